"""adaln.py: Dual-AdaLN ignores the style token at initialisation, its scale is bounded, the block-wise weights."""

import pytest
import torch

from minivista.adaln import DualAdaLNBlock, style_weights


def test_dual_adaln_ignores_the_style_token_at_initialisation_exactly():
    torch.manual_seed(0)
    block = DualAdaLNBlock(width=16, style_dim=8, weight=0.7)
    with torch.no_grad():  # a trained content modulation, so the block is not the identity
        block.modulation[1].weight.normal_()
        block.modulation[1].bias.normal_()
    x, condition = torch.randn(5, 16), torch.randn(5, 16)
    a = block(x, condition, torch.randn(5, 8))
    b = block(x, condition, torch.randn(5, 8) * 100)
    assert torch.equal(a, b)
    assert not torch.equal(a, x)


def test_dual_adaln_scale_factor_is_bounded_by_two():
    torch.manual_seed(0)
    block = DualAdaLNBlock(width=4, style_dim=3, weight=1.0)
    with torch.no_grad():
        block.style_modulation.weight.normal_(std=100)
    _, scale_s, _ = block.style_modulation(torch.randn(1000, 3)).chunk(3, dim=-1)
    factor = 2 * torch.sigmoid(block.weight * scale_s)
    assert factor.min() >= 0 and factor.max() <= 2 and (factor > 1.99).any() and (factor < 0.01).any()


def test_weight_schedule_endpoints():
    assert style_weights(16, 8) == pytest.approx([i / 23 for i in range(16, 24)])
    assert style_weights(16, 8)[-1] == 1.0 and style_weights(0, 3)[0] == 0.0
    assert style_weights(4, 2, schedule=False) == [1.0, 1.0]
