"""The masked autoregressive transformer (MAR / MARDM): context vectors for masked latent tokens.

Training: a random fraction r = cos(π/2 · u), u ~ U(0, 1), of a clip's tokens is masked (at least
one); of those, 10% are replaced by random latents, 88% by a learned mask latent and 2% kept as
they are (docs/background.md §3). The transformer reads the corrupted sequence with bidirectional attention
(padding keys masked out), text entering every block through adaLN-Zero (never as a token), and
returns a context vector z per position; the DiffMLP's loss is taken where tokens were masked.

Sampling: start fully masked and reveal tokens in a random order over `iterations` steps, leaving
round(cos(π/2 · k / iterations) · L) masked after step k. Two policies:
    "mar"    sample only the tokens revealed at this step (MAR; the default: the others would be
             thrown away, so this is the same procedure at a fraction of the DiffMLP cost)
    "mardm"  sample every still-masked token, keep the revealed ones (MARDM's code)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import torch
import torch.nn.functional as F
from einops import rearrange
from torch import nn

from .adaln import modulate, zero_linear

RANDOM_FRACTION, MASK_FRACTION = 0.10, 0.88  # of masked tokens; the remaining 2% are kept


@dataclass(frozen=True)
class MARConfig:
    token_dim: int = 128               # C, the DualAE latent per token
    width: int = 256                   # transformer width, also the context vectors' width
    depth: int = 2                     # transformer blocks
    heads: int = 4                     # attention heads
    mlp_ratio: float = 4.0             # MLP hidden width / width
    condition_dim: int = 384           # the text embedding (MiniLM 384, CLIP 512)
    style_dim: int = 0                 # > 0 only for early fusion: the style token also enters adaLN
    max_tokens: int = 64               # longest sequence (positions are sinusoidal, so only a check)
    attention_bias: str = "none"       # "none", or "alibi": each head's scores less slope · |i - j| (locality)

    def __post_init__(self):
        if self.attention_bias not in ("none", "alibi"):
            raise ValueError(f"attention_bias must be 'none' or 'alibi', got {self.attention_bias!r}")


def sinusoidal_positions(length: int, width: int, device=None) -> torch.Tensor:
    position = torch.arange(length, device=device, dtype=torch.float32)[:, None]
    rates = torch.exp(-math.log(10000) * torch.arange(0, width, 2, device=device, dtype=torch.float32) / width)
    table = torch.zeros(length, width, device=device)
    table[:, 0::2] = torch.sin(position * rates)
    table[:, 1::2] = torch.cos(position * rates)
    return table                                                             # (L, W)


def alibi_bias(length: int, heads: int, device=None) -> torch.Tensor:
    """(heads, L, L) of -m_h · |i - j|, with ALiBi's slopes m_h = 2^(-8 h / heads), h = 1..heads (Press
    et al., 2022), made symmetric for bidirectional attention. With 4 heads the slopes are 1/4 ... 1/256:
    the steepest head's weight halves every 2.8 tokens, the shallowest's every 180. Why an option
    (docs/content_style.md §12): without it the trained attention is near uniform; with it the heads
    look nearer, yet the generator reads its neighbours as little, so it stays off by default."""
    slopes = 2.0 ** (-8.0 * torch.arange(1, heads + 1, device=device, dtype=torch.float32) / heads)
    position = torch.arange(length, device=device, dtype=torch.float32)
    distance = (position[:, None] - position[None]).abs()                    # (L, L)
    return -slopes[:, None, None] * distance                                 # (heads, L, L)


class AdaLNTransformerBlock(nn.Module):
    """DiT block: x + gate · Attn(modulate(LN(x))), x + gate · MLP(modulate(LN(x))), all from the condition."""

    def __init__(self, c: MARConfig):
        super().__init__()
        self.heads = c.heads
        self.norm_attention = nn.LayerNorm(c.width, elementwise_affine=False, eps=1e-6)
        self.qkv = nn.Linear(c.width, 3 * c.width)
        self.attention_out = nn.Linear(c.width, c.width)
        self.norm_mlp = nn.LayerNorm(c.width, elementwise_affine=False, eps=1e-6)
        hidden = int(c.width * c.mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(c.width, hidden), nn.GELU(approximate="tanh"), nn.Linear(hidden, c.width))
        self.modulation = nn.Sequential(nn.SiLU(), zero_linear(c.width, 6 * c.width))

    def forward(self, x, condition, attend, maps: list | None = None):     # (B, L, W), (B, W), (B, 1, 1, L) or (B, H, L, L)
        """`attend`: the keys each query may read (bool), or an additive score bias with -inf at padding
        (float). `maps`, where given, receives this block's attention weights (B, heads, L, L)."""
        shift_a, scale_a, gate_a, shift_m, scale_m, gate_m = self.modulation(condition)[:, None].chunk(6, dim=-1)
        q, k, v = rearrange(self.qkv(modulate(self.norm_attention(x), shift_a, scale_a)),
                            "b l (three h d) -> three b h l d", three=3, h=self.heads)
        attended = F.scaled_dot_product_attention(q, k, v, attn_mask=attend)
        if maps is not None:  # the same softmax(q k^T / sqrt(d) + bias) that the fused kernel applies
            scores = (q @ k.transpose(-1, -2)) / math.sqrt(q.shape[-1])
            scores = scores.masked_fill(~attend, float("-inf")) if attend.dtype == torch.bool else scores + attend
            maps.append(scores.softmax(dim=-1))
        x = x + gate_a * self.attention_out(rearrange(attended, "b h l d -> b l (h d)"))
        return x + gate_m * self.mlp(modulate(self.norm_mlp(x), shift_m, scale_m))


class MARTransformer(nn.Module):
    def __init__(self, config: MARConfig | None = None):
        super().__init__()
        self.config = c = config or MARConfig()
        self.mask_latent = nn.Parameter(torch.zeros(c.token_dim))
        nn.init.normal_(self.mask_latent, std=0.02)
        self.input = nn.Linear(c.token_dim, c.width)
        self.condition = nn.Linear(c.condition_dim, c.width)
        self.style_condition = nn.Linear(c.style_dim, c.width) if c.style_dim else None
        self.blocks = nn.ModuleList(AdaLNTransformerBlock(c) for _ in range(c.depth))
        self.norm = nn.LayerNorm(c.width, eps=1e-6)

    def forward(self, tokens, valid, text, style_token=None, maps: list | None = None):  # (B, L, C), (B, L) bool, (B, Dt), (B, S)
        """Context vectors (B, L, W). `tokens` already carry the mask (see `corrupt`); `maps`, where
        given, receives every block's attention weights (B, heads, L, L), first block first."""
        batch, length, _ = tokens.shape
        if length > self.config.max_tokens:
            raise ValueError(f"{length} tokens exceed max_tokens={self.config.max_tokens}")
        if text.shape != (batch, self.config.condition_dim):
            raise ValueError(f"text must be (B, {self.config.condition_dim}), got {tuple(text.shape)}")
        condition = self.condition(text)                                     # (B, W)
        if self.style_condition is not None:
            if style_token is None:
                raise ValueError("this transformer routes style early: pass a style token (zeros for null)")
            condition = condition + self.style_condition(style_token)
        x = self.input(tokens) + sinusoidal_positions(length, self.config.width, tokens.device)
        attend = (valid | ~valid.any(dim=1, keepdim=True))[:, None, None, :]  # (B, 1, 1, L); all padding: NaN
        if self.config.attention_bias == "alibi":
            bias = alibi_bias(length, self.config.heads, tokens.device)       # (H, L, L)
            attend = bias[None].masked_fill(~attend, float("-inf"))          # (B, H, L, L)
        for block in self.blocks:
            x = block(x, condition, attend, maps)
        return self.norm(x)                                                  # (B, L, W)


# ---------------------------------------------------------------------------------------------
# Training mask policy
# ---------------------------------------------------------------------------------------------

def training_mask(valid: torch.Tensor, generator=None) -> torch.Tensor:
    """(B, L) bool of masked positions: ratio cos(π/2 · u) of each clip's valid tokens, at least one."""
    batch, length = valid.shape
    lengths = valid.sum(1)
    u = torch.rand(batch, generator=generator, device=valid.device)
    counts = torch.ceil(torch.cos(math.pi / 2 * u) * lengths).long().clamp(min=1)
    scores = torch.rand(batch, length, generator=generator, device=valid.device).masked_fill(~valid, 2.0)
    ranks = scores.argsort(dim=1).argsort(dim=1)  # random order of the valid positions, padding last
    return (ranks < counts[:, None]) & valid


def corrupt(tokens, masked, mask_latent, generator=None):
    """Masked tokens: 10% random latents, 88% the mask latent, 2% unchanged. Returns (tokens, kind)."""
    draw = torch.rand(masked.shape, generator=generator, device=tokens.device)
    random = masked & (draw < RANDOM_FRACTION)
    mask = masked & (draw >= RANDOM_FRACTION) & (draw < RANDOM_FRACTION + MASK_FRACTION)
    noise = torch.randn(tokens.shape, generator=generator, device=tokens.device)
    out = torch.where(random[..., None], noise, tokens)
    out = torch.where(mask[..., None], mask_latent.to(tokens.dtype).expand_as(tokens), out)
    return out, {"random": random, "mask": mask, "kept": masked & ~random & ~mask}


# ---------------------------------------------------------------------------------------------
# Iterative unmasking
# ---------------------------------------------------------------------------------------------

def masked_after(length: int, iterations: int) -> list[int]:
    """Tokens still masked after each of the iterations: round(cos(π/2 · k / n) · L), k = 1..n, ending at 0."""
    counts = [round(math.cos(math.pi / 2 * k / iterations) * length) for k in range(1, iterations + 1)]
    counts[-1] = 0
    return counts


def iterative_unmask(sample_tokens: Callable, valid: torch.Tensor, token_dim: int, iterations: int = 18,
                     policy: str = "mar", generator=None, trace: list | None = None) -> torch.Tensor:
    """Fill every valid position of a (B, L) sequence with a sampled token.

    sample_tokens(tokens (B, L, C), masked (B, L), wanted (B, L)) -> (B, L, C), the sampled tokens at
    `wanted` positions (others ignored); `tokens` are zero wherever `masked` (the callback puts
    the mask latent there). A `trace` list receives one dict a step that revealed tokens: the
    positions sampled ("wanted") and revealed ("newly"), the samples, and the tokens after the step.
    """
    if policy not in ("mar", "mardm"):
        raise ValueError(f"policy must be 'mar' or 'mardm', got {policy!r}")
    batch, length = valid.shape
    device = valid.device
    tokens = torch.zeros(batch, length, token_dim, device=device)
    masked = valid.clone()
    scores = torch.rand(batch, length, generator=generator, device=device).masked_fill(~valid, 2.0)
    reveal_rank = scores.argsort(dim=1).argsort(dim=1)   # the order tokens are revealed in
    lengths = valid.sum(1)
    schedule = torch.tensor([masked_after(n, iterations) for n in lengths.tolist()], device=device)  # (B, iterations)
    revealed_by_then = lengths[:, None] - schedule                     # (B, iterations) tokens revealed after step k
    for k in range(iterations):
        # positions revealed at this step: the next ones in the reveal order, up to revealed_by_then[:, k]
        revealed_by_now = revealed_by_then[:, k:k + 1]
        newly = masked & (reveal_rank < revealed_by_now)
        if not newly.any():
            continue
        wanted = newly if policy == "mar" else masked
        sampled = sample_tokens(tokens, masked, wanted)
        tokens = torch.where(newly[..., None], sampled, tokens)
        masked = masked & ~newly
        if trace is not None:
            trace.append({"step": k, "wanted": wanted, "newly": newly, "sampled": sampled, "tokens": tokens})
    return tokens
