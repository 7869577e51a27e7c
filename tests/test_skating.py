"""The skating diagnosis on cases with known answers (minivista/skating.py)."""

import numpy as np
import torch

from helpers import trained_like
from minivista.guidance import Guidance
from minivista.skating import (attention_locality, by_content_code, every_other, floor_offset, high_frequency_share, neighbour_ridge,
                               neighbour_use, noised_tokens, resampled_tokens, ridge_fill, rms_error, running_split)


def sliding_walk(frames=40, speed=1.0, foot_height=0.0):
    """(T, 22, 3) joints: every joint moves forward at `speed` m/s, the feet at `foot_height`."""
    joints = np.zeros((frames, 22, 3))
    joints[:, :, 1] = 0.5
    joints[:, (10, 11), 1] = foot_height
    joints[:, :, 2] = np.arange(frames)[:, None] * speed / 20
    return joints


def test_by_content_code_groups_skating_and_speeds_by_code():
    generated = [sliding_walk(speed=1.0), sliding_walk(speed=0.2), sliding_walk(speed=2.0, foot_height=0.3)]
    truths = [sliding_walk(speed=2.0)] * 3
    rows = by_content_code(generated, truths, ["FR", "ID", "FR"])
    assert rows["FR"]["count"] == 2 and rows["ID"]["count"] == 1
    assert np.isclose(rows["FR"]["skating"], 0.5)        # one slides on the floor, one moves 30 cm above it
    assert rows["ID"]["skating"] == 0.0                  # 0.2 m/s is under the 0.5 m/s threshold
    assert np.isclose(rows["FR"]["true_speed"], 2.0) and np.isclose(rows["FR"]["generated_speed"], 1.5)


def test_floor_offset_lifts_sunk_feet_out_of_contact():
    sunk = [sliding_walk(foot_height=-0.01)]
    out = floor_offset(sunk, offsets_m=(0.01, 0.07))
    assert np.isclose(out["median_lowest_foot_cm"], -1.0)
    assert out["skating_lifted_by_cm"]["+1"] == 1.0 and out["skating_lifted_by_cm"]["+7"] == 0.0


def test_high_frequency_share_separates_fast_from_slow_oscillation():
    steps = np.arange(48)[:, None]
    fast = np.cos(2 * np.pi * steps / 2.75) * np.ones((1, 8))    # a running stride: 11 frames, 2.75 tokens
    slow = np.cos(2 * np.pi * steps / 12) * np.ones((1, 8))
    assert high_frequency_share(fast) > 0.9 and high_frequency_share(slow) < 0.1


def test_running_split_reads_running_codes_apart():
    out = running_split(np.array([0.4, 0.2, 0.0, 0.1]), ["FR", "BR", "FW", "ID"])
    assert np.isclose(out["running"], 0.3) and np.isclose(out["other"], 0.05) and np.isclose(out["all"], 0.175)


def test_resampled_tokens_replace_every_valid_token_and_leave_padding():
    model = trained_like()
    tokens = torch.randn(2, 7, 16)
    valid = torch.arange(7)[None] < torch.tensor([7, 4])[:, None]
    text, style = torch.randn(2, 12), torch.randn(2, 24)
    out = resampled_tokens(model, tokens, valid, text, style, Guidance("2way", 2.0), torch.Generator().manual_seed(0))
    assert out.shape == tokens.shape
    assert (out[valid] != tokens[valid]).all(dim=-1).all()     # every valid token sampled again
    assert torch.equal(out[~valid], tokens[~valid])            # padding untouched


def test_noised_tokens_has_the_asked_size_and_spares_padding():
    tokens = torch.zeros(4, 50, 16)
    valid = torch.arange(50)[None] < torch.tensor([50, 50, 50, 10])[:, None]
    noised = noised_tokens(tokens, valid, 0.2, torch.Generator().manual_seed(0))
    assert abs(noised[valid].std().item() - 0.2) < 0.01
    assert torch.equal(noised[~valid], tokens[~valid])


def test_every_other_keeps_inner_odd_positions_with_both_neighbours():
    valid = torch.arange(6)[None] < torch.tensor([6, 3])[:, None]
    assert every_other(valid).nonzero().tolist() == [[0, 1], [0, 3], [1, 1]]


def test_ridge_map_recovers_a_linear_interpolation():
    steps = np.arange(30, dtype=np.float64)[:, None]
    sequences = [a + b * steps * np.ones((1, 4)) for a, b in ((0.0, 0.1), (1.0, -0.2), (-0.5, 0.05))]
    weights = neighbour_ridge(sequences, penalty=1e-9)
    tokens = torch.tensor(0.3 - 0.07 * steps * np.ones((1, 4)), dtype=torch.float32)[None]
    valid = torch.ones(1, 30, dtype=torch.bool)
    masked = every_other(valid)
    filled = ridge_fill(tokens, masked, weights)
    assert rms_error(filled, tokens, masked) < 1e-3
    assert torch.equal(filled[~masked], tokens[~masked])


def test_attention_locality_of_uniform_attention_is_the_uniform_share():
    model = trained_like()
    for block in model.mar.blocks:   # zero queries and keys: every score equal, attention uniform
        torch.nn.init.zeros_(block.qkv.weight), torch.nn.init.zeros_(block.qkv.bias)
    valid = torch.arange(9)[None] < torch.tensor([9, 6])[:, None]
    out = attention_locality(model, torch.randn(2, 9, 16), valid, every_other(valid), torch.randn(2, 12), torch.randn(2, 24))
    assert len(out["blocks"]) == len(model.mar.blocks) and len(out["blocks"][0]) == model.config.mar_heads
    assert np.allclose(out["blocks"], out["uniform"], atol=1e-6)


def test_attention_maps_are_the_blocks_softmax_and_leave_the_output_alone():
    model = trained_like()
    tokens, text = torch.randn(2, 8, 16), torch.randn(2, 12)
    valid = torch.arange(8)[None] < torch.tensor([8, 5])[:, None]
    maps = []
    with torch.no_grad():
        with_maps = model.mar(tokens, valid, text, None, maps)
        assert torch.equal(with_maps, model.mar(tokens, valid, text))
    assert len(maps) == len(model.mar.blocks) and maps[0].shape == (2, model.config.mar_heads, 8, 8)
    assert torch.allclose(maps[0].sum(-1), torch.ones(2, model.config.mar_heads, 8))
    assert (maps[0][1, :, :, 5:] == 0).all()                   # no weight on padding


def test_neighbour_use_reports_each_condition_finite():
    model = trained_like()
    tokens = torch.randn(3, 10, 16)
    valid = torch.arange(10)[None] < torch.tensor([10, 8, 6])[:, None]
    weights = neighbour_ridge([tokens[b, :n].numpy() for b, n in enumerate((10, 8, 6))])
    out = neighbour_use(model, tokens, valid, torch.randn(3, 12), torch.randn(3, 24), Guidance("2way", 2.0),
                        torch.Generator().manual_seed(0), weights)
    assert set(out) == {"true neighbours", "another clip's tokens", "nothing shown", "ridge on the true neighbours"}
    assert all(np.isfinite(v) and v > 0 for v in out.values())
