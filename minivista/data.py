"""Loaders for datasets in HumanML3D's layout: our synthetic sets, real HumanML3D, SMooDi's 100STYLE.

    root/new_joint_vecs/<id>.npy   (T, 67) ours, (T, 263) real HumanML3D: we keep dims 0:67
    root/new_joints/<id>.npy       (T, 22, 3)
    root/texts/<id>.txt            caption#tokens#start#end, one caption a line
    root/{train,val,test}.txt      ids, one a line
    root/Mean.npy, root/Std.npy    feature statistics (67 or 263 dims)
    root/meta.jsonl                optional: one JSON object per clip (style, action, source_id, ...)

Without meta.jsonl (real data) a clip's style comes from its id when that reads <Style>_<rest>
and names a known style (SMooDi's 100STYLE release), and is "neutral" otherwise (HumanML3D).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .motion import FEATURE_DIM, Normalizer
from .skeleton import FPS

MIN_FRAMES, MAX_FRAMES = 40, 200  # HumanML3D's loaders keep 40 <= T < 200


@dataclass
class Caption:
    text: str
    tokens: list[str]
    start: float   # seconds; 0.0 and 0.0 mean the whole clip
    end: float


@dataclass
class Clip:
    id: str
    features: np.ndarray            # (T, 67) float32, not normalised
    captions: list[Caption]
    meta: dict = field(default_factory=dict)

    @property
    def style(self) -> str:
        return self.meta.get("style", "neutral")


def parse_text_file(text: str) -> list[Caption]:
    captions = []
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        parts = line.split("#")
        if len(parts) != 4:
            raise ValueError(f"line {number}: expected caption#tokens#start#end, got {line!r}")
        start, end = float(parts[2] or 0), float(parts[3] or 0)
        captions.append(Caption(parts[0].strip(), parts[1].split(), 0.0 if np.isnan(start) else start,
                                0.0 if np.isnan(end) else end))
    return captions


def read_meta(root: str | Path) -> list[dict]:
    """The records of a dataset's meta.jsonl, one dict per clip, in file order."""
    path = Path(root) / "meta.jsonl"
    try:
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    except FileNotFoundError:
        raise FileNotFoundError(f"{path} not found: build the dataset first (python -m data_synth --out DIR)") from None
    except json.JSONDecodeError as error:
        raise ValueError(f"{path} is corrupt ({error}); rebuild the dataset") from None


class MotionDataset:
    """One split of a HumanML3D-layout dataset, clips kept to MIN_FRAMES <= T < MAX_FRAMES."""

    def __init__(self, root: str | Path, split: str = "train", known_styles: tuple[str, ...] = (),
                 min_frames: int = MIN_FRAMES, max_frames: int = MAX_FRAMES):
        self.root = Path(root)
        split_file = self.root / f"{split}.txt"
        if not split_file.exists():
            raise FileNotFoundError(f"{split_file} not found: is {self.root} a dataset in HumanML3D's layout? "
                                    "Build the synthetic one with: python -m data_synth --out DIR")
        self.normalizer = Normalizer.load(self.root)
        meta = {r["id"]: r for r in read_meta(self.root)} if (self.root / "meta.jsonl").exists() else {}
        self.clips: list[Clip] = []
        for clip_id in split_file.read_text().split():
            features = self._load_features(clip_id)
            texts = self.root / "texts" / f"{clip_id}.txt"
            captions = parse_text_file(texts.read_text()) if texts.exists() else []
            record = meta.get(clip_id) or {"id": clip_id, "style": self._style_from_id(clip_id, known_styles)}
            if min_frames <= len(features) < max_frames:
                self.clips.append(Clip(clip_id, features, captions, record))

    def _load_features(self, clip_id: str) -> np.ndarray:
        path = self.root / "new_joint_vecs" / f"{clip_id}.npy"
        try:
            features = np.load(path)
        except FileNotFoundError:
            raise FileNotFoundError(f"{path} is listed in a split file but missing; rebuild the dataset") from None
        except ValueError as error:
            raise ValueError(f"{path} is corrupt ({error}); rebuild the dataset") from None
        if features.ndim != 2 or features.shape[1] < FEATURE_DIM:
            raise ValueError(f"{path} has shape {features.shape}; expected (T, 67) or (T, 263)")
        return np.ascontiguousarray(features[:, :FEATURE_DIM], dtype=np.float32)

    @staticmethod
    def _style_from_id(clip_id: str, known_styles) -> str:
        prefix = clip_id.split("_", 1)[0]
        return prefix if prefix in known_styles else "neutral"

    def __len__(self) -> int:
        return len(self.clips)

    def __getitem__(self, index: int) -> Clip:
        return self.clips[index]

    def joints(self, clip_id: str) -> np.ndarray:
        return np.load(self.root / "new_joints" / f"{clip_id}.npy")

    def styles(self) -> list[str]:
        return sorted({clip.style for clip in self.clips})

    def caption_frames(self, caption: Caption) -> slice:
        """Frames a caption describes: HumanML3D's start/end in seconds, or the whole clip."""
        if caption.start == 0.0 and caption.end == 0.0:
            return slice(None)
        return slice(int(caption.start * FPS), int(caption.end * FPS))


def transfer_pairs(root: str | Path, split: str = "test", known_styles: tuple[str, ...] = ()) -> tuple[MotionDataset, list]:
    """The transfer set's (neutral source, styled truth) clip pairs of a split, and the set itself.

    Each styled clip names its neutral source in meta `source_id`: the same content performed in
    a style, the ground truth that zero-shot transfer is measured against.
    """
    dataset = MotionDataset(root, split, known_styles=known_styles)
    by_id = {clip.id: clip for clip in dataset}
    pairs = [(by_id[clip.meta["source_id"]], clip) for clip in dataset
             if clip.meta.get("source_id") in by_id and clip.style != "neutral"]
    return dataset, pairs


def seeded_subset(items: list, count: int, seed: int) -> list:
    """`count` items drawn without replacement for a seed, kept in list order (all of them if fewer)."""
    chosen = np.random.default_rng(seed).choice(len(items), min(count, len(items)), replace=False)
    return [items[k] for k in sorted(chosen)]
