"""Metrics on motions. This file starts with the physical ones; evaluation_protocol.py adds the learned ones.

MPJPE: mean per-joint position error. With `align_pelvis` (the default) the pelvis is subtracted
in every frame first (Human3.6M's protocol 1, MoMask's reconstruction MPJPE): the pose's error.
Without it the root's path counts too. Two motions of different lengths are compared over the
shorter one.

Foot skating ratio (GMD, SMooDi, VISTA; docs/background.md §6): a foot joint (10 or 11) is in contact at
frame t when its height is below 5 cm at t and t+1; frame t skates when a foot in contact moves
horizontally faster than 0.5 m/s, both at t and on a 5-frame mean. The ratio is skating frames
over T-1. Padded frames are masked out, a fault of the public code that we do not repeat.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import norm as normal
from scipy.stats import t as student_t

from .skeleton import FPS

FOOT_JOINTS = (10, 11)
CONTACT_HEIGHT = 0.05   # m
SKATE_SPEED = 0.5       # m/s


def foot_skating_ratio(joints: np.ndarray, lengths: np.ndarray | None = None, fps: int = FPS) -> np.ndarray:
    """(B, T, 22, 3) or (T, 22, 3) joints, true lengths (B,) -> skating ratio per motion (B,) or scalar."""
    joints = np.asarray(joints, dtype=np.float64)
    single = joints.ndim == 3
    joints = joints[None] if single else joints
    if joints.ndim != 4 or joints.shape[2:] != (22, 3):
        raise ValueError(f"joints must be (B, T, 22, 3) or (T, 22, 3), got {joints.shape}")
    batch, frames = joints.shape[:2]
    lengths = np.full(batch, frames) if lengths is None else np.asarray(lengths)
    feet = joints[:, :, FOOT_JOINTS]                                                # (B, T, 2, 3)
    contact = (feet[:, :-1, :, 1] < CONTACT_HEIGHT) & (feet[:, 1:, :, 1] < CONTACT_HEIGHT)  # (B, T-1, 2)
    speed = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=1), axis=-1) * fps      # (B, T-1, 2)
    kernel = np.ones(5) / 5
    mean_speed = np.apply_along_axis(lambda s: np.convolve(s, kernel, mode="same"), 1, speed)
    skating = (contact & (speed > SKATE_SPEED) & (mean_speed > SKATE_SPEED)).any(axis=-1)  # (B, T-1)
    valid = np.arange(frames - 1)[None, :] < (lengths[:, None] - 1)
    ratio = (skating & valid).sum(axis=1) / np.maximum(lengths - 1, 1)
    return float(ratio[0]) if single else ratio


def mpjpe(predicted: np.ndarray, truth: np.ndarray, align_pelvis: bool = True) -> float:
    """Mean per-joint position error (metres) of two (T, 22, 3) motions, over the shorter length."""
    predicted, truth = np.asarray(predicted, dtype=np.float64), np.asarray(truth, dtype=np.float64)
    if predicted.ndim != 3 or truth.ndim != 3 or predicted.shape[1:] != truth.shape[1:]:
        raise ValueError(f"motions must both be (T, J, 3), got {predicted.shape} and {truth.shape}")
    frames = min(len(predicted), len(truth))
    predicted, truth = predicted[:frames], truth[:frames]
    if align_pelvis:
        predicted, truth = predicted - predicted[:, :1], truth - truth[:, :1]
    return float(np.linalg.norm(predicted - truth, axis=-1).mean())


# ---------------------------------------------------------------------------------------------
# Learned-embedding metrics (docs/background.md §6): inputs are evaluator embeddings, (N, D) arrays
# ---------------------------------------------------------------------------------------------

def _psd_sqrt(matrix: np.ndarray) -> np.ndarray:
    values, vectors = np.linalg.eigh((matrix + matrix.T) / 2)
    return (vectors * np.sqrt(np.clip(values, 0, None))) @ vectors.T


def fid(generated: np.ndarray, real: np.ndarray) -> float:
    """|μ_g − μ_r|² + Tr(Σ_g + Σ_r − 2 (Σ_g Σ_r)^½).

    Tr((Σ_g Σ_r)^½) is computed as Tr((Σ_r^½ Σ_g Σ_r^½)^½), a symmetric matrix with the same
    eigenvalues, so no complex square roots appear.
    """
    generated, real = np.asarray(generated, np.float64), np.asarray(real, np.float64)
    if generated.ndim != 2 or generated.shape[1] != real.shape[1] or min(len(generated), len(real)) < 2:
        raise ValueError(f"FID needs two (N >= 2, D) sets of the same D, got {generated.shape} and {real.shape}")
    mean_g, mean_r = generated.mean(0), real.mean(0)
    cov_g, cov_r = np.cov(generated, rowvar=False), np.cov(real, rowvar=False)
    root_r = _psd_sqrt(cov_r)
    cross = np.sqrt(np.clip(np.linalg.eigvalsh(root_r @ cov_g @ root_r), 0, None)).sum()
    value = ((mean_g - mean_r) ** 2).sum() + np.trace(cov_g) + np.trace(cov_r) - 2 * cross
    return float(max(value, 0.0))  # FID >= 0; rounding can leave -1e-7 for identical sets


def retrieval_ranks(text: np.ndarray, motion: np.ndarray, group: int = 32, rng: np.random.Generator | None = None) -> np.ndarray:
    """Each motion's own text's rank (0 = nearest) among the `group` texts of its group (Euclidean).

    Rows i of `text` and `motion` are a pair. Pairs are shuffled into groups of `group`; a leftover
    smaller than a group is ranked in none: its rows read -1.
    """
    text, motion = np.asarray(text, np.float64), np.asarray(motion, np.float64)
    if text.shape != motion.shape:
        raise ValueError(f"text and motion embeddings must pair up row by row, got {text.shape} and {motion.shape}")
    if len(text) < group:
        raise ValueError(f"R-precision needs at least {group} pairs, got {len(text)}")
    order = (rng or np.random.default_rng(0)).permutation(len(text))
    ranks = np.full(len(text), -1)
    for start in range(0, len(order) - group + 1, group):
        rows = order[start:start + group]
        distances = np.linalg.norm(motion[rows][:, None] - text[rows][None], axis=-1)     # (G, G)
        ranks[rows] = (distances < distances[np.arange(group), np.arange(group)][:, None]).sum(1)
    return ranks


def r_precision(text: np.ndarray, motion: np.ndarray, group: int = 32, top_k: int = 3,
                rng: np.random.Generator | None = None) -> np.ndarray:
    """Top-1..top_k retrieval accuracy of each motion's own text among `group` texts; chance is k / group."""
    return precision_at_ranks(retrieval_ranks(text, motion, group, rng), top_k)


def precision_at_ranks(ranks: np.ndarray, top_k: int = 3) -> np.ndarray:
    """(top_k,) shares of the ranked pairs (rank >= 0) whose own text is within the first k."""
    ranked = np.asarray(ranks)[np.asarray(ranks) >= 0]
    return (ranked[:, None] < np.arange(1, top_k + 1)[None]).mean(0)


def mm_distance(text: np.ndarray, motion: np.ndarray) -> float:
    """Mean Euclidean distance between each motion and its own text."""
    return float(np.linalg.norm(np.asarray(text) - np.asarray(motion), axis=-1).mean())


def diversity(motion: np.ndarray, pairs: int = 300, rng: np.random.Generator | None = None) -> float:
    """Mean distance between `pairs` random pairs of two different motions (300 pairs, as HumanML3D's
    evaluation draws them). A motion is never paired with itself: such a pair adds a zero that
    says nothing about the spread, and lowers the figure most for the smallest sets."""
    motion = np.asarray(motion, np.float64)
    if len(motion) < 2:
        raise ValueError(f"diversity needs at least 2 motions, got {len(motion)}")
    rng = rng or np.random.default_rng(0)
    first = rng.integers(len(motion), size=pairs)
    second = (first + rng.integers(1, len(motion), size=pairs)) % len(motion)  # any other motion, uniformly
    return float(np.linalg.norm(motion[first] - motion[second], axis=-1).mean())


def style_recognition(predicted: np.ndarray, labels: np.ndarray, names: list[str]) -> dict:
    """SRA: top-1 accuracy against the reference's style, overall and per style with counts."""
    predicted, labels = np.asarray(predicted), np.asarray(labels)
    per_style = {names[k]: {"top1": float((predicted[labels == k] == k).mean()), "count": int((labels == k).sum())}
                 for k in sorted(set(labels.tolist()))}
    return {"top1": float((predicted == labels).mean()), "per_style": per_style}


def mean_interval(values) -> tuple[float, float]:
    """Mean and half-width of the 95% interval over n replications, from Student's t with n − 1
    degrees of freedom: t · s / sqrt(n), s the sample standard deviation. With 3 seeds t is 4.30,
    not the normal's 1.96: an interval from so few draws is more than twice as wide. One value has
    no interval (NaN)."""
    values = np.asarray(values, np.float64)
    if len(values) < 2:
        return float(values.mean()), float("nan")
    return float(values.mean()), float(student_t.ppf(0.975, len(values) - 1) * values.std(ddof=1) / np.sqrt(len(values)))


def proportion_interval(share: float, trials: int) -> tuple[float, float]:
    """The 95% interval (low, high) of a share of successes in `trials` (Wilson's score interval).

    For a rate read from one sampling run (the share of 96 motions whose style is recognised, of 77
    references whose style a head names), where there are no replications for Student's t. With
    p the share, n the trials and z = 1.96,

        centre = (p + z²/2n) / (1 + z²/n),   half-width = z / (1 + z²/n) · sqrt(p(1 − p)/n + z²/4n²);

    unlike the normal approximation it stays inside [0, 1] and does not shrink to nothing at a share
    of 0 or 1. It covers the draw of motions and references, not the spread between trainings."""
    if trials < 1:
        raise ValueError(f"a share needs at least one trial, got {trials}")
    if not 0 <= share <= 1:
        raise ValueError(f"a share lies in [0, 1], got {share}")
    z = float(normal.ppf(0.975))
    shrink = 1 + z ** 2 / trials
    centre = (share + z ** 2 / (2 * trials)) / shrink
    half_width = z / shrink * np.sqrt(share * (1 - share) / trials + z ** 2 / (4 * trials ** 2))
    return max(0.0, float(centre - half_width)), min(1.0, float(centre + half_width))


def average_ranks(values) -> np.ndarray:
    """Ranks 1..n, tied values sharing the mean of their ranks: (96.9, 97.9, 97.9) -> (1, 2.5, 2.5).
    Values are compared to 9 decimals, so that fractions averaged in a different order still tie."""
    values = np.round(np.asarray(values, dtype=float), 9)
    order = np.argsort(values, kind="stable")
    ranks = np.empty(len(values))
    ranks[order] = np.arange(1, len(values) + 1)
    for value in np.unique(values):
        ranks[values == value] = ranks[values == value].mean()
    return ranks


def spearman(x, y) -> float:
    """Spearman's ρ: the Pearson correlation of the average ranks. Breaking ties by position
    instead would read a saturated, flat run of values as a rising one."""
    x_ranks, y_ranks = average_ranks(x), average_ranks(y)
    if x_ranks.std() == 0 or y_ranks.std() == 0:
        return float("nan")  # all tied: no order to correlate
    return float(np.corrcoef(x_ranks, y_ranks)[0, 1])
