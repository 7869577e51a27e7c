"""How fast does Stage 2's pass 1 learn the text? A learning curve of the content trunk at a peak rate.

    python scripts/text_pathway_curve.py --scale small [--lr 1e-3] [--every 250] [--score 750 1000 1250 1500]
                                         [--out FILE.json]

The Stage 2 preset with its peak learning rate set to `--lr` (the rest unchanged: the same 2500-step
cosine schedule, 1500 steps of pass 1 alone first) is trained on the finished default Stage 1 up to
the end of its pass-1 steps, keeping its EMA weights every `--every` steps; the steps in `--score` are
then scored on the base setting (text alone, no style) by the evaluation's protocol at 2-way s = 4.5
(96 prompts a replication, the preset's replications, seed 0). The default run's trunk, at the
preset's 5e-4, reads base R-P3 0.823 ± 0.045 after its 1500 steps (docs/course/lesson-stage2-trunks-small.json):
the curve says whether a higher rate reaches that level in fewer steps, which is what a cold start
(issue 20) and the content pathway (issue 17) would both use. docs/course.md reads the result.
"""

import argparse
import json
import time
from pathlib import Path

from lesson_stage2 import scored
from minivista import pipeline
from minivista.atomic_io import atomic_write_json, json_ready
from minivista.config import get_scale
from minivista.reproduce import prepared_data
from minivista.training import snapshot_path
from minivista.vista_training import load_vista


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--scale", default="small")
    parser.add_argument("--lr", type=float, default=1e-3, help="peak learning rate of the preset's schedule")
    parser.add_argument("--every", type=int, default=250, help="steps between kept weights")
    parser.add_argument("--score", type=int, nargs="+", default=[750, 1000, 1250, 1500], help="steps to score")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    scale = get_scale(args.scale, 0)
    preset = pipeline.stage2_config(scale)
    pass1 = preset.content_first_steps
    config = pipeline.shortened_stage2_config(scale, pass1, preset.train.steps - pass1, args.lr)  # the preset at that rate
    unreachable = [step for step in args.score if step % args.every or not 0 < step <= pass1]
    if unreachable:
        raise SystemExit(f"error: steps {unreachable} are not kept: score multiples of --every {args.every} up to the "
                         f"{pass1} steps of pass 1")
    stage1 = pipeline.dualae_run_dir(scale) / "checkpoint.pt"
    if not pipeline.finished_state(stage1, mmap=True):
        raise SystemExit(f"error: no finished Stage 1 at {stage1}: run python -m minivista train-dualae --scale {scale.name}")
    data = prepared_data(scale, stage1, "cpu")
    run = pipeline.vista_run_dir(scale, config=config, stage1=stage1)
    start = time.perf_counter()
    trainer, _, _ = pipeline.vista(scale, config, stage1_checkpoint=stage1, data=data, until=pass1, snapshot_every=args.every)
    missing = [step for step in args.score if not snapshot_path(run / "checkpoint.pt", step).exists()]
    if missing:
        raise SystemExit(f"error: {run} has no kept weights at steps {missing} (trained without --every {args.every}?): "
                         "remove the folder and run again")
    report = {"scale": scale.name, "lr": args.lr, "schedule_steps": config.train.steps, "pass1_steps": pass1,
              "run": str(run), "pass1_training_seconds": round(trainer.seconds, 1),
              "seconds_this_call": round(time.perf_counter() - start, 1), "guidance": "2way 4.5",
              "date": time.strftime("%Y-%m-%d"), "curve": []}
    for step in args.score:
        model = load_vista(snapshot_path(run / "checkpoint.pt", step))
        report["curve"].append({"step": step, **scored(scale, model, data, which=("base",))})
        print(f"step {step}: base R-P3 {report['curve'][-1]['base/r_precision'][2]}", flush=True)
    if args.out:
        atomic_write_json(args.out, json_ready(report))
    print(json.dumps(json_ready(report), indent=1))


if __name__ == "__main__":
    main()
