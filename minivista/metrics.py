"""Metrics on motions. This file starts with the physical ones; evaluation adds the learned ones.

Foot skating ratio (GMD, SMooDi, VISTA; REFERENCE §6): a foot joint (10 or 11) is in contact at
frame t when its height is below 5 cm at t and t+1; frame t skates when a foot in contact moves
horizontally faster than 0.5 m/s, both at t and on a 5-frame mean. The ratio is skating frames
over T-1. Padded frames are masked out, a fault of the public code that we do not repeat.
"""

from __future__ import annotations

import numpy as np

from .skeleton import FPS

FOOT_JOINTS = (10, 11)
CONTACT_HEIGHT = 0.05   # m
SKATE_SPEED = 0.5       # m/s


def foot_skating_ratio(joints: np.ndarray, lengths: np.ndarray | None = None, fps: int = FPS) -> np.ndarray:
    """(B, T, 22, 3) or (T, 22, 3) joints, true lengths (B,) -> skating ratio per motion (B,) or scalar."""
    joints = np.asarray(joints, dtype=np.float64)
    single = joints.ndim == 3
    joints = joints[None] if single else joints
    if joints.ndim != 4 or joints.shape[2:] != (22, 3):
        raise ValueError(f"joints must be (B, T, 22, 3) or (T, 22, 3), got {joints.shape}")
    batch, frames = joints.shape[:2]
    lengths = np.full(batch, frames) if lengths is None else np.asarray(lengths)
    feet = joints[:, :, FOOT_JOINTS]                                                # (B, T, 2, 3)
    contact = (feet[:, :-1, :, 1] < CONTACT_HEIGHT) & (feet[:, 1:, :, 1] < CONTACT_HEIGHT)  # (B, T-1, 2)
    speed = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=1), axis=-1) * fps      # (B, T-1, 2)
    kernel = np.ones(5) / 5
    mean_speed = np.apply_along_axis(lambda s: np.convolve(s, kernel, mode="same"), 1, speed)
    skating = (contact & (speed > SKATE_SPEED) & (mean_speed > SKATE_SPEED)).any(axis=-1)  # (B, T-1)
    valid = np.arange(frames - 1)[None, :] < (lengths[:, None] - 1)
    ratio = (skating & valid).sum(axis=1) / np.maximum(lengths - 1, 1)
    return float(ratio[0]) if single else ratio
