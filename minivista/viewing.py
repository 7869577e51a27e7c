"""Looking at motions: skeleton animations that play everywhere, and video grids.

A notebook's JavaScript player shows blank frames on GitHub and in an untrusted Jupyter, so every
animation here is an image: a `Movie` displays in a notebook as an animated PNG (APNG, under the
`image/png` type that every notebook viewer shows; browsers play it, and a viewer that cannot shows
its first frame), and `Movie.save` writes a GIF or an APNG file. Frames are drawn off-screen by matplotlib and
share one palette, so line drawings stay small (docs/course.md).

The camera follows each body: every panel is centred on its pelvis, with one scale for all
panels (a cube `radius` metres to each side), and the floor's grid and the root's trace slide
beneath it, so a walk reads as travel while the body keeps its size. Y is up.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from mpl_toolkits import mplot3d  # noqa: F401  (registers the "3d" projection)
from PIL import Image

from .atomic_io import atomic_write_bytes
from .skeleton import FPS, KINEMATIC_CHAIN

CHAIN_COLORS = ("tab:red", "tab:blue", "black", "tab:red", "tab:blue")  # right leg, left leg, spine, right arm, left arm
TRACE_COLOR, FLOOR_COLOR = "tab:green", "0.8"
DRAWN_COLORS = ("tab:red", "tab:blue", "black", TRACE_COLOR, FLOOR_COLOR)
GRID_LINES = 4        # floor lines each way in a panel; they wrap around as the body travels
PALETTE_COLORS = 24   # one adaptive palette for every frame of a movie
DPI = 80
MOVIE_FORMATS = {".gif": "GIF", ".png": "PNG"}  # a file's suffix -> Pillow's format (PNG: animated, APNG)


def movie_format(path: str | Path) -> str:
    """The image format a movie is written in at `path`, from its suffix; anything else is refused."""
    suffix = Path(path).suffix.lower()
    if suffix not in MOVIE_FORMATS:
        raise ValueError(f"an animation is written as .gif or .png (an animated PNG), not {suffix or 'no suffix'!r}: "
                         f"{path}; give a path that ends in .gif or .png")
    return MOVIE_FORMATS[suffix]


# -------------------------------------------------------------------------------------------------
# The movie: a figure and a function that draws frame i into it
# -------------------------------------------------------------------------------------------------

@dataclass(repr=False)
class Movie:
    figure: Figure                      # drawn off-screen (Agg), never by pyplot, so a notebook shows no still copy
    draw_frame: Callable[[int], None]   # puts frame i's poses and images into the figure's artists
    frames: int                         # how many frames
    fps: float                          # playback rate

    def images(self) -> list[Image.Image]:
        """Every frame as a palette image. One palette serves all, so colours do not flicker; it is
        fitted on frames from the start, middle and end, since a colour (the trace) may be missing at first."""
        pictures = []
        for frame in range(self.frames):
            self.draw_frame(frame)
            self.figure.canvas.draw()
            pictures.append(np.asarray(self.figure.canvas.buffer_rgba())[..., :3].copy())
        samples = np.concatenate([pictures[i] for i in np.linspace(0, self.frames - 1, 4).astype(int)], axis=1)
        # thin lines cover few pixels, so each drawn colour also gets a block of its own in the fit
        swatches = [np.full((samples.shape[0], 32, 3), np.array(to_rgb(colour)) * 255, dtype=np.uint8) for colour in DRAWN_COLORS]
        samples = np.concatenate([samples, *swatches], axis=1)
        palette = Image.fromarray(samples).quantize(PALETTE_COLORS, dither=Image.Dither.NONE)
        pictures = [Image.fromarray(picture) for picture in pictures]
        return [picture.quantize(palette=palette, dither=Image.Dither.NONE) for picture in pictures]

    def encode(self, image_format: str) -> bytes:
        """The whole movie as GIF or (animated) PNG bytes, looping forever."""
        first, *rest = self.images()
        buffer = io.BytesIO()
        first.save(buffer, format=image_format, save_all=True, append_images=rest, duration=round(1000 / self.fps), loop=0)
        return buffer.getvalue()

    def save(self, path: str | Path) -> Path:
        """Write the movie as .gif or .png (APNG), atomically (temporary file, then rename)."""
        path = Path(path)
        return atomic_write_bytes(path, self.encode(movie_format(path)))

    def __repr__(self) -> str:
        return f"<Movie: {self.frames} frames at {self.fps:g} fps>"

    def _repr_png_(self) -> bytes:
        """What Jupyter shows (image/png): the animated PNG, embedded in the notebook."""
        return self.encode("PNG")


# -------------------------------------------------------------------------------------------------
# One panel: a body the camera follows
# -------------------------------------------------------------------------------------------------

def check_motion(motion) -> np.ndarray:
    motion = np.asarray(motion, dtype=np.float64)
    if motion.ndim != 3 or motion.shape[1:] != (22, 3) or len(motion) == 0:
        raise ValueError(f"each motion must be (T, 22, 3) joint positions with T >= 1, got {motion.shape}")
    if not np.isfinite(motion).all():
        raise ValueError("a motion holds NaN or infinite joint positions; check the model or the file that gave it")
    return motion


def follow_panel(axis, motion: np.ndarray, radius: float) -> Callable[[int], None]:
    """Set up a 3D axis for one (T, 22, 3) motion; returns draw(frame), which poses the body at the
    centre and slides the floor grid and the root's trace under it."""
    # matplotlib's 3D axes have Z up, so every point is plotted as (x, z, y): the motion's Y is vertical.
    axis.set_xlim(-radius, radius)
    axis.set_ylim(-radius, radius)
    axis.set_zlim(0, 1.9 * radius)
    axis.set_box_aspect((1, 1, 0.95), zoom=1.4)  # the 3D box fills its panel: bodies as large as they fit
    axis.view_init(elev=15, azim=-60)
    axis.set_axis_off()
    spacing = 2 * radius / GRID_LINES
    across = np.linspace(-radius, radius, 2)
    grid_x = [axis.plot(across, across, [0, 0], color=FLOOR_COLOR, lw=0.8)[0] for _ in range(GRID_LINES)]
    grid_z = [axis.plot(across, across, [0, 0], color=FLOOR_COLOR, lw=0.8)[0] for _ in range(GRID_LINES)]
    trace = axis.plot([], [], [], color=TRACE_COLOR, lw=1.5)[0]
    bones = [axis.plot([], [], [], color=color, lw=2)[0] for color in CHAIN_COLORS]
    root = motion[:, 0, [0, 2]]                                              # (T, 2) the pelvis on the floor

    def draw(frame: int) -> None:
        frame = min(frame, len(motion) - 1)
        centre = root[frame]
        for index, (line_x, line_z) in enumerate(zip(grid_x, grid_z)):
            # world lines every `spacing` metres, seen from the body: they wrap inside [-radius, radius)
            offset_x, offset_z = (index * spacing - centre + radius) % (2 * radius) - radius
            line_x.set_data_3d([offset_x, offset_x], across, [0, 0])
            line_z.set_data_3d(across, [offset_z, offset_z], [0, 0])
        past = root[: frame + 1] - centre
        past = np.where(np.abs(past).max(axis=1, keepdims=True) <= radius, past, np.nan)
        trace.set_data_3d(past[:, 0], past[:, 1], np.zeros(len(past)))
        pose = motion[frame] - np.array([centre[0], 0.0, centre[1]])
        for chain, line in zip(KINEMATIC_CHAIN, bones):
            line.set_data_3d(pose[list(chain), 0], pose[list(chain), 2], pose[list(chain), 1])

    return draw


# -------------------------------------------------------------------------------------------------
# Movies and figures
# -------------------------------------------------------------------------------------------------

def offscreen_figure(width: float, height: float) -> Figure:
    figure = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(figure)
    return figure


def animate_skeletons(motions: list, titles: list[str] | None = None, fps: int = FPS, stride: int = 2,
                      columns: int | None = None, size: float = 2.4, radius: float = 1.0) -> Movie:
    """Several (T, 22, 3) motions side by side, every `stride`-th frame (at 20 fps and stride 2, 10 fps)."""
    motions = [check_motion(motion)[::stride] for motion in motions]
    if titles is not None and len(titles) != len(motions):
        raise ValueError(f"{len(titles)} titles for {len(motions)} motions")
    columns = columns or len(motions)
    rows = int(np.ceil(len(motions) / columns))
    figure = offscreen_figure(size * columns, size * rows + 0.25 * bool(titles))
    panels = []
    for index, motion in enumerate(motions):
        axis = figure.add_subplot(rows, columns, index + 1, projection="3d")
        panels.append(follow_panel(axis, motion, radius))
        if titles:
            axis.set_title(titles[index], fontsize=9, pad=0)
    figure.subplots_adjust(left=0, right=1, bottom=0, top=0.93 if titles else 1, wspace=0, hspace=0.12)

    def draw_frame(frame: int) -> None:
        for draw in panels:
            draw(frame)

    return Movie(figure, draw_frame, max(len(m) for m in motions), fps / stride)


def animate_with_video(motion, video: np.ndarray, video_stride: int, title: str = "", radius: float = 1.0) -> Movie:
    """A skeleton beside its rendered views: video (V, T', H, W, 3), one frame per `video_stride` motion frames."""
    motion, video = check_motion(motion), np.asarray(video)
    if video.ndim != 5 or video.shape[-1] != 3:
        raise ValueError(f"video must be (views, T, H, W, 3), got {video.shape}")
    views = video.shape[0]
    figure = offscreen_figure(2.4 * (views + 1), 2.6)
    axis = figure.add_subplot(1, views + 1, 1, projection="3d")
    draw_body = follow_panel(axis, motion, radius)
    axis.set_title(title, fontsize=9, pad=0)
    images = []
    for view in range(views):
        image_axis = figure.add_subplot(1, views + 1, view + 2)
        images.append(image_axis.imshow(video[view, 0]))
        image_axis.set_title(("front", "left")[view] if views == 2 else f"view {view}", fontsize=9)
        image_axis.set_axis_off()

    def draw_frame(frame: int) -> None:
        draw_body(frame * video_stride)
        for view, image in enumerate(images):
            image.set_data(video[view, frame])

    figure.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=0.88, wspace=0.1)
    return Movie(figure, draw_frame, video.shape[1], FPS / video_stride)


def frame_grid(frames: np.ndarray, count: int = 8, title: str = ""):
    """A row of `count` evenly spaced frames of a (T, H, W, 3) video, each titled with its frame index."""
    frames = np.asarray(frames)
    picks = np.linspace(0, len(frames) - 1, count).round().astype(int)
    figure, axes = plt.subplots(1, count, figsize=(1.3 * count, 1.5))
    for axis, pick in zip(np.atleast_1d(axes), picks):
        axis.imshow(frames[pick])
        axis.set_title(f"frame {pick}", fontsize=7)
        axis.set_axis_off()
    if title:
        figure.suptitle(title, fontsize=9)
    figure.tight_layout()
    return figure


def save_frame_strip(frames: np.ndarray, path: str | Path, count: int = 8) -> Path:
    """`count` evenly spaced frames of a (T, H, W, 3) uint8 video side by side, as a PNG (atomically)."""
    picks = np.linspace(0, len(frames) - 1, count).round().astype(int)
    buffer = io.BytesIO()
    Image.fromarray(np.concatenate(list(np.asarray(frames)[picks]), axis=1)).save(buffer, format="PNG")
    return atomic_write_bytes(path, buffer.getvalue())

