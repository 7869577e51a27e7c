"""vista.py: the whole model's shapes, what is frozen, the paper preset's size, the style routing, the attention bias."""

import numpy as np
import pytest
import torch
from helpers import clips, tiny_vista

from minivista.tokens import collate
from minivista.vista import VISTA_PRESETS, VISTAConfig, build_paper_vista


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


def test_the_alibi_bias_adds_no_parameters_and_reaches_the_transformer_through_a_checkpoint(tmp_path):
    from dataclasses import asdict

    from minivista.training import TrainConfig, Trainer
    from minivista.vista_training import described_vista, load_vista
    plain, alibi = tiny_vista(), tiny_vista(attention_bias="alibi")
    assert alibi.mar.config.attention_bias == "alibi"
    assert [p.shape for p in plain.parameters()] == [p.shape for p in alibi.parameters()]
    batch = collate(clips(2), np.random.default_rng(0), "cpu")
    style_token = alibi.style_token(batch["pooled_video"])
    alibi.load_state_dict(plain.state_dict())                                # the same weights
    plain_maps, alibi_maps = [], []
    plain.context(batch["tokens"], batch["valid"], batch["text"], style_token, plain_maps)
    alibi.context(batch["tokens"], batch["valid"], batch["text"], style_token, alibi_maps)
    near = (torch.arange(batch["valid"].shape[1])[:, None] - torch.arange(batch["valid"].shape[1])).abs() <= 1
    assert (alibi_maps[0] * near).sum(-1).mean() > (plain_maps[0] * near).sum(-1).mean()   # attention moves near
    trainer = Trainer(alibi, TrainConfig(steps=1, ema_decay=None), tmp_path / "checkpoint.pt",
                      run_config={"vista": described_vista(alibi.config), "dualae": asdict(alibi.dualae.config)})
    trainer.save()
    assert load_vista(tmp_path / "checkpoint.pt").mar.config.attention_bias == "alibi"
    assert "attention_bias" not in described_vista(plain.config)              # off: recorded as the first runs were
