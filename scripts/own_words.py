"""Prompts in a user's own words against the world's grammar captions (minivista/own_words.py).

    python scripts/own_words.py --scale small --out results/own_words.json

Reads the trained VISTA of `reproduce`'s plan and, where --results names a reproduce output, its
recommended operating point; trains (once) and reports the action classifier; checks no style and
styled at the paper's 2-way s = 4.5 and at the recommended point, over --seeds sampling seeds.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from minivista import pipeline
from minivista.config import get_scale
from minivista.guidance import Guidance
from minivista.atomic_io import atomic_write_json
from minivista.own_words import OWN_WORDS, check, nearest_caption_actions, ratio_of_means
from minivista.atomic_io import json_ready
from minivista.reproduce import prepared_data, process_text_encoder, run_plan
from minivista.vista_training import load_vista


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scale", default="small")
    parser.add_argument("--seed", type=int, default=0, help="the world's seed")
    parser.add_argument("--seeds", type=int, default=3, help="sampling seeds")
    parser.add_argument("--results", type=Path, default=Path("results/results.json"), help="reproduce's results.json")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    scale = get_scale(args.scale, args.seed)
    run = run_plan(scale)["VISTA"]
    data = prepared_data(scale, run.stage1, args.device)
    evaluation = pipeline.evaluation_config(scale)
    classifier, report = pipeline.action_classifier(scale, data, evaluation, args.device)
    print(f"action classifier: {report}", flush=True)
    model = load_vista(run.folder / "checkpoint.pt", args.device)
    guidances = {"2-way s=4.5": Guidance("2way", 4.5)}
    if args.results.exists():
        guidances["recommended"] = Guidance(**json.loads(args.results.read_text())["recommended"]["guidance"])
    text_encoder, seeds = process_text_encoder(scale), tuple(range(args.seeds))
    nearest = nearest_caption_actions(data, text_encoder)
    world, features = pipeline.world_dir(scale), pipeline.style_set_features(scale)
    print(f"nearest training caption names the prompt's action: {nearest}", flush=True)
    checks = {}
    for name, guidance in guidances.items():
        for styled in (False, True):
            label = f"{name}, {'styled' if styled else 'no style'}"
            checks[label] = check(model, data, classifier, text_encoder, evaluation, guidance, world, features, scale.seed,
                                   seeds, styled)
            checks[label]["ratio_of_means"] = ratio_of_means(checks[label])
            print(f"{label}: own {checks[label]['own'][0]:.3f}, grammar {checks[label]['grammar'][0]:.3f}, "
                  f"ratio {checks[label]['ratio_of_means']:.2f}", flush=True)
    output = {"scale": scale.name, "seed": scale.seed, "run": str(run.folder), "action_classifier": report, "nearest_caption_action": nearest,
              "own_words": OWN_WORDS, "checks": checks, "threads": torch.get_num_threads(),
              "seconds": round(time.perf_counter() - start, 1)}
    atomic_write_json(args.out, json_ready(output))
    print(f"written: {args.out}")
    return output


if __name__ == "__main__":
    main()
