"""diffusion.py: the cosine schedule, q_sample's statistics, respacing, the posterior, the sampler."""

import math

import numpy as np
import pytest
import torch

from minivista.diffusion import DiffusionConfig, GaussianDiffusion, cosine_alpha_bar, scaled_linear_alpha_bar


def test_cosine_schedule_endpoints_and_monotone():
    alpha_bar = cosine_alpha_bar(1000)
    assert alpha_bar[0] > 0.9999 and alpha_bar[-1] < 1e-4
    assert np.all(np.diff(alpha_bar) < 0)


def test_mld_s_scaled_linear_schedule_stops_short_of_pure_noise_and_respaces_like_the_cosine():
    alpha_bar = scaled_linear_alpha_bar(1000, 0.00085, 0.012)
    assert alpha_bar[0] == pytest.approx(1 - 0.00085) and 1 - alpha_bar[-1] / alpha_bar[-2] == pytest.approx(0.012)
    assert 0.004 < alpha_bar[-1] < 0.005 and np.all(np.diff(alpha_bar) < 0)   # ᾱ_T 0.0047: x_T keeps a trace of x_0
    respaced = GaussianDiffusion(DiffusionConfig(sample_steps=50), respaced=True, alpha_bar=alpha_bar)
    assert np.allclose(respaced.alpha_bar.numpy(), alpha_bar[respaced.timesteps.numpy()])
    assert np.allclose(respaced.train_alpha_bar.numpy(), alpha_bar)
    with pytest.raises(ValueError, match="levels"):
        GaussianDiffusion(DiffusionConfig(train_steps=100), alpha_bar=alpha_bar)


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
