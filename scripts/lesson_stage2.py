"""Can a cold start teach Stage 2 with a shorter run? A shortened Stage 2, trained and scored.

    python scripts/lesson_stage2.py --scale small [--content-first 600] [--mixed 300] [--lr 5e-4]
                                    [--vista FIELD=VALUE ...] [--stage1 short|full] [--trunks] [--skip-default] [--out FILE.json]

Issue 20 asks a notebook that finds no finished default run to train a smaller one that still shows
the lesson, within 10 minutes on a 2-core CPU. Stage 1 has such a run (`pipeline.lesson_stage1_config`,
600 steps). This script trains the Stage 2 preset with fewer steps (`pipeline.shortened_stage2_config`:
`--content-first` steps of pass 1 alone, then `--mixed` of all three passes, at the peak rate `--lr`,
by default the preset's, with the model fields of `--vista` changed, by default none) on that shorter Stage 1
(`--stage1 short`, trained here where missing) or on the finished default Stage 1 (`--stage1 full`, to
tell the two shortenings apart), times it, and scores it by the evaluation's protocol at 2-way s = 4.5
(the styled, transfer and base settings, the evaluation preset's replications), beside the finished
default run scored the same way unless `--skip-default`. `--trunks` scores instead the base setting
(text alone) of the shortened run's content trunk (training only its pass-1 steps where it is
missing) and, unless `--skip-default`, the default run's: whether the text pathway is unlearned after
the pass-1 steps, or learned and then lost in the mixed ones.
"""

import argparse
import json
import time
from pathlib import Path

from minivista import pipeline
from minivista.atomic_io import atomic_write_json, json_ready
from minivista.config import get_scale
from minivista.evaluation_protocol import evaluate_model
from minivista.guidance import Guidance
from minivista.report import flat_evaluation
from minivista.reproduce import prepared_data
from minivista.training import load_checkpoint
from minivista.vista import VISTAConfig
from minivista.vista_training import load_vista, trunk_path

GUIDANCE = Guidance("2way", 4.5)


def scored(scale, model, data, which=("styled", "transfer", "base")) -> dict:
    config = pipeline.evaluation_config(scale)
    evaluators = pipeline.evaluators(scale, data, config)
    result = evaluate_model(model.eval(), pipeline.settings(scale, data, config), GUIDANCE, evaluators,
                            pipeline.text_encoder(scale), data, config, scale.seed, which=which)
    return {key: value for key, value in flat_evaluation(result).items() if "per_style" not in key}


def trunks_scored(scale, shortened, shortened_stage1: Path, with_default: bool) -> dict:
    """The base setting (text alone) of the shortened run's content trunk, and of the default run's
    where `with_default`: the state each kept at the end of its pass-1-only steps, before any style
    pass. The shortened run's pass-1 steps are trained here where its trunk is missing."""
    runs = [("shortened", shortened, shortened_stage1)]
    if with_default:
        runs.append(("default", pipeline.stage2_config(scale), pipeline.dualae_run_dir(scale) / "checkpoint.pt"))
    out = {}
    for name, config, stage1 in runs:
        data = prepared_data(scale, stage1, "cpu")                            # made once a Stage 1
        trunk = trunk_path(pipeline.vista_run_dir(scale, config=config, stage1=stage1), config)
        if not trunk.exists():
            if name == "default":
                raise SystemExit(f"error: the default run's content trunk {trunk} is missing: train that run first "
                                 f"(python -m minivista train --scale {scale.name}) or pass --skip-default")
            pipeline.vista(scale, config, stage1_checkpoint=stage1, data=data, until=config.content_first_steps)
        out[name] = {"trunk": str(trunk), "pass1_steps": config.content_first_steps, "of_steps": config.train.steps,
                     "lr": config.train.lr, "pass1_training_seconds": round(load_checkpoint(trunk, mmap=True)["seconds"], 1),
                     **scored(scale, load_vista(trunk), data, which=("base",))}
    return out


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--scale", default="small")
    parser.add_argument("--content-first", type=int, default=600, help="steps of pass 1 alone")
    parser.add_argument("--mixed", type=int, default=300, help="steps of all three passes after them")
    parser.add_argument("--lr", type=float, default=None, help="peak learning rate (default: the preset's)")
    parser.add_argument("--vista", nargs="*", default=[], metavar="FIELD=VALUE",
                        help="integer VISTAConfig fields to change, a smaller model (mar_width=128 mlp_width=256)")
    parser.add_argument("--stage1", choices=("short", "full"), default="short")
    parser.add_argument("--skip-default", action="store_true", help="do not score the finished default run (with --trunks: its trunk)")
    parser.add_argument("--trunks", action="store_true",
                        help="instead: score the base setting of this run's content trunk (and the default run's)")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    scale = get_scale(args.scale, 0)
    content_first, mixed = args.content_first, args.mixed
    try:
        vista_fields = pipeline.integer_fields(VISTAConfig, args.vista)
    except ValueError as error:
        raise SystemExit(f"error: --vista {error}")
    config = pipeline.shortened_stage2_config(scale, content_first, mixed, args.lr, **vista_fields)
    report = {"scale": scale.name, "guidance": "2way 4.5", "stage2_steps": {"content_first": content_first, "mixed": mixed},
              "lr": config.train.lr, "vista_changed": vista_fields,
              "stage1": args.stage1, "date": time.strftime("%Y-%m-%d")}
    if args.stage1 == "short":
        if scale.name not in pipeline.COLD_STAGE1_STEPS:
            raise SystemExit(f"error: the {scale.name} scale has no shorter Stage 1 (pipeline.COLD_STAGE1_STEPS): "
                             "use --stage1 full")
        stage1_config, name = pipeline.shortened_stage1_config(scale, pipeline.COLD_STAGE1_STEPS[scale.name])
        start = time.perf_counter()
        stage1, _ = pipeline.dualae_run(scale, stage1_config, name)
        report["stage1_seconds_this_call"] = round(time.perf_counter() - start, 1)
        stage1_checkpoint = stage1.checkpoint
    else:
        stage1_checkpoint = pipeline.dualae_run_dir(scale) / "checkpoint.pt"
    report["stage1_checkpoint"] = str(stage1_checkpoint)
    if args.trunks:
        report["trunks"] = trunks_scored(scale, config, stage1_checkpoint, not args.skip_default)
        return finish(report, args.out)
    start = time.perf_counter()
    data = prepared_data(scale, stage1_checkpoint, "cpu")
    trainer, _, _ = pipeline.vista(scale, config, stage1_checkpoint=stage1_checkpoint, data=data)
    report.update(stage2_seconds_this_call=round(time.perf_counter() - start, 1), stage2_training_seconds=round(trainer.seconds, 1),
                  stage2_run=str(pipeline.vista_run_dir(scale, config=config, stage1=stage1_checkpoint)))
    start = time.perf_counter()
    report["lesson"] = scored(scale, trainer.inference_model, data)
    report["scoring_seconds"] = round(time.perf_counter() - start, 1)
    if not args.skip_default and pipeline.finished_state(pipeline.vista_run_dir(scale) / "checkpoint.pt", mmap=True):
        default_data = prepared_data(scale, pipeline.dualae_run_dir(scale) / "checkpoint.pt", "cpu")
        default, _, _ = pipeline.vista(scale, data=default_data)
        report["default"] = scored(scale, default.inference_model, default_data)
    finish(report, args.out)


def finish(report: dict, out: Path | None):
    if out:
        atomic_write_json(out, json_ready(report))
    print(json.dumps(json_ready(report), indent=1))


if __name__ == "__main__":
    main()
