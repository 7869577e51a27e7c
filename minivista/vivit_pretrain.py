"""Self-supervised pretraining of the frozen ViViT backbone by masked-tubelet reconstruction.

Kinetics weights cannot be downloaded here, so the default backbone is made once, on our own
renders, without ever seeing a style or action label (as VideoMAE does, in the SimMIM form that
keeps the backbone unchanged):

    1. embed the clip into tubelet tokens, (B, N, D);
    2. tube masking: hide 75% of the spatial positions, the same ones at every time step, so a
       hidden tubelet cannot be copied from its neighbour in time; hidden tokens become a
       learned mask token;
    3. encode all tokens with the ViViT; a linear head predicts each hidden tubelet's pixels,
       normalised per tubelet (VideoMAE's target): loss = MSE on the hidden tubelets only.
"""

from __future__ import annotations

import numpy as np
import torch
from einops import rearrange
from torch import nn

from .vivit import ViViT, preprocess


class MaskedTubeletModel(nn.Module):
    def __init__(self, backbone: ViViT, mask_ratio: float = 0.75):
        super().__init__()
        self.backbone = backbone
        self.mask_ratio = mask_ratio
        c = backbone.config
        self.mask_token = nn.Parameter(torch.zeros(1, 1, c.width))
        self.pixel_head = nn.Linear(c.width, c.tubelet[0] * c.tubelet[1] * c.tubelet[2] * c.channels)

    def tube_mask(self, batch: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """(B, N) bool, True where hidden; one spatial mask per clip, repeated over time steps."""
        steps, rows, columns = self.backbone.config.grid
        positions = rows * columns
        hidden = int(round(self.mask_ratio * positions))
        order = torch.rand(batch, positions, generator=generator).argsort(dim=1)
        spatial = torch.zeros(batch, positions, dtype=torch.bool)
        spatial[torch.arange(batch)[:, None], order[:, :hidden]] = True
        return spatial[:, None, :].expand(batch, steps, positions).reshape(batch, -1)

    def targets(self, pixel_values: torch.Tensor) -> torch.Tensor:
        """Pixels of every tubelet, normalised per tubelet: (B, N, t*h*w*3)."""
        t, h, w = self.backbone.config.tubelet
        patches = rearrange(pixel_values, "b (T t) c (H h) (W w) -> b (T H W) (t h w c)", t=t, h=h, w=w)
        return (patches - patches.mean(-1, keepdim=True)) / (patches.std(-1, keepdim=True) + 1e-6)

    def forward(self, pixel_values: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        tokens = self.backbone.embed(pixel_values)                                  # (B, N, D)
        hidden = self.tube_mask(len(tokens), generator).to(tokens.device)           # (B, N)
        tokens = torch.where(hidden[..., None], self.mask_token.to(tokens.dtype), tokens)
        predicted = self.pixel_head(self.backbone.encode_tokens(tokens)[:, 1:])     # (B, N, P)
        error = (predicted - self.targets(pixel_values)).pow(2).mean(-1)            # (B, N)
        return (error * hidden).sum() / hidden.sum()


def random_windows(videos: list[np.ndarray], count: int, window: int, rng: np.random.Generator) -> torch.Tensor:
    """`count` random windows (count, window, H, W, 3) uint8 from clips given as (V, F, H, W, 3) arrays."""
    picks = []
    for _ in range(count):
        video = videos[int(rng.integers(len(videos)))]
        view = video[int(rng.integers(video.shape[0]))]
        start = int(rng.integers(0, max(view.shape[0] - window, 0) + 1))
        clip = view[start:start + window]
        if len(clip) < window:  # a short clip: hold its last frame
            clip = np.concatenate([clip, np.repeat(clip[-1:], window - len(clip), axis=0)])
        picks.append(clip)
    return torch.from_numpy(np.stack(picks))


def pretrain(backbone: ViViT, videos: list[np.ndarray], steps: int, batch_size: int = 32, lr: float = 1e-3,
             seed: int = 0, device: str = "cpu", progress: bool = False) -> list[float]:
    """Train `backbone` in place by masked-tubelet reconstruction; returns the loss history."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    generator = torch.Generator().manual_seed(seed)
    model = MaskedTubeletModel(backbone).to(device).train()
    optimizer = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=0.05, betas=(0.9, 0.95))
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimizer, max_lr=lr, total_steps=max(steps, 1), pct_start=0.1)
    history = []
    iterator = range(steps)
    if progress:
        from tqdm.auto import tqdm
        iterator = tqdm(iterator, desc="ViViT masked-tubelet pretraining")
    for _ in iterator:
        frames = random_windows(videos, batch_size, backbone.config.num_frames, rng)
        loss = model(preprocess(frames).to(device), generator)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
        schedule.step()
        history.append(float(loss.detach()))
    backbone.eval()
    for parameter in backbone.parameters():
        parameter.requires_grad_(False)
    return history
