"""Footsteps: where and when each foot is planted, and how it swings between plants.

A gait clock ψ counts steps. Each foot runs a cycle c = (ψ/2 + offset) mod 1 (left offset 0, right
0.5) and stands on the floor while c < duty (walking ~0.6, running ~0.35). A stance's plant is the
foot's anchor (the path point shifted sideways by half the hip width) at the stance's middle
frame, so the body passes over its planted foot as in real gait. When the clock stops (a
stationary segment) it first runs on to a double-support moment, so both feet end up planted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from minivista.skeleton import FPS

from .body import ANKLE_HEIGHT, HIP_HALF_WIDTH, FootTrack, heading_vectors

STOP_DUTY = 0.65  # duty used while the clock runs on to double support
DUTY_RATE = 0.02  # largest change of the duty per frame
MIN_CLEARANCE = 0.1  # m; a swing lifts the toe above the 5 cm contact height for most of its time


@dataclass
class Plant:
    start: int          # first frame of the stance
    stop: int           # last frame of the stance (inclusive)
    xz: np.ndarray      # (2,) where the ankle stands
    yaw: float          # direction the foot points
    clearance: float = 0.08   # lift of the swing that leaves this plant
    via: np.ndarray | None = None  # (2,) optional point the swing passes over (kicks)


def smootherstep(s: np.ndarray) -> np.ndarray:
    """6s⁵ - 15s⁴ + 10s³: zero velocity and acceleration at both ends."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (s * (6 * s - 15) + 10)


def track_from_plants(plants: list[Plant], frames: int) -> FootTrack:
    """Ankle positions over time: fixed on each plant, a lifted arc between consecutive plants."""
    ankle = np.zeros((frames, 3))
    yaw = np.zeros(frames)
    contact = np.zeros(frames, dtype=bool)
    for plant in plants:
        span = slice(max(plant.start, 0), min(plant.stop, frames - 1) + 1)
        ankle[span] = (plant.xz[0], ANKLE_HEIGHT, plant.xz[1])
        yaw[span] = plant.yaw
        contact[span] = True
    for leaving, landing in zip(plants[:-1], plants[1:]):
        swing = np.arange(leaving.stop + 1, landing.start)
        swing = swing[(swing >= 0) & (swing < frames)]
        if len(swing) == 0:
            continue
        s = (swing - leaving.stop) / (landing.start - leaving.stop)
        progress = smootherstep(s)[:, None]
        if leaving.via is None:
            horizontal = (1 - progress) * leaving.xz + progress * landing.xz
        else:  # quadratic Bezier through the via point's control
            horizontal = ((1 - progress) ** 2 * leaving.xz + 2 * progress * (1 - progress) * leaving.via
                          + progress**2 * landing.xz)
        # The toe leaves the floor faster than the foot moves forward (heel-off, then swing).
        lift = max(leaving.clearance, MIN_CLEARANCE) * np.sin(np.pi * s) ** 0.3
        ankle[swing, 0], ankle[swing, 2] = horizontal[:, 0], horizontal[:, 1]
        ankle[swing, 1] = ANKLE_HEIGHT + lift
        turn = np.remainder(landing.yaw - leaving.yaw + np.pi, 2 * np.pi) - np.pi
        yaw[swing] = leaving.yaw + progress[:, 0] * turn
    return FootTrack(ankle=ankle, yaw=yaw, contact=contact)


def anchors(root_xz: np.ndarray, heading: np.ndarray) -> dict[str, np.ndarray]:
    _, left = heading_vectors(heading)
    return {"left": root_xz + HIP_HALF_WIDTH * left, "right": root_xz - HIP_HALF_WIDTH * left}


def gait_clock(stepping: np.ndarray, cadence: np.ndarray, duty: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Steps taken by each frame, ψ (T,), and the duty actually in force (T,).

    The duty moves gradually towards its target (the segment's duty while stepping, STOP_DUTY
    while stopping), and never rises past a foot that is in the air: a swing in progress always
    lands where and when it was going to. Clips start from double support, right foot next.
    """
    frames = len(stepping)
    phase = np.zeros(frames)
    duty_used = np.zeros(frames)
    duty_used[0] = max(duty[0], STOP_DUTY)
    phase[0] = duty_used[0] - 0.5
    for t in range(1, frames):
        previous = duty_used[t - 1]
        cycles = ((phase[t - 1] / 2) % 1.0, (phase[t - 1] / 2 + 0.5) % 1.0)
        target = duty[t] if stepping[t] else STOP_DUTY
        new = previous + np.clip(target - previous, -DUTY_RATE, DUTY_RATE)
        if new > previous:
            new = min([new, *(c for c in cycles if c >= previous)])
        duty_used[t] = new
        settled = all(c < new for c in cycles)
        if stepping[t] or not settled:
            phase[t] = phase[t - 1] + max(cadence[t], 1.6) / FPS
        else:
            phase[t] = phase[t - 1]
    return phase, duty_used


def plan_steps(root_xz: np.ndarray, heading: np.ndarray, stepping: np.ndarray, cadence: np.ndarray,
               duty: np.ndarray, clearance: np.ndarray) -> tuple[dict[str, FootTrack], np.ndarray]:
    """Both feet's tracks for a body moving along root_xz with the given gait; and ψ."""
    frames = len(heading)
    phase, duty_used = gait_clock(stepping, cadence, duty)
    foot_anchors = anchors(root_xz, heading)
    tracks = {}
    for side, offset in (("left", 0.0), ("right", 0.5)):
        cycle = (phase / 2 + offset) % 1.0
        in_stance = cycle < duty_used
        plants = []
        t = 0
        while t < frames:
            if not in_stance[t]:
                t += 1
                continue
            start = t
            while t + 1 < frames and in_stance[t + 1]:
                t += 1
            # The body passes over the foot in the middle of a normal stance; a long closing
            # stance (the body stopping) keeps the foothold of a normal one.
            normal_stance = duty_used[start] * 2 / max(cadence[start], 1.6) * FPS
            middle = min((start + t) // 2, start + int(normal_stance / 2))
            plants.append(Plant(start, t, foot_anchors[side][middle].copy(), float(heading[middle]),
                                clearance=float(clearance[min(t + 1, frames - 1)])))
            t += 1
        # A foot that starts or ends the clip mid-swing stands where it lands or left.
        plants[0].start, plants[-1].stop = 0, frames - 1
        tracks[side] = track_from_plants(plants, frames)
    return tracks, phase
