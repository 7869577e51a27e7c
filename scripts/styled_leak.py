"""The styled setting's reference leak beside its R-P3 and SRA, at 2-way guidance scales (one seed).

    python scripts/styled_leak.py --scale small --run artifacts/small-seed0/runs/vista-XXXX --scales 2.5,4.5

In the styled setting the reference is another held-out clip of the prompt's style, which may show
another action than the caption's: the leak is the share of outputs nearer, in the text–motion evaluator's space, to that clip's own
caption than to their prompt (`content_style.reference_leak`), printed for the ground truth too.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from minivista import pipeline
from minivista.config import get_scale
from minivista.content_style import reference_leak
from minivista.evaluation_protocol import sample_motions, score
from minivista.guidance import Guidance
from minivista.reproduce import data_and_settings, process_evaluators, process_text_encoder
from minivista.vista_training import load_vista


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scale", default="small")
    parser.add_argument("--seed", type=int, default=0, help="the world's seed (and the sampling seed)")
    parser.add_argument("--run", type=Path, required=True, help="a Stage 2 run folder (checkpoint.pt)")
    parser.add_argument("--scales", default="2.5,4.5", help="2-way guidance scales, comma-separated")
    args = parser.parse_args()
    scale = get_scale(args.scale, args.seed)
    start = time.perf_counter()
    data, settings = data_and_settings(scale, "VISTA", "cpu")
    evaluators, text_encoder, config = process_evaluators(scale, "cpu"), process_text_encoder(scale), pipeline.evaluation_config(scale)
    styled = settings["styled"]
    print(f"scale={scale.name} seed={scale.seed} run={args.run} prompts={len(styled.texts)}", flush=True)
    def figures(name: str, motions: list[torch.Tensor], seed: int) -> None:
        scores = score(motions, styled, evaluators, text_encoder, data, config.group, seed)
        leak = reference_leak([m.numpy() for m in motions], styled, evaluators, text_encoder, data)
        print(f"{name:14s} SRA {scores['sra']['top1']:.3f}  R-P3 {scores['r_precision'][2]:.3f}  leak {leak:.3f}", flush=True)

    figures("ground truth", [torch.from_numpy(m) for m in styled.prompt_motions], 0)
    model = load_vista(args.run / "checkpoint.pt")
    for s in (float(v) for v in args.scales.split(",")):
        figures(f"2-way s={s:g}", sample_motions(model, styled, Guidance("2way", s), text_encoder, config, scale.seed), scale.seed)
    print(f"{time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
