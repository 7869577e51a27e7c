"""LoRA-MDM adapted to video (paper, "Baseline Adaptation to Video Conditioning"): a frozen MDM, rank-5 LoRA, video prefix tokens.

MDM (Tevet et al. 2023) is a transformer encoder that denoises motion *frames* and predicts the
clean motion x̂_0 rather than the noise:

    [ time(t) + text(c) | x_t(1) ... x_t(T) ]  ──encoder──>  x̂_0(1) ... x̂_0(T),     L = ‖x̂_0 − x_0‖²

LoRA-MDM (Sawdayee et al. 2025) keeps a text-trained MDM frozen and learns style as low-rank
updates of its attention maps,

    W' x = W x + (α / r) · B A x,      A ∈ R^{r×d}, B ∈ R^{d×r} zero-initialised, r = 5,

so the adapted model starts exactly as the prior; B A can be merged into W afterwards (no cost at
sampling). It trains on the style set with a *prior preservation* term: content clips with their
plain captions, denoised by the adapted model, so that it keeps what the prior knew (weight 1).

The paper's adaptation to video adds projection layers from the raw frozen ViViT features to
prefix tokens placed after the condition token, and a three-phase curriculum so that the model
does not learn to ignore the video: the original method named the style in the text ("... in the
Chicken style", phase 1, text only), then the style comes from the text or from the video
prefix (phase 2, mixed, half each), then from the video alone (phase 3). Sampling gives the plain
caption and the reference's prefix, with MDM's classifier-free guidance (2-way, s = 2.5).

Our frozen ViViT's features are nearly all one offset shared by every clip, so a prefix map fed them
raw hands the denoiser almost the same tokens whatever the reference; `standardised_reference`
(on in the presets) standardises each dimension by the style training set's statistics first, as
the DualAE's video branch does (docs/baselines.md, "The video's prefix").
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..diffusion import DiffusionConfig, GaussianDiffusion
from ..dualae import DOWNSAMPLE
from ..guidance import Guidance
from ..tokens import TokenData, caption_embeddings, collate
from ..training import TrainConfig, Trainer
from .denoiser import (EncoderLayer, TimestepEmbedder, condition_drop, described_baseline, draw, drop_text, finished_state,
                       guided_sample, masked_mse, sinusoid, stored_config, text_gain, training_report, valid_positions)


@dataclass(frozen=True)
class LoRAMDMConfig:
    feature_dim: int = 67              # motion features per frame (normalised)
    text_dim: int = 384                # the frozen text encoder's output
    video_dim: int = 128               # the frozen ViViT's width (its cached features)
    width: int = 128                   # transformer width (MDM: 512)
    depth: int = 4                     # encoder layers (MDM: 8)
    heads: int = 4                     # attention heads
    ff: int = 256                      # feed-forward width (MDM: 1024)
    dropout: float = 0.1               # MDM's
    segments: int = 4                  # prefix tokens per view: the reference's steps pooled into this many spans
    rank: int = 5                      # LoRA rank (LoRA-MDM's)
    lora_alpha: float = 5.0            # LoRA scale α / r = 1
    condition_drop: float = 0.1        # MDM's cond_mask_prob: rows trained with the null text (and no prefix)
    prior_weight: float = 1.0          # LoRA-MDM's lambda_prior_preserv
    guidance_scale: float = 2.5        # MDM's and LoRA-MDM's classifier-free guidance scale
    text_unit_rms: bool = False        # the text vector times sqrt(text_dim) (denoiser.text_gain); on in the presets, off as the first runs
    standardised_reference: bool = False  # the ViViT features standardised per dimension before the prefix map; likewise
    prior_train: TrainConfig = field(default_factory=lambda: TrainConfig(steps=1200, lr=4e-4, ema_decay=0.995))
    adaptor_train: TrainConfig = field(default_factory=lambda: TrainConfig(steps=400, lr=4e-4, ema_decay=0.99))
    batch: int = 16                    # clips per batch (content and style alike)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)


# Both options on (docs/baselines.md, "The text vector's magnitude" and "The video's prefix"); 800
# adaptor steps, where styled SRA had risen to what 1600 gave (33.0 and 33.3%) in 8.7 min, not 13.2.
LORA_MDM_PRESETS = {
    "ci": LoRAMDMConfig(width=32, depth=2, heads=2, ff=64, batch=8, text_unit_rms=True, standardised_reference=True,
                        prior_train=TrainConfig(steps=30, lr=1e-3, ema_decay=0.9, checkpoint_every=30),
                        adaptor_train=TrainConfig(steps=30, lr=1e-3, ema_decay=0.9, checkpoint_every=30),
                        diffusion=DiffusionConfig(sample_steps=10)),
    "small": LoRAMDMConfig(text_unit_rms=True, standardised_reference=True,
                           adaptor_train=TrainConfig(steps=800, lr=4e-4, ema_decay=0.99)),
}


# ---------------------------------------------------------------------------------------------
# LoRA
# ---------------------------------------------------------------------------------------------

class LoRALinear(nn.Module):
    """base(x) + (α / r) · up(down(x)), base frozen, `up` zero-initialised: the same map as base at the start."""

    def __init__(self, base: nn.Linear, rank: int, alpha: float):
        super().__init__()
        self.base = base.requires_grad_(False)
        self.down = nn.Linear(base.in_features, rank, bias=False)     # A: Kaiming-uniform, PyTorch's default
        self.up = nn.Linear(rank, base.out_features, bias=False)      # B = 0
        nn.init.zeros_(self.up.weight)
        self.scale = alpha / rank

    def forward(self, x):
        return self.base(x) + self.scale * self.up(self.down(x))

    def merged(self) -> nn.Linear:
        """One linear map W + (α / r) B A with the base's bias: the same outputs, no adapter cost."""
        layer = copy.deepcopy(self.base)
        with torch.no_grad():
            layer.weight += self.scale * self.up.weight @ self.down.weight
        return layer


ATTENTION_MAPS = ("query", "key", "value", "out")


def add_lora(mdm: "MDM", rank: int, alpha: float) -> None:
    """Freeze the MDM and wrap each layer's four attention maps in LoRA (the only trainable part of it)."""
    mdm.requires_grad_(False)
    for layer in mdm.layers:
        for name in ATTENTION_MAPS:
            setattr(layer.attention, name, LoRALinear(getattr(layer.attention, name), rank, alpha))


def merge_lora(mdm: "MDM") -> None:
    for layer in mdm.layers:
        for name in ATTENTION_MAPS:
            current = getattr(layer.attention, name)
            if isinstance(current, LoRALinear):
                setattr(layer.attention, name, current.merged())


# ---------------------------------------------------------------------------------------------
# MDM with video prefix tokens
# ---------------------------------------------------------------------------------------------

def pool_reference(video_features: np.ndarray, segments: int) -> torch.Tensor:
    """(2, S, D) frozen ViViT steps -> (2, segments, D): each view's steps averaged over `segments` equal spans."""
    features = torch.as_tensor(np.asarray(video_features, np.float32))
    if features.ndim != 3 or features.shape[1] < segments:
        raise ValueError(f"reference features of shape {tuple(features.shape)}: expected (views, steps >= {segments}, width)")
    return torch.stack([span.mean(dim=1) for span in torch.tensor_split(features, segments, dim=1)], dim=1)


class MDM(nn.Module):
    def __init__(self, config: LoRAMDMConfig):
        super().__init__()
        c = self.config = config
        self.motion_in = nn.Linear(c.feature_dim, c.width)
        self.time = TimestepEmbedder(c.width)
        self.text = nn.Linear(c.text_dim, c.width)
        self.text_gain = text_gain(c.text_dim, c.text_unit_rms)
        self.layers = nn.ModuleList(EncoderLayer(c.width, c.heads, c.ff, c.dropout) for _ in range(c.depth))
        self.motion_out = nn.Linear(c.width, c.feature_dim)
        # The paper's adaptation: the video's projection to prefix tokens (trained with the adapters).
        self.prefix = nn.Sequential(nn.Linear(c.video_dim, c.width), nn.SiLU(), nn.Linear(c.width, c.width))
        self.prefix_embedding = nn.Parameter(0.02 * torch.randn(2 * c.segments, c.width))  # which view, which span
        if c.standardised_reference:  # the style training set's statistics, set by `standardise_references`
            self.register_buffer("reference_mean", torch.zeros(c.video_dim))
            self.register_buffer("reference_std", torch.ones(c.video_dim))

    def standardise_references(self, pooled_references):                   # (N, 2, G, D)
        """Keep the per-dimension mean and std of the training references. The frozen ViViT's features
        are almost all a shared offset (99.85% of their second moment at the small scale; the styles
        differ in the rest, docs/baselines.md), so a Linear fed them raw gives nearly one prefix for
        every reference."""
        flat = pooled_references.flatten(0, 2)                            # (N * 2G, D)
        self.reference_mean.copy_(flat.mean(0))
        self.reference_std.copy_(flat.std(0).clamp(min=1e-6))

    def prefix_tokens(self, pooled_reference):                             # (B, 2, G, D) -> (B, 2G, W)
        if self.config.standardised_reference:
            pooled_reference = (pooled_reference - self.reference_mean) / self.reference_std
        return self.prefix(pooled_reference.flatten(1, 2)) + self.prefix_embedding

    def forward(self, x_t, t, text, valid, pooled_reference=None, prefix_on=None):
        """x̂_0 (B, T, F) from x_t (B, T, F), t (B,), text (B, Dt) (zeros: null), valid (B, T);
        pooled_reference (B, 2, G, D) with prefix_on (B,) where a row sees its prefix (None: no row)."""
        batch = x_t.shape[0]
        condition = (self.time(t) + self.text(self.text_gain * text))[:, None]       # (B, 1, W): MDM sums them
        if pooled_reference is None:
            prefix = x_t.new_zeros(batch, 2 * self.config.segments, self.config.width)
            prefix_on = torch.zeros(batch, dtype=torch.bool, device=x_t.device)
        else:
            prefix = self.prefix_tokens(pooled_reference)                             # (B, 2G, W)
        sequence = torch.cat([condition, prefix, self.motion_in(x_t)], dim=1)          # (B, 1 + 2G + T, W)
        sequence = sequence + sinusoid(torch.arange(sequence.shape[1], device=x_t.device), self.config.width)
        padding = torch.cat([torch.zeros(batch, 1, dtype=torch.bool, device=x_t.device),
                             (~prefix_on)[:, None].expand(-1, prefix.shape[1]), ~valid], dim=1)
        for layer in self.layers:
            sequence = layer(sequence, padding)
        return self.motion_out(sequence[:, 1 + prefix.shape[1]:])                    # (B, T, F)


class LoRAMDM(nn.Module):
    """The adapted MDM and its sampler; references are the frozen ViViT's features (2, S, D)."""

    def __init__(self, config: LoRAMDMConfig):
        super().__init__()
        self.config = config
        self.mdm = MDM(config)

    def add_adapters(self) -> None:
        """Freeze the prior, add LoRA to its attention, and train the video's prefix projection beside it."""
        add_lora(self.mdm, self.config.rank, self.config.lora_alpha)
        self.mdm.prefix.requires_grad_(True)
        self.mdm.prefix_embedding.requires_grad_(True)

    @torch.no_grad()
    def generate_from_references(self, text, references: list, lengths, guidance: Guidance, temperature: float = 1.0,
                                 generator=None) -> list[torch.Tensor]:
        """Normalised features (4 · length, F) per prompt: text (B, Dt), references [(2, S, D) or None], lengths in tokens."""
        device = text.device
        frames = [int(n) * DOWNSAMPLE for n in lengths]
        valid = valid_positions(frames, device)                                      # (B, T)
        has_reference = torch.tensor([r is not None for r in references], device=device)
        pooled = torch.stack([pool_reference(r, self.config.segments) if r is not None
                              else torch.zeros(2, self.config.segments, self.config.video_dim) for r in references]).to(device)
        schedule = GaussianDiffusion(self.config.diffusion, respaced=True)

        def predict(x_t, t, branches):
            count = len(branches)
            texts = torch.cat([text if b[0] else torch.zeros_like(text) for b in branches])
            prefix_on = torch.cat([has_reference & b[1] for b in branches])
            x0 = self.mdm(x_t.repeat(count, 1, 1), t.repeat(count), texts, valid.repeat(count, 1),
                          pooled.repeat(count, 1, 1, 1), prefix_on)
            return dict(zip(branches, x0.chunk(count)))
        motion = guided_sample(predict, guidance, schedule, (len(frames), max(frames), self.config.feature_dim), True,
                               temperature, generator, device)
        return [motion[b, :n].float() for b, n in enumerate(frames)]


# ---------------------------------------------------------------------------------------------
# Training: the prior, then the adapters with the three-phase curriculum
# ---------------------------------------------------------------------------------------------

def styled_caption(caption: str, style: str) -> str:
    """The original LoRA-MDM's way of naming a style: in the prompt."""
    return f"{caption.rstrip('.')} in the {style} style."


def phase(step: int, steps: int) -> str:
    """The curriculum: the first third of the adapter's steps "text", the second "mixed", the last "video"."""
    return ("text", "mixed", "video")[min(3 * step // max(steps, 1), 2)]


def _denoising_loss(mdm: MDM, diffusion: GaussianDiffusion, batch: dict, generator, pooled=None, prefix_on=None):
    index, noise, x_t = diffusion.training_terms(batch["motion"], generator)
    x0 = mdm(x_t, diffusion.timesteps.to(x_t.device)[index], batch["text"], batch["frames"], pooled, prefix_on)
    return masked_mse(x0, batch["motion"], batch["frames"])


def train_lora_mdm(config: LoRAMDMConfig, data: TokenData, features: dict, text_encoder, text_cache: Path, out: str | Path,
                   seed: int = 0, device: str = "cpu", progress: bool = False) -> tuple[LoRAMDM, dict]:
    """Train (or resume, or load) the prior on the content set, then the adapters on the style set with
    prior preservation, into the folder `out`. `features`: style clip id -> (2, S, D) frozen ViViT steps.
    Returns (model with EMA weights, report)."""
    out = Path(out)
    config = replace(config, text_dim=data.content["train"][0].text.shape[1],
                     video_dim=next(iter(features.values())).shape[-1])
    run_config = {"lora_mdm": described_baseline(replace(config, prior_train=None, adaptor_train=None))}
    diffusion = GaussianDiffusion(config.diffusion)
    content, style = data.content["train"], data.style["train"]
    generator = torch.Generator(device)

    def content_batch(rng):  # content clips with one of their captions each, the text dropped at condition_drop
        return drop_text(collate(draw(content, config.batch, rng), rng, device), config.condition_drop, generator)

    torch.manual_seed(seed)
    model = LoRAMDM(config)
    prior = Trainer(model.mdm, replace(config.prior_train, seed=seed, device=device), out / "prior.pt", run_config=run_config)

    def prior_step(index, _fraction, _shard):   # a lone process: the shard is the whole batch
        rng = np.random.default_rng([seed, index])
        generator.manual_seed(seed * 1_000_003 + index)
        return {"total": _denoising_loss(model.mdm, diffusion, content_batch(rng), generator)}
    prior.fit(prior_step, progress=progress, description="LoRA-MDM prior")
    model.mdm.load_state_dict(prior.inference_model.state_dict())

    model.add_adapters()
    pooled = {clip.id: pool_reference(features[clip.id], config.segments) for clip in style}
    if config.standardised_reference:
        model.mdm.standardise_references(torch.stack(list(pooled.values())).to(device))
    styled_texts = {(clip.id, k): styled_caption(caption, data.styles[clip.style])
                    for clip in style for k, caption in enumerate(clip.captions)}
    styled_vectors = caption_embeddings(text_encoder, list(styled_texts.values()), Path(text_cache))
    adaptor = Trainer(model.mdm, replace(config.adaptor_train, seed=seed, device=device), out / "adaptor.pt",
                      run_config={**run_config, "prior": str(out / "prior.pt")})

    def adaptor_step(index, _fraction, _shard):
        rng = np.random.default_rng([seed, 1, index])
        generator.manual_seed(seed * 1_000_003 + 500_009 + index)
        clips = draw(style, config.batch, rng)
        batch = collate(clips, rng, device)
        current = phase(index, config.adaptor_train.steps)
        by_text = np.ones(len(clips), bool) if current == "text" else (
            rng.random(len(clips)) < 0.5 if current == "mixed" else np.zeros(len(clips), bool))
        for b, clip in enumerate(clips):  # rows that name the style in the prompt instead of showing the video
            if by_text[b]:
                caption = int(rng.integers(len(clip.captions)))
                batch["text"][b] = torch.from_numpy(styled_vectors[styled_texts[(clip.id, caption)]]).to(device)
        drop = condition_drop(len(clips), config.condition_drop, generator, device)
        batch["text"] = torch.where(drop[:, None], torch.zeros_like(batch["text"]), batch["text"])
        prefix_on = torch.from_numpy(~by_text).to(device) & ~drop
        style_loss = _denoising_loss(model.mdm, diffusion, batch, generator,
                                     torch.stack([pooled[c.id] for c in clips]).to(device), prefix_on)
        prior_loss = _denoising_loss(model.mdm, diffusion, content_batch(rng), generator)
        return {"total": style_loss + config.prior_weight * prior_loss, "style": style_loss, "prior": prior_loss}
    adaptor.fit(adaptor_step, progress=progress, description="LoRA-MDM adapters")
    model.mdm.load_state_dict(adaptor.inference_model.state_dict())
    return model.eval(), training_report(model, prior, adaptor)


def load_lora_mdm(path: str | Path, device: str = "cpu") -> LoRAMDM:
    """The adapted model (EMA weights) from its adapter checkpoint, adapters merged into the frozen weights."""
    state = finished_state(path, "lora_mdm", "lora-mdm")
    config = stored_config(state, "lora_mdm", LoRAMDMConfig)
    model = LoRAMDM(config)
    model.add_adapters()
    model.mdm.load_state_dict(state["ema"] if state["ema"] is not None else state["model"])
    merge_lora(model.mdm)
    return model.to(device).eval()
