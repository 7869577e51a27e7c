"""Styles blended: a straight path between two style tokens, and where the motion goes along it.

The paper proposes a contrastive Stage 1 for "a continuous style manifold that allows interpolation
and blending". What does today's model do when asked? The style token s enters the diffusion
head's style blocks through linear maps (Dual-AdaLN, adaln.py), so the simplest blend is the line

    s(w) = (1 - w) s_A + w s_B,    w in [0, 1]

between two references' tokens (or between a style and the neutral one). Each w is sampled with the
same seed and the same prompts, so what changes along the path is the token alone. The independent
style evaluator's probabilities p_A(w) and p_B(w) say where the motion is on the way from A to B.

"Is the path smooth" is answered against two yardsticks, not by eye: a steady path's step (the
whole rise of p_B spread evenly over the K - 1 steps) and the sampling noise (`seed_gap`, how far the
same path reads under another seed, on average). The path is called smooth where p_B rises with w
(Spearman's rho with w at least 0.9) and no step exceeds the steady step by more than twice the noise.

Before any sampling, Stage 1's token space says whether the generator *could* follow the path:
Stage 2 only ever trains on tokens of training clips, so `path_gap` measures how far each point of
the path lies from the nearest of them, in units of their own spacing. About 1 means the path runs
through places Stage 2 has seen; far above 1, through a gap between the styles.
"""

from __future__ import annotations

import numpy as np
import torch

from .evaluators import style_probabilities
from .metrics import spearman


# The pairs the studies walk (scripts/in_the_wild.py --study blend, scripts/contrastive.py): two of
# arm styles, two of gaits and postures, and a style to the neutral walk.
BLEND_PAIRS = (("Aeroplane", "Robot"), ("Chicken", "Superman"), ("Old", "Proud"), ("Drunk", "neutral"))


def blend_tokens(token_a: torch.Tensor, token_b: torch.Tensor, weights: np.ndarray) -> torch.Tensor:
    """(K, D): the tokens (1 - w) a + w b for each w of `weights`."""
    w = torch.as_tensor(np.asarray(weights), dtype=token_a.dtype)[:, None]       # (K, 1)
    return (1 - w) * token_a[None] + w * token_b[None]


@torch.no_grad()
def path_probabilities(model, evaluator, text: torch.Tensor, lengths: list[int], tokens: torch.Tensor, guidance,
                       seed: int) -> np.ndarray:
    """(K, P, styles): the evaluator's style probabilities of P prompts' motions (`text` (P, C) embeddings
    on the model's device, `lengths` in tokens) sampled with each of the K `tokens`, every one from
    `seed`; the evaluator reads them on the CPU."""
    out = []
    for token in tokens.to(text.device):
        generator = torch.Generator(text.device).manual_seed(seed)   # on the model's device, as sampling.py draws
        motions = model.generate(text, token.expand(len(text), -1), lengths, guidance, generator=generator)
        out.append(style_probabilities(evaluator, [m.float().cpu().numpy() for m in motions]))
    return np.stack(out)


def path_smoothness(p_b: np.ndarray, weights: np.ndarray, p_b_other_seed: np.ndarray) -> dict:
    """How smoothly the mean probability of style B (K,) follows the weights (K,), beside the same
    path under another seed (K,): the module docstring's yardsticks and verdict."""
    steps = np.abs(np.diff(p_b))                                                   # (K - 1,)
    steady = abs(float(p_b[-1] - p_b[0])) / (len(p_b) - 1)
    noise = float(np.mean(np.abs(p_b - p_b_other_seed)))
    rho = spearman(weights, p_b)
    return {"spearman_with_weight": rho, "largest_step": float(steps.max()), "steady_step": steady, "seed_gap": noise,
            "smooth": bool(rho >= 0.9 and steps.max() <= steady + 2 * noise)}


def path_gap(path: torch.Tensor, training_tokens: torch.Tensor) -> np.ndarray:
    """(K,): each token of a `path` (K, D)'s Euclidean distance to the nearest of the (N, D)
    `training_tokens` (the distance Stage 2's linear style maps feel), over the training tokens'
    median distance to their own nearest neighbour."""
    among = torch.cdist(training_tokens, training_tokens)                          # (N, N)
    spacing = among.fill_diagonal_(float("inf")).min(dim=1).values.median()
    return (torch.cdist(path, training_tokens).min(dim=1).values / spacing).numpy()
