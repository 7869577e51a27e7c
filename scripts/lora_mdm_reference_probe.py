"""Does a trained LoRA-MDM read its video reference? And what do the frozen ViViT features it reads look like?

    python scripts/lora_mdm_reference_probe.py --scale small RUN [RUN ...]

RUN: a LoRA-MDM run folder under the scale's `runs/` (e.g. lora-mdm-882bf562, as
scripts/baseline_text_scale.py names and prints them). On the Stage 1 that notebook 04 reads
(`pipeline.lesson_stage1`), the script prints

1. the style set's pooled reference features (each view's steps averaged over the prefix's spans, the
   prefix map's input): the shared offset's share of their second moment, the share of their spread
   between the styles' means, and how often the nearest style mean (train split) names a test clip's
   style, raw and standardised;
2. for each run, the denoising loss ‖x̂_0 − x_0‖² over the style test clips with their captions (six
   noise draws a clip, fixed seeds) with the clip's own reference, one of the same style from another
   clip, one of another style, and the prefix off. A denoiser that reads the style has the first two
   below the last two. docs/baselines.md, "The video's prefix", reads the figures.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from minivista import pipeline
from minivista.baselines.lora_mdm import load_lora_mdm, pool_reference
from minivista.config import get_scale
from minivista.diffusion import GaussianDiffusion
from minivista.reproduce import prepared_data
from minivista.tokens import collate

NOISE_DRAWS = 6


def feature_statistics(train, test, features, segments: int) -> str:
    def matrix(clips):
        return np.stack([pool_reference(features[c.id], segments).flatten().numpy() for c in clips]), np.array([c.style for c in clips])
    train_x, train_style = matrix(train)
    test_x, test_style = matrix(test)
    mean = train_x.mean(0)
    offset_share = float((mean ** 2).sum() / (train_x ** 2).sum(1).mean())
    styles = np.unique(train_style)
    between = sum((train_style == s).sum() * ((train_x[train_style == s].mean(0) - mean) ** 2).sum() for s in styles)
    between_share = float(between / ((train_x - mean) ** 2).sum())

    def nearest_mean_accuracy(a, b):
        centres = np.stack([a[train_style == s].mean(0) for s in styles])
        return float((styles[((b[:, None] - centres[None]) ** 2).sum(-1).argmin(1)] == test_style).mean())
    # as `standardised_reference` does: one mean and std a feature dimension, over clips, views and spans
    by_dimension = train_x.reshape(-1, features[train[0].id].shape[-1])
    standardise = lambda x: ((x.reshape(len(x), -1, by_dimension.shape[1]) - by_dimension.mean(0))  # noqa: E731
                             / np.maximum(by_dimension.std(0), 1e-6)).reshape(len(x), -1)
    return (f"pooled references {train_x.shape}: the shared offset holds {offset_share:.4f} of the second moment "
            f"(mean |component| {np.abs(mean).mean():.3f}, spread {train_x.std(0).mean():.4f}); between the styles' means "
            f"{between_share:.3f} of the spread; nearest style mean names the test style at "
            f"{nearest_mean_accuracy(train_x, test_x):.3f} raw, {nearest_mean_accuracy(standardise(train_x), standardise(test_x)):.3f} "
            f"standardised (chance {1 / len(styles):.3f})")


@torch.no_grad()
def reference_losses(model, clips, features) -> dict:
    rng = np.random.default_rng(0)
    same, other = [], []
    for clip in clips:  # a reference of the same style from another clip, and one of another style
        pool = [c for c in clips if c.style == clip.style and c.id != clip.id]
        same.append(pool[int(rng.integers(len(pool)))])
        pool = [c for c in clips if c.style != clip.style]
        other.append(pool[int(rng.integers(len(pool)))])
    diffusion = GaussianDiffusion(model.config.diffusion)

    def pooled(part):
        return torch.stack([pool_reference(features[c.id], model.config.segments) for c in part])
    losses = {"own": [], "same style, other clip": [], "other style": [], "no prefix": []}
    for start in range(0, len(clips), 16):
        part = slice(start, start + 16)
        batch = collate(clips[part], np.random.default_rng(start), "cpu")
        own = pooled(clips[part])
        on = torch.ones(len(own), dtype=torch.bool)
        cases = {"own": (own, on), "same style, other clip": (pooled(same[part]), on), "other style": (pooled(other[part]), on),
                 "no prefix": (own, ~on)}
        for draw in range(NOISE_DRAWS):
            index, _, x_t = diffusion.training_terms(batch["motion"], torch.Generator().manual_seed(1000 * start + draw))
            for name, (reference, prefix_on) in cases.items():
                x0 = model.mdm(x_t, diffusion.timesteps[index], batch["text"], batch["frames"], reference, prefix_on)
                per_clip = (((x0 - batch["motion"]) ** 2).mean(-1) * batch["frames"]).sum(1) / batch["frames"].sum(1)  # (B,)
                losses[name].append(per_clip)
    return {name: float(torch.cat(values).mean()) for name, values in losses.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scale", default="small")
    parser.add_argument("runs", nargs="+", help="LoRA-MDM run folders under the scale's runs/")
    args = parser.parse_args()
    scale = get_scale(args.scale)
    stage1 = pipeline.lesson_stage1(scale)
    data = prepared_data(scale, stage1, "cpu")
    _, features = pipeline.dualae(scale, "cpu", checkpoint=stage1)
    segments = pipeline.baseline_config(scale, "lora-mdm").segments
    print(feature_statistics(data.style["train"], data.style["test"], features, segments), flush=True)
    for run in args.runs:
        checkpoint = pipeline.artifact_dir(scale) / "runs" / run / "adaptor.pt"
        losses = reference_losses(load_lora_mdm(checkpoint), data.style["test"], features)
        print(f"{run}: " + ", ".join(f"{name} {value:.4f}" for name, value in losses.items()), flush=True)


if __name__ == "__main__":
    main()
