"""Domain randomisation: the style set's training clips filmed many ways, so that the video branch
learns what stays the same.

The study of domain_shift.py found that every shift which costs the style changes something the
training renders never vary: the figure's size and exact place in the frame, the sharpness of its
edges, the backdrop and the light, the second view. A frozen backbone cannot be taught to ignore
them, but the DualAE's video branch, which is trained, can, if it sees them vary while the style
label and the motion to rebuild stay fixed (Tobin et al. 2017's domain randomisation).

Each training clip of the style set is filmed `copies` more times, each time under a `Shift` drawn
at random from a `Ranges` (WILD: every field of the study's shifts at about their sizes, plus a
sub-pixel offset and a blur; FILE_PATH: only what a video file's path does to a clip filmed as ours
are), and its features are cached beside the clean ones. Stage 1 then reads, for each paired crop,
the clean features or one of the copies at random, and gives a share of the crops the front view
in both slots (view dropout), as a user's single video gives it (dualae_training.crop_batch).
Validation and test clips are never randomised: the study films them afresh under its own fixed
shifts, and its cluttered backdrop is a texture the training never draws.

`filmed_style_probe` asks first whether the frozen backbone still carries the style through a set
of filmings at all (docs/in_the_wild.md §6: through WILD's, a random ViViT's features do not).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from .atomic_io import atomic_save_npz, cache_key
from .config import RenderConfig
from .domain_shift import Shift, film
from .probes import linear_probe
from .render import Renderer
from .video_features import clip_features, load_features


@dataclass(frozen=True)
class Ranges:
    """Where each field of a drawn `Shift` comes from: (low, high) uniform, or None for the training
    renders' value; a share is how many clips get that shift at all."""
    camera_distance: tuple | None = (3.0, 7.5)   # m (training renders: 4.6)
    camera_height: tuple | None = (0.8, 2.3)     # m (1.05)
    azimuth: tuple | None = (-40.0, 40.0)        # degrees
    orbit: tuple | None = (-25.0, 25.0)          # degrees a second, for the share `orbit_share` of clips
    orbit_share: float = 0.3
    body_scale: tuple | None = (0.85, 1.2)
    limb_radius: tuple | None = (0.03, 0.08)     # m (0.045)
    colour: tuple | None = (0.05, 0.95)          # each RGB channel of the body and of the backdrop
    clutter_share: float = 0.3                   # clips filmed before a cluttered backdrop (textures 1 and up)
    light: tuple | None = (0.5, 1.15)            # brightness
    occlusion: tuple | None = (0.1, 0.4)         # share of the frame hidden from the bottom, for `occlusion_share` of clips
    occlusion_share: float = 0.2
    offset: tuple | None = (-3.0, 3.0)           # pixels, each axis
    blur: tuple | None = (0.3, 1.2)              # Gaussian std in pixels, for `blur_share` of clips
    blur_share: float = 0.5


# Everything the shift study varies, at about its sizes: a phone video's camera, body and scene.
WILD = Ranges()
# Only what a video file's path does to a clip filmed as ours are (docs/in_the_wild.md §2): the
# figure a pixel or two off and a few percent off in size (the crop), softer edges (the codec), and
# the camera a little off; colours, backdrop and light stay the renders'.
FILE_PATH = Ranges(camera_distance=(4.2, 5.0), camera_height=(0.95, 1.15), azimuth=(-5.0, 5.0), orbit=None, orbit_share=0.0,
                   body_scale=(0.95, 1.05), limb_radius=(0.04, 0.05), colour=None, clutter_share=0.0, light=(0.9, 1.1),
                   occlusion=None, occlusion_share=0.0, offset=(-2.0, 2.0), blur=(0.3, 1.0), blur_share=0.5)
RANGES = {"wild": WILD, "file-path": FILE_PATH}


def random_shift(rng: np.random.Generator, ranges: Ranges = WILD) -> Shift:
    """One draw of the way a clip is filmed: every field of `Shift` but `single_view` (which Stage 1
    applies per crop, as view dropout). Every draw takes the same random numbers whatever `ranges`
    leaves out, so a preset changes the values drawn and not which clip gets what."""
    def uniform(bounds, default=None):
        value = float(rng.uniform(0.0, 1.0))
        return default if bounds is None else bounds[0] + value * (bounds[1] - bounds[0])

    def sometimes(share, bounds, off=0.0):
        hit = rng.random() < share
        value = uniform(bounds, off)
        return value if hit else off

    def colour():
        channels = rng.uniform(0.0, 1.0, size=3)
        return None if ranges.colour is None else tuple((ranges.colour[0] + channels * (ranges.colour[1] - ranges.colour[0])).round(3).tolist())
    return Shift("randomised", camera_distance=uniform(ranges.camera_distance), camera_height=uniform(ranges.camera_height),
                 azimuth=uniform(ranges.azimuth, 0.0), orbit=sometimes(ranges.orbit_share, ranges.orbit),
                 body_scale=uniform(ranges.body_scale, 1.0), limb_radius=uniform(ranges.limb_radius),
                 body_color=colour(), background=colour(),
                 clutter=bool(rng.random() < ranges.clutter_share), clutter_seed=int(rng.integers(1, 2**31)),
                 light=uniform(ranges.light, 1.0), occlusion=sometimes(ranges.occlusion_share, ranges.occlusion),
                 offset=(uniform(ranges.offset, 0.0), uniform(ranges.offset, 0.0)), blur=sometimes(ranges.blur_share, ranges.blur))


def randomised_key(backbone_key: str, copies: int, seed: int, ranges: Ranges = WILD) -> str:
    """16 hex digits naming a randomised feature cache: the backbone, the draws and their ranges."""
    return cache_key([backbone_key, copies, seed, asdict(ranges)], 16)


def randomised_features(backbone, clip_ids: list[str], joints_dir: Path, render: RenderConfig, copies: int, seed: int,
                        path: Path, key: str, ranges: Ranges = WILD, batch: int = 64, device: str = "cpu",
                        progress: bool = False) -> dict:
    """Clip id -> (copies, 2, S, D) features of each clip filmed `copies` times at random, cached at
    `path` under `key` (loaded when there, written atomically when made). A clip's draws come from
    `seed` and its id, so they do not depend on which other clips are filmed."""
    if Path(path).exists():
        return load_features(path, key)
    backbone = backbone.to(device).eval()
    iterator = clip_ids
    if progress:
        from tqdm.auto import tqdm
        iterator = tqdm(iterator, desc="randomised renders", unit="clip")
    features = {}
    for clip_id in iterator:
        rng = np.random.default_rng([seed, int(cache_key(clip_id, 8), 16)])
        joints = np.load(Path(joints_dir) / f"{clip_id}.npy")
        filmed = []
        for _ in range(copies):
            shift = random_shift(rng, ranges)
            with Renderer(shift.render_config(render)) as renderer:
                filmed.append(clip_features(backbone, film(joints, shift, render, renderer), batch, device))
        features[clip_id] = np.stack(filmed)                                 # (copies, 2, S, D)
    atomic_save_npz(path, __key__=np.array(key), **features)
    return features


# ---------------------------------------------------------------------------------------------
# Can the frozen backbone see the style through the filmings at all?
# ---------------------------------------------------------------------------------------------

# Families of a wild draw's fields, to ask which kind of shift hides the style from the backbone.
FAMILIES = {
    "geometry": ("camera_distance", "camera_height", "azimuth", "orbit", "body_scale", "limb_radius", "occlusion"),
    "picture": ("offset", "blur"),
    "appearance": ("body_color", "background", "clutter", "clutter_seed", "light"),
}


def family_shift(draw: Shift, family: str) -> Shift:
    """`draw` with only the fields of one of FAMILIES kept; the rest as the training renders have them."""
    return replace(Shift(family), **{name: getattr(draw, name) for name in FAMILIES[family]})


def probe_conditions(seed: int) -> dict:
    """Name -> shift_of(k) for `filmed_style_probe`: the clean renders, the file-path draws, each family
    of a wild draw alone, and the whole wild draw; clip k's draw comes from (seed, k) in every one."""
    def draw(index, ranges=WILD):
        return random_shift(np.random.default_rng([seed, index]), ranges)
    return {"clean": lambda index: Shift("none"), "file-path": lambda index: draw(index, FILE_PATH),
            **{f"wild, {family} only": (lambda index, family=family: family_shift(draw(index), family)) for family in FAMILIES},
            "wild": draw}


def filmed_style_probe(backbone, records: list[dict], joints_dir: Path, render: RenderConfig, shift_of, batch: int = 64,
                       train_share: float = 0.72) -> float:
    """Held-out top-1 of a linear probe of style on the frozen features (time-mean, both views) of
    clips each filmed once under `shift_of(k)` (k: the clip's place in `records`, style-set records):
    the first `train_share` of the clips train it, the rest test it."""
    described = []
    for index, record in enumerate(records):
        shift = shift_of(index)
        with Renderer(shift.render_config(render)) as renderer:
            features = clip_features(backbone, film(np.load(Path(joints_dir) / f"{record['id']}.npy"), shift, render, renderer), batch)
        described.append(features.mean(axis=1).reshape(-1))
    cut = int(train_share * len(records))
    styles = [record["style"] for record in records]
    return linear_probe(np.stack(described[:cut]), styles[:cut], np.stack(described[cut:]), styles[cut:])["top1"]
