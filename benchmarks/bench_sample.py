"""Sampling speed: 32 motions with 3-way guidance at the default settings, batched against sequential branches.

    python benchmarks/bench_sample.py --scale small [--device cpu] [--frames 120]

Default settings: the scale's unmasking iterations and respaced diffusion steps, s_text 4.5,
s_style 2.0, 120 frames (30 tokens) each. Uses the trained model when there is one (the timing
does not depend on the weights). Budget (issue 4): at most 60 s for the 32.
Last line: sample32_3way_s=<x> batched_speedup=<x>
"""

import argparse
import time

import torch

from minivista import pipeline
from minivista.config import get_scale
from minivista.guidance import Guidance
from minivista.vista_training import load_vista
from minivista.dualae import DualAE
from minivista.vista import VISTA


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--scale", default="small")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--frames", type=int, default=120)
    parser.add_argument("--count", type=int, default=32)
    args = parser.parse_args()
    scale = get_scale(args.scale, 0)
    checkpoint = pipeline.vista_run_dir(scale) / "checkpoint.pt"
    if checkpoint.exists():
        model, source = load_vista(checkpoint, args.device), f"trained model {checkpoint}"
    else:
        config = pipeline.stage2_config(scale).vista
        model, source = VISTA(config, DualAE()).to(args.device).eval(), "untrained model of the preset (no checkpoint yet)"
    c = model.config
    print(f"{source}; {c.iterations} iterations x {c.diffusion.sample_steps} diffusion steps, {args.count} motions "
          f"of {args.frames} frames, {torch.get_num_threads()} threads")
    text = torch.randn(args.count, c.text_dim, device=args.device)
    style = torch.randn(args.count, c.style_dim, device=args.device)
    lengths = [args.frames // 4] * args.count
    guidance = Guidance("3way", 4.5, 2.0)
    seconds = {}
    for batched in (True, False):
        generator = torch.Generator(args.device).manual_seed(0)
        start = time.perf_counter()
        model.generate(text, style, lengths, guidance, generator=generator, batched=batched)
        if args.device.startswith("cuda"):
            torch.cuda.synchronize()
        seconds[batched] = time.perf_counter() - start
        print(f"{'batched' if batched else 'sequential'} branches: {seconds[batched]:.1f} s")
    print(f"budget: 60 s -> {'met' if seconds[True] <= 60 else 'MISSED'}")
    print(f"sample32_3way_s={seconds[True]:.2f} batched_speedup={seconds[False] / seconds[True]:.2f}")


if __name__ == "__main__":
    main()
