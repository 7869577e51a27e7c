"""Where the styled setting's foot skating comes from (docs/content_style.md §11).

    python scripts/skating.py --scale small --out docs/content_style/skating-small.json

On a Stage 2 run (the default one unless --run) and the styled setting `reproduce` scores (one sampling seed): skating by
content code, the sampler's knobs (temperature, iterations, guidance), the floor, the tokens'
high-frequency power, each token resampled with its true neighbours, how much the generator reads
those neighbours (against a ridge map of them) and where its attention goes, and the decoder's
tolerance of token noise. Prints each figure as it is measured and writes them all to --out (JSON).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch

from minivista import pipeline
from minivista.atomic_io import atomic_write_json
from minivista.config import get_scale
from minivista.evaluation_protocol import seeded_subset
from minivista.guidance import Guidance
from minivista.reproduce import data_and_settings, process_text_encoder
from minivista.sampling import features_to_motion, generate_features
from minivista.skating import (RUNNING_CODES, attention_locality, by_content_code, decoded_skating, every_other, floor_offset,
                               high_frequency_share, neighbour_ridge, neighbour_use, noised_tokens, reference_tokens,
                               resampled_tokens, ridge_fill, rms_error, running_split, true_tokens)
from minivista.metrics import foot_skating_ratio

PAPER = Guidance("2way", 4.5)
PAPER_KNOB = "paper (2-way 4.5, 18 iterations, temperature 1)"
KNOBS = {PAPER_KNOB: (PAPER, 18, 1.0),
         "temperature 0": (PAPER, 18, 0.0),
         "50 iterations": (PAPER, 50, 1.0),
         "2-way 1.0 (no guidance)": (Guidance("2way", 1.0), 18, 1.0)}


def arguments(description: str, options: dict | None = None, **run) -> argparse.Namespace:
    """--scale, --seed, --run (its argparse keywords `run`), --out and any further `options` ({flag: keywords}), parsed."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--scale", default="small")
    parser.add_argument("--seed", type=int, default=0, help="the world's seed (and the sampling seed)")
    parser.add_argument("--run", type=Path, **run)
    parser.add_argument("--out", type=Path, required=True)
    for flag, keywords in (options or {}).items():
        parser.add_argument(flag, **keywords)
    return parser.parse_args()


def styled_setting(args: argparse.Namespace):
    """(scale, token data, the styled setting, its text encoder, its clips) as `reproduce` draws them."""
    scale = get_scale(args.scale, args.seed)
    print(f"scale={scale.name} seed={scale.seed} threads={torch.get_num_threads()}", flush=True)
    data, settings = data_and_settings(scale, "VISTA", "cpu")
    styled = settings["styled"]
    clips = seeded_subset(data.style["test"], pipeline.evaluation_config(scale).styled_count, scale.seed)   # the setting's own draw
    if [c.captions[0] for c in clips] != styled.texts:
        raise RuntimeError("the styled setting's prompts are not the seeded draw this script expects")
    return scale, data, styled, process_text_encoder(scale), clips


def main() -> None:
    args = arguments(__doc__.split("\n\n")[0], help="a Stage 2 run folder (default: the scale's default run)")
    start = time.perf_counter()
    scale, data, styled, text_encoder, clips = styled_setting(args)
    codes = [c.meta["content_code"] for c in clips]
    model = pipeline.trained_vista(scale, args.run / "checkpoint.pt" if args.run else None)[0]   # tokens: its own DualAE
    truths = [features_to_motion(torch.from_numpy(m), data.normalizer) for m in styled.prompt_motions]
    results = {"run": str(args.run or pipeline.vista_run_dir(scale)), "seed": scale.seed, "prompts": len(clips),
               "ground_truth_skating": float(np.mean([foot_skating_ratio(j) for j in truths]))}

    results["knobs"], outputs = {}, {}
    for name, (guidance, iterations, temperature) in KNOBS.items():
        model.config = dataclasses.replace(model.config, iterations=iterations)
        features = generate_features(model, text_encoder, styled.texts, styled.references, styled.frames, guidance, scale.seed,
                                     temperature=temperature)
        outputs[name] = [features_to_motion(f, data.normalizer) for f in features]
        results["knobs"][name] = running_split(np.array([foot_skating_ratio(j) for j in outputs[name]]), codes)
        print(f"{name}: skating {json.dumps(results['knobs'][name])}", flush=True)
    model.config = dataclasses.replace(model.config, iterations=KNOBS[PAPER_KNOB][1])
    results["by_content_code"] = by_content_code(outputs[PAPER_KNOB], truths, codes)
    print("by content code:", json.dumps(results["by_content_code"]), flush=True)
    results["floor"] = floor_offset(outputs[PAPER_KNOB])
    print("floor:", json.dumps(results["floor"]), flush=True)

    lengths = [f // 4 for f in styled.frames]
    tokens, valid = true_tokens(model, clips, lengths)
    text, style = text_encoder.encode(styled.texts), reference_tokens(model, styled.references)
    generator = torch.Generator().manual_seed(scale.seed)
    generated = model.sample_tokens(text, style, lengths, PAPER, generator=generator)
    running = np.isin(codes, RUNNING_CODES)
    shares = {"true": [high_frequency_share(tokens[b, :n].numpy()) for b, n in enumerate(lengths)],
              "generated": [high_frequency_share(generated[b, :n].numpy()) for b, n in enumerate(lengths)]}
    results["high_frequency_share"] = {name: {"running": float(np.mean(np.array(v)[running])),
                                              "other": float(np.mean(np.array(v)[~running]))} for name, v in shares.items()}
    print("high-frequency share of token power:", json.dumps(results["high_frequency_share"]), flush=True)

    results["decoded"] = {"true tokens": running_split(decoded_skating(model, tokens, lengths, data.normalizer), codes)}
    resampled = resampled_tokens(model, tokens, valid, text, style, PAPER, generator)
    results["decoded"]["every token resampled, true neighbours"] = running_split(
        decoded_skating(model, resampled, lengths, data.normalizer), codes)
    results["resampled_rms_error"] = rms_error(resampled, tokens, valid)
    for sigma in (0.2, 0.4, 0.8):
        noised = noised_tokens(tokens, valid, sigma, generator)
        results["decoded"][f"true tokens + noise sigma {sigma}"] = running_split(
            decoded_skating(model, noised, lengths, data.normalizer), codes)
    train_clips = data.style["train"]
    train_lengths = [min(len(c.motion) // 4, model.config.max_tokens) for c in train_clips]
    train_tokens, _ = true_tokens(model, train_clips, train_lengths)
    ridge = neighbour_ridge([train_tokens[b, :n].numpy() for b, n in enumerate(train_lengths)])
    results["neighbour_use_rms"] = neighbour_use(model, tokens, valid, text, style, PAPER, generator, ridge)
    print("every other token predicted back, RMS a channel:", json.dumps(results["neighbour_use_rms"]), flush=True)
    hidden = every_other(valid)
    results["decoded"]["every other token from the ridge map"] = running_split(
        decoded_skating(model, ridge_fill(tokens, hidden, ridge), lengths, data.normalizer), codes)
    results["attention_locality"] = attention_locality(model, tokens, valid, hidden, text, style)
    print("attention on itself and its neighbours:", json.dumps(results["attention_locality"]), flush=True)
    for name, row in results["decoded"].items():
        print(f"{name}: skating {json.dumps(row)}", flush=True)
    print(f"resampled tokens' RMS error a channel: {results['resampled_rms_error']:.3f}", flush=True)
    results["seconds"] = round(time.perf_counter() - start, 1)
    atomic_write_json(args.out, results)
    print(f"wrote {args.out} in {results['seconds']:.0f} s")


if __name__ == "__main__":
    main()
