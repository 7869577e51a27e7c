"""The synthetic world: sample content, perform it in a style, and write HumanML3D-layout datasets.

Three datasets, each in HumanML3D's layout (new_joints/, new_joint_vecs/, texts/, split files,
Mean.npy, Std.npy) plus a meta.jsonl with one JSON object per clip:

    content   neutral motions of every action and composition     (stands in for HumanML3D)
    style     100STYLE's content codes FW/BW/FR/BR/SW/SR/ID in every style (stands in for 100STYLE)
    transfer  held-out neutral motions and their versions in every style, each styled clip naming
              its neutral source in `source_id`: paired ground truth for zero-shot transfer

Everything is deterministic for a seed: clip k of a set draws from np.random.default_rng
([seed, set number, k]), so a clip does not depend on how many others are built.
"""

from __future__ import annotations

import json
import time
import zlib
from dataclasses import asdict
from pathlib import Path

import numpy as np

from minivista.config import Scale, get_scale
from minivista.atomic_io import atomic_save_npy, atomic_write_json, atomic_write_text
from minivista.motion import Normalizer, canonicalize, joints_to_features

from .actions import ACTIONS, ARM_ACTIONS, build_segment, compose, overlay
from .body import assemble
from .captions import captions, text_file_lines
from .styles import STYLE_NAMES, apply_style

MIN_FRAMES, MAX_FRAMES = 40, 196   # stored feature frames, as HumanML3D's loaders keep
STYLE_CODES = {"FW": "walk", "BW": "walk_backward", "FR": "run", "BR": "run_backward",
               "SW": "sidestep", "SR": "sidestep_run", "ID": "idle"}
SEQUENCE_FIRST = ("walk", "run", "walk_backward", "sidestep", "turn_in_place", "walk_circle")
SEQUENCE_SECOND = ("walk", "run", "turn_in_place", "sidestep", "walk_backward", "wave", "clap",
                   "squat", "sit_down_stand_up", "bow", "raise_arms", "punch", "idle")
CONCURRENT_BASES = ("walk", "walk_backward", "sidestep", "walk_circle")
SET_NUMBERS = {"content": 0, "style": 1, "transfer": 2}
# Part of a finished build's key: bump it whenever the generator's output changes, so that a world
# built by older code is rebuilt rather than reused.
GENERATOR_VERSION = 3


# ---------------------------------------------------------------------------------------------
# One clip
# ---------------------------------------------------------------------------------------------

def sample_content(rng: np.random.Generator) -> tuple[list[tuple[str, dict]], str]:
    """A content description: its parts [(action, params)] and mode single/sequence/concurrent."""
    draw = rng.uniform()
    if draw < 0.55:
        name = str(rng.choice(list(ACTIONS)))
        return [(name, ACTIONS[name].sample(rng))], "single"
    if draw < 0.8:
        first, second = str(rng.choice(SEQUENCE_FIRST)), str(rng.choice(SEQUENCE_SECOND))
        a, b = ACTIONS[first].sample(rng), ACTIONS[second].sample(rng)
        excess = a["frames"] + b["frames"] - MAX_FRAMES
        if excess > 0:  # shorten both in proportion to fit HumanML3D's length limit
            a["frames"] -= int(np.ceil(excess * a["frames"] / (a["frames"] + b["frames"])))
            b["frames"] = MAX_FRAMES - a["frames"]
        return [(first, a), (second, b)], "sequence"
    base, arms = str(rng.choice(CONCURRENT_BASES)), str(rng.choice(ARM_ACTIONS))
    base_params = ACTIONS[base].sample(rng)
    arm_params = ACTIONS[arms].sample(rng)
    arm_params["frames"] = base_params["frames"]
    return [(base, base_params), (arms, arm_params)], "concurrent"


def perform(parts: list[tuple[str, dict]], mode: str, style: str, rng: np.random.Generator,
            strength: float = 1.0) -> np.ndarray:
    """Joint positions (T, 22, 3) of the content performed in a style, canonical placement."""
    if mode == "concurrent":
        (base, base_params), (arms, arm_params) = parts
        performance = compose([overlay(build_segment(base, base_params), build_segment(arms, arm_params))])
    elif mode in ("single", "sequence"):
        performance = compose([build_segment(name, params) for name, params in parts])
    else:
        raise ValueError(f"unknown composition mode {mode!r}; use single, sequence or concurrent")
    return canonicalize(assemble(apply_style(performance, style, rng, strength)))


def make_clip(clip_id: str, parts, mode: str, style: str, rng: np.random.Generator,
              caption_list: list[str]) -> dict:
    strength = 1.0 if style == "neutral" else float(rng.uniform(0.8, 1.2))
    joints = perform(parts, mode, style, rng, strength)
    features = joints_to_features(joints).astype(np.float32)             # (T-1, 67)
    return {
        "id": clip_id, "style": style, "style_strength": round(strength, 4), "mode": mode,
        "action": "+".join(name for name, _ in parts),
        "parts": [{"action": name, "params": {k: (round(v, 5) if isinstance(v, float) else v) for k, v in params.items()}}
                  for name, params in parts],
        "frames": int(len(features)), "captions": caption_list,
        "features": features, "joints": joints[:-1].astype(np.float32),
    }


# ---------------------------------------------------------------------------------------------
# The three sets
# ---------------------------------------------------------------------------------------------

def _rng(seed: int, set_name: str, index: int) -> np.random.Generator:
    return np.random.default_rng([seed, SET_NUMBERS[set_name], index])


def content_clips(scale: Scale):
    for index in range(scale.synth.content_motions):
        rng = _rng(scale.seed, "content", index)
        parts, mode = sample_content(rng)
        caption_list = captions(parts, mode, rng, scale.synth.captions_per_motion)
        yield make_clip(f"C{index:06d}", parts, mode, "neutral", rng, caption_list)


def style_clips(scale: Scale):
    index = 0
    for style in STYLE_NAMES:
        for code, action in STYLE_CODES.items():
            for repeat in range(scale.synth.clips_per_style_code):
                rng = _rng(scale.seed, "style", index)
                parts = [(action, ACTIONS[action].sample(rng))]
                caption_list = captions(parts, "single", rng, scale.synth.captions_per_motion)
                clip = make_clip(f"{style}_{code}_{repeat:03d}", parts, "single", style, rng, caption_list)
                clip["content_code"] = code
                index += 1
                yield clip


def transfer_clips(scale: Scale):
    for source in range(scale.synth.transfer_sources):
        source_rng = _rng(scale.seed, "transfer", source)
        parts, mode = sample_content(source_rng)
        caption_list = captions(parts, mode, source_rng, scale.synth.captions_per_motion)
        source_id = f"T{source:05d}_neutral"
        for style in STYLE_NAMES:
            # The same content, the same captions; only the style (and its own draws) differ.
            rng = np.random.default_rng([scale.seed, SET_NUMBERS["transfer"], source, STYLE_NAMES.index(style)])
            clip = make_clip(f"T{source:05d}_{style}", parts, mode, style, rng, caption_list)
            clip["source_id"] = None if style == "neutral" else source_id
            yield clip


def _split_of(seed: int, clip_id: str, fractions) -> str:
    """A clip's split, drawn from its id alone, so that it never changes with the set's size."""
    rng = np.random.default_rng([seed, zlib.crc32(clip_id.encode())])
    return str(rng.choice(["train", "val", "test"], p=np.asarray(fractions) / np.sum(fractions)))


def write_set(directory: Path, clips, assign_split) -> dict:
    """Write one dataset; returns counts. Files are written atomically, the meta file last."""
    directory = Path(directory)
    meta_lines, splits, train_features = [], {"train": [], "val": [], "test": []}, []
    for clip in clips:
        split = assign_split(clip)
        atomic_save_npy(directory / "new_joint_vecs" / f"{clip['id']}.npy", clip["features"])
        atomic_save_npy(directory / "new_joints" / f"{clip['id']}.npy", clip["joints"])
        atomic_write_text(directory / "texts" / f"{clip['id']}.txt", text_file_lines(clip["captions"]))
        splits[split].append(clip["id"])
        if split == "train" or (not splits["train"] and split == "val"):
            train_features.append(clip["features"])
        meta = {k: v for k, v in clip.items() if k not in ("features", "joints")}
        meta["split"] = split
        meta_lines.append(json.dumps(meta, sort_keys=True))
    for split, ids in splits.items():
        atomic_write_text(directory / f"{split}.txt", "".join(f"{i}\n" for i in ids))
    Normalizer.fit(train_features).save(directory)
    atomic_write_text(directory / "meta.jsonl", "\n".join(meta_lines) + "\n")
    return {split: len(ids) for split, ids in splits.items()}


def build_datasets(out: str | Path, scale: Scale | str | None = None, seed: int | None = None,
                   force: bool = False) -> dict:
    """Build the content, style and transfer sets under `out`; a finished build is reused.

    Returns a summary (counts per set and split, the scale, seconds). The summary file
    `world.json` is written last, so its presence means the whole build finished.
    """
    scale = scale if isinstance(scale, Scale) else get_scale(scale, seed)
    if seed is not None and seed != scale.seed:
        scale = get_scale(scale.name, seed)
    if not scale.synthetic:
        raise ValueError(f"the {scale.name!r} scale reads real datasets, not a synthetic world: "
                         "choose --scale ci or small, or link yours with python -m minivista link-world")
    out = Path(out)
    summary_path = out / "world.json"
    expected = {"scale": scale.name, "seed": scale.seed, "generator_version": GENERATOR_VERSION,
                "synth": json.loads(json.dumps(asdict(scale.synth)))}
    if summary_path.exists() and not force:
        try:
            summary = json.loads(summary_path.read_text())
        except json.JSONDecodeError:
            summary = {}
        if {k: summary.get(k) for k in expected} == expected:
            return summary
    start = time.perf_counter()
    fractions = scale.synth.split_fractions
    counts = {
        "content": write_set(out / "content", content_clips(scale), lambda clip: _split_of(scale.seed, clip["id"], fractions)),
        "style": write_set(out / "style", style_clips(scale), lambda clip: _split_of(scale.seed, clip["id"], fractions)),
        # Transfer pairs stay together: a source and all its styled versions share a split.
        "transfer": write_set(out / "transfer", transfer_clips(scale),
                              lambda clip: "val" if int(clip["id"][1:6]) % 5 == 0 else "test"),
    }
    summary = {**expected, "counts": counts, "styles": list(STYLE_NAMES), "style_codes": STYLE_CODES,
               "actions": sorted(ACTIONS), "seconds": round(time.perf_counter() - start, 1)}
    atomic_write_json(summary_path, summary)
    return summary
