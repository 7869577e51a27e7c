"""What a hidden token's neighbours could tell, and how much of it Stage 2 runs read (docs/content_style.md §12).

    python scripts/neighbour_reads.py --scale small --run artifacts/small-seed0/runs/<run> [--run ...] \
        --out docs/content_style/neighbour-reads-small.json

On the styled setting's 96 clips (their true tokens, every other one hidden as skating.every_other
hides them), RMS error a channel of what could predict a hidden token: attention-like weighted
means of the visible tokens (weights exp(-m |i - j|), at ALiBi's slopes and steeper ones), linear
maps fitted on the training clips of one neighbour, of the two neighbours' sum, and of both; then,
for each run, the generator's own prediction (skating.neighbour_use) under 2-way guidance at s = 4.5,
1 (no guidance) and 0 (the text-free branch alone), and what a linear read-out of the transformer's
context vector at a hidden position recovers of that token and of its two (visible) neighbours,
fitted on the training clips and tested on these. Writes every figure to --out (JSON).
"""

from __future__ import annotations

import json
import time

import numpy as np
import torch
from einops import einsum

from minivista import pipeline
from minivista.atomic_io import atomic_write_json
from minivista.guidance import Guidance
from minivista.skating import every_other, neighbour_ridge, neighbour_use, reference_tokens, rms_error, true_tokens
from skating import arguments, styled_setting   # scripts/skating.py: the same styled setting

SLOPES = (0.0, 1 / 256, 1 / 64, 1 / 16, 1 / 4, 1.0, 4.0)       # ALiBi's four slopes of 4 heads, and around them
NEIGHBOUR_INPUTS = {"left neighbour x(i-1)": lambda s: s[:-2], "right neighbour x(i+1)": lambda s: s[2:],
                    "sum x(i-1) + x(i+1)": lambda s: s[:-2] + s[2:]}
GUIDANCE = {"2-way 4.5": Guidance("2way", 4.5), "2-way 1.0 (no guidance)": Guidance("2way", 1.0),
            "2-way 0.0 (text-free branch)": Guidance("2way", 0.0)}


def windowed_mean(tokens: torch.Tensor, visible: torch.Tensor, slope: float) -> torch.Tensor:
    """(B, L, C) each position's mean of the visible tokens, weighted by exp(-slope |i - j|): what one
    attention head with that distance bias and equal scores reads (before its value map)."""
    positions = torch.arange(tokens.shape[1], dtype=torch.float32)
    weights = torch.exp(-slope * (positions[:, None] - positions[None]).abs())[None] * visible[:, None, :]   # (B, L, L)
    return einsum(weights / weights.sum(-1, keepdim=True), tokens, "b i j, b j c -> b i c")


def linear_map_error(make_input, train: list[np.ndarray], test: list[np.ndarray], penalty: float = 1.0) -> float:
    """RMS error a channel on the test sequences' inner tokens of a ridge map from make_input(sequence)."""
    inputs = np.concatenate([make_input(s) for s in train])
    weights = np.linalg.solve(inputs.T @ inputs + penalty * np.eye(inputs.shape[1]), inputs.T @ np.concatenate([s[1:-1] for s in train]))
    errors = np.concatenate([make_input(s) @ weights - s[1:-1] for s in test])
    return float(np.sqrt((errors ** 2).mean()))


@torch.no_grad()
def hidden_contexts(model, tokens: torch.Tensor, valid: torch.Tensor, text: torch.Tensor, show: bool):
    """(N, W + 1) the context vector (and a constant) at every other position, with its neighbours shown
    (or nothing shown), and {target name: (N, C)} that token and its two neighbours."""
    hidden = every_other(valid)
    context = model.context(model.with_mask_latent(tokens, hidden if show else valid), valid, text, None)   # (B, L, W)
    clip, position = torch.nonzero(hidden, as_tuple=True)
    features = torch.cat([context[clip, position], torch.ones(len(clip), 1)], dim=1).numpy()
    return features, {name: tokens[clip, position + offset].numpy() for name, offset in (("x(i)", 0), ("x(i-1)", -1), ("x(i+1)", 1))}


def context_read_out(model, train: tuple, test: tuple, penalty: float = 1.0) -> dict:
    """RMS a channel of ridge read-outs from the context vector, each (tokens, valid, text) of the
    training and test clips, with the neighbours shown and with nothing shown."""
    out = {}
    for show, shown in ((True, "true neighbours shown"), (False, "nothing shown")):
        train_features, train_targets = hidden_contexts(model, *train, show)
        test_features, test_targets = hidden_contexts(model, *test, show)
        gram = train_features.T @ train_features + penalty * np.eye(train_features.shape[1])
        for name, target in train_targets.items():
            errors = test_features @ np.linalg.solve(gram, train_features.T @ target) - test_targets[name]
            out[f"{name} from the context at i, {shown}"] = float(np.sqrt((errors ** 2).mean()))
    return out


def main() -> None:
    args = arguments(__doc__.split("\n\n")[0], action="append", required=True, help="a Stage 2 run folder (repeat for more)")
    start = time.perf_counter()
    scale, data, styled, text_encoder, clips = styled_setting(args)
    lengths = [f // 4 for f in styled.frames]
    text = text_encoder.encode(styled.texts)
    train_text = torch.stack([torch.from_numpy(c.text[0]) for c in data.style["train"]])   # each clip's first caption
    results = {"seed": scale.seed, "prompts": len(clips), "runs": {}}
    for run in args.run:
        model = pipeline.trained_vista(scale, run / "checkpoint.pt")[0]
        tokens, valid = true_tokens(model, clips, lengths)
        train_lengths = [min(len(c.motion) // 4, model.config.max_tokens) for c in data.style["train"]]
        train_tokens, train_valid = true_tokens(model, data.style["train"], train_lengths)
        train = [train_tokens[b, :n].numpy() for b, n in enumerate(train_lengths)]
        if "what the neighbours tell" not in results:   # the tokens are the Stage 1's: the same for runs that share it
            hidden = every_other(valid)
            tell = {f"weighted mean of the visible, slope {slope:g}": rms_error(windowed_mean(tokens, valid & ~hidden, slope),
                                                                                 tokens, hidden) for slope in SLOPES}
            test = [tokens[b, :n].numpy() for b, n in enumerate(lengths)]
            tell.update({f"linear map of the {name}": linear_map_error(make, train, test) for name, make in NEIGHBOUR_INPUTS.items()})
            tell["linear map of both neighbours (the ridge)"] = linear_map_error(lambda s: np.concatenate([s[:-2], s[2:]], 1), train, test)
            tell["zero (the normalised mean)"] = rms_error(torch.zeros_like(tokens), tokens, hidden)
            results["what the neighbours tell"] = tell
            print("what the neighbours tell, RMS a channel:", json.dumps(tell, indent=1), flush=True)
        ridge, style = neighbour_ridge(train), reference_tokens(model, styled.references)
        results["runs"][run.name] = {name: neighbour_use(model, tokens, valid, text, style, guidance,
                                                         torch.Generator().manual_seed(scale.seed), ridge)
                                     for name, guidance in GUIDANCE.items()}
        results["runs"][run.name]["context read-out"] = context_read_out(
            model, (train_tokens, train_valid, train_text), (tokens, valid, text))
        print(run.name, json.dumps(results["runs"][run.name], indent=1), flush=True)
    results["seconds"] = round(time.perf_counter() - start, 1)
    atomic_write_json(args.out, results)
    print(f"wrote {args.out} in {results['seconds']:.0f} s")


if __name__ == "__main__":
    main()
