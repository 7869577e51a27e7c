"""Does notebook 04's loss ablation show its findings in fewer steps? Its six rows at several step counts.

    python scripts/lesson_stage1_ablation.py --scale small [--steps 140 280] [--dualae FIELD=VALUE ...] [--batch N] [--out FILE.json]

Notebook 04 (section 6) trains the scale's Stage 1 in the paper's recipe (the clean renders alone) once
per row with one loss switched off (or mean pooling) for a tenth of the preset's steps (280 at the small
scale) on half its batch, and reads the held-out figures (`pipeline.loss_ablation_config`); on a CPU
without bf16 units those six runs are most of the notebook's cold time (docs/course.md). This script
trains the same six rows (the same run names and configs, so the notebook finds the rows it asks for
built) at each of `--steps`, times them, and prints each table, so that a cheaper ablation can be read
against the notebook's before the notebook uses it. `--batch 32` trains every row on the preset's
whole batch (the notebook's rows until 2026-12-22), `--dualae width=96 video_width=192` with those
DualAEConfig fields changed (integers; a smaller model, in run folders of its own).
"""

import argparse
import time
from pathlib import Path

from minivista import pipeline
from minivista.atomic_io import atomic_write_json, json_ready
from minivista.config import get_scale
from minivista.dualae import DualAEConfig
from minivista.dualae_training import ABLATION_COLUMNS, ablation_table, evaluate


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--scale", default="small")
    parser.add_argument("--steps", type=int, nargs="+", default=[140, 280], help="steps of every row, one table each")
    parser.add_argument("--dualae", nargs="*", default=[], metavar="FIELD=VALUE",
                        help="integer DualAEConfig fields of every row, a smaller model (width=96 video_width=192)")
    parser.add_argument("--batch", type=int, default=None,
                        help="motion and paired crops a step (default: the notebook's, half the preset's)")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    if min(args.steps) < 1 or (args.batch is not None and args.batch < 1):
        raise SystemExit("error: --steps and --batch must be positive")
    try:
        model_fields = pipeline.integer_fields(DualAEConfig, args.dualae)
    except ValueError as error:
        raise SystemExit(f"error: --dualae {error}")
    scale = get_scale(args.scale, 0)
    data = pipeline.dualae_data(scale)                                    # the sets (the world and its features built where missing)
    first_row, _ = pipeline.loss_ablation_config(scale, "all losses", batch=args.batch)
    report = {"scale": scale.name, "preset_steps": pipeline.stage1_config(scale).train.steps, "dualae_changed": model_fields,
              "batch": {"motion": first_row.motion_batch, "video": first_row.video_batch},
              "date": time.strftime("%Y-%m-%d"), "tables": {}}
    for steps in args.steps:
        rows, seconds = {}, {}
        for name in pipeline.LOSS_ABLATION:
            config, run_name = pipeline.loss_ablation_config(scale, name, steps, args.batch, **model_fields)
            variant, _ = pipeline.dualae_run(scale, config, run_name, data=data)
            figures = evaluate(variant.inference_model, data, "test")
            rows[name] = {column: figures[column] for column in ABLATION_COLUMNS}
            seconds[name] = round(variant.seconds, 1)
        report["tables"][str(steps)] = {"rows": rows, "training_seconds": seconds}
        print(f"\n{steps} steps a row, {sum(seconds.values()):.0f} s of training in all")
        print(ablation_table(rows), flush=True)
    if args.out:
        atomic_write_json(args.out, json_ready(report))


if __name__ == "__main__":
    main()
