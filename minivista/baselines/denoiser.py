"""What the two baselines share: a transformer layer, the timestep embedding, the masked loss, the guided sampler.

Both SMooDi's prior (MLD's denoiser) and LoRA-MDM's (MDM's) are transformer encoders over a
sequence that starts with condition tokens (the timestep, the text, for LoRA-MDM the video prefix)
and goes on with the noisy motion (latent tokens for MLD, frames for MDM):

    [ time + text | prefix ... | x_t(1) ... x_t(L) ]  ──post-LN encoder layers──>  prediction at the x_t positions

Both use the post-LN layer of "Attention is all you need" (PyTorch's default `TransformerEncoderLayer`,
which MDM and MLD build on), written out here so that its attention has four separate linear maps
(query, key, value, out): LoRA-MDM puts its low-rank adapters on exactly those.

Sampling runs the shared ancestral sampler of `diffusion.py` with classifier-free guidance
(`guidance.py`), every branch of one step in one batched call. A network that predicts x̂_0 (MDM)
is turned into ε̂ at each step; guidance is linear, so blending x̂_0 or ε̂ gives the same step.
"""

from __future__ import annotations

import math
from typing import Callable

import torch
import torch.nn.functional as F
from einops import rearrange
from torch import nn

from ..atomic_io import described
from ..diffusion import X0_CLIP, DiffusionConfig, GaussianDiffusion
from ..guidance import Guidance, combine
from ..training import TrainConfig, load_checkpoint


def sinusoid(positions: torch.Tensor, width: int) -> torch.Tensor:
    """(N,) positions or timesteps -> (N, width): [cos(p ω_k), sin(p ω_k)], ω_k = 10000^(-k / (width/2))."""
    half = width // 2
    frequencies = torch.exp(-math.log(10000.0) * torch.arange(half, device=positions.device) / half)
    angles = positions.float()[:, None] * frequencies[None]
    return torch.cat([torch.cos(angles), torch.sin(angles)], dim=-1)


def text_gain(text_dim: int, unit_rms: bool) -> float:
    """The factor on the frozen text vector before a baseline's text map: sqrt(text_dim) under `unit_rms`.

    MiniLM's vector is unit-norm (components of RMS 1/sqrt(384)), where MDM and MLD read CLIP's,
    which is not normalised. Both priors add fixed-size codes to the text's image: MDM sums it with
    the timestep's embedding, MLD adds the position code (norm sqrt(width / 2)). In the trained small
    LoRA-MDM prior the text's image has norm 1.5 beside the timestep's 7.8 and the position's 8, so
    the text barely moves the condition (docs/baselines.md). Times sqrt(text_dim), the vector's
    components have unit RMS, the scale a Linear's default initialisation is made for.
    """
    return math.sqrt(text_dim) if unit_rms else 1.0


def described_baseline(config) -> dict:
    """A baseline's config as its runs record it; `text_unit_rms` (both) and `standardised_reference`
    (LoRA-MDM) came after the first runs and are left out when off, so those runs keep their folders
    and resume."""
    return described(config, tuple(name for name in ("text_unit_rms", "standardised_reference") if hasattr(config, name)))


class TimestepEmbedder(nn.Module):
    """t -> sinusoid -> Linear-SiLU-Linear (MDM's and MLD's timestep embedding)."""

    def __init__(self, width: int):
        super().__init__()
        self.width = width
        self.mlp = nn.Sequential(nn.Linear(width, width), nn.SiLU(), nn.Linear(width, width))

    def forward(self, t):                                                  # (N,) -> (N, W)
        return self.mlp(sinusoid(t, self.width))


class Attention(nn.Module):
    """Multi-head self-attention with separate query, key, value and out maps; padded keys are ignored."""

    def __init__(self, width: int, heads: int):
        super().__init__()
        if width % heads:
            raise ValueError(f"width {width} is not divisible by {heads} heads")
        self.heads = heads
        self.query, self.key, self.value, self.out = (nn.Linear(width, width) for _ in range(4))

    def forward(self, x, padding):                                         # (B, N, W), (B, N) True = padding
        q, k, v = (rearrange(f(x), "b n (h d) -> b h n d", h=self.heads) for f in (self.query, self.key, self.value))
        attended = F.scaled_dot_product_attention(q, k, v, attn_mask=~padding[:, None, None, :])
        return self.out(rearrange(attended, "b h n d -> b n (h d)"))       # (B, N, W)


class EncoderLayer(nn.Module):
    """Post-LN: x <- LN(x + Attention(x)); x <- LN(x + FF(x)), GELU, dropout on both residuals."""

    def __init__(self, width: int, heads: int, ff: int, dropout: float):
        super().__init__()
        self.attention = Attention(width, heads)
        self.ff = nn.Sequential(nn.Linear(width, ff), nn.GELU(), nn.Dropout(dropout), nn.Linear(ff, width))
        self.norm_attention, self.norm_ff = nn.LayerNorm(width), nn.LayerNorm(width)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x, padding):                                         # (B, N, W), (B, N)
        x = self.norm_attention(x + self.dropout(self.attention(x, padding)))
        return self.norm_ff(x + self.dropout(self.ff(x)))


def masked_mse(prediction, target, valid):
    """Mean squared error over the real positions only: (B, L, C), (B, L, C), valid (B, L)."""
    squared = ((prediction.float() - target.float()) ** 2).mean(-1)        # (B, L)
    return (squared * valid).sum() / valid.sum().clamp(min=1)


def condition_drop(batch: int, probability: float, generator: torch.Generator, device) -> torch.Tensor:
    """(B,) True where a row's condition is replaced by the null one (classifier-free guidance's training)."""
    return torch.rand(batch, generator=generator, device=device) < probability


def drop_text(batch: dict, probability: float, generator: torch.Generator) -> dict:
    """The batch with each row's text vector zeroed (the null text) with `probability`."""
    text = batch["text"]
    dropped = condition_drop(len(text), probability, generator, text.device)
    batch["text"] = torch.where(dropped[:, None], torch.zeros_like(text), text)
    return batch


def draw(clips: list, size: int, rng) -> list:
    """`size` clips drawn with replacement (a step's batch)."""
    return [clips[int(i)] for i in rng.integers(len(clips), size=size)]


def training_report(model: nn.Module, prior, adaptor) -> dict:
    """Seconds of each stage (their `Trainer`s) and the adapted model's trainable and frozen parameter counts."""
    return {"prior_seconds": prior.seconds, "adaptor_seconds": adaptor.seconds,
            "trainable_adaptor_parameters": sum(p.numel() for p in model.parameters() if p.requires_grad),
            "frozen_parameters": sum(p.numel() for p in model.parameters() if not p.requires_grad)}


def stored_config(state: dict, kind: str, config_class):
    """The config a baseline was trained with, rebuilt from its checkpoint (training settings are not needed to sample)."""
    stored = state["run_config"][kind]
    return config_class(**{**stored, "prior_train": TrainConfig(), "adaptor_train": TrainConfig(),
                           "diffusion": DiffusionConfig(**stored["diffusion"])})


def finished_state(path, kind: str, method: str) -> dict:
    """A baseline's adaptor checkpoint, refused unless it is one (its run config names `kind`) and it is finished."""
    state = load_checkpoint(path)
    if kind not in state["run_config"] or "prior" not in state["run_config"]:
        raise ValueError(f"{path} is not a {method} adaptor checkpoint: train one with python -m minivista evaluate --method {method}")
    if state["step"] < state["run_config"]["train"]["steps"]:
        raise ValueError(f"{path} stopped at step {state['step']} of {state['run_config']['train']['steps']}: run its training "
                         f"again to finish it (python -m minivista evaluate --method {method})")
    return state


@torch.no_grad()
def guided_sample(predict: Callable[[torch.Tensor, torch.Tensor, tuple], dict], guidance: Guidance, schedule: GaussianDiffusion,
                  shape: tuple, predicts_x0: bool, temperature: float = 1.0, generator: torch.Generator | None = None,
                  device="cpu") -> torch.Tensor:
    """Sample (B, L, C) with guidance. predict(x_t (B, L, C), t (B,), branches) -> {branch: prediction}
    evaluates every branch of the guidance at once; the blend is x̂_0 (predicts_x0) or ε̂. x̂_0 is
    clipped to ±X0_CLIP as in VISTA's sampler: unclipped, SMooDi's motions (on the cosine schedule)
    ended 144 m on average from their truths (docs/baselines.md)."""
    def epsilon(x_t, t):
        blended = combine(guidance, predict(x_t, t, guidance.branches))
        return schedule.epsilon_from_x0(x_t, t, blended) if predicts_x0 else blended
    # fp32 whatever the caller's autocast: bf16 made these small transformers 2-2.6x slower on this
    # repository's CPU (a forward of MDM's 192 x 160 frames 0.9 s against 1.8-2.0 s), unlike VISTA.
    with torch.autocast(torch.device(device).type, enabled=False):
        return schedule.sample(epsilon, shape, temperature, generator, device, X0_CLIP)


def valid_positions(lengths, device) -> torch.Tensor:
    """(B, max(lengths)) True at the real positions of each row."""
    lengths = torch.as_tensor(lengths, device=device)
    return torch.arange(int(lengths.max()), device=device)[None] < lengths[:, None]
