"""ViViT model 1 (joint space-time attention), with Hugging Face weight loading.

A clip of F frames (F, H, W, 3) is cut into tubelets of t x h x w pixels by a Conv3d whose kernel
equals its stride, so each tubelet becomes one token; a CLS token is prepended, learned positions
added, and pre-LN transformer blocks attend over all tokens of all frames at once:

    tokens = [CLS; Conv3d(x)] + P                       (B, 1 + F/t * H/h * W/w, D)
    x = x + Attention(LN(x));   x = x + MLP(LN(x))      (tanh-GELU MLP, LayerNorm eps 1e-6)
    output = LN(x)

Tokens are ordered time-major (step, row, column), as Hugging Face's VivitModel orders them, so a
state dict of `google/vivit-b-16x2-kinetics400` loads as is (`load_hf_state_dict`). Pixels are
scaled x / 127.5 - 1 (the current hub preprocessor config gives [-3, 1], which is wrong).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from einops import rearrange
from torch import nn


@dataclass(frozen=True)
class ViViTConfig:
    image_size: int = 64                  # square frames, pixels
    num_frames: int = 16                  # frames per clip window
    tubelet: tuple = (2, 16, 16)          # (t, h, w) pixels per token
    channels: int = 3                     # RGB
    width: int = 128                      # token dimension D
    depth: int = 4                        # transformer blocks
    heads: int = 4                        # attention heads
    mlp_dim: int = 256                    # hidden size of each block's MLP
    layer_norm_eps: float = 1e-6          # as ViViT-B

    @property
    def grid(self) -> tuple[int, int, int]:
        """Tokens along (time, rows, columns)."""
        t, h, w = self.tubelet
        return self.num_frames // t, self.image_size // h, self.image_size // w

    @property
    def num_tokens(self) -> int:
        steps, rows, columns = self.grid
        return steps * rows * columns

    def __post_init__(self):
        t, h, w = self.tubelet
        if self.num_frames % t or self.image_size % h or self.image_size % w:
            raise ValueError(f"frames {self.num_frames} and size {self.image_size} must be multiples of the tubelet {self.tubelet}")
        if self.width % self.heads:
            raise ValueError(f"width {self.width} must be a multiple of heads {self.heads}")


PRESETS = {
    # The CPU default: 64x64 renders at 10 fps; one tubelet step spans 2 frames = 4 motion frames.
    # 16-pixel tubelets (128 tokens a window) run 5x faster on a CPU than 8-pixel ones (512 tokens).
    "tiny": ViViTConfig(),
    # The paper's ViViT-B/16x2 (google/vivit-b-16x2-kinetics400).
    "b16x2": ViViTConfig(image_size=224, num_frames=32, tubelet=(2, 16, 16), width=768, depth=12, heads=12, mlp_dim=3072),
}


def preprocess(frames: torch.Tensor) -> torch.Tensor:
    """uint8 or 0..255 frames (B, F, H, W, 3) -> float pixel values (B, F, 3, H, W) in [-1, 1]."""
    if frames.shape[-1] != 3 or frames.dim() != 5:
        raise ValueError(f"frames must be (B, F, H, W, 3), got {tuple(frames.shape)}")
    return rearrange(frames.float() / 127.5 - 1.0, "b f h w c -> b f c h w")


# ---------------------------------------------------------------------------------------------
# The model
# ---------------------------------------------------------------------------------------------

class Attention(nn.Module):
    def __init__(self, width: int, heads: int):
        super().__init__()
        self.heads = heads
        self.query, self.key, self.value = (nn.Linear(width, width) for _ in range(3))
        self.output = nn.Linear(width, width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:                      # (B, N, D)
        q, k, v = (rearrange(f(x), "b n (h d) -> b h n d", h=self.heads) for f in (self.query, self.key, self.value))
        attended = F.scaled_dot_product_attention(q, k, v)                   # softmax(q k^T / sqrt(d)) v
        return self.output(rearrange(attended, "b h n d -> b n (h d)"))


class Block(nn.Module):
    def __init__(self, config: ViViTConfig):
        super().__init__()
        self.norm_before = nn.LayerNorm(config.width, eps=config.layer_norm_eps)
        self.attention = Attention(config.width, config.heads)
        self.norm_after = nn.LayerNorm(config.width, eps=config.layer_norm_eps)
        self.fc1 = nn.Linear(config.width, config.mlp_dim)
        self.fc2 = nn.Linear(config.mlp_dim, config.width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.attention(self.norm_before(x))
        return x + self.fc2(F.gelu(self.fc1(self.norm_after(x)), approximate="tanh"))


class ViViT(nn.Module):
    def __init__(self, config: ViViTConfig | str = "tiny"):
        super().__init__()
        self.config = PRESETS[config] if isinstance(config, str) else config
        c = self.config
        self.tubelet_embedding = nn.Conv3d(c.channels, c.width, kernel_size=c.tubelet, stride=c.tubelet)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, c.width))
        self.position_embedding = nn.Parameter(torch.randn(1, 1 + c.num_tokens, c.width) * 0.02)
        self.blocks = nn.ModuleList(Block(c) for _ in range(c.depth))
        self.final_norm = nn.LayerNorm(c.width, eps=c.layer_norm_eps)

    def embed(self, pixel_values: torch.Tensor) -> torch.Tensor:
        """(B, F, 3, H, W) -> tubelet tokens (B, N, D), time-major."""
        expected = (self.config.num_frames, self.config.channels, self.config.image_size, self.config.image_size)
        if tuple(pixel_values.shape[1:]) != expected:
            raise ValueError(f"clip must be (B, {', '.join(map(str, expected))}) for this ViViT, got {tuple(pixel_values.shape)}; "
                             "render at the backbone's resolution and cut clips into windows of its frame count")
        tokens = self.tubelet_embedding(rearrange(pixel_values, "b f c h w -> b c f h w"))  # (B, D, F/t, H/h, W/w)
        return rearrange(tokens, "b d t h w -> b (t h w) d")

    def encode_tokens(self, tokens: torch.Tensor) -> torch.Tensor:
        """Tubelet tokens (B, N, D) -> last hidden state (B, 1 + N, D)."""
        x = torch.cat([self.cls_token.expand(len(tokens), -1, -1), tokens], dim=1) + self.position_embedding
        for block in self.blocks:
            x = block(x)
        return self.final_norm(x)

    def forward(self, pixel_values: torch.Tensor) -> torch.Tensor:
        """(B, F, 3, H, W) pixel values in [-1, 1] -> last hidden state (B, 1 + N, D), CLS first."""
        return self.encode_tokens(self.embed(pixel_values))

    def pooled_steps(self, pixel_values: torch.Tensor) -> torch.Tensor:
        """Drop CLS and mean-pool space: one D-vector per tubelet time step, (B, F/t, D)."""
        steps, rows, columns = self.config.grid
        hidden = self(pixel_values)[:, 1:]
        return rearrange(hidden, "b (t s) d -> b t s d", t=steps).mean(dim=2)

    # -----------------------------------------------------------------------------------------
    # Hugging Face weights
    # -----------------------------------------------------------------------------------------

    def load_hf_state_dict(self, state_dict: dict) -> None:
        """Load a `transformers.VivitModel` state dict: the hub's names (docs/background.md §7, transformers 4)
        or transformers 5's renamed ones; a `vivit.` prefix (VivitForVideoClassification) is dropped."""
        ours = {}
        for name, tensor in state_dict.items():
            name = name.removeprefix("vivit.")
            mapped = _hf_name_to_ours(name)
            if mapped is not None:
                ours[mapped] = tensor
        missing = sorted(set(self.state_dict()) - set(ours))
        if missing:
            raise ValueError(f"the state dict does not fit this ViViT: missing {missing[:5]}{' ...' if len(missing) > 5 else ''}; "
                             "check that the config (width, depth, tubelet, frames, size) matches the checkpoint")
        for name, tensor in ours.items():
            if tensor.shape != self.state_dict()[name].shape:
                raise ValueError(f"{name}: checkpoint shape {tuple(tensor.shape)} != model {tuple(self.state_dict()[name].shape)}")
        self.load_state_dict(ours)

    def parameter_count(self) -> int:
        return sum(p.numel() for p in self.parameters())


_HF_BLOCK_NAMES = {
    # transformers 4 and the hub checkpoint                # transformers 5
    "layernorm_before": "norm_before", "layernorm_after": "norm_after",
    "attention.attention.query": "attention.query", "attention.q_proj": "attention.query",
    "attention.attention.key": "attention.key", "attention.k_proj": "attention.key",
    "attention.attention.value": "attention.value", "attention.v_proj": "attention.value",
    "attention.output.dense": "attention.output", "attention.o_proj": "attention.output",
    "intermediate.dense": "fc1", "mlp.fc1": "fc1", "output.dense": "fc2", "mlp.fc2": "fc2",
}


def _hf_name_to_ours(name: str) -> str | None:
    fixed = {"embeddings.cls_token": "cls_token", "embeddings.position_embeddings": "position_embedding",
             "embeddings.patch_embeddings.projection.weight": "tubelet_embedding.weight",
             "embeddings.patch_embeddings.projection.bias": "tubelet_embedding.bias",
             "layernorm.weight": "final_norm.weight", "layernorm.bias": "final_norm.bias"}
    if name in fixed:
        return fixed[name]
    for prefix in ("encoder.layer.", "layers."):
        if name.startswith(prefix):
            index, rest = name[len(prefix):].split(".", 1)
            module, parameter = rest.rsplit(".", 1)
            if module in _HF_BLOCK_NAMES:
                return f"blocks.{index}.{_HF_BLOCK_NAMES[module]}.{parameter}"
    return None  # the pooler and the classifier head are not part of the backbone


def clip_windows(video: torch.Tensor, window: int) -> torch.Tensor:
    """(F, H, W, 3) -> (ceil(F / window), window, H, W, 3), the last window padded with its last frame."""
    count = math.ceil(video.shape[0] / window)
    padded = torch.cat([video, video[-1:].expand(count * window - video.shape[0], *video.shape[1:])])
    return rearrange(padded, "(n f) h w c -> n f h w c", f=window)
