"""SMooDi adapted to video (paper, "Baseline Adaptation to Video Conditioning"): a frozen latent prior steered by a ControlNet.

SMooDi (Zhong et al. 2024) builds on MLD, a text-conditioned diffusion model over motion latents.
Here the latents are the DualAE's motion tokens (as for VISTA), and MLD's denoiser is a transformer
with long skips, U-Net style (input blocks, a middle block, output blocks that each read the
matching input block's output), predicting the noise ε:

    [ z_t(1) ... z_t(L) | time(t) | text(c) ]  ──skip transformer──>  ε̂ at the z_t positions

It is trained on the content set and frozen. The style adaptor is a trainable copy of its input
half (ControlNet, Zhang et al. 2023). The copy sees the same input plus a style embedding added to
every latent token, and each of its blocks hands a residual to the frozen prior through a
zero-initialised linear layer Z_i:

    h_i <- h_i + Z_i(h'_i),     Z_i = 0 at the start, so the adapted model starts as the prior.

The style embedding comes from a small transformer, the style encoder. SMooDi fed it a reference
*motion*; the paper's adaptation feeds it a learned projection of the post-VideoEncoder latents of
VISTA's trained DualAE (the reference video's latent sequence), and retrains it. As SMooDi does,
the reference's steps are shuffled within spans of 16 frames (4 latent steps) before encoding, so
that the embedding keeps the style's texture rather than the reference's order of events.

Training (the prior frozen): style-set clips denoised with their caption and their own video
(text and style each dropped 10% of the time, SMooDi's guidance_uncondp), plus the content prior's
preservation: content clips denoised with their caption and the null style, weight 1, so that
with no style the adapted model still behaves as the prior. The null style is a zero embedding.

Noise schedule: MLD's scaled-linear one (β from 0.00085 to 0.012 over 1000 levels), not the cosine
of VISTA and MDM. Its last level keeps a trace of the signal (ᾱ_T = 0.0047), so x̂_0 recovered from
ε̂ is never more than 15 times ε̂'s error; on the cosine's last level (ᾱ 2.4e-9) that factor is 2e4.
At width 128 this prior, on either schedule, could not carry z_t through to ε̂ at high noise and
sampled tokens 4 to 5 times wider than the training tokens; at MLD's width 256 its ε̂ error
there is 7 times smaller and the motions are plausible (docs/baselines.md). SMooDi samples with
DDIM (η = 0); here the project's ancestral sampler visits the same 50 levels.

Sampling uses SMooDi's decomposed guidance (`guidance.py`, "3way-text-first"):

    ε = ε(∅, ∅) + s_text · (ε(c, ∅) − ε(∅, ∅)) + s_style · (ε(c, s) − ε(c, ∅)),   s_text 7.5, s_style 1.5.

Left out: SMooDi's classifier-based style guidance. It adds, at every sampling step, the gradient
of a style classifier's log-probability through the decoder, one backward pass through the
DualAE decoder and the classifier per step and prompt (50 more per sample here).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from einops import rearrange
from torch import nn

from ..adaln import zero_linear
from ..diffusion import DiffusionConfig, GaussianDiffusion, scaled_linear_alpha_bar
from ..dualae import DualAE
from ..guidance import Guidance
from ..tokens import TokenData, collate
from ..training import TrainConfig, Trainer
from .denoiser import (EncoderLayer, TimestepEmbedder, condition_drop, described_baseline, draw, drop_text, finished_state,
                       guided_sample, masked_mse, sinusoid, stored_config, text_gain, training_report, valid_positions)


@dataclass(frozen=True)
class SMooDiConfig:
    token_dim: int = 128               # C, the DualAE's motion latent per token
    video_latent_dim: int = 128        # channels of the DualAE's video latent (the style encoder's input)
    text_dim: int = 384                # the frozen text encoder's output
    width: int = 256                   # transformer width, MLD's (at 128 it could not carry z_t through: docs/baselines.md)
    depth: int = 5                     # skip-transformer layers, odd: 2 input, 1 middle, 2 output (MLD: 9)
    heads: int = 4                     # attention heads
    ff: int = 512                      # feed-forward width (MLD: 1024)
    dropout: float = 0.1
    style_depth: int = 2               # style encoder layers
    shuffle_span: int = 4              # latent steps (16 frames) within which the reference is shuffled
    text_drop: float = 0.1             # SMooDi's guidance_uncondp
    style_drop: float = 0.1            # SMooDi's guidance_uncondp_style
    prior_weight: float = 1.0          # of the content prior's preservation
    s_text: float = 7.5                # SMooDi's guidance_scale
    s_style: float = 1.5               # SMooDi's guidance_scale_style
    text_unit_rms: bool = False        # the text vector times sqrt(text_dim) (denoiser.text_gain); on in the presets, off as the first runs
    beta_start: float = 0.00085        # MLD's scaled-linear noise schedule: β at the first level
    beta_end: float = 0.012            # and at the last (the cosine's tiny last ᾱ broke ε-prediction here)
    prior_train: TrainConfig = field(default_factory=lambda: TrainConfig(steps=1500, lr=4e-4, ema_decay=0.995))
    adaptor_train: TrainConfig = field(default_factory=lambda: TrainConfig(steps=600, lr=4e-4, ema_decay=0.99))
    batch: int = 16                    # clips per batch (content and style alike)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)

    def __post_init__(self):
        if self.depth % 2 != 1:
            raise ValueError(f"the skip transformer needs an odd depth (input blocks, a middle, output blocks), got {self.depth}")


SMOODI_PRESETS = {
    "ci": SMooDiConfig(width=32, depth=3, heads=2, ff=64, style_depth=1, batch=8, text_unit_rms=True,
                       prior_train=TrainConfig(steps=30, lr=1e-3, ema_decay=0.9, checkpoint_every=30),
                       adaptor_train=TrainConfig(steps=30, lr=1e-3, ema_decay=0.9, checkpoint_every=30),
                       diffusion=DiffusionConfig(sample_steps=10)),
    "small": SMooDiConfig(text_unit_rms=True),   # docs/baselines.md, "The text vector's magnitude"
}

SMOODI_GUIDANCE = "3way-text-first"


def mld_schedule(config: SMooDiConfig, respaced: bool = False) -> GaussianDiffusion:
    """The project's DDPM on MLD's scaled-linear ᾱ (SMooDi samples it with DDIM, η = 0; here the shared ancestral sampler)."""
    return GaussianDiffusion(config.diffusion, respaced,
                             scaled_linear_alpha_bar(config.diffusion.train_steps, config.beta_start, config.beta_end))


# ---------------------------------------------------------------------------------------------
# MLD's denoiser and the ControlNet adaptor
# ---------------------------------------------------------------------------------------------

class InputHalf(nn.Module):
    """What the prior and its ControlNet copy share: the token sequence and the input blocks + middle block."""

    def __init__(self, c: SMooDiConfig):
        super().__init__()
        self.width = c.width
        self.token_in = nn.Linear(c.token_dim, c.width)
        self.time = TimestepEmbedder(c.width)
        self.text = nn.Sequential(nn.ReLU(), nn.Linear(c.text_dim, c.width))   # MLD's emb_proj
        self.text_gain = text_gain(c.text_dim, c.text_unit_rms)
        self.blocks = nn.ModuleList(EncoderLayer(c.width, c.heads, c.ff, c.dropout) for _ in range(c.depth // 2 + 1))

    def sequence(self, z_t, t, text, valid, added=None):
        """(B, L + 2, W) tokens [z_t | time | text] with positions, and their padding (B, L + 2)."""
        tokens = self.token_in(z_t)
        if added is not None:
            tokens = tokens + added[:, None]                                  # SMooDi: sample += style embedding
        sequence = torch.cat([tokens, self.time(t)[:, None], self.text(self.text_gain * text)[:, None]], dim=1)
        sequence = sequence + sinusoid(torch.arange(sequence.shape[1], device=z_t.device), self.width)
        padding = torch.cat([~valid, torch.zeros(valid.shape[0], 2, dtype=torch.bool, device=valid.device)], dim=1)
        return sequence, padding


class MLDDenoiser(InputHalf):
    """ε̂ (B, L, C) from z_t (B, L, C); `control` adds one residual after each input block and the middle block."""

    def __init__(self, c: SMooDiConfig):
        super().__init__(c)
        outputs = c.depth // 2
        self.output_blocks = nn.ModuleList(EncoderLayer(c.width, c.heads, c.ff, c.dropout) for _ in range(outputs))
        self.skips = nn.ModuleList(nn.Linear(2 * c.width, c.width) for _ in range(outputs))
        self.norm = nn.LayerNorm(c.width)
        self.token_out = nn.Linear(c.width, c.token_dim)

    def forward(self, z_t, t, text, valid, control: list | None = None):
        x, padding = self.sequence(z_t, t, text, valid)
        skipped = []
        for index, block in enumerate(self.blocks):                           # input blocks, then the middle one
            x = block(x, padding)
            if control is not None:
                x = x + control[index]
            skipped.append(x)
        skipped.pop()                                                          # the middle block's output is no skip
        for block, skip in zip(self.output_blocks, self.skips):
            x = block(skip(torch.cat([x, skipped.pop()], dim=-1)), padding)
        return self.token_out(self.norm(x)[:, : z_t.shape[1]])                # (B, L, C)


class ControlAdaptor(nn.Module):
    """A trainable copy of the prior's input half; each block's output enters the prior through a zero linear."""

    def __init__(self, prior: MLDDenoiser, config: SMooDiConfig):
        super().__init__()
        self.copy = InputHalf(config)
        missing, _ = self.copy.load_state_dict(prior.state_dict(), strict=False)  # the prior's trained weights
        assert not missing, missing
        self.zero = nn.ModuleList(zero_linear(config.width, config.width) for _ in prior.blocks)

    def forward(self, z_t, t, text, valid, style_embedding) -> list:       # style_embedding (B, W)
        x, padding = self.copy.sequence(z_t, t, text, valid, added=style_embedding)
        control = []
        for block, zero in zip(self.copy.blocks, self.zero):
            x = block(x, padding)
            control.append(zero(x))
        return control


class StyleEncoder(nn.Module):
    """The reference's DualAE video latent (B, C, S) -> (B, W): a learned projection, a small transformer, a masked mean."""

    def __init__(self, c: SMooDiConfig):
        super().__init__()
        self.width = c.width
        self.project = nn.Linear(c.video_latent_dim, c.width)                # the paper's added projection
        self.layers = nn.ModuleList(EncoderLayer(c.width, c.heads, c.ff, c.dropout) for _ in range(c.style_depth))

    def forward(self, video_latent, valid):                                   # (B, C, S), (B, S)
        x = self.project(rearrange(video_latent, "b c s -> b s c"))
        x = x + sinusoid(torch.arange(x.shape[1], device=x.device), self.width)
        for layer in self.layers:
            x = layer(x, ~valid)
        return (x * valid[..., None]).sum(1) / valid.sum(1, keepdim=True).clamp(min=1)


def shuffle_spans(video_latent: torch.Tensor, length: int, span: int, generator=None) -> torch.Tensor:
    """(C, S) with its first `length` steps permuted within consecutive spans of `span` steps (SMooDi's shuffle_segments)."""
    order = torch.arange(video_latent.shape[-1])
    for start in range(0, length - length % span, span):
        order[start:start + span] = start + torch.randperm(span, generator=generator)
    return video_latent[:, order.to(video_latent.device)]


# ---------------------------------------------------------------------------------------------
# The whole baseline
# ---------------------------------------------------------------------------------------------

class SMooDi(nn.Module):
    def __init__(self, config: SMooDiConfig, dualae: DualAE, latent_mean=None, latent_std=None):
        super().__init__()
        self.config = config
        self.dualae = dualae.requires_grad_(False)  # Stage 1's: video encoder (style input) and decoder, frozen
        self.prior = MLDDenoiser(config)
        self.adaptor: ControlAdaptor | None = None
        self.style_encoder = StyleEncoder(config)
        self.register_buffer("latent_mean", torch.zeros(config.token_dim) if latent_mean is None else torch.as_tensor(latent_mean).float())
        self.register_buffer("latent_std", torch.ones(config.token_dim) if latent_std is None else torch.as_tensor(latent_std).float())

    def add_adaptor(self) -> None:
        """Freeze the trained prior and start the ControlNet copy from its weights."""
        self.prior.requires_grad_(False)
        self.adaptor = ControlAdaptor(self.prior, self.config).to(self.latent_mean.device)

    def forward(self, z_t, t, text, valid, style_embedding=None):
        """ε̂ (B, L, C); style_embedding (B, W) (zero rows: the null style), None: the prior alone."""
        if self.adaptor is None or style_embedding is None:
            return self.prior(z_t, t, text, valid)
        return self.prior(z_t, t, text, valid, self.adaptor(z_t, t, text, valid, style_embedding))

    def style_embedding(self, video_latents: list, generator=None):
        """[(C, S)] DualAE video latents -> (B, W), each shuffled within spans first."""
        steps = [v.shape[-1] for v in video_latents]
        valid = valid_positions(steps, video_latents[0].device)
        padded = video_latents[0].new_zeros(len(video_latents), video_latents[0].shape[0], max(steps))
        for b, latent in enumerate(video_latents):
            padded[b, :, : steps[b]] = shuffle_spans(latent, steps[b], self.config.shuffle_span, generator)
        return self.style_encoder(padded, valid)

    @torch.no_grad()
    def video_latent(self, video_features: np.ndarray) -> torch.Tensor:
        """(2, S, D) frozen ViViT steps -> (C, S) through the DualAE's video encoder."""
        device = self.latent_mean.device
        return self.dualae.encode_video(torch.as_tensor(np.asarray(video_features, np.float32), device=device)[None])[0]

    @torch.no_grad()
    def generate_from_references(self, text, references: list, lengths, guidance: Guidance, temperature: float = 1.0,
                                 generator=None) -> list[torch.Tensor]:
        """Normalised features (4 · length, 67) per prompt: text (B, Dt), references [(2, S, D) or None], lengths in tokens."""
        device = text.device
        valid = valid_positions(lengths, device)                              # (B, L)
        embedding = torch.zeros(len(references), self.config.width, device=device)
        given = [b for b, r in enumerate(references) if r is not None]
        if given:
            cpu = torch.Generator().manual_seed(int(torch.randint(2**31, (1,), generator=generator, device=device)))
            embedding[given] = self.style_embedding([self.video_latent(references[b]) for b in given], cpu)
        schedule = mld_schedule(self.config, respaced=True)

        def predict(z_t, t, branches):
            count = len(branches)
            texts = torch.cat([text if b[0] else torch.zeros_like(text) for b in branches])
            styles = torch.cat([embedding if b[1] else torch.zeros_like(embedding) for b in branches])
            epsilon = self(z_t.repeat(count, 1, 1), t.repeat(count), texts, valid.repeat(count, 1), styles)
            return dict(zip(branches, epsilon.chunk(count)))
        tokens = guided_sample(predict, guidance, schedule, (len(references), valid.shape[1], self.config.token_dim), False,
                               temperature, generator, device)
        latent = rearrange(tokens * self.latent_std + self.latent_mean, "b l c -> b c l")
        return [motion.float() for motion in self.dualae.decode_each(latent, lengths)]  # each alone, as VISTA's


# ---------------------------------------------------------------------------------------------
# Training: the prior, then the adaptor and the style encoder
# ---------------------------------------------------------------------------------------------

def _denoising_loss(model: SMooDi, diffusion: GaussianDiffusion, batch: dict, generator, style_embedding=None):
    index, noise, z_t = diffusion.training_terms(batch["tokens"], generator)
    epsilon = model(z_t, diffusion.timesteps.to(z_t.device)[index], batch["text"], batch["valid"], style_embedding)
    return masked_mse(epsilon, noise, batch["valid"])


def train_smoodi(config: SMooDiConfig, dualae: DualAE, data: TokenData, features: dict, out: str | Path,
                 stage1_checkpoint: Path, seed: int = 0, device: str = "cpu", progress: bool = False) -> tuple[SMooDi, dict]:
    """Train (or resume, or load) the prior on the content set's tokens, then the adaptor and style
    encoder on the style set with the prior's preservation, into the folder `out`. `features`:
    style clip id -> (2, S, D) frozen ViViT steps. Returns (model with EMA weights, report)."""
    out = Path(out)
    config = replace(config, token_dim=dualae.config.latent_dim, video_latent_dim=dualae.config.latent_dim,
                     text_dim=data.content["train"][0].text.shape[1])
    run_config = {"smoodi": described_baseline(replace(config, prior_train=None, adaptor_train=None)),
                  "dualae": json.loads(json.dumps(asdict(dualae.config))), "stage1_checkpoint": str(stage1_checkpoint)}
    diffusion = mld_schedule(config)
    content, style = data.content["train"], data.style["train"]
    generator = torch.Generator(device)
    torch.manual_seed(seed)
    model = SMooDi(config, dualae, data.latent_mean, data.latent_std).to(device)

    def content_batch(rng):  # content clips with one of their captions each, the text dropped at text_drop
        return drop_text(collate(draw(content, config.batch, rng), rng, device), config.text_drop, generator)

    prior = Trainer(model.prior, replace(config.prior_train, seed=seed, device=device), out / "prior.pt", run_config=run_config)

    def prior_step(index, _fraction, _shard):   # a lone process: the shard is the whole batch
        rng = np.random.default_rng([seed, index])
        generator.manual_seed(seed * 1_000_003 + index)
        return {"total": _denoising_loss(model, diffusion, content_batch(rng), generator)}
    prior.fit(prior_step, progress=progress, description="SMooDi prior")
    model.prior.load_state_dict(prior.inference_model.state_dict())

    model.add_adaptor()
    model.to(device)
    video_latents = {clip.id: model.video_latent(features[clip.id]) for clip in style}
    adaptor = Trainer(model, replace(config.adaptor_train, seed=seed, device=device), out / "adaptor.pt",
                      run_config={**run_config, "prior": str(out / "prior.pt")})
    shuffle = torch.Generator()

    def adaptor_step(index, _fraction, _shard):
        rng = np.random.default_rng([seed, 1, index])
        generator.manual_seed(seed * 1_000_003 + 500_009 + index)
        shuffle.manual_seed(seed * 1_000_003 + 700_001 + index)
        clips = draw(style, config.batch, rng)
        embedding = model.style_embedding([video_latents[c.id][:, : len(c.tokens)] for c in clips], shuffle)
        keep = ~condition_drop(len(clips), config.style_drop, generator, device)
        style_loss = _denoising_loss(model, diffusion, drop_text(collate(clips, rng, device), config.text_drop, generator), generator,
                                     embedding * keep[:, None])
        null_style = torch.zeros(config.batch, config.width, device=device)
        prior_loss = _denoising_loss(model, diffusion, content_batch(rng), generator, null_style)
        return {"total": style_loss + config.prior_weight * prior_loss, "style": style_loss, "prior": prior_loss}
    adaptor.fit(adaptor_step, progress=progress, description="SMooDi adaptor")
    model.load_state_dict(adaptor.inference_model.state_dict())
    return model.eval(), training_report(model, prior, adaptor)


def load_smoodi(path: str | Path, device: str = "cpu") -> SMooDi:
    """The trained baseline (EMA weights) from its adaptor checkpoint; the frozen DualAE is inside."""
    from ..dualae import DualAEConfig
    state = finished_state(path, "smoodi", "smoodi")
    config = stored_config(state, "smoodi", SMooDiConfig)
    dualae = DualAE(DualAEConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in state["run_config"]["dualae"].items()}))
    model = SMooDi(config, dualae)
    model.add_adaptor()
    model.load_state_dict(state["ema"] if state["ema"] is not None else state["model"])
    return model.to(device).eval()
