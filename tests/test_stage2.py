"""MARTransformer, masking and unmasking, the VISTA model, the three passes and sampling."""

import math

import numpy as np
import pytest
import torch

from minivista.diffusion import DiffusionConfig
from minivista.dualae import DualAE, DualAEConfig
from minivista.guidance import Guidance
from minivista.mar import MARConfig, MARTransformer, corrupt, iterative_unmask, masked_after, training_mask
from minivista.stage2 import (Stage2Config, TermGuard, TokenClip, collate, condition_dropout, content_pass, cycle_latents,
                              cycle_pass, stage2_step)
from minivista.sampling import generate_features
from minivista.style_classifier import StyleClassifier, StyleClassifierConfig
from minivista.text import HashEncoder
from minivista.training import TrainConfig, Trainer
from minivista.vista import VISTA, VISTA_PRESETS, VISTAConfig, build_paper_vista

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


# ---------------------------------------------------------------------------------------------
# Masking policy and the unmasking sampler
# ---------------------------------------------------------------------------------------------

def test_training_mask_ratio_and_at_least_one_token():
    g = torch.Generator().manual_seed(0)
    valid = torch.arange(40)[None] < torch.tensor([40, 25, 1] * 2000)[:, None]
    masked = training_mask(valid, g)
    assert not (masked & ~valid).any()
    assert (masked.sum(1) >= 1).all()
    # E[cos(π/2 u)] = 2/π of each clip's tokens
    assert abs((masked[::3].sum(1).float() / 40).mean().item() - 2 / math.pi) < 0.02


def test_corruption_proportions():
    g = torch.Generator().manual_seed(0)
    tokens = torch.randn(200, 50, 8, generator=g)
    masked = torch.ones(200, 50, dtype=torch.bool)
    mask_latent = torch.full((8,), 7.0)
    out, kind = corrupt(tokens, masked, mask_latent, g)
    n = masked.sum().item()
    assert abs(kind["random"].sum().item() / n - 0.10) < 0.01
    assert abs(kind["mask"].sum().item() / n - 0.88) < 0.01
    assert abs(kind["kept"].sum().item() / n - 0.02) < 0.005
    assert torch.equal(out[kind["mask"]], mask_latent.expand(int(kind["mask"].sum()), 8))
    assert torch.equal(out[kind["kept"]], tokens[kind["kept"]])


def test_unmasking_schedule_ends_at_zero_and_never_grows():
    for length in (1, 5, 18, 49):
        counts = masked_after(length, 18)
        assert counts[-1] == 0 and all(a >= b for a, b in zip([length] + counts, counts))


@pytest.mark.parametrize("policy", ["mar", "mardm"])
def test_unmasking_reveals_every_token_exactly_once(policy):
    valid = torch.arange(12)[None] < torch.tensor([12, 7, 3])[:, None]
    calls = []                                            # (masked, wanted) of every call

    def sample(tokens, masked, wanted):
        assert not (wanted & ~masked).any() and torch.equal(tokens[masked], torch.zeros_like(tokens[masked]))
        calls.append((masked.clone(), wanted.clone()))
        return torch.full(tokens.shape, float(len(calls)))  # token value = the call that sampled it
    tokens = iterative_unmask(sample, valid, 4, iterations=5, policy=policy, generator=torch.Generator().manual_seed(0))
    masks = [m for m, _ in calls] + [torch.zeros_like(valid)]
    revealed = sum((before & ~after).long() for before, after in zip(masks, masks[1:]))
    assert torch.equal(revealed, valid.long())            # each valid position revealed once, padding never
    assert torch.equal(calls[0][0], valid)
    assert (tokens[~valid] == 0).all()
    for k, (before, after) in enumerate(zip(masks, masks[1:])):   # a token keeps the value of the call revealing it
        assert (tokens[before & ~after] == k + 1).all()
    sampled = sum(w.long() for _, w in calls)
    if policy == "mar":
        assert torch.equal(sampled, valid.long())         # MAR samples each token exactly once
    else:
        assert (sampled[valid] >= 1).all() and sampled.sum() > valid.sum()


# ---------------------------------------------------------------------------------------------
# The transformer and the model
# ---------------------------------------------------------------------------------------------

def test_padding_does_not_change_the_valid_positions():
    torch.manual_seed(0)
    mar = MARTransformer(MARConfig(token_dim=6, width=16, depth=2, heads=2, condition_dim=5))
    for p in mar.parameters():
        torch.nn.init.normal_(p, std=0.3)
    tokens, text = torch.randn(1, 9, 6), torch.randn(1, 5)
    short = mar(tokens[:, :6], torch.ones(1, 6, dtype=torch.bool), text)
    padded_tokens = torch.cat([tokens[:, :6], torch.randn(1, 3, 6) * 50], dim=1)
    padded = mar(padded_tokens, torch.arange(9)[None] < 6, text)
    assert torch.allclose(short, padded[:, :6], atol=1e-5)
    with pytest.raises(ValueError, match="text must be"):
        mar(tokens, torch.ones(1, 9, dtype=torch.bool), torch.randn(1, 4))


def test_vista_shapes_for_variable_lengths_with_padding():
    model = tiny_vista()
    batch = collate(clips(4), np.random.default_rng(0), "cpu")
    length = batch["tokens"].shape[1]
    style_token = model.style_token(batch["pooled_video"])
    assert style_token.shape == (4, 24)
    assert model.context(batch["tokens"], batch["valid"], batch["text"], style_token).shape == (4, length, 32)
    assert model.decode(batch["tokens"]).shape == (4, 4 * length, 67)
    assert batch["frames"].sum() == 4 * batch["valid"].sum()


def test_frozen_encoders_and_trainable_decoder():
    model = tiny_vista()
    assert not any(p.requires_grad for p in model.dualae.motion_encoder.parameters())
    assert not any(p.requires_grad for p in model.dualae.video_encoder.parameters())
    assert all(p.requires_grad for p in model.dualae.decoder.parameters())
    assert all(p.requires_grad for p in model.style_mlp.parameters())


def test_paper_preset_parameter_count_on_the_meta_device():
    with torch.device("meta"):
        model = build_paper_vista()
    c = VISTA_PRESETS["paper"]
    w, z, s, C = c.mlp_width, c.mar_width, c.style_dim, c.token_dim
    block = 2 * w + 2 * (w * w + w) + (w * 3 * w + 3 * w)                  # LN, MLP, content modulation
    style_block = block + (s * 3 * w + 3 * w)
    final = (w * 2 * w + 2 * w) + (s * 2 * w + 2 * w) + (w * C + C)
    stem = (C * w + w) + (256 * w + w) + (w * w + w) + (z * w + w)          # input, time MLP, context
    expected_diffmlp = stem + 16 * block + 8 * style_block + final
    assert sum(p.numel() for p in model.diffmlp.parameters()) == expected_diffmlp
    hidden = 4 * z
    mar_block = (z * 3 * z + 3 * z) + (z * z + z) + (z * hidden + hidden) + (hidden * z + z) + (z * 6 * z + 6 * z)
    expected_mar = C + (C * z + z) + (c.text_dim * z + z) + c.mar_depth * mar_block + 2 * z
    assert sum(p.numel() for p in model.mar.parameters()) == expected_mar
    assert 400e6 < expected_diffmlp < 450e6     # about 423M: 24 blocks of 1792, with per-token modulation


def test_style_routing_early_sends_style_through_the_transformer_only():
    late, early = tiny_vista(), tiny_vista(style_routing="early")
    assert late.mar.style_condition is None and early.mar.style_condition is not None
    assert early.diffmlp.net.final.style_modulation is None
    assert len(early.diffmlp.net.blocks) == len(late.diffmlp.net.blocks)   # same depth either way
    with pytest.raises(ValueError, match="style_routing"):
        VISTAConfig(style_routing="middle")


# ---------------------------------------------------------------------------------------------
# Passes and training
# ---------------------------------------------------------------------------------------------

def classifier():
    torch.manual_seed(1)
    return StyleClassifier(StyleClassifierConfig(width=16, num_styles=3)).requires_grad_(False)


def batches(seed=0):
    rng = np.random.default_rng(seed)
    return {"content": collate(clips(6, seed, style=False), rng, "cpu"), "style": collate(clips(6, seed + 1), rng, "cpu"),
            "reference": collate(clips(6, seed + 2), rng, "cpu")}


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
    """Why notebook 06's cycle/recovery starts equal for any style and then rises: only the style modulations see it."""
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
    losses = stage2_step(model, config, batches(), classifier(), TermGuard(), run_cycle=True)
    assert set(losses) == {"content/diffusion", "content/decoder", "total"}
    with pytest.raises(ValueError, match="every pass"):
        stage2_step(model, Stage2Config(use_content_pass=False, use_style_pass=False, use_cycle_pass=False),
                    batches(), classifier(), TermGuard(), run_cycle=True)


def test_a_short_training_run_lowers_the_loss(tmp_path):
    model, config = tiny_vista(), Stage2Config(vista=VISTA_CONFIG)
    trainer = Trainer(model, TrainConfig(steps=80, lr=3e-3, ema_decay=None), tmp_path / "ckpt.pt")
    fixed = [batches(seed) for seed in range(4)]
    guard, cls = TermGuard(), classifier()
    history = trainer.fit(lambda step, _: stage2_step(model, config, fixed[step % 4], cls, guard, run_cycle=step % 2 == 0,
                                                      generator=torch.Generator().manual_seed(step)))
    first = np.mean([h["content/diffusion"] + h["style/diffusion"] for h in history[:10]])
    last = np.mean([h["content/diffusion"] + h["style/diffusion"] for h in history[-10:]])
    assert last < 0.8 * first and guard.skipped == 0
    assert any("cycle/recovery" in h for h in history)


def test_a_step_under_bf16_autocast_keeps_losses_and_gradients_fp32():
    """The small preset trains Stage 2 in bf16 autocast (precision "auto" on a chip with bf16 units)."""
    model, config = tiny_vista(), Stage2Config(vista=VISTA_CONFIG)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        losses = stage2_step(model, config, batches(), classifier(), TermGuard(), run_cycle=True,
                             generator=torch.Generator().manual_seed(0))
    assert all(torch.isfinite(v) and v.dtype == torch.float32 for v in losses.values())
    losses["total"].backward()
    gradients = [p.grad for p in model.parameters() if p.grad is not None]
    assert len(gradients) > 20 and all(g.dtype == torch.float32 and torch.isfinite(g).all() for g in gradients)


# ---------------------------------------------------------------------------------------------
# Sampling
# ---------------------------------------------------------------------------------------------

def trained_like(seed=0):
    model = tiny_vista(seed)
    for p in list(model.mar.parameters()) + list(model.diffmlp.parameters()):
        torch.nn.init.normal_(p, std=0.05)
    return model.eval()


@pytest.mark.parametrize("guidance", [Guidance("2way", 4.5), Guidance("3way", 4.5, 2.0)])
def test_sampling_is_reproducible_for_a_seed_and_has_the_asked_lengths(guidance):
    model = trained_like()
    text, style = torch.randn(2, 12), torch.randn(2, 24)
    run = [model.generate(text, style, [5, 9], guidance, generator=torch.Generator().manual_seed(s)) for s in (3, 3, 4)]
    assert [m.shape for m in run[0]] == [(20, 67), (36, 67)]
    assert all(torch.equal(a, b) for a, b in zip(run[0], run[1]))
    assert not torch.equal(run[0][1], run[2][1])


def test_without_a_style_3way_samples_what_2way_samples():
    """Why evaluation samples base (no style) as 2-way whatever the guidance, and reproduce lets its
    2-way and 3-way rows share those samples: with the null style, 3-way's style term is zero."""
    from minivista.evaluation import setting_guidance
    model = trained_like()
    text, null_style = torch.randn(2, 12), torch.zeros(2, 24)
    two, three = (model.generate(text, null_style, [5, 9], guidance, generator=torch.Generator().manual_seed(3))
                  for guidance in (Guidance("2way", 4.5), Guidance("3way", 4.5, 2.0)))
    assert all(torch.allclose(a, b, atol=1e-5) for a, b in zip(two, three))
    styled = model.generate(text, torch.randn(2, 24), [5, 9], Guidance("3way", 4.5, 2.0), generator=torch.Generator().manual_seed(3))
    assert not torch.allclose(styled[0], three[0], atol=1e-3)  # with a style the two differ: the check above can fail
    assert setting_guidance("base", Guidance("3way", 4.5, 2.0)) == Guidance("2way", 4.5)
    assert setting_guidance("styled", Guidance("3way", 4.5, 2.0)) == Guidance("3way", 4.5, 2.0)


def test_generated_features_are_float32_under_bf16_autocast():
    """Evaluation samples in bf16 autocast; the evaluators and metrics read float32 motions."""
    model = trained_like()
    encoder = HashEncoder(dim=12)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        features = generate_features(model, encoder, ["walk forward", "turn left"], [None, None], [40, 60], Guidance(), seed=0)
    assert [f.dtype for f in features] == [torch.float32] * 2 and [f.shape for f in features] == [(40, 67), (60, 67)]


def test_sampling_rejects_lengths_out_of_range():
    model = trained_like()
    with pytest.raises(ValueError, match="lengths must be"):
        model.sample_tokens(torch.randn(1, 12), torch.zeros(1, 24), [21], Guidance())
    with pytest.raises(ValueError, match="lengths must be"):
        model.sample_tokens(torch.randn(1, 12), torch.zeros(1, 24), [0], Guidance())


def test_other_references_come_from_another_clip_of_the_same_style():
    from minivista.stage2 import other_references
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


def test_snapshots_keep_the_state_at_every_interval(tmp_path):
    from minivista.training import load_checkpoint, snapshot_path
    model, config = tiny_vista(), Stage2Config(vista=VISTA_CONFIG, use_cycle_pass=False)
    trainer = Trainer(model, TrainConfig(steps=6, lr=1e-3, ema_decay=0.9), tmp_path / "checkpoint.pt", snapshot_every=3)
    fixed, cls, guard = batches(), classifier(), TermGuard()
    trainer.fit(lambda step, _: stage2_step(model, config, fixed, cls, guard, run_cycle=False))
    assert sorted(p.name for p in (tmp_path / "snapshots").iterdir()) == ["step-000003.pt", "step-000006.pt"]
    third, sixth = load_checkpoint(snapshot_path(tmp_path / "checkpoint.pt", 3)), load_checkpoint(tmp_path / "checkpoint.pt")
    assert third["step"] == 3 and sixth["step"] == 6
    assert any(not torch.equal(third["ema"][k], sixth["ema"][k]) for k in third["ema"])  # a copy of then, not of now
