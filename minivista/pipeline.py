"""The build order: each artifact is loaded where it is already built, and built from the ones above it where not.

    world       the synthetic world (data_synth), or real data linked by `link-world`   world_dir(scale)
    renders     both views of every style-set clip (render.py)                          video_dir(scale)
    backbone    the frozen ViViT: self-supervised, or random where that probes better (video_features.py)
    features    the backbone's features of every style clip, cached
    dualae      Stage 1, the Dual-channel Autoencoder (dualae_training.py)
    vista       Stage 2 (vista_training.py), on the DualAE's tokens (tokens.py)

Each step calls the one above it first, so asking for any artifact builds whatever it needs and
nothing more, and a second call only loads. The commands and benchmarks ask here. The
evaluators, and the tokens they and the reproduction's runs share, are made by reproduce.py
(`prepared_data`, `process_evaluators`), which keeps them once per worker process.
"""

from __future__ import annotations

from pathlib import Path

from .config import Scale, video_dir
from .real_world import prepare_world
from .render import render_dataset
from .dualae_training import run_dir as stage1_run_dir
from .vista_training import Stage2Config, stage1_model, train_vista
from .video_features import backbone_key, compute_features, feature_path, frozen_backbone


def world(scale: Scale) -> Path:
    return prepare_world(scale)


def renders(scale: Scale, progress: bool = False) -> dict:
    """Renders every style-set clip not rendered yet; returns render_dataset's summary."""
    return render_dataset(world(scale) / "style", video_dir(scale), scale.render, progress=progress)


def backbone(scale: Scale, device: str = "cpu", progress: bool = False):
    """(the frozen ViViT, its report: which candidate was kept and why)."""
    renders(scale, progress)
    return frozen_backbone(scale, device, progress=progress)


def features(scale: Scale, device: str = "cpu", progress: bool = False) -> tuple[Path, dict]:
    """The cached features of the style set under the frozen backbone: (their file, the backbone's report)."""
    model, report = backbone(scale, device, progress)
    key = backbone_key(model, scale)
    if not feature_path(scale, key).exists():
        compute_features(model, scale, key, "style", device, progress=progress)
    return feature_path(scale, key), report


def dualae(scale: Scale, device: str = "cpu", progress: bool = False, checkpoint: Path | None = None):
    """(the trained DualAE, the video features it reads); the scale's default run is trained if missing."""
    features(scale, device, progress)
    return stage1_model(scale, device, progress, checkpoint or stage1_run_dir(scale) / "checkpoint.pt")


def vista(scale: Scale, device: str = "cpu", progress: bool = False, config: Stage2Config | None = None, out: Path | None = None):
    """Stage 2 trained (or resumed, or loaded when finished): (trainer, tokens, report) of vista_training.train_vista,
    which loads the DualAE itself (training it first if missing): only the features are made here."""
    features(scale, device, progress)
    return train_vista(scale, config, out=out, device=device, progress=progress)

