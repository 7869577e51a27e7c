"""Frozen video features: the backbone, the key that names it, and the on-disk feature cache.

The video branch of the DualAE never sees pixels during training. Every clip's two views are run
once through the frozen ViViT in windows of its frame count; CLS is dropped and space is
mean-pooled per tubelet step (the video encoder's first operation), giving (2 views, S steps, D)
per clip with S = ceil(video frames / t). With a frame stride of 2 and t = 2, one step covers 4
motion frames: exactly one step of the motion latent (4x downsampling).

Features are cached under a key of the backbone's config and weights and of the render config, so
a cache made by another backbone, or from other renders, is refused rather than silently reused.
The default backbone is whichever of a random and a self-supervised ViViT probes better on style
and action; the choice and the probe numbers are written to backbone.json. With real weights on
disk (the paper's `google/vivit-b-16x2-kinetics400`), $MINIVISTA_VIVIT_WEIGHTS names the file and
the backbone is those weights instead; the `b16x2` preset needs them.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from .config import RenderConfig, VideoConfig
from .data import read_meta
from .atomic_io import atomic_save_npz, atomic_torch_save, atomic_write_json, cache_key
from .probes import linear_probe
from .render import load_video
from .vivit import PRESETS, ViViT, clip_windows, preprocess
from .vivit_pretrain import pretrain


def backbone_key(backbone: ViViT, render: RenderConfig) -> str:
    """16 hex digits naming the backbone's config and weights and the renders it reads."""
    return cache_key([asdict(backbone.config), asdict(render)], 16, tensors=backbone.state_dict())


@torch.no_grad()
def clip_features(backbone: ViViT, video: np.ndarray, batch: int = 64, device: str = "cpu") -> np.ndarray:
    """(V, F, H, W, 3) uint8 views -> (V, ceil(F / t), D) float32 pooled tubelet steps."""
    config = backbone.config
    views, frames = video.shape[:2]
    windows = torch.cat([clip_windows(torch.from_numpy(video[v]), config.num_frames) for v in range(views)])
    pooled = torch.cat([backbone.pooled_steps(preprocess(windows[k:k + batch]).to(device)).cpu()
                        for k in range(0, len(windows), batch)])                      # (V * n, steps, D)
    per_view = pooled.reshape(views, -1, config.width)                                 # (V, n * steps, D)
    return per_view[:, : math.ceil(frames / config.tubelet[0])].numpy()


def feature_path(features_root: Path, key: str, dataset: str = "style") -> Path:
    """The cache of one backbone's features of one dataset: a folder per backbone key."""
    return Path(features_root) / key / f"{dataset}.npz"


def compute_features(backbone: ViViT, dataset_dir: Path, videos: Path, path: Path, key: str, batch: int = 64,
                     device: str = "cpu", progress: bool = False) -> dict:
    """Features of every rendered clip of a dataset (its meta in `dataset_dir`, its renders in
    `videos`), written to one .npz at `path` (atomically) under `key`, and returned."""
    ids = [record["id"] for record in read_meta(dataset_dir)]
    iterator = ids
    if progress:
        from tqdm.auto import tqdm
        iterator = tqdm(ids, desc=f"ViViT features ({Path(dataset_dir).name})", unit="clip")
    backbone = backbone.to(device).eval()
    features = {clip_id: clip_features(backbone, load_video(videos, clip_id), batch, device) for clip_id in iterator}
    atomic_save_npz(path, __key__=np.array(key), **features)
    return features


def load_features(path: Path, key: str) -> dict:
    """The cached features at `path`; a cache from another backbone or renders is an error."""
    try:
        with np.load(path) as archive:
            stored = str(archive["__key__"])
            if stored != key:
                raise ValueError(f"{path} holds features of backbone {stored}, not {key}: "
                                 "recompute them (python -m minivista features) or load the matching backbone")
            return {name: archive[name] for name in archive.files if name != "__key__"}
    except FileNotFoundError:
        raise FileNotFoundError(f"no feature cache at {path}: run python -m minivista features") from None
    except (OSError, KeyError, EOFError) as error:
        raise ValueError(f"{path} is corrupt ({error}); delete it and run python -m minivista features") from None


FEW_SHOT = 10  # training clips per class in the sensitive probe


def style_probes(features: dict, meta: list[dict], window_steps: int) -> dict:
    """Linear probes of style and of content code on frozen features, two ways:

    full      clip-level features (time-mean, both views), the whole training split; these
              saturate near 100% on our renders, so they cannot tell backbones apart;
    few_shot  the front view's first window only (`window_steps` steps, one ViViT pass), FEW_SHOT
              training clips per class: how much a single look holds, the probe that separates backbones.
    `meta` is the style set's clip records (data.read_meta).
    """
    describe = {"full": lambda f: f.mean(axis=1).reshape(-1), "few_shot": lambda f: f[0, :window_steps].mean(axis=0)}
    train = [m for m in meta if m["split"] == "train"]
    test = [m for m in meta if m["split"] == "test"]
    results = {}
    for label, field in (("style", "style"), ("action", "content_code")):
        by_class: dict = {}
        for m in train:
            by_class.setdefault(m[field], []).append(m)
        rows = {"full": train, "few_shot": [m for group in by_class.values() for m in group[:FEW_SHOT]]}
        for kind, pick in describe.items():
            train_x = np.stack([pick(features[m["id"]]) for m in rows[kind]])
            test_x = np.stack([pick(features[m["id"]]) for m in test])
            results[f"{label}_{kind}"] = linear_probe(train_x, [m[field] for m in rows[kind]], test_x,
                                                      [m[field] for m in test])["top1"]
    return results


def choose_backbone(report: dict) -> dict:
    """Keep the backbone with the higher mean few-shot probe (style and action); record the margin."""
    score = {name: float(np.mean([p["style_few_shot"], p["action_few_shot"]])) for name, p in report["probes"].items()}
    choice = max(score, key=score.get)
    return {**report, "scores": score, "choice": choice, "margin": score[choice] - min(score.values())}


def load_backbone(path: Path, preset: str) -> ViViT:
    backbone = ViViT(PRESETS[preset])
    try:
        backbone.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
    except FileNotFoundError:
        raise FileNotFoundError(f"backbone checkpoint {path} is missing: run python -m minivista features") from None
    except (RuntimeError, EOFError, ValueError, pickle.UnpicklingError) as error:
        raise ValueError(f"backbone checkpoint {path} is corrupt ({error}); delete it and rerun") from None
    return backbone.eval().requires_grad_(False)


PRETRAINED_ENV = "MINIVISTA_VIVIT_WEIGHTS"


def load_pretrained(path: str | Path, preset: str) -> ViViT:
    """A frozen ViViT from a Hugging Face `VivitModel` checkpoint file (.bin, .pt or .safetensors)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{PRETRAINED_ENV}={path}: no such file; give the path of the checkpoint file "
                                "(pytorch_model.bin or model.safetensors of google/vivit-b-16x2-kinetics400)")
    if path.suffix == ".safetensors":
        try:
            from safetensors.torch import load_file
        except ImportError:
            raise ImportError("reading .safetensors needs the safetensors package: pip install safetensors") from None
        state = load_file(str(path))
    else:
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except (RuntimeError, EOFError, ValueError, pickle.UnpicklingError) as error:
            raise ValueError(f"{path} is not a readable state dict ({error})") from None
    backbone = ViViT(PRESETS[preset])
    backbone.load_hf_state_dict(state)
    return backbone.eval().requires_grad_(False)


def frozen_backbone(folder: Path, style_set: Path, videos: Path, features_root: Path, video: VideoConfig,
                    render: RenderConfig, seed: int, device: str = "cpu", progress: bool = False) -> tuple[ViViT, dict]:
    """The frozen ViViT kept in `folder` and its report; made (and its features cached under
    `features_root`) when missing, from the style set's records (`style_set`) and renders (`videos`).

    With $MINIVISTA_VIVIT_WEIGHTS set, the backbone is those weights (features are computed by
    `python -m minivista features`). Otherwise makes a seeded random backbone and a self-supervised
    one, caches both feature sets, probes style and action on each (`style_probes`), and keeps the
    better one (`choose_backbone`). Either way the choice is made once and recorded in backbone.json,
    whose "keys" name each candidate's feature cache.
    """
    report_path = Path(folder) / "backbone.json"
    if report_path.exists():
        report = json.loads(report_path.read_text())
        return load_backbone(Path(folder) / f"{report['choice']}.pt", video.backbone), report
    if os.environ.get(PRETRAINED_ENV):
        backbone = load_pretrained(os.environ[PRETRAINED_ENV], video.backbone)
        atomic_torch_save(Path(folder) / "pretrained.pt", backbone.state_dict())
        report = {"choice": "pretrained", "source": os.environ[PRETRAINED_ENV], "keys": {"pretrained": backbone_key(backbone, render)}}
        atomic_write_json(report_path, report)
        return backbone, report
    if video.backbone != "tiny":
        raise FileNotFoundError(f"the {video.backbone!r} backbone is not made here (self-supervised pretraining is sized for "
                                f"'tiny'): set {PRETRAINED_ENV} to its Hugging Face checkpoint file "
                                "(google/vivit-b-16x2-kinetics400) and rerun")
    preset = PRESETS[video.backbone]
    torch.manual_seed(seed)
    candidates = {"random": ViViT(preset).eval().requires_grad_(False)}
    ssl = ViViT(preset)
    meta = read_meta(style_set)
    train_videos = [load_video(videos, m["id"]) for m in meta if m["split"] == "train"]
    start = time.perf_counter()
    history = pretrain(ssl, train_videos, video.ssl_steps, video.ssl_batch, video.ssl_lr, seed, device, progress)
    ssl_seconds = time.perf_counter() - start
    candidates["ssl"] = ssl.cpu()
    report = {"seed": seed, "ssl_steps": video.ssl_steps, "ssl_seconds": round(ssl_seconds, 1),
              "ssl_loss_first": history[0], "ssl_loss_last": float(np.mean(history[-10:])), "ssl_history": history,
              "probes": {}, "keys": {}}
    for name, backbone in candidates.items():
        key = backbone_key(backbone, render)
        atomic_torch_save(Path(folder) / f"{name}.pt", backbone.state_dict())
        features = compute_features(backbone, style_set, videos, feature_path(features_root, key), key, video.feature_batch,
                                    device, progress)
        report["keys"][name] = key
        report["probes"][name] = style_probes(features, meta, preset.grid[0])
    report = choose_backbone(report)
    atomic_write_json(report_path, report)
    return candidates[report["choice"]], report
