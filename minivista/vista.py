"""VISTA: text drives content through the MARTransformer, the video's style token enters the DiffMLP.

    text ──frozen encoder──> (B, Dt) ─adaLN─> MARTransformer(masked tokens) ─> context z (B, L, W)
    style video ──frozen ViViT──> DualAE video encoder ─> concat(mean, std) ─> style MLP ─> s (B, 512)
    z, s ──> DiffMLP (content blocks, then Dual-AdaLN style blocks) ─> token x (B, L, C)
    tokens ──DualAE decoder (fine-tuned)──> motion features (B, 4L, 67)

Style routing `late` is the paper's: only the DiffMLP sees s. `early` (the ablation) adds s to the
transformer's adaLN condition instead, and the DiffMLP sees no style.

Tokens are the DualAE's motion latents, one per 4 frames, standardised per channel with the
training set's statistics (kept as buffers) so that the diffusion's unit-variance noise matches them.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import torch
from einops import rearrange
from torch import nn

from .diffmlp import DiffMLP, DiffMLPConfig
from .diffusion import DiffusionConfig
from .dualae import DOWNSAMPLE, PAPER_DUALAE, DualAE
from .guidance import Guidance
from .mar import MARConfig, MARTransformer, iterative_unmask


@dataclass(frozen=True)
class VISTAConfig:
    token_dim: int = 128               # C, the DualAE latent per token (4 frames)
    text_dim: int = 384                # the frozen text encoder's output
    pooled_dim: int = 256              # the DualAE's pooled video latent (2C for mean+std)
    style_dim: int = 512               # the style token
    style_routing: str = "late"        # "late" (Dual-AdaLN, the paper) or "early" (transformer adaLN)
    mar_width: int = 256               # transformer width = context width
    mar_depth: int = 2                 # transformer blocks
    mar_heads: int = 4                 # attention heads
    attention_bias: str = "none"       # "alibi": a per-head distance penalty on attention (mar.alibi_bias)
    mlp_width: int = 384               # DiffMLP width
    content_blocks: int = 4            # DiffMLP blocks before the style blocks
    style_blocks: int = 2              # Dual-AdaLN blocks
    weight_schedule: bool = True       # block-wise linear style weight (False: w = 1, the ablation)
    batch_multiplier: int = 4          # diffusion draws per masked token
    max_tokens: int = 50               # longest sequence in tokens (200 frames)
    iterations: int = 18               # unmasking iterations at sampling
    sample_policy: str = "mar"         # "mar" (sample newly revealed) or "mardm" (all still masked)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)

    def __post_init__(self):
        if self.style_routing not in ("late", "early"):
            raise ValueError(f"style_routing must be 'late' or 'early', got {self.style_routing!r}")

    def mar_config(self) -> MARConfig:
        return MARConfig(token_dim=self.token_dim, width=self.mar_width, depth=self.mar_depth, heads=self.mar_heads,
                         condition_dim=self.text_dim, style_dim=self.style_dim if self.style_routing == "early" else 0,
                         max_tokens=self.max_tokens, attention_bias=self.attention_bias)

    def diffmlp_config(self) -> DiffMLPConfig:
        return DiffMLPConfig(token_dim=self.token_dim, context_dim=self.mar_width, style_dim=self.style_dim,
                             width=self.mlp_width, content_blocks=self.content_blocks, style_blocks=self.style_blocks,
                             weight_schedule=self.weight_schedule, late_style=self.style_routing == "late",
                             batch_multiplier=self.batch_multiplier, diffusion=self.diffusion)


VISTA_PRESETS = {
    "ci": VISTAConfig(mar_width=64, mar_depth=1, mar_heads=2, mlp_width=96, content_blocks=2, style_blocks=1,
                      iterations=6, diffusion=DiffusionConfig(sample_steps=10)),
    "small": VISTAConfig(),
    # docs/background.md §3: 1 transformer layer of width 1024; DiffMLP 1792 wide, 16 content + 8 style blocks;
    # CLIP's 512-d text; a DualAE of width 512 (its latent 512, pooled 1024).
    "paper": VISTAConfig(token_dim=512, text_dim=512, pooled_dim=1024, mar_width=1024, mar_depth=1, mar_heads=16,
                         mlp_width=1792, content_blocks=16, style_blocks=8),
}


class VISTA(nn.Module):
    def __init__(self, config: VISTAConfig, dualae: DualAE, latent_mean=None, latent_std=None):
        super().__init__()
        self.config = c = config
        if dualae.config.latent_dim != c.token_dim or dualae.config.style_token_dim != c.style_dim:
            raise ValueError(f"the DualAE's latent ({dualae.config.latent_dim}) and style token "
                             f"({dualae.config.style_token_dim}) must match token_dim={c.token_dim}, style_dim={c.style_dim}")
        self.dualae = dualae
        # Stage 1's encoders stay frozen; its decoder is fine-tuned on generated tokens (docs/background.md §5).
        dualae.requires_grad_(False)
        dualae.decoder.requires_grad_(True)
        self.style_mlp = copy.deepcopy(dualae.style_mlp).requires_grad_(True)  # starts from Stage 1's
        self.mar = MARTransformer(c.mar_config())
        self.diffmlp = DiffMLP(c.diffmlp_config())
        self.register_buffer("latent_mean", torch.zeros(c.token_dim) if latent_mean is None else torch.as_tensor(latent_mean).float())
        self.register_buffer("latent_std", torch.ones(c.token_dim) if latent_std is None else torch.as_tensor(latent_std).float())

    # ---------------------------------------------------------------------------------------------
    # Between the DualAE's spaces and the token space
    # ---------------------------------------------------------------------------------------------

    @torch.no_grad()
    def encode_motion(self, motion):                                      # (B, T, 67) normalised features
        latent = self.dualae.encode_motion(motion)                           # (B, C, T/4)
        return (rearrange(latent, "b c l -> b l c") - self.latent_mean) / self.latent_std  # (B, L, C)

    @torch.no_grad()
    def pooled_video(self, video_features):                               # (B, 2, S, D) frozen ViViT steps
        return self.dualae.pool(self.dualae.encode_video(video_features))  # (B, 2C)

    def style_token(self, pooled_video):                                   # (B, 2C) -> (B, S)
        return self.style_mlp(pooled_video)

    def latent(self, tokens):                                              # (B, L, C) -> (B, C, L) DualAE latents
        return rearrange(tokens * self.latent_std + self.latent_mean, "b l c -> b c l")

    def decode(self, tokens):                                              # (B, L, C) -> (B, 4L, 67)
        return self.dualae.decode(self.latent(tokens))

    def context(self, tokens, valid, text, style_token, maps: list | None = None):
        """Context vectors (B, L, W); the style reaches the transformer only under early routing.
        `maps`, where given, receives each block's attention weights (mar.MARTransformer)."""
        return self.mar(tokens, valid, text, style_token if self.config.style_routing == "early" else None, maps)

    def with_mask_latent(self, tokens, masked):
        return torch.where(masked[..., None], self.mar.mask_latent.expand_as(tokens), tokens)

    # ---------------------------------------------------------------------------------------------
    # Sampling
    # ---------------------------------------------------------------------------------------------

    @torch.no_grad()
    def sample_positions(self, tokens, masked, wanted, valid, text, style_token, guidance: Guidance,
                         temperature: float = 1.0, generator=None, batched: bool = True):
        """Tokens (B, L, C) sampled at the `wanted` positions (zero elsewhere), reading `tokens` where
        not `masked` and the mask latent where masked: one step of the unmasking loop."""
        branches = guidance.branches
        null_text, null_style = torch.zeros_like(text), torch.zeros_like(style_token)
        tokens = self.with_mask_latent(tokens, masked)
        # One transformer batch for every branch's condition (late routing: text or null text).
        texts = torch.cat([text if b[0] else null_text for b in branches])
        styles = torch.cat([style_token if b[1] else null_style for b in branches])
        count = len(branches)
        contexts = self.context(tokens.repeat(count, 1, 1), valid.repeat(count, 1), texts, styles).chunk(count)
        rows = wanted.nonzero(as_tuple=True)                                 # the tokens to sample
        per_branch = {b: contexts[k][rows] for k, b in enumerate(branches)}
        sampled = self.diffmlp.sample(per_branch, style_token[rows[0]], guidance, temperature, generator, batched)
        out = torch.zeros_like(tokens)
        out[rows] = sampled
        return out

    @torch.no_grad()
    def sample_tokens(self, text, style_token, lengths, guidance: Guidance, temperature: float = 1.0,
                      generator=None, batched: bool = True, iterations: int | None = None, policy: str | None = None,
                      trace: list | None = None):
        """Tokens (B, max(lengths), C): text (B, Dt), style_token (B, S) (zeros: no style), lengths in tokens;
        `trace` as mar.iterative_unmask's."""
        c = self.config
        lengths = torch.as_tensor(lengths, device=text.device)
        if lengths.min() < 1 or lengths.max() > c.max_tokens:
            raise ValueError(f"lengths must be 1..{c.max_tokens} tokens ({DOWNSAMPLE} frames each), got {lengths.tolist()}")
        valid = torch.arange(int(lengths.max()), device=text.device)[None] < lengths[:, None]   # (B, L)

        def sample_at(tokens, masked, wanted):
            return self.sample_positions(tokens, masked, wanted, valid, text, style_token, guidance, temperature, generator,
                                         batched)
        return iterative_unmask(sample_at, valid, c.token_dim, iterations or c.iterations, policy or c.sample_policy, generator,
                                trace)

    @torch.no_grad()
    def generate(self, text, style_token, lengths, guidance: Guidance, temperature: float = 1.0, generator=None,
                 batched: bool = True) -> list[torch.Tensor]:
        """Normalised motion features, one (4 · length, 67) tensor per prompt."""
        tokens = self.sample_tokens(text, style_token, lengths, guidance, temperature, generator, batched)
        return self.dualae.decode_each(self.latent(tokens), torch.as_tensor(lengths).tolist())  # each alone: no batch-mate reaches it


def build_paper_vista() -> VISTA:
    """The paper's sizes, for counting (instantiate under torch.device('meta'): nothing is allocated)."""
    config = VISTA_PRESETS["paper"]
    return VISTA(config, DualAE(PAPER_DUALAE))
