"""The training-only style classifier: the frozen network behind Stage 2's style-feature losses.

A 1-D convolution stack over normalised motion features, mean-pooled over the valid frames into a
128-d style feature scaled to length sqrt(128) (so an MSE between two features is 2(1 − cos), of
order one whatever the clip), then a linear layer to the styles. It is trained once on the style set's
ground-truth motions and frozen; Stage 2's losses compare its *features* of generated and
reference motion (docs/background.md §5).

It is deliberately not the classifier that measures SRA: the public code scored style with the
network it trained against (docs/background.md §8), which rewards fooling that one network. The evaluation
classifier (`evaluators.py`) has another architecture and is trained separately.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from einops import rearrange
from torch import nn

from .atomic_io import atomic_torch_save
from .training import fit_classifier, load_checkpoint


@dataclass(frozen=True)
class StyleClassifierConfig:
    feature_dim: int = 67              # motion features per frame
    width: int = 128                   # channels, also the style feature's size
    num_styles: int = 10
    steps: int = 600                   # Adam steps of its one training run
    batch: int = 64                    # crops per step
    crop_frames: int = 64              # frames per training crop
    lr: float = 2e-3


class StyleClassifier(nn.Module):
    def __init__(self, config: StyleClassifierConfig):
        super().__init__()
        self.config = c = config
        self.net = nn.Sequential(
            nn.Conv1d(c.feature_dim, c.width, 5, padding=2), nn.GELU(),
            nn.Conv1d(c.width, c.width, 5, padding=4, dilation=2), nn.GELU(),
            nn.Conv1d(c.width, c.width, 5, padding=8, dilation=4), nn.GELU())
        self.head = nn.Linear(c.width, c.num_styles)

    def features(self, motion, valid=None):                               # (B, T, 67), (B, T) bool
        hidden = self.net(rearrange(motion, "b t f -> b f t"))                # (B, W, T)
        if valid is None:
            pooled = hidden.mean(-1)                                         # (B, W)
        else:
            weights = valid[:, None].float()
            pooled = (hidden * weights).sum(-1) / weights.sum(-1).clamp(min=1)
        return F.normalize(pooled, dim=-1) * self.config.width ** 0.5

    def forward(self, motion, valid=None):
        return self.head(self.features(motion, valid))                       # (B, num_styles) logits


def train_style_classifier(motions: list[np.ndarray], labels: list[int], config: StyleClassifierConfig,
                           path, seed: int = 0, device: str = "cpu") -> StyleClassifier:
    """Train on random crops of (T, 67) normalised motions, save atomically to `path`, return it frozen."""
    generator = np.random.default_rng(seed)
    torch.manual_seed(seed)
    model = StyleClassifier(config).to(device)
    labels_tensor = torch.tensor(labels)

    def batch_loss():
        picks = generator.integers(len(motions), size=config.batch)
        crops = []
        for index in picks:
            motion = motions[index]
            start = int(generator.integers(0, max(len(motion) - config.crop_frames, 0) + 1))
            crop = motion[start:start + config.crop_frames]
            if len(crop) < config.crop_frames:
                crop = np.concatenate([crop, np.repeat(crop[-1:], config.crop_frames - len(crop), axis=0)])
            crops.append(crop)
        logits = model(torch.from_numpy(np.stack(crops)).to(device))
        return F.cross_entropy(logits, labels_tensor[picks].to(device))
    fit_classifier(model, batch_loss, config.steps, config.lr)
    atomic_torch_save(path, {"config": asdict(config), "model": model.state_dict()})
    return model.eval().requires_grad_(False)


def load_style_classifier(path) -> StyleClassifier:
    state = load_checkpoint(path)
    model = StyleClassifier(StyleClassifierConfig(**state["config"]))
    model.load_state_dict(state["model"])
    return model.eval().requires_grad_(False)


@torch.no_grad()
def accuracy(model: StyleClassifier, motions: list[np.ndarray], labels: list[int], device: str = "cpu") -> float:
    """Top-1 on whole clips, one at a time (no padding)."""
    predicted = [int(model(torch.from_numpy(m)[None].to(device)).argmax()) for m in motions]
    return float(np.mean(np.array(predicted) == np.array(labels)))
