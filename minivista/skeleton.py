"""The 22-joint HumanML3D skeleton and forward kinematics.

HumanML3D (and so MARDM and VISTA) describe a body by 22 joint positions in metres, Y up, the body
facing +Z at frame 0, sampled at 20 fps. This file holds the skeleton's fixed facts (docs/background.md §1)
and one function, `forward_kinematics`, that turns per-joint local rotations into joint positions:

    R_j = R_parent(j) @ L_j                  (global rotation of joint j's frame)
    p_j = p_parent(j) + R_parent(j) @ (d_j * l_j)

with L_j the local rotation, d_j the raw offset direction and l_j the bone length. Because every
position is its parent's plus a rotated bone of fixed length, bone lengths are constant by
construction, whatever the rotations are.
"""

from __future__ import annotations

import numpy as np
import torch

# ---------------------------------------------------------------------------------------------
# Fixed facts of the skeleton
# ---------------------------------------------------------------------------------------------

NUM_JOINTS = 22
FPS = 20

JOINT_NAMES = (
    "pelvis", "l_hip", "r_hip", "spine1", "l_knee", "r_knee", "spine2", "l_ankle", "r_ankle",
    "spine3", "l_foot", "r_foot", "neck", "l_collar", "r_collar", "head", "l_shoulder",
    "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist",
)
JOINT_INDEX = {name: index for index, name in enumerate(JOINT_NAMES)}

# Five chains from the pelvis: right leg, left leg, spine to head, right arm, left arm.
KINEMATIC_CHAIN = (
    (0, 2, 5, 8, 11),
    (0, 1, 4, 7, 10),
    (0, 3, 6, 9, 12, 15),
    (9, 14, 17, 19, 21),
    (9, 13, 16, 18, 20),
)


def _parents_from_chain(chains: tuple[tuple[int, ...], ...]) -> tuple[int, ...]:
    parents = [-1] * NUM_JOINTS
    for chain in chains:
        for parent, child in zip(chain[:-1], chain[1:]):
            parents[child] = parent
    return tuple(parents)


PARENTS = _parents_from_chain(KINEMATIC_CHAIN)  # PARENTS[j] is j's parent; the pelvis has -1

# Unit direction of each bone in the rest pose (joint 0 has no bone). Left is +X, forward is +Z.
OFFSET_DIRECTIONS = np.array([
    [0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, -1, 0], [0, 1, 0], [0, -1, 0],
    [0, -1, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1], [0, 1, 0], [1, 0, 0], [-1, 0, 0], [0, 0, 1],
    [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0],
], dtype=np.float64)

# Canonical bone lengths in metres, indexed by the child joint (joint 0 has none).
BONE_LENGTHS = np.array([
    0.0, 0.1031, 0.1099, 0.1316, 0.3936, 0.3902, 0.1432, 0.4324, 0.4256, 0.0574, 0.1434,
    0.1494, 0.2194, 0.1375, 0.1434, 0.1030, 0.1316, 0.1230, 0.2568, 0.2631, 0.2660, 0.2699,
], dtype=np.float64)

FOOT_JOINTS_LEFT = (7, 10)   # ankle and foot (toe) of the left leg
FOOT_JOINTS_RIGHT = (8, 11)
FACE_JOINTS = (2, 1, 17, 16)  # r_hip, l_hip, r_shoulder, l_shoulder, as HumanML3D lists them


def rest_offsets() -> np.ndarray:
    """Bone vectors of the rest pose, (22, 3): direction times length."""
    return OFFSET_DIRECTIONS * BONE_LENGTHS[:, None]


def rest_joints() -> np.ndarray:
    """Joint positions of the rest pose, (22, 3), pelvis at the origin: each joint its parent plus its bone."""
    offsets, joints = rest_offsets(), np.zeros((NUM_JOINTS, 3))
    for joint in range(1, NUM_JOINTS):
        joints[joint] = joints[PARENTS[joint]] + offsets[joint]
    return joints


def bone_lengths(joints):
    """Length of every bone of a pose or motion: (..., 22, 3) -> (..., 21), child joints 1..21."""
    children = list(range(1, NUM_JOINTS))
    parents = [PARENTS[child] for child in children]
    difference = joints[..., children, :] - joints[..., parents, :]
    if isinstance(joints, torch.Tensor):
        return torch.linalg.norm(difference, dim=-1)
    return np.linalg.norm(difference, axis=-1)


# ---------------------------------------------------------------------------------------------
# Rotations
# ---------------------------------------------------------------------------------------------

def axis_angle_to_matrix(axis_angle: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula: (..., 3) rotation vectors -> (..., 3, 3) matrices.

    R = I + sin(θ) K + (1 - cos(θ)) K², with θ = |v| and K the cross-product matrix of v/θ.
    """
    angle = torch.linalg.norm(axis_angle, dim=-1, keepdim=True)          # (..., 1)
    # The series limits keep the formula exact and differentiable at θ = 0.
    small = angle < 1e-8
    safe_angle = torch.where(small, torch.ones_like(angle), angle)
    sin_term = torch.where(small, 1.0 - angle**2 / 6.0, torch.sin(safe_angle) / safe_angle)
    cos_term = torch.where(small, 0.5 - angle**2 / 24.0, (1.0 - torch.cos(safe_angle)) / safe_angle**2)
    x, y, z = axis_angle.unbind(-1)
    zero = torch.zeros_like(x)
    cross = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1)
    cross = cross.reshape(axis_angle.shape[:-1] + (3, 3))                 # (..., 3, 3)
    identity = torch.eye(3, dtype=axis_angle.dtype, device=axis_angle.device)
    return identity + sin_term[..., None] * cross + cos_term[..., None] * (cross @ cross)


# ---------------------------------------------------------------------------------------------
# Forward kinematics
# ---------------------------------------------------------------------------------------------

def forward_kinematics(local_rotations, root_positions, offsets=None):
    """Joint positions from per-joint local rotations.

    local_rotations: (..., 22, 3, 3) rotation matrices, or (..., 22, 3) axis-angle vectors;
        entry 0 is the root's global orientation, entry j the rotation of joint j's frame
        relative to its parent's.
    root_positions: (..., 3) pelvis positions.
    offsets: (22, 3) bone vectors of the rest pose; the canonical skeleton when None.
    Returns (..., 22, 3) joint positions, numpy for numpy input, torch for torch input.
    """
    is_numpy = not isinstance(local_rotations, torch.Tensor)
    rotations = torch.as_tensor(local_rotations, dtype=torch.float64 if is_numpy else None)
    root = torch.as_tensor(root_positions, dtype=rotations.dtype, device=rotations.device)
    if rotations.shape[-1] == 3 and rotations.shape[-2] == NUM_JOINTS:
        rotations = axis_angle_to_matrix(rotations)                      # (..., 22, 3, 3)
    if rotations.shape[-3:] != (NUM_JOINTS, 3, 3):
        raise ValueError(
            f"local_rotations must be (..., {NUM_JOINTS}, 3, 3) matrices or (..., {NUM_JOINTS}, 3) "
            f"axis-angle vectors, got shape {tuple(rotations.shape)}")
    if root.shape != rotations.shape[:-3] + (3,):
        raise ValueError(
            f"root_positions must be {tuple(rotations.shape[:-3]) + (3,)} to match the rotations, "
            f"got {tuple(root.shape)}")
    bones = torch.as_tensor(rest_offsets() if offsets is None else offsets,
                            dtype=rotations.dtype, device=rotations.device)  # (22, 3)

    global_rotations = [rotations[..., 0, :, :]]
    positions = [root]
    for joint in range(1, NUM_JOINTS):  # parents always come before children in this ordering
        parent = PARENTS[joint]
        parent_rotation = global_rotations[parent]
        positions.append(positions[parent] + parent_rotation @ bones[joint])
        global_rotations.append(parent_rotation @ rotations[..., joint, :, :])
    joints = torch.stack(positions, dim=-2)                              # (..., 22, 3)
    return joints.numpy() if is_numpy else joints
