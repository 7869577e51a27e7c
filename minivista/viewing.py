"""Looking at motions: matplotlib skeleton animations (GIF, or HTML/JS inside notebooks) and video grids.

Skeletons are drawn with Y up, a ground plane under them and the root's trace on the floor. Every
function returns a matplotlib Figure or FuncAnimation; `save_gif` and `to_html` turn an animation
into a file or into something a notebook shows.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib import animation

from .skeleton import FPS, KINEMATIC_CHAIN

CHAIN_COLORS = ("tab:red", "tab:blue", "black", "tab:red", "tab:blue")  # right, left, spine, right arm, left arm


def _draw_ground(axis, centre_x: float, centre_z: float, radius: float) -> None:
    xs = np.array([centre_x - radius, centre_x + radius])
    zs = np.array([centre_z - radius, centre_z + radius])
    grid_x, grid_z = np.meshgrid(xs, zs)
    # matplotlib's 3D axes have Z up, so we plot (x, z, y): the motion's Y becomes the vertical.
    axis.plot_surface(grid_x, grid_z, np.zeros_like(grid_x), color="0.85", alpha=0.4, zorder=0)


def animate_skeletons(motions: list[np.ndarray], titles: list[str] | None = None, fps: int = FPS,
                      stride: int = 1, columns: int | None = None, size: float = 2.6):
    """An animation of several (T, 22, 3) motions side by side, each with its ground and root trace."""
    motions = [np.asarray(m)[::stride] for m in motions]
    for motion in motions:
        if motion.ndim != 3 or motion.shape[1:] != (22, 3):
            raise ValueError(f"each motion must be (T, 22, 3), got {motion.shape}")
    columns = columns or len(motions)
    rows = int(np.ceil(len(motions) / columns))
    figure = plt.figure(figsize=(size * columns, size * rows))
    artists = []
    for index, motion in enumerate(motions):
        axis = figure.add_subplot(rows, columns, index + 1, projection="3d")
        centre = motion[:, 0, [0, 2]].mean(axis=0)
        radius = max(1.0, 0.6 * np.ptp(motion[:, 0, [0, 2]], axis=0).max() + 0.6)
        _draw_ground(axis, centre[0], centre[1], radius)
        axis.plot(motion[:, 0, 0], motion[:, 0, 2], np.zeros(len(motion)), color="tab:green", lw=1)
        axis.set_xlim(centre[0] - radius, centre[0] + radius)
        axis.set_ylim(centre[1] - radius, centre[1] + radius)
        axis.set_zlim(0, 2 * radius * 0.9)
        axis.set_box_aspect((1, 1, 0.9))
        axis.view_init(elev=15, azim=-60)
        axis.set_axis_off()
        if titles:
            axis.set_title(titles[index], fontsize=8)
        lines = [axis.plot([], [], [], color=color, lw=2)[0] for color in CHAIN_COLORS]
        artists.append((motion, lines))
    frames = max(len(m) for m in motions)

    def update(frame):
        drawn = []
        for motion, lines in artists:
            pose = motion[min(frame, len(motion) - 1)]
            for chain, line in zip(KINEMATIC_CHAIN, lines):
                line.set_data(pose[list(chain), 0], pose[list(chain), 2])
                line.set_3d_properties(pose[list(chain), 1])
                drawn.append(line)
        return drawn

    figure.tight_layout()
    movie = animation.FuncAnimation(figure, update, frames=frames, interval=1000 * stride / fps, blit=False)
    plt.close(figure)
    return movie


def animate_with_video(motion: np.ndarray, video: np.ndarray, video_stride: int, title: str = ""):
    """A skeleton beside its rendered views: video (V, T', H, W, 3), one frame per video_stride motion frames."""
    video = np.asarray(video)
    views = video.shape[0]
    figure = plt.figure(figsize=(2.6 * (views + 1), 2.6))
    axis = figure.add_subplot(1, views + 1, 1, projection="3d")
    centre = motion[:, 0, [0, 2]].mean(axis=0)
    radius = max(1.0, 0.6 * np.ptp(motion[:, 0, [0, 2]], axis=0).max() + 0.6)
    _draw_ground(axis, centre[0], centre[1], radius)
    axis.set_xlim(centre[0] - radius, centre[0] + radius)
    axis.set_ylim(centre[1] - radius, centre[1] + radius)
    axis.set_zlim(0, 1.8 * radius)
    axis.set_axis_off()
    axis.set_title(title, fontsize=8)
    lines = [axis.plot([], [], [], color=color, lw=2)[0] for color in CHAIN_COLORS]
    images = []
    for view in range(views):
        image_axis = figure.add_subplot(1, views + 1, view + 2)
        images.append(image_axis.imshow(video[view, 0]))
        image_axis.set_title(("front", "left")[view] if views == 2 else f"view {view}", fontsize=8)
        image_axis.set_axis_off()

    def update(frame):
        pose = motion[min(frame * video_stride, len(motion) - 1)]
        for chain, line in zip(KINEMATIC_CHAIN, lines):
            line.set_data(pose[list(chain), 0], pose[list(chain), 2])
            line.set_3d_properties(pose[list(chain), 1])
        for view, image in enumerate(images):
            image.set_data(video[view, frame])
        return lines + images

    figure.tight_layout()
    movie = animation.FuncAnimation(figure, update, frames=video.shape[1], interval=1000 * video_stride / FPS)
    plt.close(figure)
    return movie


def frame_grid(frames: np.ndarray, count: int = 8, title: str = ""):
    """A row of `count` evenly spaced frames of a (T, H, W, 3) video."""
    frames = np.asarray(frames)
    picks = np.linspace(0, len(frames) - 1, count).round().astype(int)
    figure, axes = plt.subplots(1, count, figsize=(1.3 * count, 1.5))
    for axis, pick in zip(np.atleast_1d(axes), picks):
        axis.imshow(frames[pick])
        axis.set_title(f"t={pick}", fontsize=7)
        axis.set_axis_off()
    if title:
        figure.suptitle(title, fontsize=9)
    figure.tight_layout()
    return figure


def save_gif(movie, path: str | Path, fps: int = FPS) -> Path:
    """Write an animation as a GIF, atomically (temporary file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.stem}.tmp.gif")
    movie.save(temporary, writer=animation.PillowWriter(fps=fps))
    temporary.replace(path)
    return path


def to_html(movie) -> str:
    """The animation as an HTML/JS player for a notebook (IPython.display.HTML of this string)."""
    return movie.to_jshtml(default_mode="loop")
