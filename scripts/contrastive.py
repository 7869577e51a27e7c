"""Stage 1 with the paper's proposed contrastive style objective beside its classification (docs/in_the_wild.md §7).

    python scripts/contrastive.py --scale small --out docs/contrastive/stage1-small.json

Trains (where missing) the scale's default DualAE and its `contrastive` variant
(pipeline.STAGE1_VARIANTS), then reads both on the style set's clips, with no sampling:

- reconstruction from either branch and the style probes of dualae_training.evaluate (held-out clips);
- a linear probe of each clip's action (its 100STYLE content code: FW, BW, ...) from the style token,
  train clips to held-out clips: how much of the action the token carries beside the style;
- for each pair of blend.BLEND_PAIRS, the straight path between the two references' tokens at nine
  weights, and blend.path_gap along it against the training clips' tokens.

Stage 2 on the contrastive tokens (transfer SRA and R-P3, the sampled blend path) is
`python scripts/in_the_wild.py --study transfer|blend --contrastive`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from minivista import pipeline
from minivista.atomic_io import atomic_write_json
from minivista.blend import BLEND_PAIRS, blend_tokens, path_gap
from minivista.config import get_scale
from minivista.data import read_meta
from minivista.dualae_training import evaluate, video_latents
from minivista.probes import linear_probe

WEIGHTS = np.linspace(0, 1, 9)


@torch.no_grad()
def style_tokens(dualae, clips) -> torch.Tensor:
    """(N, style_token_dim): the DualAE's style token of each clip's cached video features."""
    return torch.cat([dualae.style_token(latent[None]) for latent in video_latents(dualae, clips)])


@torch.no_grad()
def read_objective(dualae, data, content_code: dict, ends: dict) -> dict:
    """`ends`: style name -> its first held-out reference (the blend study's path ends)."""
    train, test = data.style["train"], data.style["test"]
    train_tokens, test_tokens = style_tokens(dualae, train), style_tokens(dualae, test)
    action = linear_probe(train_tokens.numpy(), [content_code[c.id] for c in train],
                          test_tokens.numpy(), [content_code[c.id] for c in test])["top1"]
    paths = {}
    for style_a, style_b in BLEND_PAIRS:
        tokens = [dualae.style_token(dualae.encode_video(torch.from_numpy(ends[name].video_features)[None]))[0]
                  for name in (style_a, style_b)]
        gap = path_gap(blend_tokens(*tokens, WEIGHTS), train_tokens)
        paths[f"{style_a} -> {style_b}"] = {"gap": np.round(gap, 3).tolist(), "largest_gap": float(gap.max()),
                                            "ends_gap": [float(gap[0]), float(gap[-1])]}
    return {**evaluate(dualae, data, "test"), "action_probe_top1": action, "paths": paths}


def most_common_share(labels: list) -> float:
    """A probe's chance: the share of the most common label (always guessing it)."""
    return max(labels.count(label) for label in set(labels)) / len(labels)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scale", default="small")
    parser.add_argument("--seed", type=int, default=0, help="the world's seed")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    scale = get_scale(args.scale, args.seed)
    start = time.perf_counter()
    trainers = {"classification": pipeline.dualae_run(scale, progress=True),
                "contrastive": pipeline.variant_dualae_run(scale, "contrastive", progress=True)}
    content_code = {m["id"]: m["content_code"] for m in read_meta(pipeline.world_dir(scale) / "style")}
    test = trainers["classification"][1].style["test"]
    results = {"scale": scale.name, "seed": scale.seed, "weights": WEIGHTS.tolist(), "test_clips": len(test),
               "chance": {"action": most_common_share([content_code[c.id] for c in test]),
                          "style": most_common_share([c.style for c in test])}, "objectives": {}}
    ends = {name: pipeline.style_reference(name, scale) for name in {name for pair in BLEND_PAIRS for name in pair}}
    for objective, (trainer, data) in trainers.items():
        results["objectives"][objective] = {"checkpoint": str(trainer.checkpoint), "train_seconds": round(trainer.seconds, 1),
                                            **read_objective(trainer.inference_model.eval(), data, content_code, ends)}
        print(f"{objective}: " + json.dumps(results["objectives"][objective]), flush=True)
    results["seconds"] = round(time.perf_counter() - start, 1)
    atomic_write_json(args.out, results)
    print(f"wrote {args.out} in {results['seconds']:.0f} s")


if __name__ == "__main__":
    main()
