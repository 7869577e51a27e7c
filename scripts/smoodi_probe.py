"""Where a trained SMooDi's content path fails: its noise prediction by noise level, and what its sampler makes.

    python scripts/smoodi_probe.py --scale small [--text-scales 1,2.5,7.5]

1. On 32 training clips of the content set, the prior's ε̂ error (MSE) at noise levels from 10 to
   999, beside the error of the trivial ε̂ = z_t / sqrt(1 - ᾱ) (which predicts x_0 = 0), and the
   error of x̂_0 recovered from ε̂, clipped as the sampler clips it.
2. The prior alone sampling those clips' captions at their lengths (2-way, s_text 1): the spread of
   the tokens it ends at against the training tokens'. An ε̂ that cannot copy z_t at high noise
   ends wide, whatever the guidance.
3. With --text-scales, the evaluation's base setting (one sampling seed) at each text scale, for
   the prior alone and for the adapted model with the null style: R-Precision, FID, foot skating.

docs/baselines.md reads its figures. Seeds: 0 throughout.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from minivista import pipeline
from minivista.baselines.denoiser import masked_mse
from minivista.baselines.smoodi import mld_schedule
from minivista.config import get_scale
from minivista.diffusion import X0_CLIP
from minivista.evaluation_protocol import sample_setting
from minivista.guidance import Guidance
from minivista.reproduce import data_and_settings, process_evaluators, process_text_encoder
from minivista.tokens import collate

LEVELS = (10, 100, 300, 500, 700, 900, 990, 999)


def noise_prediction_errors(model, batch: dict, seed: int = 0) -> None:
    diffusion = mld_schedule(model.config)
    generator = torch.Generator().manual_seed(seed)
    tokens, valid = batch["tokens"], batch["valid"]
    print(f"{'t':>5s} {'alpha_bar':>10s} {'eps MSE':>8s} {'trivial':>8s} {'x0 MSE':>8s}")
    for level in LEVELS:
        index = torch.full((len(tokens),), level)
        noise = torch.randn(tokens.shape, generator=generator)
        z_t = diffusion.q_sample(tokens, index, noise)
        epsilon = model(z_t, index, batch["text"], valid)
        alpha_bar = float(diffusion.alpha_bar[level])
        trivial = z_t / np.sqrt(1 - alpha_bar)
        x0 = diffusion.predict_x0(z_t, index, epsilon).clamp(-X0_CLIP, X0_CLIP)
        print(f"{level:5d} {alpha_bar:10.2e} {masked_mse(epsilon, noise, valid):8.3f} {masked_mse(trivial, noise, valid):8.3f} "
              f"{masked_mse(x0, tokens, valid):8.3f}")


def sampled_spread(model, batch: dict, seed: int = 0) -> float:
    schedule = mld_schedule(model.config, respaced=True)
    generator = torch.Generator().manual_seed(seed)
    z = schedule.sample(lambda z_t, t: model(z_t, t, batch["text"], batch["valid"]), batch["tokens"].shape,
                        generator=generator, clip_x0=X0_CLIP)
    return float(z[batch["valid"]].std())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scale", default="small")
    parser.add_argument("--text-scales", default="", help="comma-separated s_text values for the base setting (slow)")
    args = parser.parse_args()
    scale = get_scale(args.scale)
    model = pipeline.trained_baseline(scale, "smoodi")
    adaptor = model.adaptor
    data, settings = data_and_settings(scale, "VISTA", "cpu")
    batch = collate(data.content["train"][:32], np.random.default_rng(0), "cpu")
    train = np.concatenate([clip.tokens for clip in data.content["train"]])
    print(f"SMooDi {pipeline.baseline_run_dir(scale, 'smoodi')}: width {model.config.width}, "
          f"schedule beta {model.config.beta_start}..{model.config.beta_end}; seed 0")
    with torch.no_grad():
        model.adaptor = None                                                    # the prior alone
        noise_prediction_errors(model, batch)
        print(f"tokens sampled by the prior alone (s_text 1): std {sampled_spread(model, batch):.2f}; "
              f"training tokens: std {train.std():.2f}, |max| {np.abs(train).max():.2f}")
    if args.text_scales:
        evaluators, text_encoder = process_evaluators(scale, "cpu"), process_text_encoder(scale)
        config = pipeline.evaluation_config(scale)
        for label, active in (("prior alone", None), ("adapted, null style", adaptor)):
            model.adaptor = active
            for s_text in (float(s) for s in args.text_scales.split(",")):
                start = time.perf_counter()
                scores = sample_setting(model, settings["base"], Guidance("2way", s_text), evaluators, text_encoder, data, config, 0, 0)
                print(f"{label:20s} s_text {s_text:4.1f}: base R-P3 {scores['r_precision'][2]:.3f}, FID {scores['fid']:.3f}, "
                      f"skating {scores['skating']:.3f} ({time.perf_counter() - start:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
