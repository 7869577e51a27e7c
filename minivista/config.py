"""Named scales: one argument or the MINIVISTA_SCALE environment variable picks every size.

`ci` is tiny, for continuous integration; `small` is the default that students run and the
reproduction uses; `paper` reads the real datasets at the paper's sizes (see `real_world.py`).
Configs are typed dataclasses, printed wherever results are shown.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field, replace

SCALE_ENV = "MINIVISTA_SCALE"
DEFAULT_SCALE = "small"


@dataclass(frozen=True)
class SynthConfig:
    content_motions: int = 4000        # neutral motions in the content set (stands in for HumanML3D)
    clips_per_style_code: int = 24     # style-set clips for each (style, 100STYLE content code)
    transfer_sources: int = 60         # held-out neutral motions, each also rendered in every style
    captions_per_motion: int = 3       # HumanML3D has about 3
    split_fractions: tuple = (0.8, 0.1, 0.1)  # train, val, test


@dataclass(frozen=True)
class RenderConfig:
    resolution: int = 64               # square frames, pixels
    frame_stride: int = 2              # render every n-th motion frame (20 fps / 2 = 10 fps)
    limb_radius: float = 0.045         # m, capsule radius of the limbs
    camera_height: float = 1.05        # m above the floor
    camera_distance: float = 4.6       # m from the root
    background: tuple = (0.92, 0.92, 0.95)  # RGB in [0, 1]
    body_color: tuple = (0.85, 0.45, 0.2)   # RGB in [0, 1]


@dataclass(frozen=True)
class VideoConfig:
    backbone: str = "tiny"             # ViViT preset (minivista.vivit.PRESETS)
    ssl_steps: int = 900               # masked-tubelet pretraining steps of the frozen backbone
    ssl_batch: int = 32                # clip windows per pretraining step
    ssl_lr: float = 1e-3               # peak learning rate (one-cycle)
    feature_batch: int = 64            # windows per forward pass when caching features


@dataclass(frozen=True)
class Scale:
    name: str                          # "ci", "small", "paper" or "dryrun"
    seed: int = 0                      # master seed of the synthetic world
    synth: SynthConfig = field(default_factory=SynthConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    video: VideoConfig = field(default_factory=VideoConfig)
    synthetic: bool = True             # False: world/ holds real datasets, linked by `link-world`

    def describe(self) -> str:
        return f"scale={self.name} seed={self.seed} " + " ".join(
            f"{group}={value}" for group, value in asdict(self).items() if group not in ("name", "seed"))


SCALES = {
    "ci": Scale("ci", synth=SynthConfig(content_motions=160, clips_per_style_code=2, transfer_sources=6),
                video=VideoConfig(ssl_steps=15, ssl_batch=8)),
    "small": Scale("small"),
    # The paper's sizes on the real datasets (a GPU's work): HumanML3D and 100STYLE linked in by
    # `python -m minivista link-world`, renders at ViViT-B/16x2's 224 pixels, Kinetics weights.
    "paper": Scale("paper", render=RenderConfig(resolution=224), video=VideoConfig(backbone="b16x2", feature_batch=8),
                   synthetic=False),
    # The paper scale's data path at the ci's sizes, for a dry run: real-layout datasets linked by
    # `link-world` (in CI a stand-in that `python -m data_synth.real_layout` writes), the tiny backbone.
    "dryrun": Scale("dryrun", video=VideoConfig(ssl_steps=15, ssl_batch=8), synthetic=False),
}


def get_scale(name: str | None = None, seed: int | None = None) -> Scale:
    """The named scale; None reads MINIVISTA_SCALE and falls back to 'small'."""
    name = name or os.environ.get(SCALE_ENV) or DEFAULT_SCALE
    if name not in SCALES:
        raise ValueError(f"unknown scale {name!r}; choose one of {sorted(SCALES)} "
                         f"(argument --scale or environment variable {SCALE_ENV})")
    scale = SCALES[name]
    return scale if seed is None else replace(scale, seed=seed)
