"""Stage 1 at a scale: the frozen backbone's feature throughput, DualAE training time, and the budgets.

    python benchmarks/bench_dualae.py --scale small [--device cpu] [--steps N]

`--steps N` trains the preset with N steps instead (its own run folder; the curriculum's phases are
fractions of training, so they shrink with it): how much of Stage 1 a shorter run keeps, for a cold
start on a CPU without bf16 units (docs/build_order.md).

Budgets (issue 3, held-out clips; MPJPE with the pelvis aligned per frame): motion-branch MPJPE <= 3 cm, video-branch MPJPE <= 6 cm, style
token probe >= 95%, training <= 10 minutes. Last line: DUALAE_SUMMARY ... (as notebook 04 prints).
"""

import argparse
import time

import numpy as np
import torch

from minivista import pipeline
from minivista.config import get_scale
from minivista.render import load_video
from minivista.dualae_training import evaluate, summary_line
from minivista.video_features import clip_features


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--scale", default="small")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=None, help="train the preset with this many steps (default: its own)")
    args = parser.parse_args()
    scale = get_scale(args.scale, args.seed)
    print(scale.describe())
    backbone, report = pipeline.backbone(scale, args.device, progress=True)  # the world and its renders first, if missing
    print(f"backbone: {report['choice']} (probes {report['probes']})")

    videos_folder = pipeline.video_dir(scale)
    clips = sorted(videos_folder.glob("*.npz"))[:40]
    videos = [load_video(videos_folder, p.stem) for p in clips]
    start = time.perf_counter()
    for video in videos:
        clip_features(backbone, video, scale.video.feature_batch, args.device)
    print(f"feature extraction: {len(videos) / (time.perf_counter() - start):.1f} clips/s (both views, {torch.get_num_threads()} threads)")

    config, name = pipeline.shortened_stage1_config(scale, args.steps) if args.steps else (pipeline.stage1_config(scale), "dualae")
    checkpoint = pipeline.dualae_run_dir(scale, name, config) / "checkpoint.pt"
    if checkpoint.exists():
        print(f"reusing the trained DualAE at {checkpoint} (delete it to time training again)")
    trainer, data = pipeline.dualae_run(scale, config, name, device=args.device, progress=True)
    print(f"DualAE training: {trainer.step} steps in {trainer.seconds / 60:.1f} min at {trainer.precision} (budget 10 min), "
          f"{trainer.skipped} skipped non-finite steps")
    metrics = evaluate(trainer.inference_model, data, "test", args.device)
    checks = {"mpjpe_motion_cm <= 3": metrics["mpjpe_motion_cm"] <= 3, "mpjpe_video_cm <= 6": metrics["mpjpe_video_cm"] <= 6,
              "style_probe_top1 >= 0.95": metrics["style_probe_top1"] >= 0.95, "training <= 10 min": trainer.seconds <= 600}
    for name, ok in checks.items():
        print(f"  {name:26s} {'met' if ok else 'MISSED'}")
    print(f"MPJPE (pelvis aligned): motion {metrics['mpjpe_motion_cm']:.2f} cm, video {metrics['mpjpe_video_cm']:.2f} cm; "
          f"without alignment (the path's drift counts): motion {metrics['path_error_motion_cm']:.2f} cm, "
          f"video {metrics['path_error_video_cm']:.2f} cm; on {metrics['clips']} held-out clips")
    print(summary_line(metrics))


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
