"""Where generated foot skating comes from: the measurements behind docs/content_style.md §11.

Generated motion of the styled setting skates (a foot within 5 cm of the floor sliding faster than
0.5 m/s) where the ground truth never does, and more than in the transfer and base settings. These
functions take the question apart, one suspect at a time (`scripts/skating.py` runs them all):

    by_content_code      skating of a setting's outputs grouped by the prompt's 100STYLE content code
                         (FW, BW, FR, BR, SW, SR, ID), beside the true and the generated root speed
    floor_offset         the same outputs lifted or lowered: how much of it is feet sunk into the floor
    high_frequency_share the share of a token sequence's temporal power at periods under 4 tokens
                         (16 frames): a running stride is about 11 frames, so its tokens alternate
    resampled_tokens     every token of the true sequence sampled again by the diffusion head, given
                         its true neighbours (half the sequence masked at a time): the generator's
                         local precision, with no error of its own context to blame
    noised_tokens        the true tokens with Gaussian noise of a known size: the decoder's tolerance
    neighbour_ridge      a linear map from a token's two neighbours to the token, fitted on training
                         clips: how much the neighbours say, the yardstick for the generator's error
    neighbour_use        every other token predicted back with its true neighbours shown, with
                         another clip's tokens shown, with nothing shown, and by the ridge map
    attention_locality   the share of each attention head's weight that a masked position puts on
                         itself and its two neighbours, beside what uniform attention would put there

A resampled sequence that skates as much as a generated one puts the cause in the per-token
sample, not in the unmasking order, the guidance or the long-range plan of the motion.
"""

from __future__ import annotations

import numpy as np
import torch

from .guidance import Guidance
from .metrics import FOOT_JOINTS, foot_skating_ratio
from .sampling import features_to_motion, reference_token
from .skeleton import FPS
from .tokens import TokenClip
from .vista import VISTA

RUNNING_CODES = ("FR", "BR", "SR")     # forward, backward and sideways running: the fast gaits
HIGH_FREQUENCY = 0.25                  # cycles a token: periods under 4 tokens (16 frames)


def root_speed(joints: np.ndarray, fps: int = FPS) -> float:
    """Mean horizontal root speed (m/s) of a (T, 22, 3) motion."""
    return float(np.linalg.norm(np.diff(joints[:, 0, [0, 2]], axis=0), axis=-1).mean() * fps)


def by_content_code(generated: list[np.ndarray], truths: list[np.ndarray], codes: list[str]) -> dict:
    """{code: {count, skating, true_speed, generated_speed}} over (T, 22, 3) motions paired with their truths."""
    skating = np.array([foot_skating_ratio(j) for j in generated])
    out = {}
    for code in sorted(set(codes)):
        rows = [k for k, c in enumerate(codes) if c == code]
        out[code] = {"count": len(rows), "skating": float(skating[rows].mean()),
                     "true_speed": float(np.mean([root_speed(truths[k]) for k in rows])),
                     "generated_speed": float(np.mean([root_speed(generated[k]) for k in rows]))}
    return out


def floor_offset(generated: list[np.ndarray], offsets_m=(-0.01, 0.01, 0.02)) -> dict:
    """{offset in cm: skating} with every joint moved up by the offset, and the median lowest foot height (cm)."""
    lowest = np.median([j[:, FOOT_JOINTS, 1].min() for j in generated])
    shifted = {f"{100 * offset:+.0f}": float(np.mean([foot_skating_ratio(j + np.array([0.0, offset, 0.0])) for j in generated]))
               for offset in offsets_m}
    return {"median_lowest_foot_cm": float(100 * lowest), "skating_lifted_by_cm": shifted}


def high_frequency_share(tokens: np.ndarray) -> float:
    """(L, C) tokens -> the share of their temporal power (mean over channels) above HIGH_FREQUENCY."""
    centred = tokens - tokens.mean(axis=0)
    power = (np.abs(np.fft.rfft(centred, axis=0)) ** 2).mean(axis=1)   # (L//2 + 1,)
    frequencies = np.fft.rfftfreq(len(tokens))
    return float(power[frequencies > HIGH_FREQUENCY].sum() / max(power.sum(), 1e-12))


@torch.no_grad()
def true_tokens(model: VISTA, clips: list[TokenClip], lengths: list[int]) -> tuple[torch.Tensor, torch.Tensor]:
    """Stage 2's encoding of each clip's first 4 · length frames: tokens (B, L, C) and valid (B, L)."""
    longest = max(lengths)
    valid = torch.arange(longest)[None] < torch.tensor(lengths)[:, None]
    tokens = torch.zeros(len(clips), longest, model.config.token_dim)
    for b, (clip, length) in enumerate(zip(clips, lengths)):
        motion = torch.as_tensor(clip.motion[: 4 * length], dtype=torch.float32)[None]  # (1, 4L, 67)
        tokens[b, :length] = model.encode_motion(motion)[0]
    return tokens, valid


@torch.no_grad()
def resampled_tokens(model: VISTA, tokens: torch.Tensor, valid: torch.Tensor, text: torch.Tensor, style_token: torch.Tensor,
                     guidance: Guidance, generator: torch.Generator, period: int = 2) -> torch.Tensor:
    """Every valid token sampled again given the true tokens around it: positions ≡ r (mod period)
    are masked and sampled together, for r = 0 .. period-1, each time from the true sequence."""
    out = tokens.clone()
    positions = torch.arange(tokens.shape[1])[None]
    for phase in range(period):
        masked = valid & (positions % period == phase)
        sampled = model.sample_positions(tokens, masked, masked, valid, text, style_token, guidance, generator=generator)
        out = torch.where(masked[..., None], sampled, out)
    return out


@torch.no_grad()
def noised_tokens(tokens: torch.Tensor, valid: torch.Tensor, sigma: float, generator: torch.Generator) -> torch.Tensor:
    """The tokens with N(0, sigma²) added at valid positions (tokens are normalised: unit variance a channel)."""
    noise = torch.randn(tokens.shape, generator=generator) * sigma
    return tokens + noise * valid[..., None]


@torch.no_grad()
def decoded_skating(model: VISTA, tokens: torch.Tensor, lengths: list[int], normalizer) -> np.ndarray:
    """(B,) skating ratio of each token sequence, decoded alone at its length (as VISTA.generate does)."""
    motions = model.dualae.decode_each(model.latent(tokens), lengths)     # [(4n, 67)]
    return np.array([foot_skating_ratio(features_to_motion(motion, normalizer)) for motion in motions])


def every_other(valid: torch.Tensor) -> torch.Tensor:
    """(B, L) mask of positions 1, 3, 5, ... that have a valid token on both sides."""
    positions = torch.arange(valid.shape[1])[None]
    inner = valid & (positions >= 1) & (positions + 1 < valid.sum(1, keepdim=True))
    return inner & (positions % 2 == 1)


def neighbour_ridge(sequences: list[np.ndarray], penalty: float = 1.0) -> np.ndarray:
    """W (2C, C) minimising Σ ||[x_{i-1}, x_{i+1}] W - x_i||² + penalty ||W||² over every inner position."""
    inputs = np.concatenate([np.concatenate([s[:-2], s[2:]], axis=1) for s in sequences])   # (N, 2C)
    targets = np.concatenate([s[1:-1] for s in sequences])                                  # (N, C)
    return np.linalg.solve(inputs.T @ inputs + penalty * np.eye(inputs.shape[1]), inputs.T @ targets)


def ridge_fill(tokens: torch.Tensor, masked: torch.Tensor, weights: np.ndarray) -> torch.Tensor:
    """The tokens with each masked position replaced by the ridge map of its two (unmasked) neighbours."""
    neighbours = torch.cat([tokens.roll(1, dims=1), tokens.roll(-1, dims=1)], dim=-1)   # (B, L, 2C)
    predicted = neighbours @ torch.as_tensor(weights, dtype=tokens.dtype)
    return torch.where(masked[..., None], predicted, tokens)


def rms_error(predicted: torch.Tensor, truth: torch.Tensor, masked: torch.Tensor) -> float:
    """RMS error a channel over the masked positions (tokens are normalised: 1 is a channel's spread)."""
    return float((predicted - truth)[masked].pow(2).mean().sqrt())


@torch.no_grad()
def neighbour_use(model: VISTA, tokens: torch.Tensor, valid: torch.Tensor, text: torch.Tensor, style_token: torch.Tensor,
                  guidance: Guidance, generator: torch.Generator, ridge_weights: np.ndarray) -> dict:
    """RMS error a channel of every other token predicted back (the head's mean path, temperature 0)
    with its true neighbours shown, with another clip's tokens shown instead, and with nothing shown;
    beside the ridge map of the true neighbours. Equal errors: the generator does not read them."""
    masked = every_other(valid)
    other = torch.roll(torch.arange(len(tokens)), 1)                     # each clip's neighbour in the batch
    both = valid & valid[other]

    def predicted(shown, shown_valid, hidden, wanted):
        return model.sample_positions(shown, hidden, wanted, shown_valid, text, style_token, guidance, temperature=0.0,
                                      generator=generator)
    return {"true neighbours": rms_error(predicted(tokens, valid, masked, masked), tokens, masked),
            "another clip's tokens": rms_error(predicted(tokens[other], both, masked & both, masked & both), tokens, masked & both),
            "nothing shown": rms_error(predicted(tokens, valid, valid, masked), tokens, masked),
            "ridge on the true neighbours": rms_error(ridge_fill(tokens, masked, ridge_weights), tokens, masked)}


@torch.no_grad()
def attention_locality(model: VISTA, shown: torch.Tensor, valid: torch.Tensor, masked: torch.Tensor, text: torch.Tensor,
                       style_token: torch.Tensor) -> dict:
    """{"blocks": [[weight on |i - j| <= 1, one per head] per block], "uniform": the same under uniform
    attention}, averaged over the masked query positions, with the mask latent at masked positions."""
    maps: list = []
    model.context(model.with_mask_latent(shown, masked), valid, text, style_token, maps)
    positions = torch.arange(valid.shape[1])
    near = ((positions[:, None] - positions[None]).abs() <= 1).float()                 # (L, L)
    uniform = (near[None] * valid[:, None, :]).sum(-1) / valid.sum(1, keepdim=True)    # (B, L)
    return {"blocks": [[float((weights[:, head] * near).sum(-1)[masked].mean()) for head in range(weights.shape[1])]
                       for weights in maps],
            "uniform": float(uniform[masked].mean())}


def running_split(skating: np.ndarray, codes: list[str]) -> dict:
    """Mean skating of all, running and other prompts."""
    running = np.isin(codes, RUNNING_CODES)
    return {"all": float(skating.mean()), "running": float(skating[running].mean()), "other": float(skating[~running].mean())}


@torch.no_grad()
def reference_tokens(model: VISTA, references) -> torch.Tensor:
    """(B, S) the style token of each reference."""
    return torch.stack([reference_token(model, reference) for reference in references])
