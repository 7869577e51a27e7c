"""baselines/: each starts as its prior (zero ControlNet, zero LoRA), keeps the prior frozen, merges
LoRA exactly, and trains and samples end to end on tiny data."""

import math
from dataclasses import asdict, replace

import numpy as np
import pytest
import torch
from helpers import DUALAE, clips

from minivista import pipeline
from minivista.atomic_io import cache_key
from minivista.baselines.denoiser import EncoderLayer, described_baseline, guided_sample, masked_mse, stored_config
from minivista.baselines.lora_mdm import (LORA_MDM_PRESETS, LoRALinear, LoRAMDM, LoRAMDMConfig, add_lora, load_lora_mdm, merge_lora,
                                          phase, pool_reference, styled_caption, train_lora_mdm)
from minivista.baselines.smoodi import SMOODI_GUIDANCE, SMOODI_PRESETS, SMooDi, SMooDiConfig, load_smoodi, shuffle_spans, train_smoodi
from minivista.config import get_scale
from minivista.diffusion import X0_CLIP, DiffusionConfig, GaussianDiffusion
from minivista.dualae import DualAE
from minivista.guidance import Guidance
from minivista.motion import Normalizer
from minivista.text import HashEncoder
from minivista.tokens import TokenData

SMOODI = SMOODI_PRESETS["ci"]
LORA_MDM = LORA_MDM_PRESETS["ci"]


def token_data():
    content, style = clips(10, 0, style=False), clips(9, 1)
    for clip in content + style:
        clip.captions = ["a person walks", "someone jogs"]
    return TokenData(Normalizer(np.zeros(67, np.float32), np.ones(67, np.float32)), ["A", "B", "C"],
                     np.zeros(16, np.float32), np.ones(16, np.float32),
                     {"train": content, "val": [], "test": []}, {"train": style, "val": [], "test": []})


def video_features(data):
    rng = np.random.default_rng(3)
    return {c.id: rng.standard_normal((2, len(c.tokens), DUALAE.video_dim)).astype(np.float32) for c in data.style["train"]}


def inputs(batch=3, length=6, channels=16, text_dim=12, seed=0):
    g = torch.Generator().manual_seed(seed)
    valid = torch.arange(length)[None] < torch.tensor([length, length - 2, 3])[:batch, None]
    return (torch.randn(batch, length, channels, generator=g), torch.randint(0, 1000, (batch,), generator=g),
            torch.randn(batch, text_dim, generator=g), valid)


# ---------------------------------------------------------------------------------------------
# Shared pieces
# ---------------------------------------------------------------------------------------------

def test_padded_positions_change_nothing_at_the_real_ones():
    torch.manual_seed(0)
    layer = EncoderLayer(16, 2, 32, 0.0).eval()
    x = torch.randn(1, 5, 16)
    padding = torch.tensor([[False, False, False, True, True]])
    changed = x.clone()
    changed[:, 3:] = 100 * torch.randn(1, 2, 16)
    assert torch.allclose(layer(x, padding)[:, :3], layer(changed, padding)[:, :3], atol=1e-5)


def test_masked_mse_reads_only_the_real_positions():
    prediction, target = torch.zeros(1, 4, 2), torch.tensor([[[1.0, 1.0], [1.0, 1.0], [9.0, 9.0], [9.0, 9.0]]])
    assert masked_mse(prediction, target, torch.tensor([[True, True, False, False]])).item() == pytest.approx(1.0)


def test_the_guided_sampler_clips_x0_so_one_bad_first_step_cannot_blow_up():
    """ε̂ = 0 is off by about x_T at the first step, where sqrt(ᾱ) is 5e-5: unclipped, x̂_0 ~ 2e4."""
    schedule = GaussianDiffusion(DiffusionConfig(sample_steps=10), respaced=True)
    x = guided_sample(lambda x_t, t, branches: {branch: torch.zeros_like(x_t) for branch in branches}, Guidance("2way", 2.5),
                      schedule, (4, 6, 3), predicts_x0=False, generator=torch.Generator().manual_seed(0))
    unclipped = schedule.predict_x0(torch.ones(1), torch.tensor([len(schedule) - 1]), torch.zeros(1))
    assert unclipped.item() > 1e4 and x.abs().max().item() <= X0_CLIP + 1e-4


def test_text_unit_rms_feeds_each_text_map_sqrt_dim_times_the_frozen_vector():
    torch.manual_seed(0)
    assert LORA_MDM.text_unit_rms and SMOODI.text_unit_rms    # the presets' choice
    plain = LoRAMDM(replace(LORA_MDM, text_unit_rms=False)).eval()
    unit = LoRAMDM(LORA_MDM).eval()
    unit.load_state_dict(plain.state_dict())
    x_t, t, _, valid = inputs(channels=67)
    text = torch.randn(3, LORA_MDM.text_dim)
    gained = plain.mdm(x_t, t, math.sqrt(LORA_MDM.text_dim) * text, valid)
    assert torch.allclose(unit.mdm(x_t, t, text, valid), gained, atol=1e-5)
    assert not torch.allclose(plain.mdm(x_t, t, text, valid), gained, atol=1e-3)
    unit_smoodi = smoodi()
    plain_smoodi = SMooDi(replace(unit_smoodi.config, text_unit_rms=False), unit_smoodi.dualae).eval()
    plain_smoodi.load_state_dict(unit_smoodi.state_dict())
    z_t, t, text, valid = inputs()
    gained = plain_smoodi(z_t, t, math.sqrt(12) * text, valid)
    assert torch.allclose(unit_smoodi(z_t, t, text, valid), gained, atol=1e-5)
    assert not torch.allclose(plain_smoodi(z_t, t, text, valid), gained, atol=1e-3)


def test_text_unit_rms_is_recorded_only_when_on_so_earlier_runs_keep_their_folders_and_load():
    scale = get_scale("ci")
    for method, preset, config_class, kind in (("lora-mdm", LORA_MDM, LoRAMDMConfig, "lora_mdm"),
                                               ("smoodi", SMOODI, SMooDiConfig, "smoodi")):
        config = replace(preset, text_unit_rms=False, **{"standardised_reference": False} if kind == "lora_mdm" else {})
        assert "text_unit_rms" not in described_baseline(config)
        on = described_baseline(replace(config, text_unit_rms=True))
        assert on.pop("text_unit_rms") is True and on == described_baseline(config)
        as_before = {name: value for name, value in asdict(config).items()   # what runs recorded before both options
                     if name not in ("text_unit_rms", "standardised_reference")}
        before = cache_key([as_before, str(pipeline.dualae_run_dir(scale) / "checkpoint.pt")], 8)
        assert pipeline.baseline_run_dir(scale, method, config).name == f"{method}-{before}"
        unit_folder = pipeline.baseline_run_dir(scale, method, replace(config, text_unit_rms=True))
        assert unit_folder != pipeline.baseline_run_dir(scale, method, config)
        assert pipeline.baseline_run_dir(scale, method) == pipeline.baseline_run_dir(scale, method, preset) != \
            pipeline.baseline_run_dir(scale, method, config)
        default = pipeline.baseline_run_dir(scale, method)     # another training seed trains into a folder of its own
        assert pipeline.baseline_run_dir(scale, method, seed=scale.seed) == default
        assert pipeline.baseline_run_dir(scale, method, seed=scale.seed + 1).name == f"{default.name}-train-seed{scale.seed + 1}"
        for flag in (False, True):
            recorded = described_baseline(replace(config, text_unit_rms=flag, prior_train=None, adaptor_train=None))
            assert stored_config({"run_config": {kind: recorded}}, kind, config_class).text_unit_rms is flag


# ---------------------------------------------------------------------------------------------
# LoRA-MDM
# ---------------------------------------------------------------------------------------------

def test_lora_starts_as_the_base_map_and_merges_to_the_same_outputs():
    torch.manual_seed(0)
    base = torch.nn.Linear(8, 6)
    lora = LoRALinear(base, rank=5, alpha=5.0)
    x = torch.randn(4, 8)
    assert torch.equal(lora(x), base(x))                                   # B = 0
    torch.nn.init.normal_(lora.up.weight)
    assert not torch.allclose(lora(x), base(x))
    assert torch.allclose(lora.merged()(x), lora(x), atol=1e-5)
    assert not base.weight.requires_grad and lora.up.weight.requires_grad


def test_lora_mdm_with_zero_adapters_and_no_prefix_is_its_prior():
    torch.manual_seed(0)
    model = LoRAMDM(LORA_MDM).eval()
    x_t, t, _, valid = inputs(channels=67)
    text = torch.randn(3, LORA_MDM.text_dim)
    before = model.mdm(x_t, t, text, valid)
    model.add_adapters()
    assert torch.equal(model.mdm(x_t, t, text, valid), before)
    trainable = {n for n, p in model.named_parameters() if p.requires_grad}
    assert trainable and all(".down." in n or ".up." in n or n.startswith("mdm.prefix") for n in trainable)
    pooled = torch.randn(3, 2, LORA_MDM.segments, LORA_MDM.video_dim)
    assert torch.equal(model.mdm(x_t, t, text, valid, pooled, torch.zeros(3, dtype=torch.bool)), before)  # prefix off
    assert not torch.allclose(model.mdm(x_t, t, text, valid, pooled, torch.ones(3, dtype=torch.bool)), before)


def test_merging_lora_keeps_the_model_s_outputs():
    torch.manual_seed(0)
    model = LoRAMDM(LORA_MDM).eval()
    add_lora(model.mdm, 5, 5.0)
    for name, p in model.named_parameters():
        if name.endswith("up.weight"):
            torch.nn.init.normal_(p, std=0.1)
    x_t, t, _, valid = inputs(channels=67)
    text = torch.randn(3, LORA_MDM.text_dim)
    before = model.mdm(x_t, t, text, valid)
    merge_lora(model.mdm)
    assert not any(isinstance(m, LoRALinear) for m in model.modules())
    assert torch.allclose(model.mdm(x_t, t, text, valid), before, atol=1e-5)


def test_pool_reference_averages_spans_and_refuses_short_references():
    features = np.arange(2 * 8 * 3, dtype=np.float32).reshape(2, 8, 3)
    pooled = pool_reference(features, 4)
    assert pooled.shape == (2, 4, 3) and torch.allclose(pooled[0, 0], torch.from_numpy(features[0, :2].mean(0)))
    with pytest.raises(ValueError, match="steps >= 4"):
        pool_reference(features[:, :3], 4)


def test_standardised_reference_takes_the_shared_offset_off_before_the_prefix_map():
    torch.manual_seed(0)
    assert LORA_MDM.standardised_reference                   # the presets' choice
    plain = LoRAMDM(replace(LORA_MDM, standardised_reference=False)).eval()
    standardised = LoRAMDM(LORA_MDM).eval()
    standardised.load_state_dict(plain.state_dict(), strict=False)          # the same weights; its statistics unset
    offset = 5 * torch.rand(LORA_MDM.video_dim)                             # the ViViT features: a large shared part ...
    references = offset + 0.02 * torch.randn(6, 2, LORA_MDM.segments, LORA_MDM.video_dim)   # ... and small differences
    standardised.mdm.standardise_references(references)
    unit = (references - standardised.mdm.reference_mean) / standardised.mdm.reference_std
    flat = unit.flatten(0, 2)
    assert torch.allclose(flat.mean(0), torch.zeros(LORA_MDM.video_dim), atol=1e-4)
    assert torch.allclose(flat.std(0), torch.ones(LORA_MDM.video_dim), atol=1e-4)
    assert torch.allclose(standardised.mdm.prefix_tokens(references), plain.mdm.prefix_tokens(unit), atol=1e-5)

    def spread(tokens):  # how far the references' prefixes are apart, over how large a prefix is
        tokens = tokens.detach()
        return float(tokens.std(0).mean() / tokens.abs().mean())
    assert spread(standardised.mdm.prefix_tokens(references)) > 5 * spread(plain.mdm.prefix_tokens(references))


def test_standardised_reference_is_recorded_only_when_on_and_its_statistics_load_back(tmp_path):
    raw = replace(LORA_MDM, standardised_reference=False)
    assert "standardised_reference" not in described_baseline(raw)
    assert "standardised_reference" not in described_baseline(SMOODI)
    config = LORA_MDM
    assert described_baseline(config)["standardised_reference"] is True
    assert pipeline.baseline_run_dir(get_scale("ci"), "lora-mdm", raw) != pipeline.baseline_run_dir(get_scale("ci"), "lora-mdm")
    data = token_data()
    features = video_features(data)
    model, _ = train_lora_mdm(config, data, features, HashEncoder(dim=12), tmp_path / "text", tmp_path / "run")
    pooled = torch.stack([pool_reference(features[clip.id], config.segments) for clip in data.style["train"]])
    assert torch.allclose(model.mdm.reference_mean, pooled.flatten(0, 2).mean(0), atol=1e-6)
    loaded = load_lora_mdm(tmp_path / "run" / "adaptor.pt")
    assert loaded.config.standardised_reference
    assert torch.equal(loaded.mdm.reference_mean, model.mdm.reference_mean)
    assert torch.equal(loaded.mdm.reference_std, model.mdm.reference_std)


def test_the_curriculum_goes_text_then_mixed_then_video():
    assert [phase(s, 9) for s in (0, 2, 3, 5, 6, 8)] == ["text", "text", "mixed", "mixed", "video", "video"]
    assert styled_caption("A person walks.", "Chicken") == "A person walks in the Chicken style."


def test_lora_mdm_trains_keeps_its_prior_frozen_and_samples(tmp_path):
    data = token_data()
    features = video_features(data)
    model, report = train_lora_mdm(LORA_MDM, data, features, HashEncoder(dim=12), tmp_path / "text", tmp_path / "run")
    prior = torch.load(tmp_path / "run" / "prior.pt", weights_only=False)["ema"]
    state = model.mdm.state_dict()
    for name, value in prior.items():  # every prior weight, now the LoRA's base, unchanged
        key = name if name in state else name.replace("attention.query.", "attention.query.base.").replace(
            "attention.key.", "attention.key.base.").replace("attention.value.", "attention.value.base.").replace(
            "attention.out.", "attention.out.base.")
        if not name.startswith(("prefix", "reference_")):  # the prefix map and its input's statistics are the adaptor's
            assert torch.equal(state[key], value), name
    assert any(not torch.equal(state[n], prior[n]) for n in prior if n.startswith("prefix"))  # the projection trained
    assert report["trainable_adaptor_parameters"] > 0
    loaded = load_lora_mdm(tmp_path / "run" / "adaptor.pt")
    text = torch.randn(2, 12)
    references = [features[data.style["train"][0].id], None]
    out = loaded.generate_from_references(text, references, [5, 3], Guidance("2way", 2.5), generator=torch.Generator().manual_seed(0))
    assert [tuple(o.shape) for o in out] == [(20, 67), (12, 67)] and all(torch.isfinite(o).all() for o in out)
    unmerged = model.generate_from_references(text, references, [5, 3], Guidance("2way", 2.5), generator=torch.Generator().manual_seed(0))
    assert all(torch.allclose(a, b, atol=1e-4) for a, b in zip(out, unmerged))  # merged = unmerged, sampled


# ---------------------------------------------------------------------------------------------
# SMooDi
# ---------------------------------------------------------------------------------------------

def smoodi(seed=0):
    torch.manual_seed(seed)
    return SMooDi(SMOODI.__class__(**{**SMOODI.__dict__, "token_dim": 16, "video_latent_dim": 16, "text_dim": 12}),
                  DualAE(DUALAE)).eval()


def test_smoodi_with_a_zero_controlnet_is_its_prior_whatever_the_style():
    model = smoodi()
    z_t, t, text, valid = inputs()
    before = model(z_t, t, text, valid)
    model.add_adaptor()
    style = torch.randn(3, model.config.width)
    assert torch.equal(model(z_t, t, text, valid, style), before)
    assert not any(p.requires_grad for p in model.prior.parameters())
    assert not any(p.requires_grad for p in model.dualae.parameters())
    for zero in model.adaptor.zero:  # a trained adaptor moves the prior's output
        torch.nn.init.normal_(zero.weight, std=0.1)
    assert not torch.allclose(model(z_t, t, text, valid, style), before)


def test_the_controlnet_copy_starts_from_the_prior_s_weights():
    model = smoodi()
    model.add_adaptor()
    copy, prior = model.adaptor.copy.state_dict(), model.prior.state_dict()
    assert all(torch.equal(value, prior[name]) for name, value in copy.items())


def test_shuffle_spans_permutes_within_spans_and_keeps_the_rest():
    latent = torch.arange(10.0)[None].repeat(2, 1)
    shuffled = shuffle_spans(latent, 9, 4, torch.Generator().manual_seed(0))
    assert sorted(shuffled[0, :4].tolist()) == [0, 1, 2, 3] and sorted(shuffled[0, 4:8].tolist()) == [4, 5, 6, 7]
    assert shuffled[0, 8:].tolist() == [8, 9] and torch.equal(shuffled[0], shuffled[1])
    assert not torch.equal(shuffled, latent)


def test_smoodi_trains_keeps_its_prior_frozen_and_samples(tmp_path):
    data = token_data()
    features = video_features(data)
    torch.manual_seed(0)
    model, report = train_smoodi(SMOODI, DualAE(DUALAE), data, features, tmp_path / "run", tmp_path / "stage1.pt")
    prior = torch.load(tmp_path / "run" / "prior.pt", weights_only=False)["ema"]
    assert all(torch.equal(model.prior.state_dict()[n], v) for n, v in prior.items())
    assert any(zero.weight.abs().sum() > 0 for zero in model.adaptor.zero)      # the ControlNet learned something
    assert report["trainable_adaptor_parameters"] > 0
    loaded = load_smoodi(tmp_path / "run" / "adaptor.pt")
    text = torch.randn(2, 12)
    guidance = Guidance(SMOODI_GUIDANCE, SMOODI.s_text, SMOODI.s_style)
    references = [features[data.style["train"][0].id], None]
    out = loaded.generate_from_references(text, references, [5, 3], guidance, generator=torch.Generator().manual_seed(0))
    assert [tuple(o.shape) for o in out] == [(20, 67), (12, 67)] and all(torch.isfinite(o).all() for o in out)
    again = loaded.generate_from_references(text, references, [5, 3], guidance, generator=torch.Generator().manual_seed(0))
    assert all(torch.equal(a, b) for a, b in zip(out, again))                   # seeded: the same samples


def test_the_user_sampler_hands_a_baseline_its_references_features():
    from minivista.sampling import StyleReference, generate_features
    model = smoodi()
    model.add_adaptor()
    reference = StyleReference("A", "s0", np.random.default_rng(0).standard_normal((2, 12, DUALAE.video_dim)).astype(np.float32))
    out = generate_features(model, HashEncoder(dim=12), ["a person walks", "someone jogs"], [reference, None], [40, 48],
                            Guidance(SMOODI_GUIDANCE, 7.5, 1.5), seed=0)
    assert [tuple(o.shape) for o in out] == [(40, 67), (48, 67)]
    with pytest.raises(ValueError, match="length"):
        generate_features(model, HashEncoder(dim=12), ["a person walks"], [None], [42], Guidance("2way", 2.5), seed=0)
