"""guidance.py: the 2-way and 3-way formulas reduce to single branches; batched branches equal sequential ones."""

import pytest
import torch
from helpers import small_mlp

from minivista.guidance import BRANCHES, NULL, STYLE_ONLY, TEXT_AND_STYLE, TEXT_ONLY, Guidance, branch_weights, combine, guided_epsilon


def branch_values():
    g = torch.Generator().manual_seed(0)
    return {b: torch.randn(3, 4, generator=g) for b in (TEXT_AND_STYLE, NULL, TEXT_ONLY, STYLE_ONLY)}


def test_guidance_formulas_reduce_to_single_branches():
    e = branch_values()
    assert torch.allclose(combine(Guidance("2way", s_text=1.0), e), e[TEXT_AND_STYLE])
    assert torch.allclose(combine(Guidance("2way", s_text=0.0), e), e[NULL])
    assert torch.allclose(combine(Guidance("3way", s_text=1.0, s_style=0.0), e), e[TEXT_ONLY])
    assert torch.allclose(combine(Guidance("3way", s_text=0.0, s_style=1.0), e), e[STYLE_ONLY])
    assert torch.allclose(combine(Guidance("3way", s_text=0.0, s_style=0.0), e), e[NULL])
    assert torch.allclose(combine(Guidance("3way-style-first", s_text=1.0, s_style=1.0), e), e[TEXT_AND_STYLE])
    assert torch.allclose(combine(Guidance("3way-style-first", s_text=0.0, s_style=1.0), e), e[STYLE_ONLY])
    assert torch.allclose(combine(Guidance("3way-text-first", s_text=1.0, s_style=1.0), e), e[TEXT_AND_STYLE])
    assert torch.allclose(combine(Guidance("3way-text-first", s_text=1.0, s_style=0.0), e), e[TEXT_ONLY])
    # SMooDi's form: the style term is measured with the text on, ε(t,s) − ε(t,0), not against the null branch
    smoodi = combine(Guidance("3way-text-first", s_text=7.5, s_style=1.5), e)
    assert torch.allclose(smoodi, e[NULL] + 7.5 * (e[TEXT_ONLY] - e[NULL]) + 1.5 * (e[TEXT_AND_STYLE] - e[TEXT_ONLY]))
    assert torch.allclose(combine(Guidance("none"), e), e[TEXT_AND_STYLE])
    with pytest.raises(ValueError, match="unknown guidance"):
        Guidance("4way")


@pytest.mark.parametrize("mode", sorted(BRANCHES))
def test_branch_weights_are_the_blend_and_sum_to_one(mode):
    e = branch_values()
    guidance = Guidance(mode, s_text=4.5, s_style=2.0)
    weights = branch_weights(guidance)
    assert set(weights) == set(guidance.branches)
    assert sum(weights.values()) == pytest.approx(1.0)  # a blend of ε's, not a rescaling of them
    assert torch.allclose(sum(w * e[b] for b, w in weights.items()), combine(guidance, e), atol=1e-5)


def test_additive_3way_at_the_papers_scales_gives_the_null_branch_minus_5_5():
    assert branch_weights(Guidance("3way", 4.5, 2.0)) == {TEXT_ONLY: 4.5, STYLE_ONLY: 2.0, NULL: -5.5}


@pytest.mark.parametrize("mode", sorted(BRANCHES))
def test_batched_branches_equal_sequential_ones(mode):
    torch.manual_seed(0)
    mlp = small_mlp()
    for p in mlp.parameters():  # make every layer matter
        torch.nn.init.normal_(p, std=0.2)
    guidance = Guidance(mode, s_text=3.0, s_style=1.5)
    x, t = torch.randn(9, 6), torch.randint(0, 100, (9,))
    contexts = {b: torch.randn(9, 10) for b in guidance.branches}
    style = torch.randn(9, 5)
    batched = guided_epsilon(mlp.net, guidance, contexts, style, batched=True)(x, t)
    sequential = guided_epsilon(mlp.net, guidance, contexts, style, batched=False)(x, t)
    assert torch.allclose(batched, sequential, atol=1e-5)


@pytest.mark.parametrize("mode", ["2way", "3way"])
def test_a_chains_fixed_condition_gives_every_step_what_the_whole_net_gives(mode):
    """guided_epsilon computes each branch's context and style terms once for a chain; at any later
    step (another t, another x_t) that must equal the whole net run on the step's own inputs."""
    torch.manual_seed(0)
    mlp = small_mlp()
    for p in mlp.parameters():
        torch.nn.init.normal_(p, std=0.2)
    guidance = Guidance(mode, s_text=3.0, s_style=1.5)
    contexts = {b: torch.randn(9, 10) for b in guidance.branches}
    style = torch.randn(9, 5)
    epsilon = guided_epsilon(mlp.net, guidance, contexts, style)
    for step in range(3):
        x, t = torch.randn(9, 6), torch.full((9,), 30 * step, dtype=torch.long)
        whole = combine(guidance, {b: mlp.net(x, t, contexts[b], style if b[1] else torch.zeros_like(style))
                                   for b in guidance.branches})
        assert torch.allclose(epsilon(x, t), whole, atol=1e-5)
    assert not torch.allclose(epsilon(x, t), epsilon(x, torch.full((9,), 90)), atol=1e-3)  # t still matters
