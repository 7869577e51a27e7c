"""Diffusion, adaLN blocks, the DiffMLP and guidance: closed forms, identities at init, formulas."""

import math

import numpy as np
import pytest
import torch

from minivista.adaln import DualAdaLNBlock, style_weights
from minivista.diffmlp import DiffMLP, DiffMLPConfig
from minivista.diffusion import DiffusionConfig, GaussianDiffusion, cosine_alpha_bar
from minivista.guidance import BRANCHES, NULL, STYLE_ONLY, TEXT_AND_STYLE, TEXT_ONLY, Guidance, combine, guided_epsilon


# ---------------------------------------------------------------------------------------------
# Diffusion
# ---------------------------------------------------------------------------------------------

def test_cosine_schedule_endpoints_and_monotone():
    alpha_bar = cosine_alpha_bar(1000)
    assert alpha_bar[0] > 0.9999 and alpha_bar[-1] < 1e-4
    assert np.all(np.diff(alpha_bar) < 0)


def test_q_sample_has_the_closed_form_statistics():
    diffusion = GaussianDiffusion(DiffusionConfig())
    x0 = torch.full((200_000, 1), 2.0)
    index = torch.full((len(x0),), 400)
    x_t = diffusion.q_sample(x0, index, torch.randn(x0.shape, generator=torch.Generator().manual_seed(0)))
    alpha_bar = float(diffusion.alpha_bar[400])
    assert abs(x_t.mean().item() - 2 * math.sqrt(alpha_bar)) < 0.01
    assert abs(x_t.var().item() - (1 - alpha_bar)) < 0.01


def test_respacing_keeps_the_visited_alpha_bars_and_full_respacing_is_the_identity():
    config = DiffusionConfig(train_steps=1000, sample_steps=50)
    full, respaced = GaussianDiffusion(config), GaussianDiffusion(config, respaced=True)
    assert len(respaced) == 50 and respaced.timesteps[0] == 0 and respaced.timesteps[-1] == 999
    assert torch.allclose(respaced.alpha_bar, full.alpha_bar[respaced.timesteps])
    # the respaced β's multiply back to the same ᾱ's
    assert torch.allclose(torch.cumprod(1 - respaced.betas, 0), respaced.alpha_bar)
    every = GaussianDiffusion(DiffusionConfig(train_steps=1000, sample_steps=1000), respaced=True)
    assert torch.allclose(every.betas, full.betas)


def test_posterior_mean_matches_bayes_rule():
    """Posterior mean of q(x_{t-1}|x_t, x_0) from the product of the two Gaussians, by hand."""
    diffusion = GaussianDiffusion(DiffusionConfig(train_steps=100))
    i = 37
    x0, x_t = torch.tensor([[0.7]]), torch.tensor([[-0.3]])
    beta, ab_prev = diffusion.betas[i], diffusion.alpha_bar_previous[i]
    # x_{t-1} ~ N(sqrt(ab_prev) x0, 1 - ab_prev); x_t | x_{t-1} ~ N(sqrt(1-beta) x_{t-1}, beta)
    precision = 1 / (1 - ab_prev) + (1 - beta) / beta
    mean = (math.sqrt(ab_prev) * 0.7 / (1 - ab_prev) + math.sqrt(1 - beta) * -0.3 / beta) / precision
    got = diffusion.posterior_mean(x0, x_t, torch.tensor([i]))
    assert abs(got.item() - float(mean)) < 1e-6
    assert abs(float(diffusion.posterior_variance[i]) - float(1 / precision)) < 1e-9


def test_sampler_draws_the_data_law_and_temperature_scales_its_noise():
    """Data N(0, 0.5²) has the exact ε̂(x_t) = sqrt(1-ᾱ) x_t / (ᾱ σ² + 1 - ᾱ): sampling must give std 0.5."""
    diffusion = GaussianDiffusion(DiffusionConfig(train_steps=1000, sample_steps=50), respaced=True)
    sigma2 = 0.25
    alpha_bar_of = dict(zip(diffusion.timesteps.tolist(), diffusion.alpha_bar.tolist()))

    def exact_epsilon(x, t):
        ab = torch.tensor([alpha_bar_of[int(i)] for i in t], dtype=x.dtype)[:, None]
        return (1 - ab).sqrt() * x / (ab * sigma2 + 1 - ab)
    stds = {temperature: diffusion.sample(exact_epsilon, (20_000, 1), temperature, torch.Generator().manual_seed(0)).std().item()
            for temperature in (0.0, 1.0)}
    assert abs(stds[1.0] - 0.5) < 0.03
    assert stds[0.0] < 0.8 * stds[1.0]       # without the per-step noise the law is narrower
    with pytest.raises(ValueError, match="temperature"):
        diffusion.sample(exact_epsilon, (2, 1), -1.0)


# ---------------------------------------------------------------------------------------------
# adaLN blocks
# ---------------------------------------------------------------------------------------------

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


# ---------------------------------------------------------------------------------------------
# DiffMLP
# ---------------------------------------------------------------------------------------------

def small_mlp(**kwargs):
    return DiffMLP(DiffMLPConfig(token_dim=6, context_dim=10, style_dim=5, width=32, content_blocks=2, style_blocks=2,
                                 diffusion=DiffusionConfig(train_steps=100, sample_steps=8), **kwargs))


def test_diffmlp_output_is_zero_at_init_and_independent_of_style():
    torch.manual_seed(0)
    mlp = small_mlp()
    x, t, z = torch.randn(7, 6), torch.randint(0, 100, (7,)), torch.randn(7, 10)
    assert torch.equal(mlp.net(x, t, z, torch.randn(7, 5)), torch.zeros(7, 6))  # zero final layer
    assert [round(w, 3) for w in mlp.net.block_weights] == [round(2 / 3, 3), 1.0]


def test_diffmlp_loss_weights_and_learns():
    torch.manual_seed(0)
    mlp = small_mlp()
    target, context, style = torch.randn(64, 6) * 0.2 + 1.0, torch.randn(64, 10), torch.zeros(64, 5)
    out = mlp(target, context, style)
    assert out["x0"].shape == (64, 6) and out["loss"].item() == pytest.approx(1.0, abs=0.15)
    optimizer = torch.optim.Adam(mlp.parameters(), lr=3e-3)
    first = None
    for _ in range(150):
        loss = mlp(target, context, style)["loss"]
        first = first if first is not None else loss.item()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert loss.item() < 0.7 * first
    # once trained (ε̂ depends on x_t), a token of weight zero still does not count: garbage in it
    # leaves the loss unchanged under the same draws, and changes it when every token counts
    weight = (torch.arange(64) % 2).float()
    garbage = target.clone()
    garbage[weight == 0] = 1e3

    def loss_of(x, w):
        with torch.no_grad():
            return mlp(x, context, style, w, generator=torch.Generator().manual_seed(5))["loss"]
    assert torch.allclose(loss_of(target, weight), loss_of(garbage, weight), rtol=1e-6)
    assert not torch.allclose(loss_of(target, None), loss_of(garbage, None))


def test_distinct_style_tokens_with_an_index_equal_one_token_per_row():
    """Training passes a clip's style once with each row's index; it must equal the per-row form."""
    torch.manual_seed(0)
    mlp = small_mlp()
    for parameter in mlp.parameters():  # away from the zero init, so that the style matters
        torch.nn.init.normal_(parameter, std=0.3)
    x, t, z = torch.randn(7, 6), torch.randint(0, 100, (7,)), torch.randn(7, 10)
    styles, index = torch.randn(3, 5), torch.tensor([0, 0, 1, 2, 2, 2, 1])
    per_row = mlp.net(x, t, z, styles[index])
    assert torch.allclose(mlp.net(x, t, z, styles, index), per_row, atol=1e-5)
    assert not torch.allclose(mlp.net(x, t, z, styles[torch.tensor([1, 0, 1, 2, 2, 2, 1])]), per_row, atol=1e-3)
    draws = [mlp(x, z, s, generator=torch.Generator().manual_seed(3), style_index=i)
             for s, i in ((styles, index), (styles[index], None))]
    assert torch.allclose(draws[0]["loss"], draws[1]["loss"], atol=1e-5) and torch.allclose(draws[0]["x0"], draws[1]["x0"], atol=1e-4)


def test_diffmlp_needs_a_style_token_when_routing_late():
    mlp = small_mlp()
    with pytest.raises(ValueError, match="style token"):
        mlp.net(torch.randn(2, 6), torch.zeros(2, dtype=torch.long), torch.randn(2, 10))


# ---------------------------------------------------------------------------------------------
# Guidance
# ---------------------------------------------------------------------------------------------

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
    assert torch.allclose(combine(Guidance("none"), e), e[TEXT_AND_STYLE])
    with pytest.raises(ValueError, match="unknown guidance"):
        Guidance("4way")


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
    batched = guided_epsilon(mlp.net, guidance, x, t, contexts, style, batched=True)
    sequential = guided_epsilon(mlp.net, guidance, x, t, contexts, style, batched=False)
    assert torch.allclose(batched, sequential, atol=1e-5)
