"""The evaluation networks: a text–motion contrastive evaluator and the independent SRA style classifier.

Both are trained once, on ground truth only, and cached under a version key of their config and
training data, so every evaluation of every model reads the same frozen networks.

    TextMotionEvaluator  a bidirectional GRU over motion features (4 frames a step) and an MLP
                         over the frozen text embedding, both to unit-length 256-d vectors, trained
                         with a symmetric InfoNCE loss on the content set. FID, R-Precision, MM-Dist and Diversity are
                         computed in its motion (and text) space.
    StyleEvaluator       a bidirectional GRU classifier of style trained on the style set. It is
                         deliberately a different architecture from Stage 2's convolutional
                         training-only classifier (docs/background.md §8): SRA must not reward fooling the
                         network the generator was trained against.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from einops import rearrange
from torch import nn

from .atomic_io import atomic_torch_save, cache_key
from .training import fit_classifier, load_checkpoint

EVALUATOR_VERSION = 2  # bump when the architecture or training changes: cached evaluators are retrained


@dataclass(frozen=True)
class EvaluatorConfig:
    feature_dim: int = 67              # motion features per frame
    text_dim: int = 384                # frozen text embedding
    width: int = 128                   # GRU hidden size per direction
    frames_per_step: int = 4           # motion frames stacked into one GRU step
    embed_dim: int = 256               # shared text–motion space
    num_styles: int = 10               # classes of the style evaluator
    steps: int = 1200                  # Adam steps of each evaluator's one training run
    batch: int = 128                   # clips per step
    lr: float = 1e-3
    temperature: float = 0.07          # InfoNCE temperature


class MotionGRU(nn.Module):
    """(B, T, 67) features with lengths -> (B, 2·width) mean of bidirectional GRU states.

    Every `frames_per_step` frames are stacked into one GRU input (nothing is lost), so the GRU runs
    T/4 sequential steps instead of T: on a CPU that is what makes it 4x faster. HumanML3D's own
    evaluator also reads motion at a quarter of the frame rate (its convolutions stride by 4).
    """

    def __init__(self, c: EvaluatorConfig):
        super().__init__()
        self.frames_per_step = c.frames_per_step
        self.input = nn.Linear(c.frames_per_step * c.feature_dim, c.width)
        self.gru = nn.GRU(c.width, c.width, batch_first=True, bidirectional=True)

    def forward(self, motion, lengths):                                    # (B, T, 67), (B,)
        k = self.frames_per_step
        steps = -(-motion.shape[1] // k)
        motion = F.pad(motion, (0, 0, 0, steps * k - motion.shape[1]))    # zero frames, as pad() adds
        stacked = rearrange(motion, "b (s k) f -> b s (k f)", k=k)         # (B, T/k, k·67)
        step_lengths = (lengths + k - 1) // k
        packed = nn.utils.rnn.pack_padded_sequence(F.gelu(self.input(stacked)), step_lengths.cpu(), batch_first=True,
                                                   enforce_sorted=False)
        states, _ = self.gru(packed)
        states, _ = nn.utils.rnn.pad_packed_sequence(states, batch_first=True, total_length=steps)
        valid = (torch.arange(steps, device=motion.device)[None] < step_lengths[:, None].to(motion.device)).float()
        return (states * valid[..., None]).sum(1) / valid.sum(1, keepdim=True)   # (B, 2W)


class TextMotionEvaluator(nn.Module):
    def __init__(self, config: EvaluatorConfig):
        super().__init__()
        self.config = c = config
        self.motion_encoder = MotionGRU(c)
        self.motion_head = nn.Linear(2 * c.width, c.embed_dim)
        self.text_head = nn.Sequential(nn.Linear(c.text_dim, 2 * c.width), nn.GELU(), nn.Linear(2 * c.width, c.embed_dim))

    def embed_motion(self, motion, lengths):
        return F.normalize(self.motion_head(self.motion_encoder(motion, lengths)), dim=-1)  # (B, E)

    def embed_text(self, text):
        return F.normalize(self.text_head(text), dim=-1)                                    # (B, E)

    def loss(self, motion, lengths, text):
        """Symmetric InfoNCE; captions repeated in a batch are masked out as negatives."""
        m, t = self.embed_motion(motion, lengths), self.embed_text(text)
        logits = m @ t.T / self.config.temperature
        same_text = (text[:, None] == text[None]).all(-1) & ~torch.eye(len(text), dtype=torch.bool, device=text.device)
        logits = logits.masked_fill(same_text, -1e4)
        targets = torch.arange(len(text), device=text.device)
        return (F.cross_entropy(logits, targets) + F.cross_entropy(logits.T, targets)) / 2


class StyleEvaluator(nn.Module):
    def __init__(self, config: EvaluatorConfig):
        super().__init__()
        self.config = c = config
        self.encoder = MotionGRU(c)
        self.head = nn.Sequential(nn.Dropout(0.1), nn.Linear(2 * c.width, c.num_styles))

    def forward(self, motion, lengths):
        return self.head(self.encoder(motion, lengths))                      # (B, num_styles) logits


# ---------------------------------------------------------------------------------------------
# Batching, training, caching
# ---------------------------------------------------------------------------------------------

def pad(motions: list[np.ndarray], device="cpu"):
    """A list of (T_i, 67) -> (B, max T, 67) zero-padded and lengths (B,)."""
    lengths = torch.tensor([len(m) for m in motions])
    batch = torch.zeros(len(motions), int(lengths.max()), motions[0].shape[1])
    for k, m in enumerate(motions):
        batch[k, : len(m)] = torch.from_numpy(np.asarray(m, np.float32))
    return batch.to(device), lengths.to(device)


def version_key(kind: str, config: EvaluatorConfig, ids: list[str], seed: int) -> str:
    return cache_key([EVALUATOR_VERSION, kind, asdict(config), sorted(ids), seed], 12, sort_keys=False)


def train_text_motion(motions: list[np.ndarray], texts: list[np.ndarray], config: EvaluatorConfig, seed: int = 0,
                      device: str = "cpu") -> TextMotionEvaluator:
    """motions[i] (T, 67) normalised; texts[i] (K_i, Dt) embeddings of its captions (one drawn per step)."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    model = TextMotionEvaluator(config).to(device)

    def batch_loss():
        picks = rng.integers(len(motions), size=config.batch)
        motion, lengths = pad([motions[i] for i in picks], device)
        text = torch.from_numpy(np.stack([texts[i][rng.integers(len(texts[i]))] for i in picks])).to(device)
        return model.loss(motion, lengths, text)
    return fit_classifier(model, batch_loss, config.steps, config.lr).eval().requires_grad_(False)


def train_style_evaluator(motions: list[np.ndarray], labels: list[int], config: EvaluatorConfig, seed: int = 0,
                          device: str = "cpu") -> StyleEvaluator:
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    model = StyleEvaluator(config).to(device)
    labels_tensor = torch.tensor(labels)

    def batch_loss():
        picks = rng.integers(len(motions), size=config.batch)
        motion, lengths = pad([motions[i] for i in picks], device)
        return F.cross_entropy(model(motion, lengths), labels_tensor[picks].to(device))
    return fit_classifier(model, batch_loss, config.steps, config.lr).eval().requires_grad_(False)


def save_evaluator(path, model: nn.Module, kind: str, report: dict) -> None:
    atomic_torch_save(path, {"kind": kind, "version": EVALUATOR_VERSION, "config": asdict(model.config),
                             "model": model.state_dict(), "report": report})


def load_evaluator(path, kind: str):
    """(model, report) of a cached evaluator; refuses another kind or an older version."""
    state = load_checkpoint(path)
    if state.get("kind") != kind or state.get("version") != EVALUATOR_VERSION:
        raise ValueError(f"{path} holds a {state.get('kind')} evaluator of version {state.get('version')}, not a "
                         f"{kind} of version {EVALUATOR_VERSION}: delete it to retrain")
    model = (TextMotionEvaluator if kind == "text_motion" else StyleEvaluator)(EvaluatorConfig(**state["config"]))
    model.load_state_dict(state["model"])
    return model.eval().requires_grad_(False), state["report"]


@torch.no_grad()
def embed_motions(model: TextMotionEvaluator, motions: list[np.ndarray], batch: int = 256, device: str = "cpu") -> np.ndarray:
    return np.concatenate([model.embed_motion(*pad(motions[k:k + batch], device)).cpu().numpy()
                           for k in range(0, len(motions), batch)])


@torch.no_grad()
def style_probabilities(model: StyleEvaluator, motions: list[np.ndarray], batch: int = 256, device: str = "cpu") -> np.ndarray:
    """(N, styles): the evaluator's softmax over styles for each motion."""
    return np.concatenate([F.softmax(model(*pad(motions[k:k + batch], device)), dim=1).cpu().numpy()
                           for k in range(0, len(motions), batch)])


def classify_styles(model: StyleEvaluator, motions: list[np.ndarray], batch: int = 256, device: str = "cpu") -> np.ndarray:
    return style_probabilities(model, motions, batch, device).argmax(1)
