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
- the picture: the whole frame moved by a fraction of a pixel or a few (`offset`: where a crop
  put the figure), softened by a lens or a codec (`blur`);
- the views: one view in both of the model's slots, as a user's single video gives it.

The same `Shift`, drawn at random, films the training clips of domain_randomisation.py.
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
from .sampling import StyleReference, read_style_video, reference_token
from .skeleton import FPS
from .video_features import clip_features
from .video_file import border_pixels, crop_and_resize, crop_boxes, figure_masks, renderer_framing, write_video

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
    clutter_seed: int = 0                  # which texture (the study's is 0; randomised training draws others)
    light: float = 1.0                     # brightness of the whole frame (training: 1)
    occlusion: float = 0.0                 # share of the frame's height, from the bottom, hidden by a bar
    offset: tuple = (0.0, 0.0)             # pixels the whole frame is moved (right, down), sub-pixel allowed
    blur: float = 0.0                      # std of a Gaussian blur, pixels (0: the renders' hard edges)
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


def moved_and_blurred(views: np.ndarray, offset: tuple, blur: float) -> np.ndarray:
    """(..., H, W, 3) float frames moved by `offset` pixels (right, down; bilinear, the border
    colour fills what comes in) and then blurred by a Gaussian of std `blur` pixels."""
    shape = views.shape
    size = shape[-2]
    images = torch.from_numpy(np.ascontiguousarray(views)).reshape(-1, *shape[-3:]).permute(0, 3, 1, 2)  # (N, 3, H, W)
    if any(offset):
        # grid_sample reads each output pixel at its position minus the offset, in [-1, 1] units.
        theta = torch.tensor([[1.0, 0.0, -2 * offset[0] / size], [0.0, 1.0, -2 * offset[1] / size]]).expand(len(images), 2, 3)
        grid = F.affine_grid(theta, list(images.shape), align_corners=False)
        images = F.grid_sample(images, grid, mode="bilinear", padding_mode="border", align_corners=False)
    if blur:
        radius = max(1, int(np.ceil(3 * blur)))
        taps = torch.exp(-0.5 * (torch.arange(-radius, radius + 1, dtype=torch.float32) / blur) ** 2)
        taps = taps / taps.sum()
        channels = images.shape[1]
        padded = F.pad(images, (radius, radius, radius, radius), mode="replicate")
        images = F.conv2d(padded, taps.view(1, 1, 1, -1).expand(channels, 1, 1, -1), groups=channels)   # along rows
        images = F.conv2d(images, taps.view(1, 1, -1, 1).expand(channels, 1, -1, 1), groups=channels)   # along columns
    return images.permute(0, 2, 3, 1).reshape(shape).numpy()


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
        views = np.where(backdrop, clutter_texture(config.resolution, shift.clutter_seed).astype(np.float32), views)
    if shift.occlusion:
        views[..., int(round((1 - shift.occlusion) * config.resolution)):, :, :] = (90, 80, 70)  # a brown bar
    if any(shift.offset) or shift.blur:
        views = moved_and_blurred(views, shift.offset, shift.blur)
    views = np.clip(views * shift.light, 0, 255).round().astype(np.uint8)
    if shift.single_view:
        views = np.stack([views[0], views[0]])
    return views


def file_path_steps(front: np.ndarray, render: RenderConfig, folder: Path, clip_id: str) -> dict[str, np.ndarray]:
    """The training render's front view (T, H, W, 3) through each step of a video file's path alone
    (video_file.py), each (T, H, W, 3) uint8: which step moves the style token. `folder` holds the
    H.264 round trip's file."""
    fill, size = np.median(border_pixels(front), axis=0), render.resolution
    side, tops, lefts = crop_boxes(figure_masks(front), renderer_framing(render))

    def exact_box(shift_px=0.0, zoom=1.0):   # the crop's machinery on a box we choose
        edge = np.full(len(front), -(zoom - 1) / 2 * size)
        return crop_and_resize(front, zoom * size, edge, edge + shift_px, size, fill)
    pixels = torch.from_numpy(front).permute(0, 3, 1, 2).float()
    blurred = F.avg_pool2d(pixels, 3, stride=1, padding=1, count_include_pad=False).round().byte().permute(0, 2, 3, 1).numpy()
    return {"front view twice": front, "exact box (identity)": exact_box(), "exact box, 1 px to the side": exact_box(shift_px=1.0),
            "exact box, zoomed 3%": exact_box(zoom=1.03),
            "our crop (estimated box)": crop_and_resize(front, side, tops, lefts, size, fill), "3x3 blur": blurred,
            "H.264 round trip": read_style_video(write_video(Path(folder) / f"{clip_id}.mp4", front, fps=10), render)[0]}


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


@torch.no_grad()
def stage1_reading(dualae, references: dict[str, StyleReference], unshifted: dict[str, StyleReference], styles: list[str]) -> dict:
    """What Stage 1 alone makes of references (clip id -> reference), before any sampling: the share
    whose style the DualAE's own style head names, and the median cosine distance of its style token
    from the token of the same clip in `unshifted`."""
    if dualae.config.style_objective != "classification":
        raise ValueError("stage1_reading reads the DualAE's style head, which a contrastively trained DualAE does not have; "
                         "compare such runs with dualae_training.token_probes")
    device = str(next(dualae.parameters()).device)

    def read(reference):
        latent = dualae.encode_video(torch.from_numpy(reference.video_features)[None].to(device))   # (1, C, S)
        return dualae.style_head(latent.mean(-1))[0].argmax().item(), dualae.style_token(latent)[0]
    correct, distances = [], []
    for clip_id, reference in references.items():
        named, token = read(reference)
        correct.append(named == styles.index(reference.name))
        distances.append(float(1 - F.cosine_similarity(token, read(unshifted[clip_id])[1], dim=0)))
    return {"head_accuracy": float(np.mean(correct)), "token_cosine_distance_median": float(np.median(distances))}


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
