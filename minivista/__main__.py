"""python -m minivista main|render|features|train-dualae --scale ci|small --seed N [--device cpu|cuda]

`main` builds the synthetic world (or reuses it), renders clips of the paper's five styles, and
writes an animation and a summary into --out. `render` renders both views of every style-set clip.
`features` makes the frozen ViViT backbone (self-supervised, or random if that probes better) and
caches its features. `train-dualae` trains Stage 1 and prints its DUALAE_SUMMARY line.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from .config import SCALES, get_scale, video_dir, world_dir


def main_job(scale_name: str | None, seed: int, out: Path) -> dict:
    from data_synth import PAPER_STYLES, build_datasets

    from .io import atomic_write_json
    from .render import Renderer
    from .viewing import animate_skeletons, save_gif

    scale = get_scale(scale_name, seed)
    print(scale.describe())
    start = time.perf_counter()
    world = world_dir(scale)
    summary = build_datasets(world, scale)
    print(f"world: {world} ({json.dumps(summary['counts'])})")
    out.mkdir(parents=True, exist_ok=True)
    walks = [f"{style}_FW_000" for style in ("neutral",) + PAPER_STYLES]
    motions = [np.load(world / "style" / "new_joints" / f"{clip}.npy") for clip in walks]
    with Renderer(scale.render) as renderer:
        videos = {clip: renderer.render_views(motion) for clip, motion in zip(walks, motions)}
    strip = np.concatenate([np.concatenate(list(v[:, len(v[0]) // 2]), axis=0) for v in videos.values()], axis=1)
    from PIL import Image
    Image.fromarray(strip).save(out / "styles_front_left.png")
    gif = save_gif(animate_skeletons(motions, titles=walks, stride=2), out / "styles_walk.gif", fps=10)
    result = {"scale": scale.name, "seed": seed, "world": str(world), "counts": summary["counts"],
              "rendered_clips": list(videos), "animation": str(gif), "frames_png": str(out / "styles_front_left.png"),
              "seconds": round(time.perf_counter() - start, 1)}
    atomic_write_json(out / "summary.json", result)
    print(f"animation: {gif}\nrenders: {out / 'styles_front_left.png'}\nsummary: {out / 'summary.json'}")
    return result


def render_job(scale_name: str | None, seed: int) -> dict:
    from data_synth import build_datasets

    from .render import render_dataset

    scale = get_scale(scale_name, seed)
    print(scale.describe())
    world = world_dir(scale)
    build_datasets(world, scale)
    result = render_dataset(world / "style", video_dir(scale), scale.render, progress=True)
    print(json.dumps(result))
    return result


def features_job(scale_name: str | None, seed: int, device: str) -> dict:
    from .video_features import backbone_key, compute_features, feature_path, frozen_backbone

    render_job(scale_name, seed)
    scale = get_scale(scale_name, seed)
    backbone, report = frozen_backbone(scale, device, progress=True)
    key = backbone_key(backbone, scale)
    if not feature_path(scale, key).exists():
        compute_features(backbone, scale, key, "style", device, progress=True)
    summary = {k: report[k] for k in ("choice", "margin", "probes", "keys", "ssl_seconds")}
    print(json.dumps(summary, indent=2))
    print(f"features: {feature_path(scale, key)}")
    return summary


def train_dualae_job(scale_name: str | None, seed: int, device: str, out: Path | None) -> dict:
    from .stage1 import evaluate, summary_line, train_dualae

    features_job(scale_name, seed, device)
    scale = get_scale(scale_name, seed)
    trainer, data = train_dualae(scale, out=out, device=device, progress=True)
    metrics = evaluate(trainer.inference_model, data, "test", device)
    print(json.dumps({**metrics, "train_seconds": round(trainer.seconds, 1), "steps": trainer.step,
                      "skipped_steps": trainer.skipped}, indent=2))
    print(summary_line(metrics))
    return metrics


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m minivista")
    commands = parser.add_subparsers(dest="command", required=True)
    job = commands.add_parser("main", help="build the world, render the paper's styles, write an animation and a summary")
    job.add_argument("--scale", choices=sorted(SCALES), default=None, help="default: $MINIVISTA_SCALE or small")
    job.add_argument("--seed", type=int, default=0)
    job.add_argument("--out", type=Path, default=Path("outputs"))
    render = commands.add_parser("render", help="render both views of every style-set clip (resumable)")
    render.add_argument("--scale", choices=sorted(SCALES), default=None)
    render.add_argument("--seed", type=int, default=0)
    for name, text in (("features", "make the frozen ViViT and cache its features of the style set"),
                       ("train-dualae", "train the Dual-channel Autoencoder (Stage 1) and evaluate it")):
        command = commands.add_parser(name, help=text)
        command.add_argument("--scale", choices=sorted(SCALES), default=None)
        command.add_argument("--seed", type=int, default=0)
        command.add_argument("--device", default="cpu", help="cpu (default) or cuda")
        command.add_argument("--out", type=Path, default=None, help="run folder (default: the scale's artifacts/runs/)")
    args = parser.parse_args(argv)
    if args.command == "main":
        main_job(args.scale, args.seed, args.out)
    elif args.command == "render":
        render_job(args.scale, args.seed)
    elif args.command == "features":
        features_job(args.scale, args.seed, args.device)
    elif args.command == "train-dualae":
        train_dualae_job(args.scale, args.seed, args.device, args.out)


if __name__ == "__main__":
    main()
