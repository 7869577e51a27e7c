"""A performance (what the body does, frame by frame) and its assembly into 22 joint positions.

Upper body by forward kinematics from local rotations (minivista.skeleton); legs by analytic
two-bone inverse kinematics towards planned ankle positions, so that a planted foot stays exactly
where it was planted. Every joint is its parent plus a bone of canonical length, so bone lengths are
exact whatever the performance asks for.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from minivista.skeleton import BONE_LENGTHS, JOINT_INDEX, NUM_JOINTS, forward_kinematics

ANKLE_HEIGHT = 0.06        # m, ankle above the floor with the foot flat (real HumanML3D: ~0.055)
STAND_PELVIS_HEIGHT = 0.86  # m, pelvis height standing upright (real HumanML3D: ~0.84-0.94)
MAX_REACH = 0.97           # fraction of the leg's length that planning lets the hip-ankle distance use
HIP_HALF_WIDTH = 0.1       # m, lateral offset of a foot's anchor from the path

LEGS = {  # side: (hip, knee, ankle, toe)
    "left": (1, 4, 7, 10),
    "right": (2, 5, 8, 11),
}
# Rest rotations that make the axis-aligned raw offsets a natural pose: the head sits above the
# neck rather than in front of it (real HumanML3D: neck->head is (0.02, 0.09, 0.06)).
REST_NECK_PITCH = -0.95   # rad about X


def leg_length(side: str) -> float:
    _, knee, ankle, _ = LEGS[side]
    return float(BONE_LENGTHS[knee] + BONE_LENGTHS[ankle])


def foot_pitch(side: str) -> float:
    """Downward pitch of the foot bone that puts the toe on the floor when the ankle is at ANKLE_HEIGHT."""
    return float(np.arcsin(ANKLE_HEIGHT / BONE_LENGTHS[LEGS[side][3]]))


def yaw_matrix(angle: np.ndarray) -> np.ndarray:
    """(...,) yaw angles about +Y -> (..., 3, 3); angle 0 faces +Z, positive turns +Z towards +X."""
    cos, sin = np.cos(angle), np.sin(angle)
    zero, one = np.zeros_like(angle), np.ones_like(angle)
    return np.stack([cos, zero, sin, zero, one, zero, -sin, zero, cos], axis=-1).reshape(angle.shape + (3, 3))


def heading_vectors(heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward and left unit vectors in the XZ plane, (T, 2) each, for heading angles (T,)."""
    forward = np.stack([np.sin(heading), np.cos(heading)], axis=-1)
    left = np.stack([np.cos(heading), -np.sin(heading)], axis=-1)
    return forward, left


@dataclass
class FootTrack:
    """Planned ankle trajectory of one foot."""
    ankle: np.ndarray    # (T, 3) world position of the ankle
    yaw: np.ndarray      # (T,) direction the foot points
    contact: np.ndarray  # (T,) bool, planted on the floor


@dataclass
class Performance:
    """Everything the body does, per frame. Styles rewrite it; `assemble` turns it into joints."""
    root_xz: np.ndarray                  # (T, 2) point on the floor the body travels along
    heading: np.ndarray                  # (T,) yaw of the pelvis; 0 faces +Z
    pelvis_height: np.ndarray            # (T,) desired pelvis height; lowered where legs cannot reach
    pelvis_shift: np.ndarray             # (T, 2) pelvis offset from the path, (left, forward) in m
    pelvis_tilt: np.ndarray              # (T, 3) pelvis rotation (Euler X, Y, Z, body frame) after heading
    euler: np.ndarray                    # (T, 22, 3) local rotations of the upper body, angles about
                                         # X, Y, Z applied in that order (R = Rz Ry Rx)
    arm_swing: np.ndarray                # (T, 2) shoulder flexion of the gait's arm swing (left, right)
    feet: dict[str, FootTrack]           # "left"/"right" ankle plans
    gait_phase: np.ndarray               # (T,) steps taken so far (fractional); styles sync to it
    arms_used: frozenset = field(default_factory=frozenset)  # arms the content drives: "left", "right"

    @property
    def frames(self) -> int:
        return len(self.heading)

    def crop(self, frames: int) -> "Performance":
        return Performance(
            root_xz=self.root_xz[:frames], heading=self.heading[:frames],
            pelvis_height=self.pelvis_height[:frames], pelvis_shift=self.pelvis_shift[:frames],
            pelvis_tilt=self.pelvis_tilt[:frames], euler=self.euler[:frames],
            arm_swing=self.arm_swing[:frames],
            feet={side: FootTrack(t.ankle[:frames], t.yaw[:frames], t.contact[:frames]) for side, t in self.feet.items()},
            gait_phase=self.gait_phase[:frames], arms_used=self.arms_used)


# ---------------------------------------------------------------------------------------------
# Assembly
# ---------------------------------------------------------------------------------------------

def feasible_pelvis_height(performance: Performance) -> np.ndarray:
    """Highest pelvis at each frame from which both hips still reach their planned ankles."""
    forward, left = heading_vectors(performance.heading)
    pelvis_xz = performance.root_xz + performance.pelvis_shift[:, :1] * left + performance.pelvis_shift[:, 1:] * forward
    limit = np.full(performance.frames, np.inf)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        hip_xz = pelvis_xz + sign * BONE_LENGTHS[LEGS[side][0]] * left
        track = performance.feet[side]
        horizontal = np.linalg.norm(track.ankle[:, [0, 2]] - hip_xz, axis=-1)
        reach = MAX_REACH * leg_length(side)
        vertical = np.sqrt(np.clip(reach**2 - horizontal**2, 1e-6, None))
        limit = np.minimum(limit, track.ankle[:, 1] + vertical)
    return limit


def _smooth_below(values: np.ndarray, ceiling: np.ndarray, radius: int = 3) -> np.ndarray:
    """Smooth a height curve without ever exceeding `ceiling` (erode, blur, clamp)."""
    limited = np.minimum(values, ceiling)
    padded = np.pad(limited, radius, mode="edge")
    eroded = np.min(np.stack([padded[i:i + len(limited)] for i in range(2 * radius + 1)]), axis=0)
    kernel = np.exp(-0.5 * (np.arange(-radius, radius + 1) / (radius / 2)) ** 2)
    blurred = np.convolve(np.pad(eroded, radius, mode="edge"), kernel / kernel.sum(), mode="valid")
    return np.minimum(blurred, ceiling)


def _two_bone_knee(hip, ankle, pole, upper, lower):
    """Knee positions for hips (T, 3), ankles (T, 3): in the plane of hip, ankle and pole (T, 3)."""
    reach = ankle - hip
    distance = np.linalg.norm(reach, axis=-1, keepdims=True)
    distance = np.clip(distance, abs(upper - lower) + 1e-6, upper + lower - 1e-9)
    direction = reach / np.linalg.norm(reach, axis=-1, keepdims=True)
    ankle = hip + direction * distance  # an unreachable target is approached as far as the leg goes
    bend = pole - np.sum(pole * direction, axis=-1, keepdims=True) * direction
    bend = bend / np.linalg.norm(bend, axis=-1, keepdims=True)
    cos_hip = (upper**2 + distance**2 - lower**2) / (2 * upper * distance)  # law of cosines
    sin_hip = np.sqrt(np.clip(1 - cos_hip**2, 0, None))
    return hip + upper * (cos_hip * direction + sin_hip * bend), ankle


def assemble(performance: Performance) -> np.ndarray:
    """Performance -> (T, 22, 3) joint positions in metres."""
    frames = performance.frames
    height = _smooth_below(performance.pelvis_height, feasible_pelvis_height(performance))
    forward, left = heading_vectors(performance.heading)
    pelvis_xz = performance.root_xz + performance.pelvis_shift[:, :1] * left + performance.pelvis_shift[:, 1:] * forward
    root = np.stack([pelvis_xz[:, 0], height, pelvis_xz[:, 1]], axis=-1)            # (T, 3)

    euler = performance.euler.copy()                                               # (T, 22, 3)
    euler[:, JOINT_INDEX["neck"], 0] += REST_NECK_PITCH
    # Flexion (arm forward) is a negative rotation about X for both arms.
    euler[:, JOINT_INDEX["l_shoulder"], 0] -= performance.arm_swing[:, 0]
    euler[:, JOINT_INDEX["r_shoulder"], 0] -= performance.arm_swing[:, 1]
    matrices = euler_to_matrix(euler)                                              # (T, 22, 3, 3)
    matrices[:, 0] = yaw_matrix(performance.heading) @ euler_to_matrix(performance.pelvis_tilt)
    joints = forward_kinematics(matrices, root)                                    # (T, 22, 3)

    forward_3d = np.stack([forward[:, 0], np.zeros(frames), forward[:, 1]], axis=-1)
    for side, (hip, knee, ankle, toe) in LEGS.items():
        track = performance.feet[side]
        foot_forward = np.stack([np.sin(track.yaw), np.zeros(frames), np.cos(track.yaw)], axis=-1)
        pole = forward_3d + foot_forward  # knees bend over the toes
        joints[:, knee], joints[:, ankle] = _two_bone_knee(
            joints[:, hip], track.ankle, pole, BONE_LENGTHS[knee], BONE_LENGTHS[ankle])
        pitch = foot_pitch(side)
        joints[:, toe] = joints[:, ankle] + BONE_LENGTHS[toe] * (
            np.cos(pitch) * foot_forward - np.sin(pitch) * np.array([0.0, 1.0, 0.0]))
    return joints


def euler_to_matrix(euler: np.ndarray) -> np.ndarray:
    """(..., 3) angles about X, Y, Z -> (..., 3, 3) matrices R = Rz Ry Rx (X is applied first)."""
    x, y, z = (euler[..., axis] for axis in range(3))
    zero, one = np.zeros_like(x), np.ones_like(x)

    def matrix(*entries):
        return np.stack(entries, axis=-1).reshape(x.shape + (3, 3))

    rot_x = matrix(one, zero, zero, zero, np.cos(x), -np.sin(x), zero, np.sin(x), np.cos(x))
    rot_y = matrix(np.cos(y), zero, np.sin(y), zero, one, zero, -np.sin(y), zero, np.cos(y))
    rot_z = matrix(np.cos(z), -np.sin(z), zero, np.sin(z), np.cos(z), zero, zero, zero, one)
    return rot_z @ rot_y @ rot_x


def empty_euler(frames: int) -> np.ndarray:
    return np.zeros((frames, NUM_JOINTS, 3))
