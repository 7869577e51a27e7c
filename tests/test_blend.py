"""Styles blended: the straight path between tokens, sampling along it, and the smoothness verdict."""

import numpy as np
import torch
from helpers import trained_like

from minivista.blend import blend_tokens, path_gap, path_probabilities, path_smoothness
from minivista.evaluators import EvaluatorConfig, StyleEvaluator
from minivista.guidance import Guidance
from minivista.sampling import StyleReference, reference_token


def test_the_blend_is_the_straight_line_between_the_two_tokens():
    a, b = torch.randn(24), torch.randn(24)
    path = blend_tokens(a, b, np.linspace(0, 1, 5))
    assert path.shape == (5, 24) and torch.equal(path[0], a) and torch.allclose(path[-1], b)
    assert torch.allclose(path[2], (a + b) / 2) and torch.allclose(path[1] - path[0], path[3] - path[2], atol=1e-6)


def test_along_the_path_only_the_token_changes_the_motion():
    model = trained_like()
    evaluator = StyleEvaluator(EvaluatorConfig(text_dim=12, width=8, embed_dim=8, num_styles=3)).eval()
    video = np.random.default_rng(0).standard_normal((2, 6, 8)).astype(np.float32)
    token = reference_token(model, StyleReference("x", None, video))
    assert token.shape == (model.config.style_dim,)
    other = torch.randn_like(token)
    text = torch.randn(3, 12)
    tokens = torch.stack([token, token, other])
    probabilities = path_probabilities(model, evaluator, text, [5, 6, 4], tokens, Guidance("2way", 2.0), seed=0)
    assert probabilities.shape == (3, 3, 3) and np.allclose(probabilities.sum(-1), 1, atol=1e-5)
    assert np.array_equal(probabilities[0], probabilities[1])              # one seed: the same token, the same motion
    assert not np.allclose(probabilities[0], probabilities[2])             # another token, another motion


def test_a_steady_rise_is_smooth_and_a_jump_or_a_fall_is_not():
    weights = np.linspace(0, 1, 6)
    noise = np.full(6, 0.02)
    ramp = path_smoothness(weights * 0.8, weights, weights * 0.8 + noise)
    assert ramp["smooth"] and abs(ramp["largest_step"] - ramp["steady_step"]) < 1e-12 and abs(ramp["seed_gap"] - 0.02) < 1e-12
    jump = path_smoothness(np.array([0.0, 0.0, 0.0, 0.8, 0.8, 0.8]), weights, np.array([0.0, 0.0, 0.0, 0.8, 0.8, 0.8]) + noise)
    assert not jump["smooth"] and jump["largest_step"] == 0.8
    fall = path_smoothness(0.8 - weights * 0.8, weights, 0.8 - weights * 0.8)
    assert not fall["smooth"] and fall["spearman_with_weight"] < 0


def test_the_gap_is_small_through_populated_space_and_large_between_clusters():
    line = torch.linspace(-5, 5, 101)[:, None] * torch.tensor([[1.0, 0.0, 0.0]])          # spacing 0.1 along x
    clusters = torch.cat([line[:5], line[-5:]])                                          # only the two ends of it
    a, b = line[2], line[-3]
    weights = np.linspace(0, 1, 9)
    through_the_line = path_gap(blend_tokens(a, b, weights), line)
    assert through_the_line.max() <= 1.0 + 1e-5                                           # never farther than one spacing
    between = path_gap(blend_tokens(a, b, weights), clusters)
    assert between[0] < 1e-5 and between[-1] < 1e-5 and between[4] > 40                # the midpoint: 4.8 away, in 0.1s
    scaled = path_gap(blend_tokens(3 * a, 3 * b, weights), 3 * clusters)
    assert np.allclose(scaled, between, atol=1e-4)                                       # in units of the spacing
