"""The build order: each artifact is loaded where it is already built, and built from the ones above it where not.

    world       the synthetic world (data_synth), or real data linked by `link-world`   world_dir(scale)
    renders     both views of every style-set clip (render.py)                          video_dir(scale)
    backbone    the frozen ViViT: self-supervised, or random where that probes better (video_features.py)
    features    the backbone's features of every style clip, cached
    dualae      Stage 1, the Dual-channel Autoencoder (dualae_training.py)
    tokens      both sets through the frozen DualAE, every caption through the text encoder (tokens.py)
    vista       Stage 2 (vista_training.py)
    evaluators  the text–motion and style evaluators that score generated motion (evaluation_protocol.py)

Each step calls the one above it first, so asking for any artifact builds whatever it needs and
nothing more, and a second call only loads. Commands, benchmarks and notebooks ask here.
"""

from __future__ import annotations

from pathlib import Path

from .config import Scale, video_dir
from .evaluation_protocol import evaluation_config, evaluators_for
from .real_world import prepare_world
from .render import render_dataset
from .dualae_training import run_dir as stage1_run_dir
from .vista_training import STAGE2_PRESETS, Stage2Config, stage1_model, train_vista
from .text import make_text_encoder
from .tokens import TokenData, prepare_data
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


def features(scale: Scale, device: str = "cpu", progress: bool = False) -> Path:
    """The cached features of the style set under the frozen backbone; their file."""
    model, _ = backbone(scale, device, progress)
    key = backbone_key(model, scale)
    if not feature_path(scale, key).exists():
        compute_features(model, scale, key, "style", device, progress=progress)
    return feature_path(scale, key)


def dualae(scale: Scale, device: str = "cpu", progress: bool = False, checkpoint: Path | None = None):
    """(the trained DualAE, the video features it reads); the scale's default run is trained if missing."""
    features(scale, device, progress)
    return stage1_model(scale, device, progress, checkpoint or stage1_run_dir(scale) / "checkpoint.pt")


def tokens(scale: Scale, device: str = "cpu", progress: bool = False, checkpoint: Path | None = None) -> TokenData:
    """Both sets as the DualAE's tokens, with the scale's text encoder's caption embeddings."""
    model, video_features = dualae(scale, device, progress, checkpoint)
    return prepare_data(scale, model, make_text_encoder(STAGE2_PRESETS[scale.name].text_encoder), video_features)


def vista(scale: Scale, device: str = "cpu", progress: bool = False, config: Stage2Config | None = None, out: Path | None = None):
    """Stage 2 trained (or resumed, or loaded when finished): (trainer, tokens, report) of vista_training.train_vista."""
    dualae(scale, device, progress)
    return train_vista(scale, config, out=out, device=device, progress=progress)


def evaluators(scale: Scale, device: str = "cpu", progress: bool = False):
    """The evaluators, trained on the default DualAE's held-out ground truth (cached)."""
    return evaluators_for(scale, tokens(scale, device, progress), evaluation_config(scale).evaluator, device)
