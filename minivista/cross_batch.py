"""The three cross-batch passes of a Stage 2 step (paper §3.3; notebook 07).

Each step trains on two datasets that share no samples (docs/background.md §5):

    pass 1  content set  text -> tokens, no style            diffusion + decoded-motion SmoothL1
    pass 2  style set    text + its own video's style         diffusion + SmoothL1 + style features
            with CFG dropout: 5% both conditions, 10% text, 10% style
    pass 3  (p = 0.5)    content text + an *unpaired* video   the hybrid latent cycle, weight 0.1:
            x̂_styled = one-step x̂_0 of content tokens under the unpaired style (masked positions);
            x̂_recovered = one-step x̂_0 from noised stopgrad(x̂_styled) with the null style;
            MSE(x̂_recovered, content tokens) + 0.3 · style-feature MSE(decode(x̂_styled), reference)

Gradients through x̂_0 = (x_t − sqrt(1−ᾱ) ε̂) / sqrt(ᾱ) grow as 1/sqrt(ᾱ): the losses that need
them draw levels with ᾱ >= 0.1 (`DiffMLP.one_step_x0`), where the factor is at most 3. Pass 1's
SmoothL1 reads the diffusion loss's x̂_0 (all levels) detached: it fine-tunes the decoder on
generated tokens without steering ε̂. Every term is checked for finite values; a non-finite one is
dropped from the step and counted.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch
import torch.nn.functional as F

from .mar import corrupt, training_mask
from .tokens import TokenClip
from .vista import VISTA

if TYPE_CHECKING:
    from .vista_training import Stage2Config


class TermGuard:
    """Drops non-finite loss terms from a step and counts them, so they are reported, never trained on."""

    def __init__(self):
        self.skipped = 0

    def __call__(self, term: torch.Tensor) -> torch.Tensor:
        if torch.isfinite(term):
            return term
        self.skipped += 1
        return term.new_zeros(()).requires_grad_()


def masked_smooth_l1(predicted, target, frames):                          # (B, T, F), (B, T, F), (B, T)
    per_frame = F.smooth_l1_loss(predicted, target, reduction="none").mean(-1)
    return (per_frame * frames).sum() / frames.sum().clamp(min=1)


def diffusion_pass(model: VISTA, batch: dict, text, style_token, generator=None) -> dict:
    """Mask, corrupt, context, diffusion loss on the masked tokens; x̂_0 merged into the clean tokens."""
    tokens, valid = batch["tokens"], batch["valid"]
    masked = training_mask(valid, generator)
    corrupted, _ = corrupt(tokens, masked, model.mar.mask_latent, generator)
    context = model.context(corrupted, valid, text, style_token)           # (B, L, W)
    rows = masked.nonzero(as_tuple=True)
    late = model.config.style_routing == "late"
    out = model.diffmlp(tokens[rows], context[rows], style_token if late else None, generator=generator,
                        style_index=rows[0] if late else None)                 # a masked row's clip: rows[0]
    predicted = tokens.clone()
    predicted[rows] = out["x0"]
    return {"loss": out["loss"], "x0": predicted, "masked": masked, "context": context, "rows": rows}


def styled_x0(model: VISTA, batch: dict, context, rows, style_token, source=None, generator=None):
    """One-step x̂_0 at `rows` (noising `source`, default the clean tokens) merged into the clean tokens."""
    late = model.config.style_routing == "late"
    source = batch["tokens"] if source is None else source
    x0 = model.diffmlp.one_step_x0(source[rows], context[rows], style_token if late else None, generator=generator,
                                   style_index=rows[0] if late else None)
    merged = batch["tokens"].clone()
    merged[rows] = x0
    return merged, x0


def content_pass(model: VISTA, config: Stage2Config, batch: dict, guard: TermGuard, generator=None) -> dict:
    text = batch["text"] * (torch.rand(len(batch["text"]), 1, device=batch["text"].device, generator=generator)
                            >= config.content_text_drop)
    null_style = torch.zeros(len(text), config.vista.style_dim, device=text.device)
    out = diffusion_pass(model, batch, text, null_style, generator)
    decoded = model.decode(out["x0"].detach())
    return {"diffusion": guard(out["loss"]), "decoder": guard(masked_smooth_l1(decoded, batch["motion"], batch["frames"]))}


def other_references(clips: list[TokenClip], by_style: dict[int, list[TokenClip]], rng: np.random.Generator) -> torch.Tensor:
    """(B, 2C) pooled video latents, each of another clip of the same style (itself only if it is its style's one clip).

    The reference then shows the style doing some other action, as at transfer time: whatever of
    the clip's own action the token holds no longer predicts the clip, so pass 2 cannot learn to
    read content from the style token."""
    pooled = []
    for clip in clips:
        others = [other for other in by_style[clip.style] if other.id != clip.id] or [clip]
        pooled.append(others[int(rng.integers(len(others)))].pooled_video)
    return torch.from_numpy(np.stack(pooled))


def condition_dropout(config: Stage2Config, batch_size: int, device, generator=None):
    """(keep_text, keep_style) (B, 1) floats: 5% drop both, 10% drop text, 10% drop style."""
    u = torch.rand(batch_size, 1, device=device, generator=generator)
    both = u < config.drop_both
    text_dropped = (u >= config.drop_both) & (u < config.drop_both + config.drop_text)
    style_dropped = (u >= config.drop_both + config.drop_text) & (u < config.drop_both + config.drop_text + config.drop_style)
    return (~(both | text_dropped)).float(), (~(both | style_dropped)).float()


def style_pass(model: VISTA, config: Stage2Config, batch: dict, classifier, guard: TermGuard, generator=None) -> dict:
    """Diffusion loss; then one decode of a one-step x̂_0 (ᾱ >= 0.1) for both SmoothL1 and style features."""
    keep_text, keep_style = condition_dropout(config, len(batch["text"]), batch["text"].device, generator)
    text = batch["text"] * keep_text
    style_token = model.style_token(batch["pooled_video"]) * keep_style
    out = diffusion_pass(model, batch, text, style_token, generator)
    styled, _ = styled_x0(model, batch, out["context"], out["rows"], style_token, generator=generator)
    decoded = model.decode(styled)
    feature_loss = F.mse_loss(classifier.features(decoded, batch["frames"]), classifier.features(batch["motion"], batch["frames"]))
    return {"diffusion": guard(out["loss"]), "decoder": guard(masked_smooth_l1(decoded, batch["motion"], batch["frames"])),
            "style_feature": guard(feature_loss)}


def cycle_latents(model: VISTA, batch: dict, style_token, generator=None) -> dict:
    """The cycle's forward half: content tokens styled by `style_token`, then recovered with the null style.

    Returns the styled tokens merged into the clean ones (B, L, C), and at the masked `rows` the styled
    x̂_0 and the recovered x̂_0 (M, C) that pass 3 compares with the content tokens.
    """
    tokens, valid = batch["tokens"], batch["valid"]
    null_style = torch.zeros_like(style_token)
    masked = training_mask(valid, generator)
    corrupted, _ = corrupt(tokens, masked, model.mar.mask_latent, generator)
    rows = masked.nonzero(as_tuple=True)
    styled_context = model.context(corrupted, valid, batch["text"], style_token)
    pred_styled, styled = styled_x0(model, batch, styled_context, rows, style_token, generator=generator)
    # Re-mask the same positions of the detached styled prediction; recover the content with null style.
    recover_input, _ = corrupt(pred_styled.detach(), masked, model.mar.mask_latent, generator)
    null_context = model.context(recover_input, valid, batch["text"], null_style)
    _, recovered = styled_x0(model, batch, null_context, rows, null_style, source=pred_styled.detach(), generator=generator)
    return {"pred_styled": pred_styled, "styled": styled, "recovered": recovered, "rows": rows}


def cycle_pass(model: VISTA, batch: dict, reference: dict, classifier, guard: TermGuard, generator=None) -> dict:
    """Content tokens styled by an unpaired reference, then recovered with the null style."""
    style_token = model.style_token(reference["pooled_video"])             # (B, S), never dropped here
    cycle = cycle_latents(model, batch, style_token, generator)
    recovery = F.mse_loss(cycle["recovered"], batch["tokens"][cycle["rows"]])
    reference_features = classifier.features(reference["motion"], reference["frames"])
    feature_loss = F.mse_loss(classifier.features(model.decode(cycle["pred_styled"]), batch["frames"]), reference_features)
    return {"recovery": guard(recovery), "style_feature": guard(feature_loss)}


def cross_batch_step(model: VISTA, config: Stage2Config, batches: dict, classifier, guard: TermGuard, run_cycle: bool,
                generator=None) -> dict:
    """All passes of one step; `total` is what the optimiser minimises, the rest is logged per pass."""
    losses, total = {}, 0.0
    if config.use_content_pass:
        terms = content_pass(model, config, batches["content"], guard, generator)
        total = total + terms["diffusion"] + config.decoder_weight * terms["decoder"]
        losses.update({f"content/{k}": v for k, v in terms.items()})
    if config.use_style_pass:
        terms = style_pass(model, config, batches["style"], classifier, guard, generator)
        total = total + terms["diffusion"] + config.decoder_weight * terms["decoder"] + config.style_feature_weight * terms["style_feature"]
        losses.update({f"style/{k}": v for k, v in terms.items()})
    if config.use_cycle_pass and run_cycle:
        terms = cycle_pass(model, batches["content"], batches["reference"], classifier, guard, generator)
        total = total + config.cycle_weight * (terms["recovery"] + config.cycle_style_weight * terms["style_feature"])
        losses.update({f"cycle/{k}": v for k, v in terms.items()})
    if not torch.is_tensor(total):
        raise ValueError("every pass is switched off: enable at least one of use_content_pass, use_style_pass, use_cycle_pass")
    losses["total"] = total
    return losses
