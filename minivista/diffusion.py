"""Gaussian diffusion (DDPM): the cosine schedule, epsilon prediction, respacing and the ancestral sampler.

A clean latent token x_0 is noised in closed form,

    q(x_t | x_0) = N( sqrt(ᾱ_t) x_0, (1 - ᾱ_t) I ),      ᾱ_t = Π_{s<=t} (1 - β_s),

a network ε_θ(x_t, t, condition) learns the noise with an MSE, and sampling walks back through the
posterior q(x_{t-1} | x_t, x_0) with x_0 predicted from ε. Training uses `train_steps` (1000) noise
levels; sampling visits `sample_steps` (50) of them, evenly spaced, with the β's recomputed so that
the visited ᾱ's are exactly the trained ones (respacing, Nichol & Dhariwal 2021).

The sampler's `temperature` multiplies the standard deviation of the noise added at every step
(docs/background.md §8: the public code ignored it): 0 gives the posterior-mean path, 1 the model's law.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

# |x̂_0| bound in normalised latent units. x̂_0 = (x_t - sqrt(1 - ᾱ_t) ε̂) / sqrt(ᾱ_t) explodes where ᾱ_t
# is tiny: at the sampler's first respaced step (ᾱ 2.4e-9, the next 9.7e-4) an error in ε̂ reaches
# x_{t-1} multiplied by sqrt(9.7e-4 / 2.4e-9) = 632, so every ε-predicting sampler here clips x̂_0.
X0_CLIP = 10.0


@dataclass(frozen=True)
class DiffusionConfig:
    train_steps: int = 1000            # noise levels the network is trained on
    sample_steps: int = 50             # of those, how many the sampler visits (respaced)
    cosine_offset: float = 0.008       # s in the cosine schedule, keeps β_0 from vanishing
    max_beta: float = 0.999            # clip of β near t = T, where the cosine's ᾱ reaches 0


def cosine_alpha_bar(steps: int, offset: float = 0.008, max_beta: float = 0.999) -> np.ndarray:
    """ᾱ_t for t = 0..steps-1 from f(t) = cos²((t/T + s) / (1 + s) · π/2), via β_t = 1 - f(t+1)/f(t)."""
    f = np.cos((np.arange(steps + 1) / steps + offset) / (1 + offset) * math.pi / 2) ** 2
    betas = np.minimum(1 - f[1:] / f[:-1], max_beta)
    return np.cumprod(1 - betas)


def scaled_linear_alpha_bar(steps: int, beta_start: float, beta_end: float) -> np.ndarray:
    """ᾱ_t of MLD's (and Stable Diffusion's) "scaled linear" schedule: sqrt(β_t) linear from sqrt(β_start) to
    sqrt(β_end). It never reaches pure noise (ᾱ_T = 0.0047 for 0.00085..0.012 over 1000 steps), so x̂_0
    from ε̂ is at most sqrt((1 - ᾱ_T) / ᾱ_T) = 15 times the error of ε̂, where the cosine's last step gives 2e4."""
    return np.cumprod(1 - np.linspace(math.sqrt(beta_start), math.sqrt(beta_end), steps) ** 2)


class GaussianDiffusion:
    """The schedule's tensors and the three things done with them: noise, train, sample.

    `timesteps[i]` is the training-time index of the i-th visited level (all of them when not
    respaced); the network is always called with those training indices. `alpha_bar` replaces the
    cosine schedule by another one's ᾱ over all `train_steps` levels.
    """

    def __init__(self, config: DiffusionConfig | None = None, respaced: bool = False, alpha_bar: np.ndarray | None = None):
        self.config = c = config or DiffusionConfig()
        full = cosine_alpha_bar(c.train_steps, c.cosine_offset, c.max_beta) if alpha_bar is None else np.asarray(alpha_bar, np.float64)
        if len(full) != c.train_steps:
            raise ValueError(f"alpha_bar has {len(full)} levels, the config trains {c.train_steps}")
        if respaced:
            if not 1 <= c.sample_steps <= c.train_steps:
                raise ValueError(f"sample_steps must be in 1..{c.train_steps}, got {c.sample_steps}")
            timesteps = np.unique(np.round(np.linspace(0, c.train_steps - 1, c.sample_steps)).astype(np.int64))
        else:
            timesteps = np.arange(c.train_steps)
        alpha_bar = full[timesteps]                                   # the visited ᾱ's, unchanged
        previous = np.concatenate([[1.0], alpha_bar[:-1]])
        betas = 1 - alpha_bar / previous                              # respaced β_i = 1 - ᾱ_i / ᾱ_{i-1}
        self.timesteps = torch.from_numpy(timesteps)
        self.train_alpha_bar = torch.from_numpy(full)                 # ᾱ at every training index, for x_0 -> ε
        self.alpha_bar = torch.from_numpy(alpha_bar)                  # float64 for the sampler's algebra
        self.alpha_bar_previous = torch.from_numpy(previous)
        self.betas = torch.from_numpy(betas)
        # Posterior q(x_{t-1} | x_t, x_0) = N(c0 x_0 + ct x_t, σ²):
        self.posterior_variance = torch.from_numpy(betas * (1 - previous) / (1 - alpha_bar))
        self.posterior_coef_x0 = torch.from_numpy(betas * np.sqrt(previous) / (1 - alpha_bar))
        self.posterior_coef_xt = torch.from_numpy((1 - previous) * np.sqrt(1 - betas) / (1 - alpha_bar))

    def __len__(self) -> int:
        return len(self.timesteps)

    @staticmethod
    def _at(values: torch.Tensor, index: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        """values[index] shaped to broadcast over `like` (index (N,), like (N, ...))."""
        picked = values.to(like.device)[index].to(like.dtype)
        return picked.reshape(-1, *([1] * (like.dim() - 1)))

    # ---------------------------------------------------------------------------------------------
    # Forward process and training loss
    # ---------------------------------------------------------------------------------------------

    def q_sample(self, x0: torch.Tensor, index: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """x_t = sqrt(ᾱ_t) x_0 + sqrt(1 - ᾱ_t) ε."""
        alpha_bar = self._at(self.alpha_bar, index, x0)
        return alpha_bar.sqrt() * x0 + (1 - alpha_bar).sqrt() * noise

    def predict_x0(self, x_t: torch.Tensor, index: torch.Tensor, epsilon: torch.Tensor) -> torch.Tensor:
        """x̂_0 = (x_t - sqrt(1 - ᾱ_t) ε̂) / sqrt(ᾱ_t); large where ᾱ_t is tiny, so callers guard it."""
        alpha_bar = self._at(self.alpha_bar, index, x_t)
        return (x_t - (1 - alpha_bar).sqrt() * epsilon) / alpha_bar.sqrt()

    def epsilon_from_x0(self, x_t: torch.Tensor, t: torch.Tensor, x0: torch.Tensor) -> torch.Tensor:
        """ε = (x_t - sqrt(ᾱ_t) x̂_0) / sqrt(1 - ᾱ_t) at training indices t: how a network that predicts
        x_0 (MDM) is driven by this ε sampler; guidance is linear, so blending x̂_0 or ε is the same."""
        alpha_bar = self._at(self.train_alpha_bar, t, x_t)
        return (x_t - alpha_bar.sqrt() * x0) / (1 - alpha_bar).sqrt()

    def training_terms(self, x0: torch.Tensor, generator: torch.Generator | None = None):
        """A random level and noise per row: (index (N,), noise like x0, x_t like x0)."""
        index = torch.randint(0, len(self), (x0.shape[0],), device=x0.device, generator=generator)
        noise = torch.randn(x0.shape, device=x0.device, dtype=x0.dtype, generator=generator)
        return index, noise, self.q_sample(x0, index, noise)

    # ---------------------------------------------------------------------------------------------
    # Reverse process
    # ---------------------------------------------------------------------------------------------

    def posterior_mean(self, x0: torch.Tensor, x_t: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        return self._at(self.posterior_coef_x0, index, x_t) * x0 + self._at(self.posterior_coef_xt, index, x_t) * x_t

    @torch.no_grad()
    def sample(self, epsilon_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], shape: tuple,
               temperature: float = 1.0, generator: torch.Generator | None = None, device="cpu",
               clip_x0: float | None = None) -> torch.Tensor:
        """DDPM ancestral sampling from x_T ~ N(0, I).

        epsilon_fn(x_t (N, C), t (N,) training indices) -> ε̂ (N, C); guidance lives inside it.
        """
        if temperature < 0:
            raise ValueError(f"temperature must be >= 0, got {temperature}")
        x = torch.randn(shape, generator=generator, device=device)
        for i in reversed(range(len(self))):
            index = torch.full((shape[0],), i, device=device, dtype=torch.long)
            epsilon = epsilon_fn(x, self.timesteps.to(device)[index])
            x0 = self.predict_x0(x, index, epsilon)
            if clip_x0 is not None:
                x0 = x0.clamp(-clip_x0, clip_x0)
            mean = self.posterior_mean(x0, x, index)
            if i > 0:
                noise = torch.randn(shape, generator=generator, device=device)
                x = mean + temperature * self._at(self.posterior_variance, index, x).sqrt() * noise
            else:
                x = mean
        return x
