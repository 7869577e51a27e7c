"""How a Stage 2 transformer learns to read a hidden token's neighbours, and what holds it back (docs/content_style.md §13).

    python scripts/neighbour_learning.py --scale small --run artifacts/small-seed0/runs/vista-aed7e81b \
        --run artifacts/small-seed0/runs/vista-7adb2c4f --out docs/content_style/neighbour-learning-small.json

On the styled setting's 96 clips with every other token hidden (skating.every_other), three measurements:
1. A learning curve: for every kept state of each run (snapshots/step-*.pt, state-*.pt, checkpoint.pt),
   the linear read-out of the hidden token from the transformer's context vector
   (neighbour_reads.context_read_out, fitted on the training clips).
2. The diffusion head's posterior mean beside its samples: K samples without guidance at temperature 1;
   one sample's squared error is b² + v (b the mean's error, v the spread) and the K samples' mean's
   b² + v / K, which solve for b and sqrt(v).
3. Proxies: a fresh transformer of the run's size, trained for --proxy-steps steps of 32 true-token
   clips with Stage 2's mask and corruption, either by a linear head's MSE on the masked tokens or
   by a fresh DiffMLP's diffusion loss (what Stage 2 trains it with), on content and style clips in
   turn or on content clips alone; the same read-out at every fifth of the steps.
Writes every figure to --out (JSON).
"""

from __future__ import annotations

import json
import re
import time

import numpy as np
import torch
from torch import nn

from minivista import pipeline
from minivista.atomic_io import atomic_write_json
from minivista.diffmlp import DiffMLP
from minivista.guidance import Guidance
from minivista.mar import MARTransformer, corrupt, training_mask
from minivista.skating import every_other, reference_tokens, rms_error, true_tokens
from neighbour_reads import context_read_out   # scripts/neighbour_reads.py: the same read-out
from skating import arguments, styled_setting  # scripts/skating.py: the same styled setting

SAMPLES = 8           # samples a hidden token for the posterior-mean estimate
PROXY_BATCH = 32      # clips a proxy step
PROXIES = {"MSE head, content and style clips": ("mse", ("content", "style")),
           "MSE head, content clips alone": ("mse", ("content",)),
           "diffusion loss (DiffMLP), content and style clips": ("diffusion", ("content", "style"))}


def kept_states(run) -> list:
    """(step, path) of every kept state of a run folder and its checkpoint, one a step, in order."""
    found = {int(re.findall(r"\d+", p.stem)[0]): p for p in [*run.glob("snapshots/step-*.pt"), *run.glob("state-*.pt")]}
    checkpoint = run / "checkpoint.pt"
    found.setdefault(int(torch.load(checkpoint, map_location="cpu", weights_only=False)["step"]), checkpoint)
    return sorted(found.items())


@torch.no_grad()
def posterior_mean_error(model, tokens, valid, text, style_token, seed: int) -> dict:
    """RMS a channel of one sample, of the mean of SAMPLES samples, and solved from them: the head's
    posterior mean's error b and its spread sqrt(v), every other token hidden, no guidance."""
    hidden = every_other(valid)
    samples = torch.stack([model.sample_positions(tokens, hidden, hidden, valid, text, style_token, Guidance("2way", 1.0),
                                                  generator=torch.Generator().manual_seed(seed + k)) for k in range(SAMPLES)])
    one = float(np.mean([rms_error(s, tokens, hidden) ** 2 for s in samples]))          # b² + v
    mean = rms_error(samples.mean(0), tokens, hidden) ** 2                               # b² + v / K
    spread = (one - mean) * SAMPLES / (SAMPLES - 1)
    return {"one sample": one ** 0.5, f"mean of {SAMPLES} samples": mean ** 0.5,
            "posterior mean (solved)": max(one - spread, 0.0) ** 0.5, "spread (solved)": spread ** 0.5}


class Proxy(nn.Module):
    """A fresh transformer with a head that reads its context: what `context_read_out` expects of a model."""

    def __init__(self, vista_config, head: str):
        super().__init__()
        self.mar = MARTransformer(vista_config.mar_config())
        self.head = nn.Linear(vista_config.mar_width, vista_config.token_dim) if head == "mse" else DiffMLP(vista_config.diffmlp_config())
        self.style_dim = vista_config.style_dim

    def context(self, tokens, valid, text, style_token):
        return self.mar(tokens, valid, text)

    def with_mask_latent(self, tokens, masked):
        return torch.where(masked[..., None], self.mar.mask_latent.expand_as(tokens), tokens)

    def loss(self, tokens, valid, text, generator):
        masked = training_mask(valid, generator)
        corrupted, _ = corrupt(tokens, masked, self.mar.mask_latent, generator)
        context = self.mar(corrupted, valid, text)                          # (B, L, W)
        if isinstance(self.head, nn.Linear):
            return (self.head(context) - tokens).pow(2).mean(-1)[masked].mean()
        rows = masked.nonzero(as_tuple=True)                                 # the null style: late fusion sees zeros
        return self.head(tokens[rows], context[rows], torch.zeros(len(rows[0]), self.style_dim), generator=generator)["loss"]


def train_proxy(vista_config, head: str, sets: dict, names: tuple, steps: int, read_out, seed: int) -> list:
    """[(step, loss, read-out of x(i) with its neighbours shown)] at every fifth of the steps."""
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    proxy = Proxy(vista_config, head)
    optimizer = torch.optim.AdamW(proxy.parameters(), lr=5e-4, weight_decay=0.0)    # Stage 2's small preset rate
    curve = []
    for step in range(1, steps + 1):
        tokens, valid, text = sets[names[step % len(names)]]
        rows = torch.randint(0, len(tokens), (PROXY_BATCH,), generator=generator)
        loss = proxy.loss(tokens[rows], valid[rows], text[rows], generator)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if step % max(steps // 5, 1) == 0:
            with torch.no_grad():
                curve.append({"step": step, "loss": float(loss), "x(i), true neighbours shown": read_out(proxy)})
            print(head, names, curve[-1], flush=True)
    return curve


def main() -> None:
    args = arguments(__doc__.split("\n\n")[0], {"--proxy-steps": {"type": int, "default": 1000, "help": "training steps a proxy (0: no proxies)"}},
                     action="append", required=True, help="a Stage 2 run folder (repeat for more)")
    start = time.perf_counter()
    scale, data, styled, text_encoder, clips = styled_setting(args)
    lengths = [f // 4 for f in styled.frames]
    text = text_encoder.encode(styled.texts)
    results = {"seed": scale.seed, "prompts": len(clips), "samples": SAMPLES, "runs": {}}
    for run in args.run:
        results["runs"][run.name] = {}
        for index, (step, path) in enumerate(kept_states(run)):
            model = pipeline.trained_vista(scale, path)[0]
            if index == 0:  # the tokens are the run's Stage 1's (frozen): the same for every kept state
                tokens, valid = true_tokens(model, clips, lengths)
                sets = training_sets(data, model)
            read = context_read_out(model, sets["style"], (tokens, valid, text))
            read.update(posterior_mean_error(model, tokens, valid, text, reference_tokens(model, styled.references), scale.seed))
            results["runs"][run.name][str(step)] = read
            print(run.name, step, json.dumps(read, indent=1), flush=True)

    if args.proxy_steps:
        results["proxies"] = proxies(model.config, sets, (tokens, valid, text), args.proxy_steps, scale.seed)
        results["proxy_steps"], results["proxy_batch"] = args.proxy_steps, PROXY_BATCH
    results["seconds"] = round(time.perf_counter() - start, 1)
    atomic_write_json(args.out, results)
    print(f"wrote {args.out} in {results['seconds']:.0f} s")


def training_sets(data, model) -> dict:
    """{"content", "style": (tokens, valid, each clip's first caption embedded)} of the training clips."""
    sets = {}
    for name in ("content", "style"):
        part = getattr(data, name)["train"]
        part_lengths = [min(len(c.motion) // 4, model.config.max_tokens) for c in part]
        sets[name] = (*true_tokens(model, part, part_lengths), torch.stack([torch.from_numpy(c.text[0]) for c in part]))
    return sets


def proxies(vista_config, sets: dict, test: tuple, steps: int, seed: int) -> dict:
    """{label: train_proxy's curve} of every proxy, on the training `sets` of the last run's Stage 1
    (the runs here share it), read on the `test` (tokens, valid, text)."""
    def read_out(proxy) -> float:
        return context_read_out(proxy, sets["style"], test)["x(i) from the context at i, true neighbours shown"]
    return {label: train_proxy(vista_config, head, sets, names, steps, read_out, seed) for label, (head, names) in PROXIES.items()}


if __name__ == "__main__":
    main()
