"""Content beside style for one trained run: token probes, the reference leak, the content–style
plane over guidance settings, and (with --curve) the learning curve of the run's snapshots.

    python scripts/content_style.py --scale small --run artifacts/small-seed0/runs/vista-XXXX --out docs/content_style/vista.json
    python scripts/content_style.py --scale small --run RUN --out OUT.json --setting styled --points 2.5,4.5

Prints each figure as it is measured and writes them all to --out (JSON). The evaluators are the
ones `reproduce` uses; the tokens, the probes' pooled latents and the settings are made by the run's
own Stage 1 (the checkpoint its run config records), so that a run of `--paper-stage1` or
`--contrastive` is read through its DualAE, not the default's. One sampling seed per point.
`--setting styled` reads the plane in the styled setting instead, where the reference is another
held-out clip of the prompt's style that may show another action than the caption's (the leak:
outputs nearer that clip's own caption than their prompt); the learning curve stays transfer's.
`--points` takes 'all', 'paper' (2-way 4.5 and 3-way 4.5/2) or 2-way scales, comma-separated.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from minivista import pipeline
from minivista.config import get_scale
from minivista.content_style import ground_truth_point, learning_curve, operating_points, token_probes
from minivista.guidance import Guidance
from minivista.atomic_io import atomic_write_json
from minivista.reproduce import data_and_settings, process_evaluators, process_text_encoder
from minivista.training import load_checkpoint
from minivista.vista_training import load_vista

GUIDANCES = ([Guidance("2way", s) for s in (1.5, 2.5, 3.5, 4.5, 6.0)]
             + [Guidance("3way", 4.5, s) for s in (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)]
             + [Guidance("3way", s, 3.0) for s in (2.0, 3.0)])


def guidance_points(parser: argparse.ArgumentParser, points: str) -> list[Guidance]:
    """The guidance settings `--points` names."""
    if points == "all":
        return GUIDANCES
    if points == "paper":
        return [Guidance("2way", 4.5), Guidance("3way", 4.5, 2.0)]
    try:
        return [Guidance("2way", float(s)) for s in points.split(",")]
    except ValueError:
        parser.error(f"--points {points!r}: give 'all', 'paper' or 2-way scales such as 2.5,4.5")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scale", default="small")
    parser.add_argument("--seed", type=int, default=0, help="the world's seed (and the sampling seed)")
    parser.add_argument("--run", type=Path, required=True, help="a Stage 2 run folder (checkpoint.pt, snapshots/)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--curve", action="store_true", help="also score every snapshot of the run")
    parser.add_argument("--points", default="all",
                        help="'all' guidance settings, 'paper' (2-way 4.5 and 3-way 4.5/2), or 2-way scales such as 2.5,4.5")
    parser.add_argument("--setting", choices=("transfer", "styled"), default="transfer", help="the setting of the plane")
    args = parser.parse_args()
    guidances = guidance_points(parser, args.points)
    scale = get_scale(args.scale, args.seed)
    start = time.perf_counter()
    print(f"scale={scale.name} seed={scale.seed} run={args.run} setting={args.setting} threads={torch.get_num_threads()}",
          flush=True)
    state = load_checkpoint(args.run / "checkpoint.pt")
    data, settings = data_and_settings(scale, "VISTA", "cpu", Path(state["run_config"]["stage1_checkpoint"]))
    evaluators, text_encoder, config = process_evaluators(scale, "cpu"), process_text_encoder(scale), pipeline.evaluation_config(scale)
    model = load_vista(args.run / "checkpoint.pt", state=state)
    results = {"run": str(args.run), "seed": scale.seed, "setting": args.setting, "evaluators": evaluators.report}
    results["token_probes"] = token_probes(model, data)
    print("token probes:", json.dumps(results["token_probes"]), flush=True)
    plane_setting = settings[args.setting]
    results["ground_truth"] = ground_truth_point(plane_setting, evaluators, text_encoder, data, config)
    print("ground truth:", json.dumps(results["ground_truth"]), flush=True)
    results["plane"] = []
    for guidance in guidances:
        results["plane"] += operating_points(model, plane_setting, [guidance], evaluators, text_encoder, data, config, scale.seed)
        print("point:", json.dumps(results["plane"][-1]), flush=True)
    if args.curve:
        snapshots = sorted((args.run / "snapshots").glob("step-*.pt"))
        results["curve"] = learning_curve(snapshots, settings, Guidance("2way", 4.5), evaluators, text_encoder, data, config,
                                          scale.seed)
        for row in results["curve"]:
            print("curve:", json.dumps(row), flush=True)
    results["seconds"] = round(time.perf_counter() - start, 1)
    atomic_write_json(args.out, results)
    print(f"wrote {args.out} in {results['seconds']:.0f} s")


if __name__ == "__main__":
    main()
