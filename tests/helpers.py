"""Tiny models and token clips that several test files share (not a test file itself)."""

import numpy as np
import torch

from minivista.diffmlp import DiffMLP, DiffMLPConfig
from minivista.diffusion import DiffusionConfig
from minivista.dualae import DualAE, DualAEConfig
from minivista.style_feature_classifier import StyleClassifier, StyleClassifierConfig
from minivista.tokens import TokenClip, collate
from minivista.vista import VISTA, VISTAConfig

DUALAE = DualAEConfig(width=32, latent_dim=16, video_width=32, video_dim=8, num_styles=3, style_token_dim=24)


VISTA_CONFIG = VISTAConfig(token_dim=16, text_dim=12, pooled_dim=32, style_dim=24, mar_width=32, mar_depth=1, mar_heads=2,
                           mlp_width=48, content_blocks=2, style_blocks=1, max_tokens=20, iterations=5,
                           diffusion=DiffusionConfig(train_steps=100, sample_steps=6))


def tiny_vista(seed=0, **overrides):
    torch.manual_seed(seed)
    config = VISTAConfig(**{**VISTA_CONFIG.__dict__, **overrides})
    return VISTA(config, DualAE(DUALAE))


def clips(count, seed=0, style=True):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        length = int(rng.integers(5, 15))
        base = np.sin(np.arange(length)[:, None] * 0.5 + k % 3).astype(np.float32)  # structured tokens
        out.append(TokenClip(f"c{k}", (base * np.ones((1, 16))).astype(np.float32), rng.standard_normal((4 * length, 67)).astype(np.float32),
                             ["a caption"], rng.standard_normal((2, 12)).astype(np.float32), k % 3 if style else -1,
                             rng.standard_normal(32).astype(np.float32) if style else None))
    return out


def classifier():
    torch.manual_seed(1)
    return StyleClassifier(StyleClassifierConfig(width=16, num_styles=3)).requires_grad_(False)


def batches(seed=0):
    rng = np.random.default_rng(seed)
    return {"content": collate(clips(6, seed, style=False), rng, "cpu"), "style": collate(clips(6, seed + 1), rng, "cpu"),
            "reference": collate(clips(6, seed + 2), rng, "cpu")}


def trained_like(seed=0):
    model = tiny_vista(seed)
    for p in list(model.mar.parameters()) + list(model.diffmlp.parameters()):
        torch.nn.init.normal_(p, std=0.05)
    return model.eval()


# a DualAE with a video branch, for Stage 1's tests, and a batch for it: motion, motion, video (B, 2, T/4, 24), style
STAGE1_CONFIG = DualAEConfig(width=32, latent_dim=16, video_dim=24, num_styles=5, style_token_dim=48)


def stage1_batch(frames=40, b=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(b, frames, 67, generator=g), torch.randn(b, frames, 67, generator=g),
            torch.randn(b, 2, frames // 4, 24, generator=g), torch.tensor([0, 3, 1])[:b])


def small_mlp(**kwargs):
    return DiffMLP(DiffMLPConfig(token_dim=6, context_dim=10, style_dim=5, width=32, content_blocks=2, style_blocks=2,
                                 diffusion=DiffusionConfig(train_steps=100, sample_steps=8), **kwargs))
