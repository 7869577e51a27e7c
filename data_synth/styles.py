"""Styles: transformations of *how* any content is performed, never of *what* is done.

A style rewrites the upper body, the pelvis tilt and height and the timing of a `Performance`; it
never touches the path, the heading or the footsteps, so a styled walk covers the same ground in
the same time. Each style mixes three kinds of change:

    pose       arm, torso and head postures (Aeroplane's wings, ArmsFolded, Superman's reach)
    timing     Robot's hold-and-snap, Chicken's head bob locked to the steps, Drunk's lagging sway
    amplitude  how far the arms swing, how much the torso banks or bounces

An arm the content action drives (a wave, a clap) keeps its motion: the style's arm pose enters it
only with CONTENT_ARM_WEIGHT, so in a conflict ("claps while walking" in Aeroplane style) content
wins on that arm while the style still shows in the torso, head, timing and the other arm.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from minivista.skeleton import FPS, JOINT_INDEX as J

from .body import Performance

CONTENT_ARM_WEIGHT = 0.3
PAPER_STYLES = ("Aeroplane", "ArmsFolded", "Chicken", "Robot", "Superman")


@dataclass(frozen=True)
class StylePose:
    """Angles (X, Y, Z) for the left side; the right side mirrors them."""
    shoulder: tuple = (0.0, 0.0, 0.0)
    elbow: tuple = (0.0, 0.0, 0.0)
    collar: tuple = (0.0, 0.0, 0.0)
    spine: tuple = (0.0, 0.0, 0.0)      # split over spine1..3
    neck: tuple = (0.0, 0.0, 0.0)
    swing_scale: float = 1.0            # multiplies the gait's arm swing
    pelvis_drop: float = 0.0            # m, knees bent


def _side_mirror(side: str) -> np.ndarray:
    return np.array([1.0, -1.0, -1.0]) if side == "right" else np.ones(3)


def apply_pose(performance: Performance, pose: StylePose, strength: float) -> Performance:
    euler = performance.euler.copy()
    for side, (collar, shoulder, elbow) in (("left", ("l_collar", "l_shoulder", "l_elbow")),
                                            ("right", ("r_collar", "r_shoulder", "r_elbow"))):
        weight = strength * (CONTENT_ARM_WEIGHT if side in performance.arms_used else 1.0)
        mirror = _side_mirror(side)
        euler[:, J[shoulder]] += weight * np.array(pose.shoulder) * mirror
        euler[:, J[elbow]] += weight * np.array(pose.elbow) * mirror
        euler[:, J[collar]] += strength * np.array(pose.collar) * mirror
    for joint in ("spine1", "spine2", "spine3"):
        euler[:, J[joint]] += strength * np.array(pose.spine) / 3
    euler[:, J["neck"]] += strength * np.array(pose.neck)
    swing = performance.arm_swing * (1 + strength * (pose.swing_scale - 1))
    return replace(performance, euler=euler, arm_swing=swing,
                   pelvis_height=performance.pelvis_height - strength * pose.pelvis_drop)


def hold_and_snap(signal: np.ndarray, rate_hz: float, snap_frames: int = 2) -> np.ndarray:
    """Sample a (T, ...) signal at rate_hz, hold each sample, and snap to the next in snap_frames."""
    frames = len(signal)
    hold = max(int(round(FPS / rate_hz)), snap_frames + 1)
    keys = np.arange(0, frames, hold)
    output = np.empty_like(signal)
    for index, key in enumerate(keys):
        stop = keys[index + 1] if index + 1 < len(keys) else frames
        target = signal[key]
        previous = signal[keys[index - 1]] if index > 0 else target
        output[key:stop] = target
        for k in range(min(snap_frames, stop - key)):  # a short linear snap from the last hold
            blend = (k + 1) / (snap_frames + 1)
            output[key + k] = previous + blend * (target - previous)
    return output


# ---------------------------------------------------------------------------------------------
# The styles
# ---------------------------------------------------------------------------------------------

def aeroplane(performance, rng, strength):
    styled = apply_pose(performance, StylePose(shoulder=(-0.15, 0, 1.45), elbow=(0, 0, 0.05), swing_scale=0.1), strength)
    # Bank like wings: roll the torso with the steps and into turns.
    turn_rate = np.gradient(performance.heading) * FPS
    bank = 0.12 * np.sin(np.pi * performance.gait_phase + rng.uniform(0, 0.5)) + 0.25 * np.clip(turn_rate, -1.5, 1.5)
    styled.euler[:, J["spine2"], 2] += strength * bank
    return styled


def arms_folded(performance, rng, strength):
    return apply_pose(performance, StylePose(shoulder=(-0.35, -1.35, 0.15), elbow=(-1.9, 0, 0), collar=(0, 0, 0.12),
                                             spine=(-0.08, 0, 0), swing_scale=0.0), strength)


def chicken(performance, rng, strength):
    styled = apply_pose(performance, StylePose(shoulder=(0.1, -0.9, 0.55), elbow=(-2.2, 0, 0), spine=(0.2, 0, 0),
                                               neck=(0.15, 0, 0), swing_scale=0.2), strength)
    t = np.arange(performance.frames) / FPS
    flap = 0.4 * np.maximum(0, np.sin(2 * np.pi * rng.uniform(3.0, 3.8) * t))
    for side, shoulder in (("left", "l_shoulder"), ("right", "r_shoulder")):
        weight = CONTENT_ARM_WEIGHT if side in performance.arms_used else 1.0
        styled.euler[:, J[shoulder], 2] += strength * weight * flap * _side_mirror(side)[2]
    # Peck: the head thrusts forward on every step (twice per second when standing).
    clock = performance.gait_phase + 2.0 * t * (np.ptp(performance.gait_phase) < 1)
    peck = np.abs(np.sin(np.pi * clock)) ** 3
    styled.euler[:, J["neck"], 0] += strength * 0.45 * peck
    styled.euler[:, J["head"], 0] -= strength * 0.3 * peck
    return styled


def robot(performance, rng, strength):
    styled = apply_pose(performance, StylePose(shoulder=(-0.1, 0, 0.05), elbow=(-1.45, 0, 0), swing_scale=0.8), strength)
    upper = [J[n] for n in ("spine1", "spine2", "spine3", "neck", "head", "l_collar", "r_collar",
                            "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist")]
    rate = rng.uniform(2.5, 3.5)
    euler = styled.euler.copy()
    euler[:, upper] = hold_and_snap(styled.euler[:, upper], rate)
    tilt = performance.pelvis_tilt * (1 - strength)  # stiff: no pelvis rock
    return replace(styled, euler=euler, arm_swing=hold_and_snap(styled.arm_swing, rate), pelvis_tilt=tilt)


def superman(performance, rng, strength):
    styled = apply_pose(performance, StylePose(shoulder=(-2.75, 0.0, -0.12), spine=(0.25, 0, 0),
                                               neck=(-0.35, 0, 0), swing_scale=0.05), strength)
    return styled


def old(performance, rng, strength):
    styled = apply_pose(performance, StylePose(shoulder=(-0.15, 0, 0.05), elbow=(-0.5, 0, 0), spine=(0.55, 0, 0),
                                               neck=(0.35, 0, 0), swing_scale=0.3, pelvis_drop=0.05), strength)
    t = np.arange(performance.frames) / FPS
    styled.euler[:, J["head"], 1] += strength * 0.03 * np.sin(2 * np.pi * 4.5 * t)  # a slight tremor
    return styled


def proud(performance, rng, strength):
    return apply_pose(performance, StylePose(shoulder=(0.1, 0, 0.1), collar=(0, 0.25, -0.05), spine=(-0.3, 0, 0),
                                             neck=(-0.3, 0, 0), swing_scale=1.8), strength)


def hands_on_hips(performance, rng, strength):
    return apply_pose(performance, StylePose(shoulder=(0.25, 1.0, 0.75), elbow=(-1.7, 0, 0), swing_scale=0.0), strength)


def drunk(performance, rng, strength):
    styled = apply_pose(performance, StylePose(elbow=(-0.2, 0, 0), neck=(0.15, 0, 0), swing_scale=1.3), strength)
    t = np.arange(performance.frames) / FPS
    frequency, phase = rng.uniform(0.35, 0.55), rng.uniform(0, 2 * np.pi)
    sway = np.sin(2 * np.pi * frequency * t + phase)
    lagged = np.sin(2 * np.pi * frequency * t + phase - 1.2)  # the head follows the torso late
    styled.euler[:, J["spine1"], 2] += strength * 0.25 * sway
    styled.euler[:, J["neck"], 2] += strength * 0.4 * lagged
    tilt = styled.pelvis_tilt.copy()
    tilt[:, 2] -= strength * 0.08 * sway
    return replace(styled, pelvis_tilt=tilt)


STYLES: dict[str, Callable] = {
    "neutral": lambda performance, rng, strength: performance,
    "Aeroplane": aeroplane, "ArmsFolded": arms_folded, "Chicken": chicken, "Robot": robot,
    "Superman": superman, "Old": old, "Proud": proud, "HandsOnHips": hands_on_hips, "Drunk": drunk,
}
STYLE_NAMES = tuple(STYLES)


def apply_style(performance: Performance, style: str, rng: np.random.Generator, strength: float = 1.0) -> Performance:
    """The performance done in `style`; strength 0 is the content unchanged, 1 the full style."""
    if style not in STYLES:
        raise ValueError(f"unknown style {style!r}; choose one of {list(STYLES)}")
    if not 0.0 <= strength <= 1.5:
        raise ValueError(f"style strength must be in [0, 1.5], got {strength}")
    return STYLES[style](performance, rng, strength)
