"""When the video is not like training: a style clip filmed the way a real video might film it.

The paper's in-the-wild reference "adheres to neither signal", which it blames on the video
encoder not extracting style from unconstrained video. Our world can measure that: it renders any
motion under any camera, body and scene, and the true styled motion is known. A `Shift` changes one
thing (or, combined, several) about how a reference clip is filmed; `film` renders both views
under it. Everything else is the training renders' (render.py):

- the camera: its distance and height, its angle about the body (`azimuth`), a camera that circles
  the body while it films (`orbit`);
- the body: its size about the floor (`body_scale`: the same motion by a taller or smaller person)
  and its limbs' thickness; its colour;
- the scene: the backdrop's colour, a cluttered backdrop (a fixed random texture of coloured
  blobs behind the body, composited where the render shows the backdrop), dimmer light (the whole
  frame darker, as under-exposed footage is), a bar across the lower part of the frame hiding the
  legs (partial occlusion);
- the views: one view in both of the model's slots, as a user's single video gives it.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from .config import RenderConfig
from .evaluation_protocol import sample_setting, summarise
from .render import VIEWS, Renderer
from .sampling import StyleReference, reference_token
from .skeleton import FPS
from .video_features import clip_features

BACKDROP_THRESHOLD = 12   # 0-255: a pixel this close to the backdrop colour is backdrop (renders are not antialiased)


@dataclass(frozen=True)
class Shift:
    name: str                              # what the study calls it
    camera_distance: float | None = None   # m from the root (training: 4.6)
    camera_height: float | None = None     # m above the floor (training: 1.05)
    azimuth: float = 0.0                   # degrees the camera is turned about the body, toward its left
    orbit: float = 0.0                     # degrees a second the camera circles the body while filming
    body_scale: float = 1.0                # the body's size about the floor under its root
    limb_radius: float | None = None       # m (training: 0.045)
    body_color: tuple | None = None        # RGB in [0, 1] (training: orange)
    background: tuple | None = None        # RGB in [0, 1] (training: light grey)
    clutter: bool = False                  # a random texture behind the body instead of a plain backdrop
    light: float = 1.0                     # brightness of the whole frame (training: 1)
    occlusion: float = 0.0                 # share of the frame's height, from the bottom, hidden by a bar
    single_view: bool = False              # the front view in both of the model's view slots

    def render_config(self, base: RenderConfig) -> RenderConfig:
        """`base` with this shift's camera, limbs, body colour and backdrop where it sets them."""
        changed = {f.name: getattr(self, f.name) for f in fields(RenderConfig)
                   if hasattr(self, f.name) and getattr(self, f.name) is not None}
        return replace(base, **changed)


def combined(name: str, *shifts: Shift) -> Shift:
    """Several shifts at once: each one's changes from the unshifted defaults."""
    default, out = Shift("none"), {}
    for shift in shifts:
        out.update({f.name: getattr(shift, f.name) for f in fields(Shift)
                    if f.name != "name" and getattr(shift, f.name) != getattr(default, f.name)})
    return Shift(name, **out)


# The study's shifts (notebook 11, scripts/in_the_wild.py): one at a time, each a change a phone
# video plausibly makes, then all of them at once.
SHIFTS = (
    Shift("closer camera", camera_distance=3.0),
    Shift("farther camera", camera_distance=7.0),
    Shift("high camera", camera_height=2.2),
    Shift("camera at 30 degrees", azimuth=30.0),
    Shift("circling camera", orbit=20.0),
    Shift("taller body", body_scale=1.15),
    Shift("thick limbs", limb_radius=0.07),
    Shift("blue body", body_color=(0.2, 0.35, 0.8)),
    Shift("dark backdrop", background=(0.25, 0.25, 0.28)),
    Shift("cluttered backdrop", clutter=True),
    Shift("dim light", light=0.55),
    Shift("legs hidden", occlusion=0.3),
    Shift("one view", single_view=True),
)
# All at once: every shift but the closer camera (a camera is closer or farther, not both).
ALL_AT_ONCE = combined("all at once", *(shift for shift in SHIFTS if shift.name != "closer camera"))


def scaled_body(joints: np.ndarray, scale: float) -> np.ndarray:
    """(T, 22, 3) joints of a body `scale` times the size, doing the same motion over the same floor path."""
    anchor = joints[:, :1] * np.array([1.0, 0.0, 1.0])                       # (T, 1, 3): the floor under the root
    return anchor + scale * (joints - anchor)


def clutter_texture(size: int, seed: int = 0) -> np.ndarray:
    """(size, size, 3) uint8: smooth blobs of colour, one fixed texture for every clip."""
    generator = torch.Generator().manual_seed(seed)
    coarse = torch.rand(1, 3, 6, 6, generator=generator)
    texture = F.interpolate(coarse, size=(size, size), mode="bicubic", align_corners=False)[0]   # (3, size, size)
    return (texture.clamp(0, 1).permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)


def film(joints: np.ndarray, shift: Shift, base: RenderConfig, renderer: Renderer | None = None) -> np.ndarray:
    """(2, T', H, W, 3) uint8: both views of a clip as `shift` films it. `renderer` (made with
    `shift.render_config(base)`) may be passed to reuse one across clips."""
    config = shift.render_config(base)
    own = renderer is None
    renderer = renderer or Renderer(config)
    try:
        joints = scaled_body(joints, shift.body_scale)
        frames = len(range(0, len(joints), config.frame_stride))
        fps = FPS / config.frame_stride                                    # rendered frames a second
        azimuth = shift.azimuth + shift.orbit * np.arange(frames) / fps
        views = np.stack([renderer.render(joints, view, azimuth=azimuth) for view in VIEWS])  # (2, T', H, W, 3)
    finally:
        if own:
            renderer.close()
    views = views.astype(np.float32)
    if shift.clutter:
        backdrop = np.abs(views - 255 * np.asarray(config.background)).max(axis=-1, keepdims=True) <= BACKDROP_THRESHOLD
        views = np.where(backdrop, clutter_texture(config.resolution).astype(np.float32), views)
    if shift.occlusion:
        views[..., int(round((1 - shift.occlusion) * config.resolution)):, :, :] = (90, 80, 70)  # a brown bar
    views = np.clip(views * shift.light, 0, 255).round().astype(np.uint8)
    if shift.single_view:
        views = np.stack([views[0], views[0]])
    return views


# ---------------------------------------------------------------------------------------------
# Measuring a shift: how far the style token moves, and what transfer does with it
# ---------------------------------------------------------------------------------------------

def filmed_references(shift: Shift, references: dict[str, StyleReference], joints_dir: Path, backbone, render: RenderConfig,
                      batch: int = 64) -> dict[str, StyleReference]:
    """Each reference clip (id -> reference) filmed again under `shift`, through the frozen `backbone`;
    its joints are read from `joints_dir` (the style set's new_joints/)."""
    with Renderer(shift.render_config(render)) as renderer:
        return {clip_id: StyleReference(reference.name, clip_id, clip_features(
                    backbone, film(np.load(Path(joints_dir) / f"{clip_id}.npy"), shift, render, renderer), batch))
                for clip_id, reference in references.items()}


def token_distance(model, reference: StyleReference, other: StyleReference) -> float:
    """Cosine distance between the style tokens that `model` makes of two references (0: the same direction)."""
    device = str(next(model.parameters()).device)
    return float(1 - F.cosine_similarity(reference_token(model, reference, device), reference_token(model, other, device), dim=0))


def transfer_scores(model, transfer, references: dict[str, StyleReference], guidance, evaluators, text_encoder, data,
                    config, seeds: int) -> dict:
    """The transfer setting sampled with its references replaced (clip id -> reference), over `seeds`
    sampling seeds: SRA, R-P3 (top 3), joint and MPJPE to the paired truth, each (mean, half-width), and
    the first seed's SRA per reference style (which styles the outputs are recognised as)."""
    setting = replace(transfer, references=[references[r.clip_id] for r in transfer.references])
    summary = summarise([sample_setting(model, setting, guidance, evaluators, text_encoder, data, config, 0, replication)
                         for replication in range(seeds)])
    return {"sra": summary["sra"], "rp3": summary["r_precision"][2], "joint": summary["joint"], "mpjpe_cm": summary["mpjpe_cm"],
            "sra_per_style": summary["sra_per_style"]}
