"""A video file as the style reference: decode it, resample it, crop it around the figure, resize it.

The frozen ViViT was trained on our renderer's clips (render.py): 64x64 frames at 10 fps, a camera
that keeps its height and distance and follows the body over the floor, the whole body in view.
A user's clip (`.mp4`, `.webm`, `.mov`, `.avi`, `.mkv`, `.gif`) of any size, frame rate and length
is brought to that form in four steps:

1. **decode** with PyAV (FFmpeg's libraries, the codecs in its wheels), scaled so the longer side
   is at most `WORKING_SIDE` pixels, for at most `MAX_SECONDS` (the longest clip Stage 1 saw);
2. **resample** to the renderer's frame rate (20 fps / frame stride) by taking, for each output
   time, the decoded frame nearest to it: variable frame rates and GIF delays are read from the
   frames' own timestamps;
3. **find the figure**: a pixel is the figure where it differs from the background by more than
   `FIGURE_THRESHOLD` (0-255, largest channel). Where the frame's border is plain (nine in ten
   border pixels near its median colour: a backdrop, as in our renders), the background is that
   colour, which works under a moving or following camera and for a body that hardly moves;
   otherwise it is the per-pixel median over time, which needs a fixed camera and a moving body;
4. **crop as the renderer frames**: one square side for the whole clip, set so that the figure's
   standing height (90th percentile of its per-frame height) fills the share of the frame that a
   standing body fills in our renders (`renderer_framing`, from the camera's geometry); the floor
   row (90th percentile of the figure's lowest row) fixed where the renderer's floor is; the
   centre following the figure's median column, averaged over `SMOOTHING` frames, as the
   renderer's camera glides with the root. The frames are area-resized and each crop read off at
   its sub-pixel position (outside the frame: the border's colour), so the figure glides rather
   than jumping a pixel at a time.

The size is a guess from the figure's height: a body that stoops all clip long (the world's Old)
is taken for a smaller body seen closer and enlarged (by about 9% on our renders).
One view is given; the renderer gives two (front, left). The clip stands in for both, so the
video encoder reads the front twice; `scripts/in_the_wild.py --study video-file` measures what that costs.
What the method cannot do: separate the figure from a cluttered background under a moving
camera, or from another moving person. Its output is what the model sees: `sample` writes it
beside the motion so a user can check the crop.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from .atomic_io import atomic_write_bytes
from .config import RenderConfig
from .data import MAX_FRAMES, MIN_FRAMES
from .render import LOOK_AT_HEIGHT, CapsuleBody
from .skeleton import FPS, JOINT_INDEX, rest_joints

VIDEO_SUFFIXES = (".mp4", ".webm", ".mov", ".avi", ".mkv", ".gif")
MIN_SECONDS = MIN_FRAMES / FPS     # 2 s: the shortest clip Stage 1 and Stage 2 saw
MAX_SECONDS = MAX_FRAMES / FPS     # 10 s: the longest; a longer video is read for its first 10 s
WORKING_SIDE = 480                 # pixels: decoded frames are scaled so the longer side is at most this
FIGURE_THRESHOLD = 40              # 0-255: a pixel this far from the background is the figure
VIEW_ANGLE = 30.0                  # degrees: the vertical field of view of VTK's camera (the renderer's)
# m: how high the world's bodies hold their head joint above the lower foot when upright (the 90th
# percentile over a clip's frames; median over the small world's 6280 clips 1.475, quartiles 1.45-1.49)
STANDING_HEAD_HEIGHT = 1.48
SMOOTHING = 5                      # frames (0.5 s) over which the crop's centre is averaged
STILL_LEVEL = 2                    # 0-255: a video whose frames never differ by more is a still image


# ---------------------------------------------------------------------------------------------
# Where the renderer puts a standing body
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Framing:
    top: float        # the standing body's highest row, a fraction of the frame's height from its top
    bottom: float     # its lowest row (the floor under its feet), the same way

    @property
    def height(self) -> float:
        return self.bottom - self.top


def renderer_framing(config: RenderConfig) -> Framing:
    """The rows a standing body of the world spans in the renderer's front view, from its pinhole camera.

    The camera stands `camera_distance` in front of the root at `camera_height` and looks at
    LOOK_AT_HEIGHT above the root's floor point; a point at forward depth z and height y (camera
    axes) lands at the normalised row y / (z tan(view angle / 2)), 0 at the centre, 1 at the top.
    """
    joints = rest_joints()
    joints[:, 1] -= joints[:, 1].min()  # the floor under the lowest joint, as HumanML3D places it
    joints *= STANDING_HEAD_HEIGHT / joints[JOINT_INDEX["head"], 1]  # the rest pose stoops: raise it to the world's stance
    vertices = CapsuleBody(config.limb_radius).pose(joints[None])[0]                      # (V, 3)
    camera = np.array([0.0, config.camera_height, config.camera_distance])
    forward = np.array([0.0, LOOK_AT_HEIGHT, 0.0]) - camera
    forward /= np.linalg.norm(forward)
    up = np.cross(np.cross(forward, [0.0, 1.0, 0.0]), forward)                             # the camera's up
    relative = vertices - camera
    rows = (relative @ up) / ((relative @ forward) * math.tan(math.radians(VIEW_ANGLE / 2)))  # (V,) in [-1, 1]
    return Framing(top=float((1 - rows.max()) / 2), bottom=float((1 - rows.min()) / 2))


# ---------------------------------------------------------------------------------------------
# Decoding and resampling
# ---------------------------------------------------------------------------------------------

def decode(path: str | Path, max_seconds: float = MAX_SECONDS, working_side: int = WORKING_SIDE) -> tuple[np.ndarray, np.ndarray]:
    """(T, H, W, 3) uint8 RGB frames and their (T,) times in seconds from the first frame."""
    import av

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"style video {path} not found")
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise ValueError(f"style video {path}: give a video file ({', '.join(VIDEO_SUFFIXES)}), our renderer's .npz, "
                         "or a .npy of uint8 frames (T, H, W, 3)")
    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError) as error:
        raise ValueError(f"style video {path} cannot be read ({error}); is it a whole video file? "
                         "Re-encode it (for example ffmpeg -i IN -c:v libx264 OUT.mp4)") from None
    with container:
        if not container.streams.video:
            raise ValueError(f"style video {path} has no video stream")
        stream = container.streams.video[0]
        rate = float(stream.average_rate or stream.guessed_rate or 25)
        scale = min(1.0, working_side / max(stream.width, stream.height))
        # Even sizes: FFmpeg's scaler and some decoders prefer them.
        width, height = (max(2, 2 * round(stream.width * scale / 2)), max(2, 2 * round(stream.height * scale / 2)))
        frames, times = [], []
        try:
            for index, frame in enumerate(container.decode(stream)):
                time = frame.time if frame.time is not None else index / rate
                if times and time - times[0] >= max_seconds - 1e-6:
                    break
                frames.append(frame.to_ndarray(format="rgb24", width=width, height=height))
                times.append(time)
        except av.error.FFmpegError as error:
            if not frames:
                raise ValueError(f"style video {path} cannot be decoded ({error}); re-encode it") from None
            # A truncated file: keep the frames that decoded, as players do.
    if not frames:
        raise ValueError(f"style video {path} holds no frames")
    return np.stack(frames), np.asarray(times, dtype=np.float64) - times[0]


def resample(frames: np.ndarray, times: np.ndarray, fps: float) -> np.ndarray:
    """The frames nearest to the times 0, 1/fps, 2/fps, ... within the video's duration."""
    step = float(np.median(np.diff(times))) if len(times) > 1 else 1.0 / fps
    duration = times[-1] + step                                   # the last frame is shown for one step
    wanted = np.arange(math.floor(duration * fps + 1e-6)) / fps   # (T',)
    nearest = np.clip(np.searchsorted(times, wanted), 1, len(times) - 1) if len(times) > 1 else np.zeros(len(wanted), int)
    if len(times) > 1:
        before_is_nearer = wanted - times[nearest - 1] <= times[nearest] - wanted
        nearest = np.where(before_is_nearer, nearest - 1, nearest)
    return frames[nearest]


# ---------------------------------------------------------------------------------------------
# Finding the figure and cropping around it
# ---------------------------------------------------------------------------------------------

def border_pixels(frames: np.ndarray) -> np.ndarray:
    """(N, 3) the colours of the frames' outermost rows and columns."""
    border = np.concatenate([frames[:, 0], frames[:, -1], frames[:, :, 0], frames[:, :, -1]], axis=1)  # (T, 2H+2W, 3)
    return border.reshape(-1, 3).astype(np.float32)


def figure_masks(frames: np.ndarray, threshold: float = FIGURE_THRESHOLD) -> np.ndarray:
    """(T, H, W) bool: where each frame shows the figure (module docstring, step 3)."""
    # A 3x3 box blur first: a GIF's dithering and a codec's ringing are pixel-sized, a body is not.
    blurred = F.avg_pool2d(torch.from_numpy(frames).permute(0, 3, 1, 2).float(), 3, stride=1, padding=1,
                           count_include_pad=False)
    pixels = blurred.permute(0, 2, 3, 1).numpy()                                          # (T, H, W, 3)
    border = border_pixels(pixels)
    backdrop = np.median(border, axis=0)
    if (np.abs(border - backdrop).max(axis=-1) <= threshold).mean() >= 0.9:
        return np.abs(pixels - backdrop).max(axis=-1) > threshold
    return np.abs(pixels - np.median(pixels, axis=0)).max(axis=-1) > threshold


def figure_rows_and_centres(masks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame: the figure's top and bottom rows and its median column (the pixel's centre), (T,) each; frames where no
    figure was found take their neighbours' values."""
    rows = masks.sum(axis=2) >= 2                                   # (T, H): rows with the figure in them
    present = rows.any(axis=1)
    if not present.any():
        raise ValueError("no figure found in the style video: it needs one person who stands out from the "
                         "background (a plain backdrop, or a fixed camera and a moving person)")
    height = masks.shape[1]
    top = np.where(present, rows.argmax(axis=1), 0).astype(float)
    bottom = np.where(present, height - 1 - rows[:, ::-1].argmax(axis=1), 0).astype(float)
    weights = masks.sum(axis=1)                                      # (T, W): figure pixels per column
    centre = np.array([np.searchsorted(np.cumsum(w), w.sum() / 2) for w in weights], dtype=float) + 0.5
    index = np.arange(len(masks))

    def from_neighbours(values: np.ndarray) -> np.ndarray:
        return np.interp(index, index[present], values[present])

    return from_neighbours(top), from_neighbours(bottom), from_neighbours(centre)


def crop_boxes(masks: np.ndarray, framing: Framing) -> tuple[float, np.ndarray, np.ndarray]:
    """One square side and per-frame top and left edges, in pixels, not rounded (module docstring, step 4)."""
    top, bottom, centre = figure_rows_and_centres(masks)
    top, bottom = top + 1, bottom - 1                  # the masks' 3x3 blur widened the figure by a pixel each way
    standing = np.percentile(bottom - top + 1, 90)
    side = max(2.0, standing / framing.height)
    floor = np.percentile(bottom + 1, 90)              # the row boundary under the feet
    crop_top = np.full(len(masks), floor - framing.bottom * side)
    # A moving average: the renderer's camera glides with the root, and a crop that jumps a pixel
    # from frame to frame adds motion that the style token's std pooling would read.
    padded = np.pad(centre, SMOOTHING // 2, mode="edge")
    smooth = np.convolve(padded, np.ones(SMOOTHING) / SMOOTHING, mode="valid")
    return side, crop_top, smooth - side / 2


def crop_and_resize(frames: np.ndarray, side: float, tops: np.ndarray, lefts: np.ndarray, size: int,
                    fill: np.ndarray) -> np.ndarray:
    """(T, size, size, 3) uint8: each frame's square crop at sub-pixel edges, filled with `fill` outside the frame.

    The frames are first area-resized by size / side (antialiased), then each crop is read off
    with bilinear interpolation at its fractional position, so the figure glides instead of jumping."""
    height, width = frames.shape[1:3]
    scale = size / side
    pixels = torch.from_numpy(frames).permute(0, 3, 1, 2).float()                          # (T, 3, H, W)
    scaled_size = (max(1, round(height * scale)), max(1, round(width * scale)))
    scaled = F.interpolate(pixels, size=scaled_size, mode="bilinear", antialias=True, align_corners=False)
    scaled = scaled - torch.as_tensor(fill, dtype=torch.float32).view(1, 3, 1, 1)           # zero outside: the fill
    # grid_sample's coordinates: -1 and 1 are the outer edges of the scaled frame (align_corners=False)
    offsets = (torch.arange(size, dtype=torch.float32) + 0.5)                               # pixel centres in the crop
    rows = (torch.as_tensor(tops, dtype=torch.float32)[:, None] * scale + offsets) / scaled_size[0] * 2 - 1   # (T, size)
    cols = (torch.as_tensor(lefts, dtype=torch.float32)[:, None] * scale + offsets) / scaled_size[1] * 2 - 1  # (T, size)
    grid = torch.stack(torch.broadcast_tensors(cols[:, None, :], rows[:, :, None]), dim=-1)                # (T, size, size, 2)
    crops = F.grid_sample(scaled, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    crops = crops + torch.as_tensor(fill, dtype=torch.float32).view(1, 3, 1, 1)
    return crops.round().clamp(0, 255).byte().permute(0, 2, 3, 1).numpy()


# ---------------------------------------------------------------------------------------------
# All of it
# ---------------------------------------------------------------------------------------------

def reference_frames(path: str | Path, render: RenderConfig | None = None) -> np.ndarray:
    """A video file -> (T, size, size, 3) uint8 frames framed as the renderer frames its clips."""
    render = render or RenderConfig()
    fps = FPS / render.frame_stride
    frames = resample(*decode(path), fps)
    if len(frames) < 2 or np.abs(frames.astype(np.int16) - frames[0]).max() <= STILL_LEVEL:
        raise ValueError(f"style video {path} is a still image: style is in how a body moves; give a video of a person moving")
    if len(frames) < MIN_SECONDS * fps:
        raise ValueError(f"style video {path} lasts {len(frames) / fps:.1f} s; the model needs at least {MIN_SECONDS:g} s "
                         f"of a person moving (at most {MAX_SECONDS:g} s are read)")
    side, tops, lefts = crop_boxes(figure_masks(frames), renderer_framing(render))
    return crop_and_resize(frames, side, tops, lefts, render.resolution, np.median(border_pixels(frames), axis=0))


WRITERS = {".mp4": ("mp4", "libx264"), ".mov": ("mov", "libx264"), ".mkv": ("matroska", "libx264"),
           ".webm": ("webm", "libvpx-vp9"), ".avi": ("avi", "mpeg4"), ".gif": ("gif", "gif")}  # suffix: (container, codec)


def write_video(path: str | Path, frames: np.ndarray, fps: float) -> Path:
    """Write (T, H, W, 3) uint8 frames as a video file (its codec from the suffix), atomically: the
    tests' and studies' way to make the files a user would give."""
    import av

    path = Path(path)
    if path.suffix.lower() not in WRITERS:
        raise ValueError(f"cannot write {path}: give one of {', '.join(WRITERS)}")
    container_format, codec = WRITERS[path.suffix.lower()]
    buffer = io.BytesIO()
    with av.open(buffer, mode="w", format=container_format) as container:
        stream = container.add_stream(codec, rate=Fraction(fps).limit_denominator(1000))
        stream.width, stream.height = frames.shape[2] // 2 * 2, frames.shape[1] // 2 * 2
        stream.pix_fmt = "rgb8" if path.suffix.lower() == ".gif" else "yuv420p"
        for image in frames[:, : stream.height, : stream.width]:
            for packet in stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return atomic_write_bytes(path, buffer.getvalue())
