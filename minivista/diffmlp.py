"""The diffusion MLP (DiffMLP): a per-token denoiser conditioned on context and style, with its loss and sampler.

MAR's idea: the transformer says *what* goes at a masked position as a context vector z; a small
MLP models the distribution of the token there by diffusion. VISTA splits the MLP in two:

    x_t ─Linear─> [content block] x n_content ─> [Dual-AdaLN style block] x n_style ─> final layer ─> ε̂
                        ^ y = t_emb + Linear(z)        ^ y and the style token s (weights w_i)

Like MAR's `DiffLoss`, one module holds the network and the diffusion: `forward` is the training
loss (each token drawn `batch_multiplier` times, docs/background.md §3) and `sample` is the reverse
process, with classifier-free guidance from `guidance.py` inside every step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from einops import repeat
from torch import nn

from .adaln import ContentBlock, DualAdaLNBlock, FinalLayer, style_weights
from .diffusion import X0_CLIP, DiffusionConfig, GaussianDiffusion
from .guidance import Guidance, guided_epsilon


@dataclass(frozen=True)
class DiffMLPConfig:
    token_dim: int = 128               # C, the latent token being denoised
    context_dim: int = 256             # width of the transformer's context vectors z
    style_dim: int = 512               # the style token
    width: int = 512                   # channels of every block
    content_blocks: int = 4            # blocks that see only timestep + context
    style_blocks: int = 2              # Dual-AdaLN blocks that also see the style
    weight_schedule: bool = True       # w = linspace(0, 1) over the blocks (False: w = 1, the ablation)
    late_style: bool = True            # False: no style input here (style went through the transformer)
    batch_multiplier: int = 4          # (t, noise) draws per masked token and transformer pass
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)


class TimestepEmbedding(nn.Module):
    """Sinusoidal features of the (training) timestep, then an MLP (DiT)."""

    def __init__(self, width: int, frequencies: int = 256):
        super().__init__()
        self.frequencies = frequencies
        self.mlp = nn.Sequential(nn.Linear(frequencies, width), nn.SiLU(), nn.Linear(width, width))

    def forward(self, t):                                                    # (N,)
        half = self.frequencies // 2
        rates = torch.exp(-math.log(10000) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
        angles = t.float()[:, None] * rates[None]
        return self.mlp(torch.cat([angles.cos(), angles.sin()], dim=-1))    # (N, W)


class DiffMLPNet(nn.Module):
    """ε̂ = net(x_t, t, z, s) for N independent tokens."""

    def __init__(self, c: DiffMLPConfig):
        super().__init__()
        self.config = c
        self.input = nn.Linear(c.token_dim, c.width)
        self.time_embedding = TimestepEmbedding(c.width)
        self.context_embedding = nn.Linear(c.context_dim, c.width)
        style_blocks = c.style_blocks if c.late_style else 0
        content_blocks = c.content_blocks + (c.style_blocks - style_blocks)  # early fusion keeps the depth
        self.block_weights = style_weights(content_blocks, style_blocks, c.weight_schedule)
        self.blocks = nn.ModuleList([ContentBlock(c.width) for _ in range(content_blocks)]
                                    + [DualAdaLNBlock(c.width, c.style_dim, w) for w in self.block_weights])
        self.final = FinalLayer(c.width, c.token_dim, c.style_dim if c.late_style else None)

    def forward(self, x_t, t, context, style_token=None, style_index=None):  # (N, C), (N,), (N, Z), (N, S)
        """style_token (N, S) per row, or (B, S) distinct tokens with style_index (N,) (adaln.py)."""
        return self.denoise(x_t, t, self.fixed_condition(context, style_token, style_index))

    def fixed_condition(self, context, style_token=None, style_index=None) -> tuple:
        """What no diffusion step changes: Linear(z) (N, W) and each layer's style terms (adaln.py).

        A sampler computes it once for its 50 steps: at the small preset the two are a quarter of the
        head's multiply-adds a step (docs/stages.md)."""
        if self.config.late_style and style_token is None:
            raise ValueError("this DiffMLP routes style late: pass a style token (zeros for the null style)")
        style_terms = [layer.style_terms(style_token, style_index) for layer in (*self.blocks, self.final)]
        return self.context_embedding(context), style_terms

    def denoise(self, x_t, t, fixed: tuple):                                 # (N, C), (N,), fixed_condition's
        context_term, style_terms = fixed
        h = self.input(x_t)                                                  # (N, W)
        condition = self.time_embedding(t) + context_term                   # y = t_emb + Linear(z) (N, W)
        for block, terms in zip(self.blocks, style_terms):
            h = block.modulated(h, condition, terms)
        return self.final.modulated(h, condition, style_terms[-1])           # (N, C)


class DiffMLP(nn.Module):
    def __init__(self, config: DiffMLPConfig | None = None):
        super().__init__()
        self.config = c = config or DiffMLPConfig()
        self.net = DiffMLPNet(c)
        self.train_diffusion = GaussianDiffusion(c.diffusion)
        self.sample_diffusion = GaussianDiffusion(c.diffusion, respaced=True)

    def forward(self, target, context, style_token=None, weight=None, generator=None, style_index=None) -> dict:
        """Diffusion loss on tokens. target (N, C), context (N, Z), style (N, S) or (B, S) with
        style_index (N,), weight (N,) e.g. the mask.

        Returns `loss` (weighted mean MSE of ε) and `x0`, the one-step prediction of the first draw
        of every token, clipped to ±X0_CLIP, for the losses that need a clean token.
        """
        multiplier = self.config.batch_multiplier
        targets = repeat(target, "n c -> (m n) c", m=multiplier)
        contexts = repeat(context, "n z -> (m n) z", m=multiplier)
        if style_token is not None and style_index is None:  # one token per row
            style_index = torch.arange(len(style_token), device=style_token.device)
        # The tokens are not repeated: each of a row's draws points at the row's token (adaln.py).
        style_rows = repeat(style_index, "n -> (m n)", m=multiplier) if style_index is not None else None
        index, noise, x_t = self.train_diffusion.training_terms(targets, generator)
        epsilon = self.net(x_t, index, contexts, style_token, style_rows)
        per_token = (epsilon - noise).pow(2).mean(-1)                       # (M N,)
        weights = torch.ones(len(target), device=target.device) if weight is None else weight.float()
        weights = repeat(weights, "n -> (m n)", m=multiplier)
        loss = (per_token * weights).sum() / weights.sum().clamp(min=1)
        first = slice(0, len(target))
        x0 = self.train_diffusion.predict_x0(x_t[first], index[first], epsilon[first]).clamp(-X0_CLIP, X0_CLIP)
        return {"loss": loss, "x0": x0}

    def one_step_x0(self, target, context, style_token, min_alpha_bar: float = 0.1, generator=None, style_index=None):
        """Noise `target` to a level with ᾱ_t >= min_alpha_bar and predict x̂_0 in one step (the cycle pass).

        Restricting the level is the guard of docs/background.md §5: at ᾱ_t -> 0 the division by sqrt(ᾱ_t)
        turns ε̂'s error into an unbounded x̂_0.
        """
        diffusion = self.train_diffusion
        allowed = int((diffusion.alpha_bar >= min_alpha_bar).sum())
        index = torch.randint(0, allowed, (len(target),), device=target.device, generator=generator)
        noise = torch.randn(target.shape, device=target.device, dtype=target.dtype, generator=generator)
        x_t = diffusion.q_sample(target, index, noise)
        epsilon = self.net(x_t, index, context, style_token, style_index)
        return diffusion.predict_x0(x_t, index, epsilon).clamp(-X0_CLIP, X0_CLIP)

    @torch.no_grad()
    def sample(self, contexts: dict, style_token, guidance: Guidance, temperature: float = 1.0,
               generator=None, batched: bool = True):
        """Tokens (N, C) by DDPM over the respaced levels, guided by `guidance` at every step.

        contexts maps each branch's (text on, style on) to the transformer's (N, Z) output under it
        (`Guidance.branches`); style_token (N, S) is the reference's, zeros standing for the null style.
        """
        epsilon_fn = guided_epsilon(self.net, guidance, contexts, style_token, batched)
        first = next(iter(contexts.values()))
        shape = (first.shape[0], self.config.token_dim)
        return self.sample_diffusion.sample(epsilon_fn, shape, temperature, generator, first.device, X0_CLIP)
