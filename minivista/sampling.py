"""Sampling for users: prompts and a style reference in, joint positions (and an animation) out.

A style reference is either a style's name (a held-out clip of that style from the style set's
test split, through its cached ViViT features) or a video: a video file (`.mp4`, `.webm`, `.mov`,
`.avi`, `.mkv`, `.gif`) of any size, rate and length, which video_file.py frames as the renderer
frames its clips; our renderer's `.npz` (both views); or a `.npy` of uint8 frames (T, H, W, 3) or
(2, T, H, W, 3) at the size the frozen ViViT was built for. One view (a file, a 4-dim `.npy`) is
used for both of the model's view slots.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from .config import RenderConfig
from .data import MAX_FRAMES, MIN_FRAMES, MotionDataset
from .dualae import DOWNSAMPLE
from .guidance import Guidance
from .motion import features_to_joints
from .render import load_video
from .text import TextEncoder
from .video_features import clip_features
from .video_file import VIDEO_SUFFIXES, reference_frames
from .vista import VISTA
from .vivit import ViViT


@dataclass
class StyleReference:
    name: str                          # the style's name, or the video file's
    clip_id: str | None                # the style-set clip it came from, if any
    video_features: np.ndarray         # (2, S, D) frozen ViViT steps


@functools.lru_cache(maxsize=8)
def reference_clips(world: Path) -> dict[str, list[str]]:
    """Style name -> ids of the style set's clips of that style, held-out ones first.

    Test clips come first, then validation clips, then training clips: a style with no held-out
    clip (possible in a tiny world) still has a reference. Read as real 100STYLE data is, once
    per world and process (a built world does not change).
    """
    styles = tuple(json.loads((Path(world) / "world.json").read_text())["styles"])
    out: dict[str, list[str]] = {}
    for split in ("test", "val", "train"):
        for clip in MotionDataset(Path(world) / "style", split, known_styles=styles):
            out.setdefault(clip.style, []).append(clip.id)
    return out


def pick_reference(name: str, clips: dict[str, list[str]], index: int = 0) -> str:
    if name not in clips:
        raise ValueError(f"unknown style {name!r}; known styles: {', '.join(sorted(clips))}")
    return clips[name][index % len(clips[name])]


def style_by_name(name: str, world: Path, features: dict, index: int = 0) -> StyleReference:
    """The index-th reference clip of a style in the `world` folder (held-out clips first), through the
    style set's cached ViViT `features` (clip id -> (2, S, D))."""
    clip_id = pick_reference(name, reference_clips(Path(world)), index)
    return StyleReference(name, clip_id, features[clip_id])


def read_style_video(path: str | Path, render: RenderConfig | None = None) -> np.ndarray:
    """(2, T, H, W, 3) uint8 views from a video file (framed for `render`), our renderer's .npz or a .npy of frames."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"style video {path} not found")
    if path.suffix.lower() in VIDEO_SUFFIXES:
        frames = reference_frames(path, render)
        return np.stack([frames, frames])  # one view stands in for both: scripts/in_the_wild.py measures the cost
    if path.suffix == ".npz":
        return load_video(path.parent, path.stem)
    if path.suffix != ".npy":
        raise ValueError(f"style video {path}: give a video file ({', '.join(VIDEO_SUFFIXES)}), our renderer's .npz "
                         "or a .npy of uint8 frames (T, H, W, 3)")
    frames = np.load(path)
    if frames.ndim == 4:
        frames = np.stack([frames, frames])
    if frames.ndim != 5 or frames.shape[0] != 2 or frames.shape[-1] != 3:
        raise ValueError(f"style video {path} has shape {frames.shape}; expected (T, H, W, 3) or (2, T, H, W, 3)")
    return frames


def style_from_frames(name: str, frames: np.ndarray, backbone: ViViT, batch: int = 64, device: str = "cpu") -> StyleReference:
    """(2, T, H, W, 3) uint8 views through the frozen `backbone` (`batch` windows per pass)."""
    size = backbone.config.image_size
    if frames.shape[2:4] != (size, size):
        raise ValueError(f"style video {name} has {frames.shape[2]}x{frames.shape[3]} frames; the frozen ViViT reads "
                         f"{size}x{size}: give a video file (it is framed and resized), or resize the frames first")
    if frames.dtype != np.uint8:
        raise ValueError(f"style video {name} has dtype {frames.dtype}; expected uint8 RGB frames")
    return StyleReference(name, None, clip_features(backbone, frames, batch, device))


def check_request(texts: list[str], frames: list[int]) -> list[int]:
    """Validate prompts and lengths; lengths in frames -> tokens."""
    if not texts or any(not t or not t.strip() for t in texts):
        raise ValueError("every prompt must be a non-empty text (the empty prompt is the null condition, "
                         "used inside guidance only)")
    for n in frames:
        if not MIN_FRAMES <= n < MAX_FRAMES or n % DOWNSAMPLE:
            raise ValueError(f"length {n} frames is out of range: give a multiple of {DOWNSAMPLE} in "
                             f"{MIN_FRAMES}..{MAX_FRAMES - DOWNSAMPLE} (20 fps)")
    return [n // DOWNSAMPLE for n in frames]


@torch.no_grad()
def reference_token(model: VISTA, reference: StyleReference, device: str = "cpu") -> torch.Tensor:
    """(S,) the style token `model` makes of a reference's video features."""
    video = torch.from_numpy(reference.video_features)[None].to(device)
    return model.style_token(model.pooled_video(video))[0]


@torch.no_grad()
def generate_features(model, text_encoder: TextEncoder, texts: list[str], references: list[StyleReference | None],
                      frames: list[int], guidance: Guidance, seed: int, temperature: float = 1.0,
                      device: str = "cpu") -> list[torch.Tensor]:
    """Normalised motion features (4L, 67) per prompt; a None reference means no style (the null token).
    `model` is a VISTA or a baseline of `baselines/` (which has `generate_from_references`)."""
    lengths = check_request(texts, frames)
    if not len(texts) == len(references) == len(frames):
        raise ValueError("give one style reference (or None) and one length per prompt")
    model = model.to(device).eval()
    text = text_encoder.encode(texts).to(device)
    generator = torch.Generator(device).manual_seed(seed)
    if not isinstance(model, VISTA):  # a baseline (baselines/) turns the references' features into its own condition
        features = [None if r is None else r.video_features for r in references]
        return [m.float().cpu() for m in model.generate_from_references(text, features, lengths, guidance, temperature, generator)]
    tokens = [torch.zeros(model.config.style_dim, device=device) if reference is None else reference_token(model, reference, device)
              for reference in references]
    # float(): under bf16 autocast (evaluation_protocol.py) the decoder's output is bf16
    return [m.float().cpu() for m in model.generate(text, torch.stack(tokens), lengths, guidance, temperature, generator)]


def features_to_motion(features: torch.Tensor, normalizer) -> np.ndarray:
    """Normalised (T, 67) features -> (T, 22, 3) joints in metres."""
    return features_to_joints(normalizer.denormalize(features.numpy()).astype(np.float64))


def generate_joints(model: VISTA, text_encoder: TextEncoder, texts: list[str], references: list[StyleReference | None],
                    frames: list[int], guidance: Guidance, seed: int, normalizer, temperature: float = 1.0,
                    device: str = "cpu") -> list[np.ndarray]:
    """(4L, 22, 3) joints in metres per prompt; a None reference means no style (the null token)."""
    features = generate_features(model, text_encoder, texts, references, frames, guidance, seed, temperature, device)
    return [features_to_motion(f, normalizer) for f in features]
