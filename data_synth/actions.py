"""Content actions: what is done, with continuous parameters, and how actions compose.

Each action builds a `Segment`: how the body travels (velocity in its own frame, turn rate), its
gait (stepping, cadence, duty, foot clearance), its pelvis and its upper-body rotations. `compose`
joins segments in time (sequential) and `overlay` lays an arm action over a locomotion
(concurrent), then plans the footsteps and returns a `Performance`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from minivista.skeleton import FPS, JOINT_INDEX as J

from .body import STAND_PELVIS_HEIGHT, Performance, empty_euler, heading_vectors
from .gait import Plant, anchors, plan_steps, smootherstep, track_from_plants

PAD_FRAMES = 30  # frames simulated past the end so that a swing in progress at the cut is a real one
L_ARM = ("l_shoulder", "l_elbow", "l_wrist")
R_ARM = ("r_shoulder", "r_elbow", "r_wrist")


@dataclass
class Segment:
    """A stretch of one action, n frames."""
    action: str
    params: dict
    velocity: np.ndarray        # (n, 2) body-frame (left, forward) velocity, m/s
    turn_rate: np.ndarray       # (n,) rad/s, positive turns left (towards +X from +Z)
    stepping: np.ndarray        # (n,) bool, the gait clock runs
    cadence: np.ndarray         # (n,) steps per second
    duty: np.ndarray            # (n,) fraction of a foot's cycle spent on the floor
    clearance: np.ndarray       # (n,) m, swing lift
    pelvis_drop: np.ndarray     # (n,) m below standing height
    pelvis_shift: np.ndarray    # (n, 2) m, (left, forward) offset from the path
    pelvis_tilt: np.ndarray     # (n, 3) Euler angles of the pelvis
    euler: np.ndarray           # (n, 22, 3) upper-body local rotations
    swing: np.ndarray           # (n, 2) arm-swing amplitude (left, right), rad
    bob: np.ndarray             # (n,) m, vertical bounce of the gait
    arms_used: frozenset = frozenset()
    custom_feet: Callable | None = None  # (root_xz, heading) -> {side: [Plant]} for jumps and kicks

    @property
    def frames(self) -> int:
        return len(self.turn_rate)


def blank_segment(action: str, params: dict, frames: int) -> Segment:
    return Segment(
        action=action, params=params, velocity=np.zeros((frames, 2)), turn_rate=np.zeros(frames),
        stepping=np.zeros(frames, dtype=bool), cadence=np.full(frames, 1.8), duty=np.full(frames, 0.62),
        clearance=np.full(frames, 0.08), pelvis_drop=np.zeros(frames), pelvis_shift=np.zeros((frames, 2)),
        pelvis_tilt=np.zeros((frames, 3)), euler=empty_euler(frames), swing=np.zeros((frames, 2)),
        bob=np.zeros(frames))


def envelope(frames: int, ramp_in: int, ramp_out: int | None = None) -> np.ndarray:
    """0 -> 1 -> 0 with smooth ramps, (frames,)."""
    t = np.arange(frames, dtype=float)
    ramp_out = ramp_in if ramp_out is None else ramp_out
    return smootherstep(t / max(ramp_in, 1)) * smootherstep((frames - 1 - t) / max(ramp_out, 1))


def seconds(frames: int) -> np.ndarray:
    return np.arange(frames) / FPS


# ---------------------------------------------------------------------------------------------
# Locomotion
# ---------------------------------------------------------------------------------------------

def _locomotion(action, params, frames, velocity, turn_rate, cadence, duty, clearance, swing, bob,
                lean=0.0, elbow=-0.25) -> Segment:
    segment = blank_segment(action, params, frames)
    speed_in = smootherstep(np.arange(frames) / (0.6 * FPS))  # start from standing
    segment.velocity = np.asarray(velocity, dtype=float)[None, :] * speed_in[:, None]
    segment.turn_rate = np.full(frames, float(turn_rate)) * speed_in
    segment.stepping[:] = True
    segment.cadence[:], segment.duty[:], segment.clearance[:] = cadence, duty, clearance
    segment.swing[:] = swing
    segment.bob[:] = bob
    segment.pelvis_tilt[:, 0] = lean * speed_in
    for elbow_joint in ("l_elbow", "r_elbow"):
        segment.euler[:, J[elbow_joint], 0] = elbow
    return segment


def walk(params, frames):
    speed = params["speed"]
    return _locomotion("walk", params, frames, (0.0, speed), 0.0, 1.5 + 0.4 * speed, 0.62,
                       params["step_height"], 0.2 + 0.15 * speed, 0.02)


def run(params, frames):
    speed = params["speed"]
    return _locomotion("run", params, frames, (0.0, speed), 0.0, 2.2 + 0.2 * speed, 0.38,
                       params["step_height"], 0.45 + 0.05 * speed, 0.04, lean=0.18, elbow=-1.4)


def walk_backward(params, frames):
    return _locomotion("walk_backward", params, frames, (0.0, -params["speed"]), 0.0, 1.8, 0.66,
                       params["step_height"], 0.15, 0.015)


def run_backward(params, frames):
    return _locomotion("run_backward", params, frames, (0.0, -params["speed"]), 0.0, 2.6, 0.42,
                       params["step_height"], 0.35, 0.03, lean=-0.05, elbow=-1.3)


def sidestep(params, frames):
    sign = 1.0 if params["direction"] == "left" else -1.0
    return _locomotion("sidestep", params, frames, (sign * params["speed"], 0.0), 0.0, 2.0, 0.66,
                       params["step_height"], 0.05, 0.01)


def sidestep_run(params, frames):
    sign = 1.0 if params["direction"] == "left" else -1.0
    return _locomotion("sidestep_run", params, frames, (sign * params["speed"], 0.0), 0.0, 2.8, 0.5,
                       params["step_height"], 0.05, 0.02, elbow=-0.9)


def turn_in_place(params, frames):
    segment = _locomotion("turn_in_place", params, frames, (0.0, 0.0), 0.0, 1.9, 0.66, 0.05, 0.05, 0.01)
    sign = 1.0 if params["direction"] == "left" else -1.0
    profile = envelope(frames, frames // 4)
    segment.turn_rate = sign * np.radians(params["angle"]) * profile / (profile.sum() / FPS)
    return segment


def walk_circle(params, frames):
    sign = 1.0 if params["direction"] == "left" else -1.0
    speed = params["speed"]
    return _locomotion("walk_circle", params, frames, (0.0, speed), sign * speed / params["radius"],
                       1.5 + 0.4 * speed, 0.62, params["step_height"], 0.2 + 0.15 * speed, 0.02)


# ---------------------------------------------------------------------------------------------
# Stationary actions (feet stay planted)
# ---------------------------------------------------------------------------------------------

def _arm(euler, side, shoulder=(0.0, 0.0, 0.0), elbow=(0.0, 0.0, 0.0)):
    """Add angles (X, Y, Z; each a number or a (n,) curve) to one arm's shoulder and elbow.

    Angles are given for the left arm; the right arm mirrors them (Y and Z change sign).
    """
    mirror = np.array([1.0, -1.0, -1.0]) if side == "right" else np.ones(3)
    names = L_ARM if side == "left" else R_ARM
    for joint, angles in ((names[0], shoulder), (names[1], elbow)):
        euler[:, J[joint]] += np.asarray(angles, dtype=float).T.reshape(-1, 3) * mirror


def _stack(*channels, frames):
    return np.stack([np.broadcast_to(np.asarray(c, dtype=float), (frames,)) for c in channels], axis=0)


def wave(params, frames):
    segment = blank_segment("wave", params, frames)
    t, on = seconds(frames), envelope(frames, 10)
    oscillation = params["amplitude"] * np.sin(2 * np.pi * params["frequency"] * t)
    _arm(segment.euler, params["hand"], shoulder=_stack(-0.3 * on, 0, 2.3 * on, frames=frames),
         elbow=_stack(0, 0, (0.5 + oscillation) * on, frames=frames))
    segment.arms_used = frozenset({params["hand"]})
    return segment


def clap(params, frames):
    segment = blank_segment("clap", params, frames)
    t, on = seconds(frames), envelope(frames, 10)
    apart = 0.5 * (1 + np.cos(2 * np.pi * params["frequency"] * t))  # 0 when the hands meet
    for side in ("left", "right"):
        _arm(segment.euler, side, shoulder=_stack(-1.1 * on, -(0.55 - 0.35 * apart) * on, 0, frames=frames),
             elbow=_stack(-0.9 * on, 0, 0, frames=frames))
    segment.arms_used = frozenset({"left", "right"})
    return segment


def punch(params, frames):
    segment = blank_segment("punch", params, frames)
    guard = envelope(frames, 10)
    hands = ["left", "right"] if params["hand"] == "alternate" else [params["hand"]]
    strike = {side: np.zeros(frames) for side in ("left", "right")}
    period = frames / (params["count"] + 1)
    for k in range(params["count"]):
        centre = (k + 1) * period
        phase = (np.arange(frames) - centre) / (params["speed"] * FPS)
        strike[hands[k % len(hands)]] += np.exp(-0.5 * (phase / 0.35) ** 2)
    for side in ("left", "right"):
        extend = np.clip(strike[side], 0, 1)
        _arm(segment.euler, side, shoulder=_stack(-(0.9 + 0.6 * extend) * guard, -0.3 * guard, 0.1 * guard, frames=frames),
             elbow=_stack(-(2.0 - 1.9 * extend) * guard, 0, 0, frames=frames))
        twist = (1 if side == "left" else -1) * -0.25 * extend
        segment.euler[:, J["spine3"], 1] += twist
    segment.arms_used = frozenset({"left", "right"})
    return segment


def raise_arms(params, frames):
    segment = blank_segment("raise_arms", params, frames)
    up = envelope(frames, int(0.35 * frames))
    for side in ("left", "right"):
        _arm(segment.euler, side, shoulder=_stack(-params["height"] * up, 0, 0.15 * up, frames=frames))
    segment.arms_used = frozenset({"left", "right"})
    return segment


def bow(params, frames):
    segment = blank_segment("bow", params, frames)
    down = envelope(frames, int(0.3 * frames))
    for joint, share in (("spine1", 0.4), ("spine2", 0.35), ("spine3", 0.25)):
        segment.euler[:, J[joint], 0] += share * params["depth"] * down
    segment.euler[:, J["neck"], 0] += 0.3 * params["depth"] * down
    segment.pelvis_shift[:, 1] = -0.08 * params["depth"] * down  # hips back to keep balance
    return segment


def squat(params, frames):
    segment = blank_segment("squat", params, frames)
    t = np.arange(frames) / frames
    depth = params["depth"] * np.sin(np.pi * params["repetitions"] * t) ** 2 * envelope(frames, 6)
    segment.pelvis_drop = depth
    segment.pelvis_shift[:, 1] = -0.45 * depth
    segment.pelvis_tilt[:, 0] = 1.2 * depth
    for side in ("left", "right"):
        _arm(segment.euler, side, shoulder=_stack(-3.5 * depth, 0, 0, frames=frames))
    return segment


def sit_down_stand_up(params, frames):
    segment = blank_segment("sit_down_stand_up", params, frames)
    seated = envelope(frames, int(0.3 * frames))
    transition = np.abs(np.gradient(seated)) * frames * 0.3  # peaks while moving
    segment.pelvis_drop = (STAND_PELVIS_HEIGHT - params["seat_height"]) * seated
    segment.pelvis_shift[:, 1] = -0.28 * seated
    segment.pelvis_tilt[:, 0] = 0.5 * np.clip(transition, 0, 1) + 0.05 * seated
    for side in ("left", "right"):
        _arm(segment.euler, side, shoulder=_stack(-0.35 * seated - 0.4 * np.clip(transition, 0, 1), 0, 0.1 * seated, frames=frames),
             elbow=_stack(-0.6 * seated, 0, 0, frames=frames))
    return segment


def idle(params, frames):
    segment = blank_segment("idle", params, frames)
    t = seconds(frames)
    sway = params["sway"] * np.sin(2 * np.pi * 0.3 * t + params["phase"])
    segment.pelvis_shift[:, 0] = sway
    segment.pelvis_tilt[:, 2] = -1.5 * sway
    segment.euler[:, J["spine2"], 0] += 0.02 * np.sin(2 * np.pi * 0.25 * t)  # breathing
    segment.euler[:, J["head"], 1] += 0.3 * np.sin(2 * np.pi * 0.15 * t + params["phase"])
    return segment


# ---------------------------------------------------------------------------------------------
# Jumps and kicks: their feet are planned by hand
# ---------------------------------------------------------------------------------------------

def _jump(action, params, frames, distance):
    segment = blank_segment(action, params, frames)
    takeoff, flight = int(0.4 * frames), max(int(round(2 * np.sqrt(2 * params["height"] / 9.81) * FPS)), 4)
    landing = takeoff + flight
    t = np.arange(frames)
    crouch = 0.16 * (np.exp(-0.5 * ((t - takeoff + 3) / 3.5) ** 2) + np.exp(-0.5 * ((t - landing - 3) / 3.5) ** 2))
    airborne = (t >= takeoff) & (t <= landing)
    s = np.clip((t - takeoff) / flight, 0, 1)
    rise = np.where(airborne, 4 * params["height"] * s * (1 - s), 0.0)  # ballistic parabola
    segment.pelvis_drop = crouch - rise
    segment.pelvis_tilt[:, 0] = 2.0 * crouch
    travel = distance * smootherstep(s)
    segment.velocity[:, 1] = np.gradient(travel) * FPS
    swing_up = np.exp(-0.5 * ((t - takeoff) / 4.0) ** 2)
    for side in ("left", "right"):
        _arm(segment.euler, side, shoulder=_stack(-1.8 * swing_up + 0.6 * crouch / 0.16, 0, 0, frames=frames))

    def feet(root_xz, heading):
        plants = {}
        foot_anchors = anchors(root_xz, heading)
        for side in ("left", "right"):
            plants[side] = [
                Plant(0, takeoff - 1, foot_anchors[side][0].copy(), float(heading[0]), clearance=0.6 * params["height"] + 0.05),
                Plant(landing + 1, len(heading) - 1, foot_anchors[side][landing].copy(), float(heading[landing])),
            ]
        return plants

    segment.custom_feet = feet
    return segment


def jump_in_place(params, frames):
    return _jump("jump_in_place", params, frames, 0.0)


def jump_forward(params, frames):
    return _jump("jump_forward", params, frames, params["distance"])


def kick(params, frames):
    segment = blank_segment("kick", params, frames)
    kicking = params["leg"]
    start, stop = int(0.3 * frames), int(0.3 * frames) + 14
    t = np.arange(frames)
    effort = np.exp(-0.5 * ((t - (start + stop) / 2) / 4.0) ** 2)
    segment.pelvis_tilt[:, 0] = -0.25 * effort           # lean back against the kick
    segment.pelvis_shift[:, 0] = (0.06 if kicking == "right" else -0.06) * envelope(frames, 10)
    for side in ("left", "right"):
        _arm(segment.euler, side, shoulder=_stack(-0.3 * effort, 0, 0.5 * effort, frames=frames))

    def feet(root_xz, heading):
        foot_anchors = anchors(root_xz, heading)
        forward, _ = heading_vectors(heading[:1])
        home = foot_anchors[kicking][0].copy()
        target = home + forward[0] * 0.55 + (foot_anchors["left"][0] - foot_anchors["right"][0]) * (-0.5 if kicking == "left" else 0.5)
        other = "left" if kicking == "right" else "right"
        return {
            other: [Plant(0, len(heading) - 1, foot_anchors[other][0].copy(), float(heading[0]))],
            kicking: [Plant(0, start, home, float(heading[0]), clearance=params["height"], via=target),
                      Plant(stop, len(heading) - 1, home, float(heading[0]))],
        }

    segment.custom_feet = feet
    return segment


# ---------------------------------------------------------------------------------------------
# Registry: the kind of each action and how its parameters are drawn
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Action:
    name: str
    kind: str                                     # "locomotion", "stationary" or "special"
    build: Callable[[dict, int], Segment]
    sample: Callable[[np.random.Generator], dict]  # parameters, including "frames"
    arms: bool = False                            # an arm action that can overlay a locomotion


def _frames(rng, low, high):
    return int(rng.integers(low, high + 1))


def _side(rng):
    return str(rng.choice(["left", "right"]))


ACTIONS = {action.name: action for action in [
    Action("walk", "locomotion", walk, lambda r: dict(speed=float(r.uniform(0.8, 1.6)), step_height=float(r.uniform(0.07, 0.11)), frames=_frames(r, 60, 160))),
    Action("run", "locomotion", run, lambda r: dict(speed=float(r.uniform(2.0, 3.2)), step_height=float(r.uniform(0.13, 0.2)), frames=_frames(r, 50, 120))),
    Action("walk_backward", "locomotion", walk_backward, lambda r: dict(speed=float(r.uniform(0.5, 1.0)), step_height=float(r.uniform(0.06, 0.09)), frames=_frames(r, 60, 140))),
    Action("run_backward", "locomotion", run_backward, lambda r: dict(speed=float(r.uniform(1.2, 1.8)), step_height=float(r.uniform(0.1, 0.15)), frames=_frames(r, 50, 110))),
    Action("sidestep_run", "locomotion", sidestep_run, lambda r: dict(direction=_side(r), speed=float(r.uniform(0.7, 1.0)), step_height=float(r.uniform(0.08, 0.12)), frames=_frames(r, 50, 110))),
    Action("sidestep", "locomotion", sidestep, lambda r: dict(direction=_side(r), speed=float(r.uniform(0.3, 0.55)), step_height=float(r.uniform(0.06, 0.09)), frames=_frames(r, 50, 120))),
    Action("turn_in_place", "locomotion", turn_in_place, lambda r: dict(direction=_side(r), angle=float(r.uniform(60, 180)), frames=_frames(r, 40, 80))),
    Action("walk_circle", "locomotion", walk_circle, lambda r: dict(direction=_side(r), radius=float(r.uniform(1.0, 3.0)), speed=float(r.uniform(0.8, 1.3)), step_height=float(r.uniform(0.07, 0.1)), frames=_frames(r, 80, 196))),
    Action("jump_in_place", "special", jump_in_place, lambda r: dict(height=float(r.uniform(0.12, 0.3)), frames=_frames(r, 40, 70))),
    Action("jump_forward", "special", jump_forward, lambda r: dict(height=float(r.uniform(0.12, 0.25)), distance=float(r.uniform(0.4, 0.9)), frames=_frames(r, 40, 70))),
    Action("kick", "special", kick, lambda r: dict(leg=_side(r), height=float(r.uniform(0.3, 0.6)), frames=_frames(r, 40, 70))),
    Action("squat", "stationary", squat, lambda r: dict(depth=float(r.uniform(0.2, 0.38)), repetitions=int(r.integers(1, 4)), frames=_frames(r, 60, 140))),
    Action("sit_down_stand_up", "stationary", sit_down_stand_up, lambda r: dict(seat_height=float(r.uniform(0.45, 0.55)), frames=_frames(r, 80, 160))),
    Action("wave", "stationary", wave, lambda r: dict(hand=_side(r), amplitude=float(r.uniform(0.3, 0.6)), frequency=float(r.uniform(1.5, 2.5)), frames=_frames(r, 40, 100)), arms=True),
    Action("clap", "stationary", clap, lambda r: dict(frequency=float(r.uniform(1.5, 2.5)), frames=_frames(r, 40, 100)), arms=True),
    Action("punch", "stationary", punch, lambda r: dict(hand=str(r.choice(["left", "right", "alternate"])), count=int(r.integers(1, 5)), speed=float(r.uniform(0.25, 0.4)), frames=_frames(r, 40, 100)), arms=True),
    Action("raise_arms", "stationary", raise_arms, lambda r: dict(height=float(r.uniform(2.4, 3.0)), frames=_frames(r, 40, 90)), arms=True),
    Action("bow", "stationary", bow, lambda r: dict(depth=float(r.uniform(0.4, 1.1)), frames=_frames(r, 40, 90))),
    Action("idle", "stationary", idle, lambda r: dict(sway=float(r.uniform(0.01, 0.03)), phase=float(r.uniform(0, 2 * np.pi)), frames=_frames(r, 40, 120))),
]}
ARM_ACTIONS = tuple(name for name, action in ACTIONS.items() if action.arms)
LOCOMOTIONS = tuple(name for name, action in ACTIONS.items() if action.kind == "locomotion")


def build_segment(name: str, params: dict) -> Segment:
    if name not in ACTIONS:
        raise ValueError(f"unknown action {name!r}; choose one of {sorted(ACTIONS)}")
    return ACTIONS[name].build(params, params["frames"])


# ---------------------------------------------------------------------------------------------
# Composition
# ---------------------------------------------------------------------------------------------

def overlay(base: Segment, arms: Segment) -> Segment:
    """A locomotion with an arm action done at the same time ("walks forward while waving")."""
    if arms.frames != base.frames:
        raise ValueError("an overlaid arm action must be built with the base's frame count")
    combined = replace(base, euler=base.euler.copy(), swing=base.swing.copy(), arms_used=arms.arms_used)
    for side, names in (("left", L_ARM), ("right", R_ARM)):
        if side in arms.arms_used:
            combined.euler[:, [J[n] for n in names]] = arms.euler[:, [J[n] for n in names]]
            combined.swing[:, 0 if side == "left" else 1] = 0.0
    combined.euler[:, J["spine3"]] += arms.euler[:, J["spine3"]]
    return combined


# The per-frame fields of a Segment. Segments start and end at rest in pelvis drop and shift, so
# only the SMOOTHED fields need blending where two segments meet.
CHANNELS = ("velocity", "turn_rate", "stepping", "cadence", "duty", "clearance", "pelvis_drop",
            "pelvis_shift", "pelvis_tilt", "euler", "swing", "bob")
SMOOTHED = ("velocity", "turn_rate", "swing", "bob", "cadence", "pelvis_tilt", "euler")


def _concatenate(segments: list[Segment]) -> Segment:
    joined = {name: np.concatenate([getattr(s, name) for s in segments]) for name in CHANNELS}
    if len(segments) > 1:
        # Speed, turning and posture change smoothly across a boundary (no infinite accelerations).
        kernel = np.exp(-0.5 * (np.arange(-12, 13) / 4.0) ** 2)
        kernel /= kernel.sum()
        for name in SMOOTHED:
            values = joined[name].reshape(len(joined[name]), -1)
            padded = np.pad(values, ((12, 12), (0, 0)), mode="edge")
            smoothed = [np.convolve(padded[:, c], kernel, mode="valid") for c in range(values.shape[1])]
            joined[name] = np.stack(smoothed, axis=1).reshape(joined[name].shape)
    arms_used = frozenset().union(*(s.arms_used for s in segments))
    return Segment(action="+".join(s.action for s in segments), params={}, arms_used=arms_used,
                   custom_feet=segments[0].custom_feet if len(segments) == 1 else None, **joined)


def _extend(segment: Segment, extra: int) -> Segment:
    """Hold the last frame of every channel for `extra` more frames."""
    def hold(array):
        return np.concatenate([array, np.repeat(array[-1:], extra, axis=0)])
    return replace(segment, **{name: hold(getattr(segment, name)) for name in CHANNELS})


def compose(segments: list[Segment]) -> Performance:
    """Segments one after another -> the Performance of the whole clip.

    Each segment's `frames` counts feature frames; the clip has one joint frame more, because
    features are differences between consecutive frames.
    """
    if any(s.custom_feet is not None for s in segments) and len(segments) > 1:
        raise ValueError("jumps and kicks are single actions; they do not compose in sequence")
    frames = sum(s.frames for s in segments)
    whole = _extend(_concatenate(segments), PAD_FRAMES)
    heading = np.cumsum(whole.turn_rate) / FPS
    heading -= heading[0]
    forward, left = heading_vectors(heading)
    world_velocity = whole.velocity[:, :1] * left + whole.velocity[:, 1:] * forward
    root_xz = np.cumsum(world_velocity, axis=0) / FPS
    root_xz -= root_xz[0]
    if whole.custom_feet is not None:
        plants = whole.custom_feet(root_xz, heading)
        feet = {side: track_from_plants(plants[side], len(heading)) for side in ("left", "right")}
        phase = np.zeros(len(heading))
    else:
        feet, phase = plan_steps(root_xz, heading, whole.stepping, whole.cadence, whole.duty, whole.clearance)
    cycle_left = (phase / 2) % 1.0
    arm_swing = -whole.swing * np.stack([np.cos(2 * np.pi * cycle_left), np.cos(2 * np.pi * (cycle_left + 0.5))], axis=-1)
    bounce = whole.bob * 0.5 * (1 - np.cos(4 * np.pi * cycle_left))  # lowest at double support
    performance = Performance(
        root_xz=root_xz, heading=heading, pelvis_height=STAND_PELVIS_HEIGHT - whole.pelvis_drop + bounce - whole.bob,
        pelvis_shift=whole.pelvis_shift, pelvis_tilt=whole.pelvis_tilt, euler=whole.euler,
        arm_swing=arm_swing, feet=feet, gait_phase=phase, arms_used=whole.arms_used)
    return performance.crop(frames + 1)

