"""Video files made by other tools than ours, read the way `sample --style-video` reads them.

    python scripts/video_files_check.py --ffmpeg PATH/TO/ffmpeg --scale small --out docs/video_reference/other-tools-small.json

Our tests write their videos with PyAV, the library `video_file.py` reads with: this checks that the
reader is not fitted to its own writer. Reference clips of the transfer setting (`--per-style` of
each style) are filmed as a phone stands (our renderer, twice the camera distance, 320x320 at 20 fps,
the front view) and saved as PNG frames; the ffmpeg command-line tool (any build: the `imageio-ffmpeg`
wheel carries one) then encodes them into files of other sizes, frame rates and codecs, letterboxed
in the backdrop's colour where the frame is not square, and Pillow into a GIF of uneven frame delays;
the first row is our own `write_video` (PyAV), to read the others against. Each file goes through
`sampling.read_style_video`, and per format the script reports: how far the figure's top and bottom
rows lie from the training render's (`video_file`'s own figure finder on both; the median over
frames, then over clips), the share of clips whose style Stage 1's style head names, and the style
token's cosine distance from the clip's two-view training token (the default runs, median over
clips). With `--sample` it also runs `python -m minivista sample --style-video` on each format's
first file.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from PIL import Image

from minivista import pipeline
from minivista.atomic_io import atomic_write_json
from minivista.config import get_scale
from minivista.domain_shift import stage1_reading, token_distance
from minivista.render import Renderer
from minivista.sampling import StyleReference, read_style_video
from minivista.video_features import clip_features
from minivista.video_file import figure_masks, figure_rows_and_centres, write_video

BACKDROP = "0xEBEBF2"  # the renderer's backdrop (0.92, 0.92, 0.95) as hex, so a letterbox reads as a wider shot
FORMATS = {  # name: (suffix, ffmpeg's output options)
    "H.264, 1280x720, 30 fps (.mp4)": (".mp4", ["-vf", f"fps=30,scale=720:720,pad=1280:720:280:0:color={BACKDROP}",
                                               "-c:v", "libx264", "-pix_fmt", "yuv420p"]),
    "AV1, 640x480, 25 fps (.webm)": (".webm", ["-vf", f"fps=25,scale=480:480,pad=640:480:80:0:color={BACKDROP}",
                                              "-c:v", "libaom-av1", "-cpu-used", "8", "-crf", "35"]),
    "MPEG-4 part 2, 480x480, 24 fps (.mov)": (".mov", ["-vf", "fps=24,scale=480:480", "-c:v", "mpeg4", "-q:v", "4"]),
    "Motion JPEG, 854x480, 15 fps (.avi)": (".avi", ["-vf", f"fps=15,scale=480:480,pad=854:480:187:0:color={BACKDROP}",
                                                    "-c:v", "mjpeg", "-q:v", "5"]),
    "HEVC, 360x360, 60 fps (.mkv)": (".mkv", ["-vf", "fps=60,scale=360:360", "-c:v", "libx265", "-pix_fmt", "yuv420p",
                                             "-x265-params", "log-level=error"]),
    "GIF by ffmpeg, 240x240, 12 fps (.gif)": (".gif", ["-vf", "fps=12,scale=240:240"]),
}
PILLOW_GIF = "GIF by Pillow, 200x200, delays 40/60 ms (.gif)"
OURS = "H.264 by our write_video (PyAV), 320x320, 20 fps (.mp4)"   # the row the others are read against


def encode(ffmpeg: str, frames_dir: Path, out: Path, options: list[str]) -> Path:
    subprocess.run([ffmpeg, "-hide_banner", "-loglevel", "error", "-y", "-framerate", "20", "-i", str(frames_dir / "%04d.png"),
                    *options, str(out)], check=True)
    return out


def pillow_gif(frames: np.ndarray, out: Path) -> Path:
    """Every frame kept, at alternating 40 and 60 ms (20 fps on average, never evenly spaced)."""
    images = [Image.fromarray(frame).resize((200, 200), Image.Resampling.BILINEAR) for frame in frames]
    images[0].save(out, save_all=True, append_images=images[1:], duration=[40, 60] * (len(images) // 2) + [40] * (len(images) % 2),
                   loop=0)
    return out


def rows_off(frames: np.ndarray, training: np.ndarray) -> float:
    """Median over frames of how far the figure's top and bottom rows lie from the training render's
    (the reader's own figure finder on both)."""
    count = min(len(frames), len(training))
    (top, bottom, _), (training_top, training_bottom, _) = (figure_rows_and_centres(figure_masks(clip[:count]))
                                                            for clip in (frames, training))
    return float(np.median(np.abs(np.concatenate([top - training_top, bottom - training_bottom]))))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ffmpeg", required=True, help="an ffmpeg executable")
    parser.add_argument("--scale", default="small")
    parser.add_argument("--seed", type=int, default=0, help="the world's seed")
    parser.add_argument("--per-style", type=int, default=3, help="reference clips of each style")
    parser.add_argument("--sample", action="store_true", help="also run `python -m minivista sample` on each format's first file")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    scale = get_scale(args.scale, args.seed)
    start = time.perf_counter()
    version = subprocess.run([args.ffmpeg, "-version"], capture_output=True, text=True, check=True).stdout.splitlines()[0]
    trainer, data, _ = pipeline.vista(scale)
    model = trainer.inference_model.eval()
    dualae = pipeline.dualae(scale)[0]
    backbone, _ = pipeline.backbone(scale)
    references = {}   # clip id -> its reference: the first --per-style clips of each style, in the setting's order
    for reference in {r.clip_id: r for r in pipeline.settings(scale, data)["transfer"].references}.values():
        if sum(r.name == reference.name for r in references.values()) < args.per_style:
            references[reference.clip_id] = reference
    joints_dir = pipeline.world_dir(scale) / "style" / "new_joints"
    phone = replace(scale.render, resolution=320, camera_distance=2 * scale.render.camera_distance)
    print(f"{version}; {len(references)} reference clips, scale={scale.name} seed={scale.seed}", flush=True)
    read = {name: {} for name in [OURS, *FORMATS, PILLOW_GIF]}
    rows_apart = {name: [] for name in read}
    first_file = {}
    with tempfile.TemporaryDirectory() as folder, Renderer(phone) as camera, Renderer(scale.render) as training_camera:
        folder = Path(folder)
        for clip_id, reference in references.items():
            joints = np.load(joints_dir / f"{clip_id}.npy")
            filmed = camera.render(joints, "front", stride=1)                               # (T, 320, 320, 3) at 20 fps
            frames_dir = folder / clip_id
            frames_dir.mkdir()
            for index, frame in enumerate(filmed):
                Image.fromarray(frame).save(frames_dir / f"{index:04d}.png")
            training = training_camera.render(joints, "front")                              # (ceil(T / 2), 64, 64, 3)
            files = {OURS: write_video(folder / f"{clip_id}-ours.mp4", filmed, fps=20)}
            files.update({name: encode(args.ffmpeg, frames_dir, folder / f"{clip_id}{suffix}", options)
                          for name, (suffix, options) in FORMATS.items()})
            files[PILLOW_GIF] = pillow_gif(filmed, folder / f"{clip_id}-pillow.gif")
            for name, path in files.items():
                views = read_style_video(path, scale.render)                                # (2, T, 64, 64, 3)
                rows_apart[name].append(rows_off(views[0], training))
                read[name][clip_id] = StyleReference(reference.name, clip_id, clip_features(backbone, views, scale.video.feature_batch))
                first_file.setdefault(name, path)
        results = {"ffmpeg": version, "clips": len(references), "scale": scale.name, "seed": scale.seed, "formats": {}}
        for name in read:
            reading = stage1_reading(dualae, read[name], references, data.styles)
            distances = [token_distance(model, references[c], read[name][c]) for c in references]
            results["formats"][name] = {"rows_off_median_px": float(np.median(rows_apart[name])), "rows_off_max_px": max(rows_apart[name]),
                                        "stage1_head_accuracy": reading["head_accuracy"],
                                        "token_distance_median": float(np.median(distances))}
            print(f"{name:48s} rows off {np.median(rows_apart[name]):.1f} px (max {max(rows_apart[name]):.1f}), Stage 1 head "
                  f"{reading['head_accuracy']:.2f}, token distance {np.median(distances):.3f}", flush=True)
        if args.sample:
            for name, path in first_file.items():
                run = subprocess.run([sys.executable, "-m", "minivista", "sample", "--scale", scale.name, "--text",
                                      "a person walks forward", "--style-video", str(path), "--out", str(folder / f"{path.stem}.gif")],
                                     capture_output=True, text=True)
                results["formats"][name]["sample_returncode"] = run.returncode
                print(f"sample --style-video ({name}): exit {run.returncode}" + (f"\n{run.stderr[-600:]}" if run.returncode else ""),
                      flush=True)
    results["seconds"] = round(time.perf_counter() - start, 1)
    atomic_write_json(args.out, results)
    print(f"wrote {args.out} in {results['seconds']:.0f} s")


if __name__ == "__main__":
    main()
