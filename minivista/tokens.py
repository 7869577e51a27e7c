"""Stage 2's data: both sets as DualAE tokens, their captions' embeddings, and padded batches.

Stage 2 never sees raw motion at its input: every clip is encoded once by the frozen Stage 1
DualAE (motion -> tokens, one per 4 frames, normalised by the training tokens' mean and std), the
style set's videos are pooled once into their (2C,) latents, and every distinct caption is embedded
once by the frozen text encoder and cached on disk. Batches pad clips to the longest one and say
which positions are real (`valid`, `frames`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from .data import MotionDataset
from .dualae import DOWNSAMPLE
from .atomic_io import atomic_save_npz, cache_key
from .motion import Normalizer
from .text import TextEncoder


@dataclass
class TokenClip:
    id: str
    tokens: np.ndarray                 # (L, C) normalised DualAE latents, one per 4 frames
    motion: np.ndarray                 # (4L, 67) normalised features
    captions: list[str]
    text: np.ndarray                   # (K, Dt) embeddings of the captions
    style: int = -1                    # index into TokenData.styles (-1: content set)
    pooled_video: np.ndarray | None = None  # (2C,) pooled video latent (style set)
    meta: dict = field(default_factory=dict)


@dataclass
class TokenData:
    normalizer: Normalizer
    styles: list[str]
    latent_mean: np.ndarray
    latent_std: np.ndarray
    content: dict[str, list[TokenClip]]
    style: dict[str, list[TokenClip]]


def caption_embeddings(encoder: TextEncoder, captions: list[str], cache: Path) -> dict[str, np.ndarray]:
    """Every distinct caption's embedding, cached on disk under the encoder's name and the caption set."""
    distinct = sorted(set(captions))
    # "alone": each caption encoded by itself (text.py); caches of batched encodings are not reused.
    key = cache_key([encoder.name, encoder.dim, "alone", distinct], 16)
    path = cache / f"{encoder.name}-{key}.npz"
    if path.exists():
        stored = np.load(path)
        return dict(zip(distinct, stored["embeddings"]))
    embeddings = encoder.encode(distinct).numpy()
    atomic_save_npz(path, embeddings=embeddings)
    return dict(zip(distinct, embeddings))


@torch.no_grad()
def prepare_data(world: Path, dualae, text_encoder: TextEncoder, features: dict, text_cache: Path) -> TokenData:
    """Both sets of the `world` folder as tokens through the frozen DualAE encoders (read by
    `MotionDataset`, as real data is); the style set's videos from their cached `features`; caption
    embeddings cached in the folder `text_cache`."""
    world = Path(world)
    styles = json.loads((world / "world.json").read_text())["styles"]
    normalizer = Normalizer.load(world / "content")
    raw: dict[str, dict[str, list]] = {}
    for dataset in ("content", "style"):
        raw[dataset] = {split: list(MotionDataset(world / dataset, split, known_styles=tuple(styles)))
                        for split in ("train", "val", "test")}
    captions = [c.text for sets in raw.values() for clips in sets.values() for clip in clips for c in clip.captions]
    embeddings = caption_embeddings(text_encoder, captions, Path(text_cache))

    def latent(motion):
        return dualae.encode_motion(torch.from_numpy(motion)[None])[0].T.numpy()    # (L, C)

    encoded = {}
    for dataset, sets in raw.items():
        for split, clips in sets.items():
            for clip in clips:
                frames = len(clip.features) // DOWNSAMPLE * DOWNSAMPLE
                motion = normalizer.normalize(clip.features[:frames]).astype(np.float32)
                pooled = None
                if dataset == "style":
                    video = torch.from_numpy(features[clip.id][:, : frames // DOWNSAMPLE])[None]
                    pooled = dualae.pool(dualae.encode_video(video))[0].numpy()
                encoded[clip.id] = (motion, latent(motion), pooled)
    train_latents = np.concatenate([encoded[c.id][1] for d in raw.values() for c in d["train"]])
    mean, std = train_latents.mean(0), train_latents.std(0) + 1e-5

    def to_clips(dataset):
        out = {}
        for split, clips in raw[dataset].items():
            out[split] = []
            for clip in clips:
                motion, tokens, pooled = encoded[clip.id]
                texts = [c.text for c in clip.captions]
                out[split].append(TokenClip(clip.id, ((tokens - mean) / std).astype(np.float32), motion, texts,
                                            np.stack([embeddings[t] for t in texts]).astype(np.float32),
                                            styles.index(clip.style) if dataset == "style" else -1, pooled, clip.meta))
        return out
    return TokenData(normalizer, styles, mean.astype(np.float32), std.astype(np.float32), to_clips("content"), to_clips("style"))


def collate(clips: list[TokenClip], rng: np.random.Generator, device) -> dict:
    """Pad a list of clips: tokens (B, L, C), valid (B, L), motion (B, 4L, 67), frames (B, 4L), text (B, Dt)."""
    length = max(len(c.tokens) for c in clips)
    batch = len(clips)
    token_dim, feature_dim = clips[0].tokens.shape[1], clips[0].motion.shape[1]
    tokens = np.zeros((batch, length, token_dim), np.float32)
    motion = np.zeros((batch, length * DOWNSAMPLE, feature_dim), np.float32)
    valid = np.zeros((batch, length), bool)
    for b, clip in enumerate(clips):
        tokens[b, : len(clip.tokens)] = clip.tokens
        motion[b, : len(clip.motion)] = clip.motion
        valid[b, : len(clip.tokens)] = True
    text = np.stack([c.text[int(rng.integers(len(c.text)))] for c in clips])
    out = {"tokens": tokens, "valid": valid, "motion": motion, "frames": np.repeat(valid, DOWNSAMPLE, axis=1), "text": text,
           "style": np.array([c.style for c in clips])}
    if clips[0].pooled_video is not None:
        out["pooled_video"] = np.stack([c.pooled_video for c in clips])
    return {k: torch.from_numpy(v).to(device) for k, v in out.items()}
