"""Does notebook 04's loss ablation show its findings in fewer steps? Its six rows at several step counts.

    python scripts/lesson_stage1_ablation.py --scale small [--steps 140 280] [--out FILE.json]

Notebook 04 (section 6) trains the scale's Stage 1 preset once per row with one loss switched off (or
mean pooling) for a tenth of the preset's steps, 280 at the small scale, and reads the held-out
figures; on a CPU without bf16 units those six runs are 20 of the notebook's 27 cold minutes
(docs/course.md). This script trains the same six rows (the same run names, so the 280-step runs are
the notebook's own and it finds them built) at each of `--steps`, times them, and prints each table,
so that a shorter ablation can be read against the notebook's before the notebook uses it.
"""

import argparse
import time
from dataclasses import replace
from pathlib import Path

from minivista import pipeline
from minivista.atomic_io import atomic_write_json, json_ready
from minivista.config import get_scale
from minivista.dualae_training import evaluate

# The rows of notebook 04, section 6: DualAEConfig fields changed from the preset.
VARIANTS = {"all losses": {}, "no alignment": {"use_alignment": False}, "no style loss": {"use_style": False},
            "no adversarial": {"use_adversarial": False}, "no cycle": {"use_cycle": False}, "mean pooling": {"pooling": "mean"}}
COLUMNS = ("mpjpe_motion_cm", "mpjpe_video_cm", "path_error_video_cm", "style_probe_top1", "probe_meanstd_top1", "probe_mean_top1")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--scale", default="small")
    parser.add_argument("--steps", type=int, nargs="+", default=[140, 280], help="steps of every row, one table each")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    if min(args.steps) < 1:
        raise SystemExit("error: --steps must be positive")
    scale = get_scale(args.scale, 0)
    stage1 = pipeline.stage1_config(scale)
    _, data = pipeline.dualae_run(scale, stage1)                          # the full Stage 1's sets (trained where missing)
    report = {"scale": scale.name, "preset_steps": stage1.train.steps, "date": time.strftime("%Y-%m-%d"), "tables": {}}
    for steps in args.steps:
        rows, seconds = {}, {}
        for name, change in VARIANTS.items():
            config = replace(stage1, dualae=replace(stage1.dualae, **change),
                             train=replace(stage1.train, steps=steps, checkpoint_every=steps))
            variant, _ = pipeline.dualae_run(scale, config, "ablation-" + name.replace(" ", "-"), data=data)
            figures = evaluate(variant.inference_model, data, "test")
            rows[name] = {column: figures[column] for column in COLUMNS}
            seconds[name] = round(variant.seconds, 1)
        report["tables"][str(steps)] = {"rows": rows, "training_seconds": seconds}
        print(f"\n{steps} steps a row, {sum(seconds.values()):.0f} s of training in all")
        print(f"{'':16s}" + "".join(f"{column[:20]:>22s}" for column in COLUMNS))
        for name, row in rows.items():
            print(f"{name:16s}" + "".join(f"{row[column]:22.3f}" for column in COLUMNS), flush=True)
    if args.out:
        atomic_write_json(args.out, json_ready(report))


if __name__ == "__main__":
    main()
