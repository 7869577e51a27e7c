"""The 67-dim motion features of MARDM (HumanML3D's 263 dims 0:67), their inverse, and normalisation.

A motion of T frames of joint positions becomes T-1 frames of features (docs/background.md §1):

    [0]     root angular velocity about Y: half the change of facing angle per frame
    [1:3]   root X/Z velocity, expressed in the root's facing frame of the next frame (m/frame)
    [3]     root height
    [4:67]  joints 1..21 relative to the root: X/Z minus the root's X/Z, Y absolute,
            rotated so that the root faces +Z

The facing angle φ_t is the yaw that turns the body's forward direction to +Z. HumanML3D estimates
the forward direction from the hips and shoulders, smooths it in time (Gaussian, σ = 20 frames)
and, through a known unfixed quirk of its inverse kinematics, uses the hips in reverse order:

    across_t = (p_l_hip - p_r_hip) + (p_r_shoulder - p_l_shoulder),   forward_t = up × across_t

We keep the quirk so that our features match the released ones. Yaw is handled as an angle, not as
a quaternion: a yaw quaternion (cos φ/2, 0, sin φ/2, 0) has y part sin(φ/2), so HumanML3D's
"arcsin of the y part of r_{t+1} r_t⁻¹" is Δφ/2, which is what we store. We take Δφ the short way
round, where HumanML3D's arcsin flips sign on the one frame at which the facing crosses ±180°.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import torch

from .atomic_io import atomic_save_npy
from .skeleton import FACE_JOINTS, NUM_JOINTS

FEATURE_DIM = 67
SMOOTHING_SIGMA = 20.0   # frames; the Gaussian that smooths the facing direction
FEATURE_GROUPS = ((0, 1), (1, 3), (3, 4), (4, 67))  # dims whose std is averaged (MARDM)


# ---------------------------------------------------------------------------------------------
# Input handling: numpy in, numpy out; torch in, torch out
# ---------------------------------------------------------------------------------------------

def _as_tensor(array, trailing_shape: tuple[int, ...], name: str, min_frames: int):
    is_numpy = not isinstance(array, torch.Tensor)
    tensor = torch.as_tensor(np.asarray(array, dtype=np.float64)) if is_numpy else array
    if tuple(tensor.shape[tensor.dim() - len(trailing_shape):]) != trailing_shape or tensor.dim() < len(trailing_shape) + 1:
        raise ValueError(f"{name} must have shape (..., T, {', '.join(map(str, trailing_shape))}), "
                         f"got {tuple(tensor.shape)}")
    frames = tensor.shape[-len(trailing_shape) - 1]
    if frames < min_frames:
        raise ValueError(f"{name} needs at least {min_frames} frames, got {frames}")
    if not torch.isfinite(tensor).all():
        raise ValueError(f"{name} contains NaN or infinite values; clean or drop that motion first")
    return tensor, is_numpy


def rotate_y(vectors: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rotate (..., 3) vectors about +Y by `angle` (broadcast against vectors[..., 0])."""
    cos, sin = torch.cos(angle), torch.sin(angle)
    x, y, z = vectors.unbind(-1)
    return torch.stack([x * cos + z * sin, y, -x * sin + z * cos], dim=-1)


def _wrap_angle(angle: torch.Tensor) -> torch.Tensor:
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


# ---------------------------------------------------------------------------------------------
# Facing direction
# ---------------------------------------------------------------------------------------------

def _gaussian_smooth_time(signal: torch.Tensor, sigma: float) -> torch.Tensor:
    """scipy.ndimage.gaussian_filter1d(signal, sigma, axis=-2, mode='nearest'), truncate 4σ."""
    radius = int(4.0 * sigma + 0.5)
    offsets = torch.arange(-radius, radius + 1, dtype=signal.dtype, device=signal.device)
    weights = torch.exp(-0.5 * (offsets / sigma) ** 2)
    weights = weights / weights.sum()                                    # (K,)
    frames = signal.shape[-2]
    # 'nearest' extends the first and last frame as far as the window reaches.
    index = (torch.arange(frames, device=signal.device)[:, None]
             + torch.arange(-radius, radius + 1, device=signal.device)[None, :]).clamp(0, frames - 1)
    windows = signal[..., index, :]                                      # (..., T, K, C)
    return torch.einsum("...tkc,k->...tc", windows, weights)


def facing_angles(joints) -> torch.Tensor:
    """φ_t, the yaw about +Y that turns the smoothed forward direction to +Z: (..., T, 22, 3) -> (..., T)."""
    joints = torch.as_tensor(joints)
    r_hip, l_hip, r_shoulder, l_shoulder = FACE_JOINTS
    across = (joints[..., l_hip, :] - joints[..., r_hip, :]) + (joints[..., r_shoulder, :] - joints[..., l_shoulder, :])
    across = across / torch.linalg.norm(across, dim=-1, keepdim=True)
    # forward = up × across, with up = (0, 1, 0): (a_z, 0, -a_x)
    forward = torch.stack([across[..., 2], torch.zeros_like(across[..., 0]), -across[..., 0]], dim=-1)
    forward = _gaussian_smooth_time(forward, SMOOTHING_SIGMA)
    # R_y(φ) f = +Z  <=>  f = (-sin φ, cos φ)
    return torch.atan2(-forward[..., 0], forward[..., 2])


# ---------------------------------------------------------------------------------------------
# Joints <-> features
# ---------------------------------------------------------------------------------------------

def joints_to_features(joints):
    """(..., T, 22, 3) joint positions -> (..., T-1, 67) features, as HumanML3D's process_file.

    The floor is moved to the lowest joint (HumanML3D does the same); the features do not depend
    on where the motion stands or which way it faces, so no other normalisation is needed.
    """
    joints, is_numpy = _as_tensor(joints, (NUM_JOINTS, 3), "joints", min_frames=2)
    floor = joints[..., 1].amin(dim=(-2, -1), keepdim=True)             # (..., 1, 1)
    joints = joints.clone()
    joints[..., 1] = joints[..., 1] - floor
    facing = facing_angles(joints)                                       # (..., T)
    root = joints[..., 0, :]                                             # (..., T, 3)

    rotation_velocity = _wrap_angle(facing[..., 1:] - facing[..., :-1]) / 2          # (..., T-1)
    root_velocity = rotate_y(root[..., 1:, :] - root[..., :-1, :], facing[..., 1:])  # (..., T-1, 3)
    local = joints[..., 1:, :].clone()                                   # (..., T, 21, 3)
    local[..., 0] = local[..., 0] - root[..., None, 0]
    local[..., 2] = local[..., 2] - root[..., None, 2]
    local = rotate_y(local, facing[..., None])
    features = torch.cat([
        rotation_velocity[..., :, None],
        root_velocity[..., [0, 2]],
        root[..., :-1, 1:2],
        local[..., :-1, :, :].flatten(-2),
    ], dim=-1)                                                           # (..., T-1, 67)
    return features.numpy() if is_numpy else features


def features_to_joints(features):
    """(..., T, 67) features -> (..., T, 22, 3) joints (HumanML3D's recover_from_ric).

    The first frame faces +Z with the root above the origin: φ_0 = 0, φ_t = 2 Σ_{s<t} f_s[0],
    root_t = Σ_{s<t} R_y(-φ_{s+1}) v_s, joints_t = R_y(-φ_t) local_t + root_t.
    """
    features, is_numpy = _as_tensor(features, (FEATURE_DIM,), "features", min_frames=1)
    half_angle_steps = features[..., :-1, 0]
    facing = 2 * torch.cat([torch.zeros_like(features[..., :1, 0]), torch.cumsum(half_angle_steps, dim=-1)], dim=-1)
    velocity = torch.zeros(features.shape[:-1] + (3,), dtype=features.dtype, device=features.device)
    velocity[..., 1:, 0] = features[..., :-1, 1]
    velocity[..., 1:, 2] = features[..., :-1, 2]
    root = torch.cumsum(rotate_y(velocity, -facing), dim=-2)            # (..., T, 3)
    root[..., 1] = features[..., 3]
    local = features[..., 4:FEATURE_DIM].unflatten(-1, (NUM_JOINTS - 1, 3))
    joints = rotate_y(local, -facing[..., None])                        # (..., T, 21, 3)
    joints = torch.cat([root[..., None, :], joints + root[..., None, :] * torch.tensor(
        [1.0, 0.0, 1.0], dtype=features.dtype, device=features.device)], dim=-2)
    return joints.numpy() if is_numpy else joints


def canonicalize(joints):
    """Place a motion as `features_to_joints` returns it: lowest joint on the floor, root above
    the origin at frame 0, facing +Z at frame 0 (by the same smoothed facing the features use).

    For a canonical motion, features_to_joints(joints_to_features(x)) == x[:-1] to float precision.
    """
    joints, is_numpy = _as_tensor(joints, (NUM_JOINTS, 3), "joints", min_frames=2)
    joints = joints.clone()
    joints[..., 1] = joints[..., 1] - joints[..., 1].amin(dim=(-2, -1), keepdim=True)
    start = joints[..., :1, :1, :] * torch.tensor([1.0, 0.0, 1.0], dtype=joints.dtype, device=joints.device)
    joints = joints - start
    joints = rotate_y(joints, facing_angles(joints)[..., :1, None])
    return joints.numpy() if is_numpy else joints


# ---------------------------------------------------------------------------------------------
# Normalisation
# ---------------------------------------------------------------------------------------------

class Normalizer:
    """Per-dim mean, std averaged within the groups [0:1] [1:3] [3:4] [4:67] (MARDM)."""

    def __init__(self, mean: np.ndarray, std: np.ndarray):
        mean, std = np.asarray(mean, dtype=np.float32), np.asarray(std, dtype=np.float32)
        if mean.shape != (FEATURE_DIM,) or std.shape != (FEATURE_DIM,):
            raise ValueError(f"mean and std must be ({FEATURE_DIM},), got {mean.shape} and {std.shape}")
        if not (np.isfinite(mean).all() and np.isfinite(std).all() and (std > 0).all()):
            raise ValueError("mean and std must be finite with std > 0; refit the normaliser")
        self.mean, self.std = mean, std

    @classmethod
    def fit(cls, motions: list[np.ndarray]) -> "Normalizer":
        """Fit on a list of (T, 67) feature arrays (all frames of all motions pooled)."""
        frames = np.concatenate([np.asarray(m, dtype=np.float64) for m in motions], axis=0)
        if frames.ndim != 2 or frames.shape[1] != FEATURE_DIM:
            raise ValueError(f"motions must be (T, {FEATURE_DIM}) arrays, got pooled shape {frames.shape}")
        mean = frames.mean(axis=0)
        per_dim_std = frames.std(axis=0)
        std = np.empty(FEATURE_DIM)
        for start, stop in FEATURE_GROUPS:
            std[start:stop] = per_dim_std[start:stop].mean()
        return cls(mean, np.maximum(std, 1e-6))

    @classmethod
    def from_humanml3d(cls, mean_263: np.ndarray, std_263: np.ndarray) -> "Normalizer":
        """HumanML3D's released Mean.npy / Std.npy (263 dims) restricted to the first 67."""
        return cls(np.asarray(mean_263)[:FEATURE_DIM], np.asarray(std_263)[:FEATURE_DIM])

    def normalize(self, features):
        mean, std = self._like(features)
        return (features - mean) / std

    def denormalize(self, features):
        mean, std = self._like(features)
        return features * std + mean

    def _like(self, features):
        if features.shape[-1] != FEATURE_DIM:
            raise ValueError(f"features must end in {FEATURE_DIM} dims, got shape {tuple(features.shape)}")
        if isinstance(features, torch.Tensor):
            return (torch.as_tensor(self.mean, dtype=features.dtype, device=features.device),
                    torch.as_tensor(self.std, dtype=features.dtype, device=features.device))
        return self.mean, self.std

    def save(self, directory: str | Path) -> None:
        """Write Mean.npy and Std.npy (HumanML3D's names), each atomically."""
        directory = Path(directory)
        atomic_save_npy(directory / "Mean.npy", self.mean)
        atomic_save_npy(directory / "Std.npy", self.std)

    @classmethod
    def load(cls, directory: str | Path) -> "Normalizer":
        directory = Path(directory)
        try:
            mean, std = np.load(directory / "Mean.npy"), np.load(directory / "Std.npy")
        except FileNotFoundError as error:
            raise FileNotFoundError(f"{error.filename} is missing: build the dataset first "
                                    f"(python -m data_synth --out {directory.parent})") from None
        except ValueError as error:
            raise ValueError(f"Mean.npy/Std.npy in {directory} are corrupt ({error}); rebuild the dataset") from None
        if mean.shape[-1] == 263:  # real HumanML3D statistics
            return cls.from_humanml3d(mean, std)
        return cls(mean, std)

    def __repr__(self) -> str:
        return f"Normalizer(std by group={json.dumps([round(float(self.std[a]), 4) for a, _ in FEATURE_GROUPS])})"

