"""Adaptive LayerNorm blocks: the content block and VISTA's Dual-AdaLN style block.

A condition vector y (diffusion timestep + the transformer's context) regresses, per block,

    (shift, scale, gate) = Linear(SiLU(y)),     h = MLP(modulate(LN(x), shift, scale)),
    x <- x + gate · h,                          modulate(x, shift, scale) = x · (1 + scale) + shift

with the Linear zero-initialised, so every block starts as the identity (adaLN-Zero, DiT).

Dual-AdaLN (docs/background.md §3) adds a second modulation from the style token s, also zero-initialised,
(shift_s, scale_s, gate_s) = Linear(s), merged with a block weight w:

    shift = shift + w · shift_s          (additive)
    gate  = gate  + w · gate_s           (additive)
    scale = scale · 2σ(w · scale_s)      (bounded multiplicative: within (0, 2)·scale, 1 at init)

so at initialisation the output does not depend on the style token at all, and a trained style can
at most double or remove the content's scale, never flip its sign.

A clip's tokens share one style token, so a caller may pass the B distinct tokens (B, S) with
`style_index` (N,), each row's token: the style modulations are then computed once per token and
gathered, instead of once per row (during training a clip has about 100 rows: its masked tokens,
each drawn 4 times). The style terms do not depend on the diffusion step either, so each block
splits them off (`style_terms`) from the step's own work (`modulated`): a sampler computes them once
for all its steps (diffmlp.py).

The weight schedule: w = linspace(0, 1, n_blocks) over the whole stack of blocks, content blocks
first. Only the style blocks read their w, so style enters late and grows with depth; the final
layer uses w = 1. `schedule=False` (the ablation) gives every style block w = 1.
"""

from __future__ import annotations

import torch
from torch import nn


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x * (1 + scale) + shift


def per_row(modulation: torch.Tensor, style_index: torch.Tensor | None) -> torch.Tensor:
    """(B, K) modulations of distinct style tokens -> (N, K) rows; None: they are per row already."""
    return modulation if style_index is None else modulation[style_index]


def zero_linear(in_features: int, out_features: int) -> nn.Linear:
    layer = nn.Linear(in_features, out_features)
    nn.init.zeros_(layer.weight)
    nn.init.zeros_(layer.bias)
    return layer


def style_weights(content_blocks: int, style_blocks: int, schedule: bool = True) -> list[float]:
    """w of each style block: its place in linspace(0, 1) over all blocks (or 1 without the schedule)."""
    total = content_blocks + style_blocks
    if not schedule:
        return [1.0] * style_blocks
    if total == 1:
        return [1.0] * style_blocks
    return [index / (total - 1) for index in range(content_blocks, total)]


class ContentBlock(nn.Module):
    """x + gate · MLP(modulate(LN(x), shift, scale)), (shift, scale, gate) from the condition."""

    def __init__(self, width: int):
        super().__init__()
        self.norm = nn.LayerNorm(width, eps=1e-6)
        self.mlp = nn.Sequential(nn.Linear(width, width), nn.SiLU(), nn.Linear(width, width))
        self.modulation = nn.Sequential(nn.SiLU(), zero_linear(width, 3 * width))

    def content_modulation(self, condition):                              # (N, W) -> 3 x (N, W)
        return self.modulation(condition).chunk(3, dim=-1)

    def residual(self, x, shift, scale, gate):
        return x + gate * self.mlp(modulate(self.norm(x), shift, scale))

    def style_terms(self, style_token=None, style_index=None):
        return None                                                       # a content block reads no style

    def modulated(self, x, condition, style_terms=None):                  # (N, W), (N, W)
        return self.residual(x, *self.content_modulation(condition))

    def forward(self, x, condition, style_token=None, style_index=None):
        return self.modulated(x, condition, self.style_terms(style_token, style_index))


class DualAdaLNBlock(ContentBlock):
    """A content block whose (shift, scale, gate) are also moved by the style token, with weight w."""

    def __init__(self, width: int, style_dim: int, weight: float):
        super().__init__(width)
        self.weight = weight
        self.style_modulation = zero_linear(style_dim, 3 * width)

    def style_terms(self, style_token, style_index=None):                # (N or B, S), (N,) -> 3 x (N, W)
        return per_row(self.style_modulation(style_token), style_index).chunk(3, dim=-1)

    def modulated(self, x, condition, style_terms):                       # (N, W), (N, W), 3 x (N, W)
        shift, scale, gate = self.content_modulation(condition)
        shift_s, scale_s, gate_s = style_terms
        w = self.weight
        return self.residual(x, shift + w * shift_s, scale * 2 * torch.sigmoid(w * scale_s), gate + w * gate_s)


class FinalLayer(nn.Module):
    """No-affine LayerNorm, modulate by (shift, scale) from the condition and the style (w = 1), Linear."""

    def __init__(self, width: int, out_features: int, style_dim: int | None):
        super().__init__()
        self.norm = nn.LayerNorm(width, elementwise_affine=False, eps=1e-6)
        self.modulation = nn.Sequential(nn.SiLU(), zero_linear(width, 2 * width))
        self.style_modulation = zero_linear(style_dim, 2 * width) if style_dim else None
        self.linear = zero_linear(width, out_features)

    def style_terms(self, style_token=None, style_index=None):           # -> 2 x (N, W), or None without style
        if self.style_modulation is None:
            return None
        return per_row(self.style_modulation(style_token), style_index).chunk(2, dim=-1)

    def modulated(self, x, condition, style_terms=None):
        shift, scale = self.modulation(condition).chunk(2, dim=-1)
        if style_terms is not None:
            shift_s, scale_s = style_terms
            shift, scale = shift + shift_s, scale * 2 * torch.sigmoid(scale_s)
        return self.linear(modulate(self.norm(x), shift, scale))

    def forward(self, x, condition, style_token=None, style_index=None):
        return self.modulated(x, condition, self.style_terms(style_token, style_index))
