"""A baseline's text path at MiniLM's unit norm and at unit RMS a component (`text_unit_rms`): its content and its style.

    python scripts/baseline_text_scale.py --scale small --method lora-mdm|smoodi [--[no-]unit-rms] [--adaptor-steps N]
        [--[no-]standardised-reference] [--train-seed K] [--seeds 3]

Each option defaults to the preset's (since 2026-12-25 both on, and LoRA-MDM's 800 adaptor steps; the
runs of docs/baselines.md before that day read the preset of their day: both off, 400 steps).

1. The condition the trained prior reads: the norm of the text's image under its frozen text map
   beside the timestep's embedding and the position code, and how far apart two captions' images are.
2. The evaluation's base, transfer and styled settings (and for LoRA-MDM the styled prompts with the
   style named in the text and no video, as its curriculum's first phase trained them), sampled at
   `--seeds` sampling seeds with the method's own guidance: means and 95% intervals (Student's t).

LoRA-MDM's `--standardised-reference` standardises the ViViT features before its prefix map
(docs/baselines.md, "The video's prefix"; scripts/lora_mdm_reference_probe.py probes the runs).
The baseline is trained where missing (its folder is named by its config) on the Stage 1 that
notebook 04 reads (`pipeline.lesson_stage1`: the full one where it is built). docs/baselines.md
reads the figures. Training seed: the scale's (or `--train-seed`); sampling seeds 0 + 1000 k.
"""

from __future__ import annotations

import argparse
import itertools
import time
from dataclasses import replace

import numpy as np
import torch

from minivista import pipeline
from minivista.baselines.denoiser import sinusoid
from minivista.baselines.lora_mdm import styled_caption
from minivista.config import get_scale
from minivista.evaluation_protocol import sample_setting, summarise
from minivista.reproduce import data_and_settings, prepared_data, process_evaluators, process_text_encoder


@torch.no_grad()
def condition_scales(model, method: str, texts: list[str], text_encoder) -> str:
    """The text's share of the condition the prior reads, as norms of the trained maps' outputs."""
    network = model.mdm if method == "lora-mdm" else model.prior
    images = network.text(network.text_gain * text_encoder.encode(texts))                      # (N, W)
    apart = [float((images[a] - images[b]).norm()) for a, b in itertools.combinations(range(len(texts)), 2)]
    timesteps = network.time(torch.arange(0, 1000, 50)).norm(dim=-1)
    position = sinusoid(torch.arange(1), images.shape[-1]).norm()                             # sqrt(W / 2) at every position
    return (f"text image norm {images.norm(dim=-1).mean():.3f}, two captions' images {np.mean(apart):.3f} apart; "
            f"timestep embedding norm {timesteps.mean():.3f} (t = 0..950); position code norm {position:.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scale", default="small")
    parser.add_argument("--method", choices=["lora-mdm", "smoodi"], required=True)
    parser.add_argument("--unit-rms", action=argparse.BooleanOptionalAction, default=None,
                        help="train and sample with text_unit_rms on (off); default: the preset's")
    parser.add_argument("--adaptor-steps", type=int, default=None, help="default: the preset's")
    parser.add_argument("--standardised-reference", action=argparse.BooleanOptionalAction, default=None,
                        help="LoRA-MDM: the ViViT features standardised before the prefix map (or raw); default: the preset's")
    parser.add_argument("--train-seed", type=int, default=None,
                        help="train the prior and adaptor at this seed instead of the scale's, into RUN-train-seedK")
    parser.add_argument("--seeds", type=int, default=3, help="sampling seeds of each setting")
    args = parser.parse_args()
    if args.standardised_reference is not None and args.method != "lora-mdm":
        parser.error("--standardised-reference is LoRA-MDM's option (SMooDi reads the DualAE's video latents, whose encoder standardises the features)")
    scale = get_scale(args.scale)
    start = time.perf_counter()
    stage1 = pipeline.lesson_stage1(scale)
    data = prepared_data(scale, stage1, "cpu")
    config = pipeline.baseline_config(scale, args.method)
    if args.unit_rms is not None:
        config = replace(config, text_unit_rms=args.unit_rms)
    if args.adaptor_steps:
        config = replace(config, adaptor_train=replace(config.adaptor_train, steps=args.adaptor_steps))
    if args.standardised_reference is not None:
        config = replace(config, standardised_reference=args.standardised_reference)
    run = pipeline.baseline_run_dir(scale, args.method, config, stage1, args.train_seed)
    model, _, report = pipeline.baseline(scale, args.method, data=data, config=config, stage1_checkpoint=stage1, seed=args.train_seed)
    print(f"{args.method} {run.name} (text_unit_rms {config.text_unit_rms}, "
          f"standardised_reference {getattr(config, 'standardised_reference', False)}, "
          f"{config.adaptor_train.steps} adaptor steps, Stage 1 {stage1.parent.name}): trained in "
          f"{(report['prior_seconds'] + report['adaptor_seconds']) / 60:.1f} min; ready in {time.perf_counter() - start:.0f} s",
          flush=True)
    text_encoder = process_text_encoder(scale)
    evaluation = pipeline.evaluation_config(scale)
    eval_data, settings = data_and_settings(scale, "VISTA", "cpu", stage1)
    evaluators = process_evaluators(scale, "cpu", stage1)
    print(condition_scales(model, args.method, settings["base"].texts[:16], text_encoder))
    wanted = {name: settings[name] for name in ("base", "transfer", "styled")}
    if args.method == "lora-mdm":
        styled = settings["styled"]
        wanted["styled, style named"] = replace(styled, references=[None] * len(styled.texts),
                                                texts=[styled_caption(text, reference.name)
                                                       for text, reference in zip(styled.texts, styled.references)])
    guidance = pipeline.baseline_guidance(args.method)
    for name, setting in wanted.items():
        begun = time.perf_counter()
        runs = summarise([sample_setting(model, setting, guidance, evaluators, text_encoder, eval_data, evaluation, 0, k)
                          for k in range(args.seeds)])
        figures = [("R-P3", runs["r_precision"][2]), ("FID", runs["fid"]), ("skating", runs["skating"])]
        if "sra" in runs:
            figures = [("SRA", runs["sra"])] + figures
        print(f"{name:20s} " + ", ".join(f"{label} {mean:.3f} ± {spread:.3f}" for label, (mean, spread) in figures)
              + f"  ({args.seeds} seeds, {guidance}, {time.perf_counter() - begun:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
