"""cross_batch.py: the three passes, the cycle's stop-gradient, condition dropout, other references, bf16."""

import numpy as np
import pytest
import torch
from helpers import VISTA_CONFIG, batches, classifier, clips, tiny_vista

from minivista.cross_batch import TermGuard, condition_dropout, content_pass, cross_batch_step, cycle_latents, cycle_pass
from minivista.vista_training import Stage2Config


def test_cycle_pass_detaches_the_styled_prediction():
    model = tiny_vista()
    for p in model.diffmlp.parameters():
        torch.nn.init.normal_(p, std=0.1)
    captured = {}
    original = model.diffmlp.one_step_x0

    def spy(x0, context, style_token, **kwargs):
        captured.setdefault("inputs", []).append(x0)
        return original(x0, context, style_token, **kwargs)
    model.diffmlp.one_step_x0 = spy
    b = batches()
    terms = cycle_pass(model, b["content"], b["reference"], classifier(), TermGuard(), torch.Generator().manual_seed(0))
    styled_input, recovery_input = captured["inputs"]
    assert not styled_input.requires_grad            # clean tokens
    assert not recovery_input.requires_grad          # stopgrad(x̂_styled): the recovery cannot reach the styling step
    assert terms["recovery"].requires_grad and terms["style_feature"].requires_grad


def test_the_cycle_is_blind_to_style_until_the_zero_initialised_style_modulations_learn():
    """Why notebook 07's cycle/recovery starts equal for any style and then rises: only the style modulations see it."""
    model = tiny_vista()
    for name, p in model.diffmlp.named_parameters():
        if "style_modulation" not in name:
            torch.nn.init.normal_(p, std=0.1)
    b = batches()
    style_token = model.style_token(b["reference"]["pooled_video"])

    def cycle(token):
        out = cycle_latents(model, b["content"], token, torch.Generator().manual_seed(0))
        return out["styled"], out["recovered"]
    with torch.no_grad():
        assert all(torch.equal(x, y) for x, y in zip(cycle(style_token), cycle(torch.zeros_like(style_token))))
        for name, p in model.diffmlp.named_parameters():
            if "style_modulation" in name:
                torch.nn.init.normal_(p, std=0.1)
        assert not torch.allclose(cycle(style_token)[0], cycle(torch.zeros_like(style_token))[0])


def test_pass_1_keeps_its_text_by_default_so_the_null_condition_is_learned_on_the_style_set():
    model, batch = tiny_vista(), batches()["content"]
    seen = []
    original = model.context

    def spy(tokens, valid, text, style_token):
        seen.append(text)
        return original(tokens, valid, text, style_token)
    model.context = spy
    assert Stage2Config().content_text_drop == 0
    for drop in (0.0, 1.0):
        content_pass(model, Stage2Config(vista=VISTA_CONFIG, content_text_drop=drop), batch, TermGuard(),
                     torch.Generator().manual_seed(0))
    kept, dropped = seen
    assert torch.equal(kept, batch["text"]) and not dropped.any()


def test_condition_dropout_proportions():
    keep_text, keep_style = condition_dropout(Stage2Config(), 100_000, "cpu", torch.Generator().manual_seed(0))
    both = ((keep_text == 0) & (keep_style == 0)).float().mean().item()
    text_only_dropped = ((keep_text == 0) & (keep_style == 1)).float().mean().item()
    style_only_dropped = ((keep_text == 1) & (keep_style == 0)).float().mean().item()
    assert abs(both - 0.05) < 0.005 and abs(text_only_dropped - 0.10) < 0.005 and abs(style_only_dropped - 0.10) < 0.005


def test_term_guard_drops_and_counts_non_finite_terms():
    guard = TermGuard()
    assert guard(torch.tensor(2.0)) == 2.0 and guard.skipped == 0
    assert guard(torch.tensor(float("nan"))) == 0 and guard(torch.tensor(float("inf"))) == 0 and guard.skipped == 2


def test_passes_can_be_switched_off_and_all_off_is_an_error():
    model, config = tiny_vista(), Stage2Config(vista=VISTA_CONFIG, use_cycle_pass=False, use_style_pass=False)
    losses = cross_batch_step(model, config, batches(), classifier(), TermGuard(), run_cycle=True)
    assert set(losses) == {"content/diffusion", "content/decoder", "total"}
    with pytest.raises(ValueError, match="every pass"):
        cross_batch_step(model, Stage2Config(use_content_pass=False, use_style_pass=False, use_cycle_pass=False),
                    batches(), classifier(), TermGuard(), run_cycle=True)


def test_a_step_under_bf16_autocast_keeps_losses_and_gradients_fp32():
    """The small preset trains Stage 2 in bf16 autocast (precision "auto" on a chip with bf16 units)."""
    model, config = tiny_vista(), Stage2Config(vista=VISTA_CONFIG)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        losses = cross_batch_step(model, config, batches(), classifier(), TermGuard(), run_cycle=True,
                             generator=torch.Generator().manual_seed(0))
    assert all(torch.isfinite(v) and v.dtype == torch.float32 for v in losses.values())
    losses["total"].backward()
    gradients = [p.grad for p in model.parameters() if p.grad is not None]
    assert len(gradients) > 20 and all(g.dtype == torch.float32 and torch.isfinite(g).all() for g in gradients)


def test_other_references_come_from_another_clip_of_the_same_style():
    from minivista.cross_batch import other_references
    style_clips = clips(9)                                          # styles 0, 1, 2, three clips each
    by_style: dict = {}
    for clip in style_clips:
        by_style.setdefault(clip.style, []).append(clip)
    pooled = other_references(style_clips, by_style, np.random.default_rng(0)).numpy()   # (9, 32)
    own = np.stack([c.pooled_video for c in style_clips])
    for row, clip in enumerate(style_clips):
        matches = [other for other in by_style[clip.style] if np.array_equal(other.pooled_video, pooled[row])]
        assert matches and matches[0].id != clip.id                   # a clip of its style, never itself
    assert not np.array_equal(pooled, own)
    single = {0: style_clips[:1]}                                   # a style with one clip falls back to it
    assert np.array_equal(other_references(style_clips[:1], single, np.random.default_rng(0)).numpy()[0], own[0])
    with pytest.raises(ValueError, match="style_reference"):
        Stage2Config(style_reference="neighbour")
