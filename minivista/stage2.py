"""Stage 2 end to end: token data, the three cross-batch passes, training, and loading a trained model.

Each step trains on two datasets that share no samples (docs/background.md §5):

    pass 1  content set  text -> tokens, no style            diffusion + decoded-motion SmoothL1
    pass 2  style set    text + its own video's style         diffusion + SmoothL1 + style features
            with CFG dropout: 5% both conditions, 10% text, 10% style
    pass 3  (p = 0.5)    content text + an *unpaired* video   the hybrid latent cycle, weight 0.1:
            x̂_styled = one-step x̂_0 of content tokens under the unpaired style (masked positions);
            x̂_recovered = one-step x̂_0 from noised stopgrad(x̂_styled) with the null style;
            MSE(x̂_recovered, content tokens) + 0.3 · style-feature MSE(decode(x̂_styled), reference)

Gradients through x̂_0 = (x_t − sqrt(1−ᾱ) ε̂) / sqrt(ᾱ) grow as 1/sqrt(ᾱ): the losses that need
them draw levels with ᾱ >= 0.1 (`DiffMLP.one_step_x0`), where the factor is at most 3. Pass 1's
SmoothL1 reads the diffusion loss's x̂_0 (all levels) detached: it fine-tunes the decoder on
generated tokens without steering ε̂. Every term is checked for finite values; a non-finite one is
dropped from the step and counted.

Tokens are precomputed once by the frozen Stage 1 encoders (whole clips), and so are the pooled
video latents of the style set and the caption embeddings of the frozen text encoder.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from .config import Scale, artifact_dir, world_dir
from .data import MotionDataset
from .diffusion import DiffusionConfig
from .dualae import DOWNSAMPLE, DualAE, DualAEConfig
from .io import atomic_save_npz
from .mar import corrupt, training_mask
from .motion import Normalizer
from .stage1 import STAGE1_PRESETS, load_dualae, run_dir as stage1_run_dir, train_dualae
from .style_classifier import (StyleClassifierConfig, accuracy, load_style_classifier, train_style_classifier)
from .text import TextEncoder, make_text_encoder
from .training import TrainConfig, Trainer, kept_state_path, load_checkpoint
from .video_features import backbone_key, feature_path, frozen_backbone, load_features
from .vista import VISTA, VISTA_PRESETS, VISTAConfig


def stage2_training(**fields) -> TrainConfig:
    """Stage 2's training settings: bf16 autocast where the chip has bf16 units ("auto"), 1.2x
    faster steps here (benchmarks/bench_train.py --precision bf16), fp32 elsewhere."""
    return TrainConfig(precision="auto", **fields)


@dataclass(frozen=True)
class Stage2Config:
    vista: VISTAConfig = field(default_factory=VISTAConfig)
    train: TrainConfig = field(default_factory=lambda: stage2_training(steps=1000, lr=5e-4, ema_decay=0.995))
    content_batch: int = 16            # content clips per step (passes 1 and 3)
    style_batch: int = 16              # style clips per step (pass 2)
    text_encoder: str = "minilm"       # frozen text encoder (text.py)
    use_content_pass: bool = True      # pass 1
    use_style_pass: bool = True        # pass 2
    use_cycle_pass: bool = True        # pass 3
    cycle_probability: float = 0.5     # of running pass 3 in a step
    cycle_weight: float = 0.1          # weight of pass 3
    cycle_style_weight: float = 0.3    # of the style-feature term inside pass 3
    decoder_weight: float = 1.0        # SmoothL1 of decoded motion (decoder fine-tuning)
    style_feature_weight: float = 0.1  # style-feature MSE in pass 2
    content_text_drop: float = 0.0     # pass 1 null text: the paper gives it none, so ε(0, 0) is the style set's
    content_first_steps: int = 0       # of train.steps, the first ones run pass 1 alone (a third of a step's cost)
    style_reference: str = "own"       # pass 2's style token from the clip's "own" video (the paper) or from "other"
                                       # clips of its style, so that the token cannot tell the denoiser the clip's action
    drop_both: float = 0.05            # pass 2 CFG dropout (docs/background.md §4)
    drop_text: float = 0.10
    drop_style: float = 0.10
    classifier: StyleClassifierConfig = field(default_factory=StyleClassifierConfig)

    def __post_init__(self):
        if self.style_reference not in ("own", "other"):
            raise ValueError(f"style_reference must be 'own' or 'other', got {self.style_reference!r}")


# The small and ci presets add one thing to the paper's recipe, which docs/content_style.md
# measured: a content-first phase (pass 1 alone; text-only transfer R-P3 56 -> 77% at the small
# scale). Pass 2 reads the clip's own video, as in the paper: after the content-first steps, style
# tokens from other clips of the style cost more style than the leak they stop (§8; the
# "other reference" ablation of reproduce.py measures it again). The paper preset keeps the paper's recipe.
STAGE2_PRESETS = {
    "ci": Stage2Config(vista=VISTA_PRESETS["ci"], train=stage2_training(steps=60, lr=1e-3, ema_decay=0.9, checkpoint_every=30),
                       content_batch=8, style_batch=8, classifier=StyleClassifierConfig(steps=60, batch=16),
                       content_first_steps=30),
    "small": Stage2Config(vista=VISTA_PRESETS["small"], train=stage2_training(steps=2500, lr=5e-4, ema_decay=0.995),
                          content_first_steps=1500),
    # CLIP's text tower ($MINIVISTA_CLIP_WEIGHTS); steps and batches are our guesses for one GPU.
    "paper": Stage2Config(vista=VISTA_PRESETS["paper"], text_encoder="clip", content_batch=64, style_batch=64,
                          train=stage2_training(steps=100_000, lr=2e-4, ema_decay=0.9999, checkpoint_every=5000)),
}


# ---------------------------------------------------------------------------------------------
# Data: tokens, captions, style references
# ---------------------------------------------------------------------------------------------

@dataclass
class TokenClip:
    id: str
    tokens: np.ndarray                 # (L, C) normalised DualAE latents, one per 4 frames
    motion: np.ndarray                 # (4L, 67) normalised features
    captions: list[str]
    text: np.ndarray                   # (K, Dt) embeddings of the captions
    style: int = -1                    # index into Stage2Data.styles (-1: content set)
    pooled_video: np.ndarray | None = None  # (2C,) pooled video latent (style set)
    meta: dict = field(default_factory=dict)


@dataclass
class Stage2Data:
    normalizer: Normalizer
    styles: list[str]
    latent_mean: np.ndarray
    latent_std: np.ndarray
    content: dict[str, list[TokenClip]]
    style: dict[str, list[TokenClip]]


def caption_embeddings(encoder: TextEncoder, captions: list[str], cache: Path) -> dict[str, np.ndarray]:
    """Every distinct caption's embedding, cached on disk under the encoder's name and the caption set."""
    distinct = sorted(set(captions))
    # "alone": each caption encoded by itself (text.py); caches of batched encodings are not reused.
    key = hashlib.sha256(json.dumps([encoder.name, encoder.dim, "alone", distinct]).encode()).hexdigest()[:16]
    path = cache / f"{encoder.name}-{key}.npz"
    if path.exists():
        stored = np.load(path)
        return dict(zip(distinct, stored["embeddings"]))
    embeddings = encoder.encode(distinct).numpy()
    atomic_save_npz(path, embeddings=embeddings)
    return dict(zip(distinct, embeddings))


@torch.no_grad()
def prepare_data(scale: Scale, dualae, text_encoder: TextEncoder, features: dict) -> Stage2Data:
    """Both sets as tokens through the frozen DualAE encoders (read by `MotionDataset`, as real data is)."""
    world = world_dir(scale)
    styles = json.loads((world / "world.json").read_text())["styles"]
    normalizer = Normalizer.load(world / "content")
    raw: dict[str, dict[str, list]] = {}
    for dataset in ("content", "style"):
        raw[dataset] = {split: list(MotionDataset(world / dataset, split, known_styles=tuple(styles)))
                        for split in ("train", "val", "test")}
    captions = [c.text for sets in raw.values() for clips in sets.values() for clip in clips for c in clip.captions]
    embeddings = caption_embeddings(text_encoder, captions, artifact_dir(scale) / "text")

    def latent(motion):
        return dualae.encode_motion(torch.from_numpy(motion)[None])[0].T.numpy()    # (L, C)

    encoded = {}
    for dataset, sets in raw.items():
        for split, clips in sets.items():
            for clip in clips:
                frames = len(clip.features) // DOWNSAMPLE * DOWNSAMPLE
                motion = normalizer.normalize(clip.features[:frames]).astype(np.float32)
                pooled = None
                if dataset == "style":
                    video = torch.from_numpy(features[clip.id][:, : frames // DOWNSAMPLE])[None]
                    pooled = dualae.pool(dualae.encode_video(video))[0].numpy()
                encoded[clip.id] = (motion, latent(motion), pooled)
    train_latents = np.concatenate([encoded[c.id][1] for d in raw.values() for c in d["train"]])
    mean, std = train_latents.mean(0), train_latents.std(0) + 1e-5

    def to_clips(dataset):
        out = {}
        for split, clips in raw[dataset].items():
            out[split] = []
            for clip in clips:
                motion, tokens, pooled = encoded[clip.id]
                texts = [c.text for c in clip.captions]
                out[split].append(TokenClip(clip.id, ((tokens - mean) / std).astype(np.float32), motion, texts,
                                            np.stack([embeddings[t] for t in texts]).astype(np.float32),
                                            styles.index(clip.style) if dataset == "style" else -1, pooled, clip.meta))
        return out
    return Stage2Data(normalizer, styles, mean.astype(np.float32), std.astype(np.float32), to_clips("content"), to_clips("style"))


def collate(clips: list[TokenClip], rng: np.random.Generator, device) -> dict:
    """Pad a list of clips: tokens (B, L, C), valid (B, L), motion (B, 4L, 67), frames (B, 4L), text (B, Dt)."""
    length = max(len(c.tokens) for c in clips)
    batch = len(clips)
    token_dim, feature_dim = clips[0].tokens.shape[1], clips[0].motion.shape[1]
    tokens = np.zeros((batch, length, token_dim), np.float32)
    motion = np.zeros((batch, length * DOWNSAMPLE, feature_dim), np.float32)
    valid = np.zeros((batch, length), bool)
    for b, clip in enumerate(clips):
        tokens[b, : len(clip.tokens)] = clip.tokens
        motion[b, : len(clip.motion)] = clip.motion
        valid[b, : len(clip.tokens)] = True
    text = np.stack([c.text[int(rng.integers(len(c.text)))] for c in clips])
    out = {"tokens": tokens, "valid": valid, "motion": motion, "frames": np.repeat(valid, DOWNSAMPLE, axis=1), "text": text,
           "style": np.array([c.style for c in clips])}
    if clips[0].pooled_video is not None:
        out["pooled_video"] = np.stack([c.pooled_video for c in clips])
    return {k: torch.from_numpy(v).to(device) for k, v in out.items()}


# ---------------------------------------------------------------------------------------------
# The three passes
# ---------------------------------------------------------------------------------------------

class TermGuard:
    """Drops non-finite loss terms from a step and counts them, so they are reported, never trained on."""

    def __init__(self):
        self.skipped = 0

    def __call__(self, term: torch.Tensor) -> torch.Tensor:
        if torch.isfinite(term):
            return term
        self.skipped += 1
        return term.new_zeros(()).requires_grad_()


def masked_smooth_l1(predicted, target, frames):                          # (B, T, F), (B, T, F), (B, T)
    per_frame = F.smooth_l1_loss(predicted, target, reduction="none").mean(-1)
    return (per_frame * frames).sum() / frames.sum().clamp(min=1)


def diffusion_pass(model: VISTA, batch: dict, text, style_token, generator=None) -> dict:
    """Mask, corrupt, context, diffusion loss on the masked tokens; x̂_0 merged into the clean tokens."""
    tokens, valid = batch["tokens"], batch["valid"]
    masked = training_mask(valid, generator)
    corrupted, _ = corrupt(tokens, masked, model.mar.mask_latent, generator)
    context = model.context(corrupted, valid, text, style_token)           # (B, L, W)
    rows = masked.nonzero(as_tuple=True)
    late = model.config.style_routing == "late"
    out = model.diffmlp(tokens[rows], context[rows], style_token if late else None, generator=generator,
                        style_index=rows[0] if late else None)                 # a masked row's clip: rows[0]
    predicted = tokens.clone()
    predicted[rows] = out["x0"]
    return {"loss": out["loss"], "x0": predicted, "masked": masked, "context": context, "rows": rows}


def styled_x0(model: VISTA, batch: dict, context, rows, style_token, source=None, generator=None):
    """One-step x̂_0 at `rows` (noising `source`, default the clean tokens) merged into the clean tokens."""
    late = model.config.style_routing == "late"
    source = batch["tokens"] if source is None else source
    x0 = model.diffmlp.one_step_x0(source[rows], context[rows], style_token if late else None, generator=generator,
                                   style_index=rows[0] if late else None)
    merged = batch["tokens"].clone()
    merged[rows] = x0
    return merged, x0


def content_pass(model: VISTA, config: Stage2Config, batch: dict, guard: TermGuard, generator=None) -> dict:
    text = batch["text"] * (torch.rand(len(batch["text"]), 1, device=batch["text"].device, generator=generator)
                            >= config.content_text_drop)
    null_style = torch.zeros(len(text), config.vista.style_dim, device=text.device)
    out = diffusion_pass(model, batch, text, null_style, generator)
    decoded = model.decode(out["x0"].detach())
    return {"diffusion": guard(out["loss"]), "decoder": guard(masked_smooth_l1(decoded, batch["motion"], batch["frames"]))}


def other_references(clips: list[TokenClip], by_style: dict[int, list[TokenClip]], rng: np.random.Generator) -> torch.Tensor:
    """(B, 2C) pooled video latents, each of another clip of the same style (itself only if it is its style's one clip).

    The reference then shows the style doing some other action, as at transfer time: whatever of
    the clip's own action the token holds no longer predicts the clip, so pass 2 cannot learn to
    read content from the style token."""
    pooled = []
    for clip in clips:
        others = [other for other in by_style[clip.style] if other.id != clip.id] or [clip]
        pooled.append(others[int(rng.integers(len(others)))].pooled_video)
    return torch.from_numpy(np.stack(pooled))


def condition_dropout(config: Stage2Config, batch_size: int, device, generator=None):
    """(keep_text, keep_style) (B, 1) floats: 5% drop both, 10% drop text, 10% drop style."""
    u = torch.rand(batch_size, 1, device=device, generator=generator)
    both = u < config.drop_both
    text_dropped = (u >= config.drop_both) & (u < config.drop_both + config.drop_text)
    style_dropped = (u >= config.drop_both + config.drop_text) & (u < config.drop_both + config.drop_text + config.drop_style)
    return (~(both | text_dropped)).float(), (~(both | style_dropped)).float()


def style_pass(model: VISTA, config: Stage2Config, batch: dict, classifier, guard: TermGuard, generator=None) -> dict:
    """Diffusion loss; then one decode of a one-step x̂_0 (ᾱ >= 0.1) for both SmoothL1 and style features."""
    keep_text, keep_style = condition_dropout(config, len(batch["text"]), batch["text"].device, generator)
    text = batch["text"] * keep_text
    style_token = model.style_token(batch["pooled_video"]) * keep_style
    out = diffusion_pass(model, batch, text, style_token, generator)
    styled, _ = styled_x0(model, batch, out["context"], out["rows"], style_token, generator=generator)
    decoded = model.decode(styled)
    feature_loss = F.mse_loss(classifier.features(decoded, batch["frames"]), classifier.features(batch["motion"], batch["frames"]))
    return {"diffusion": guard(out["loss"]), "decoder": guard(masked_smooth_l1(decoded, batch["motion"], batch["frames"])),
            "style_feature": guard(feature_loss)}


def cycle_latents(model: VISTA, batch: dict, style_token, generator=None) -> dict:
    """The cycle's forward half: content tokens styled by `style_token`, then recovered with the null style.

    Returns the styled tokens merged into the clean ones (B, L, C), and at the masked `rows` the styled
    x̂_0 and the recovered x̂_0 (M, C) that pass 3 compares with the content tokens.
    """
    tokens, valid = batch["tokens"], batch["valid"]
    null_style = torch.zeros_like(style_token)
    masked = training_mask(valid, generator)
    corrupted, _ = corrupt(tokens, masked, model.mar.mask_latent, generator)
    rows = masked.nonzero(as_tuple=True)
    styled_context = model.context(corrupted, valid, batch["text"], style_token)
    pred_styled, styled = styled_x0(model, batch, styled_context, rows, style_token, generator=generator)
    # Re-mask the same positions of the detached styled prediction; recover the content with null style.
    recover_input, _ = corrupt(pred_styled.detach(), masked, model.mar.mask_latent, generator)
    null_context = model.context(recover_input, valid, batch["text"], null_style)
    _, recovered = styled_x0(model, batch, null_context, rows, null_style, source=pred_styled.detach(), generator=generator)
    return {"pred_styled": pred_styled, "styled": styled, "recovered": recovered, "rows": rows}


def cycle_pass(model: VISTA, batch: dict, reference: dict, classifier, guard: TermGuard, generator=None) -> dict:
    """Content tokens styled by an unpaired reference, then recovered with the null style."""
    style_token = model.style_token(reference["pooled_video"])             # (B, S), never dropped here
    cycle = cycle_latents(model, batch, style_token, generator)
    recovery = F.mse_loss(cycle["recovered"], batch["tokens"][cycle["rows"]])
    reference_features = classifier.features(reference["motion"], reference["frames"])
    feature_loss = F.mse_loss(classifier.features(model.decode(cycle["pred_styled"]), batch["frames"]), reference_features)
    return {"recovery": guard(recovery), "style_feature": guard(feature_loss)}


def stage2_step(model: VISTA, config: Stage2Config, batches: dict, classifier, guard: TermGuard, run_cycle: bool,
                generator=None) -> dict:
    """All passes of one step; `total` is what the optimiser minimises, the rest is logged per pass."""
    losses, total = {}, 0.0
    if config.use_content_pass:
        terms = content_pass(model, config, batches["content"], guard, generator)
        total = total + terms["diffusion"] + config.decoder_weight * terms["decoder"]
        losses.update({f"content/{k}": v for k, v in terms.items()})
    if config.use_style_pass:
        terms = style_pass(model, config, batches["style"], classifier, guard, generator)
        total = total + terms["diffusion"] + config.decoder_weight * terms["decoder"] + config.style_feature_weight * terms["style_feature"]
        losses.update({f"style/{k}": v for k, v in terms.items()})
    if config.use_cycle_pass and run_cycle:
        terms = cycle_pass(model, batches["content"], batches["reference"], classifier, guard, generator)
        total = total + config.cycle_weight * (terms["recovery"] + config.cycle_style_weight * terms["style_feature"])
        losses.update({f"cycle/{k}": v for k, v in terms.items()})
    if not torch.is_tensor(total):
        raise ValueError("every pass is switched off: enable at least one of use_content_pass, use_style_pass, use_cycle_pass")
    losses["total"] = total
    return losses


# ---------------------------------------------------------------------------------------------
# Training and loading
# ---------------------------------------------------------------------------------------------

def config_tag(config: Stage2Config, stage1_checkpoint: Path) -> str:
    described = json.dumps([asdict(replace(config, train=replace(config.train, seed=0, device="cpu"))), str(stage1_checkpoint)],
                           sort_keys=True)
    return hashlib.sha256(described.encode()).hexdigest()[:8]


def run_dir(scale: Scale, name: str = "vista", config: Stage2Config | None = None, stage1: Path | None = None) -> Path:
    config = config or STAGE2_PRESETS[scale.name]
    stage1 = stage1 or stage1_run_dir(scale) / "checkpoint.pt"
    return artifact_dir(scale) / "runs" / f"{name}-{config_tag(config, stage1)}"


def stage1_model(scale: Scale, device: str = "cpu", progress: bool = False, checkpoint: Path | None = None):
    """The trained DualAE (trained now if missing) and the cached video features it reads."""
    default = stage1_run_dir(scale) / "checkpoint.pt"
    checkpoint = Path(checkpoint or default)
    state = load_checkpoint(checkpoint) if checkpoint.exists() else None
    if state is None or state["step"] < state["run_config"]["train"]["steps"]:
        if checkpoint != default:
            raise FileNotFoundError(f"Stage 1 checkpoint {checkpoint} is missing or unfinished: train it first "
                                    "(train_dualae with its config and out folder)")
        train_dualae(scale, STAGE1_PRESETS[scale.name], device=device, progress=progress)
    backbone, _ = frozen_backbone(scale, device)
    key = backbone_key(backbone, scale)
    return load_dualae(checkpoint), load_features(feature_path(scale, key), key)


def style_classifier(scale: Scale, data: Stage2Data, config: StyleClassifierConfig, device: str = "cpu"):
    """The training-only classifier, trained once per data and config, and its held-out accuracy."""
    key = hashlib.sha256(json.dumps([asdict(config), [c.id for c in data.style["train"]], scale.seed]).encode()).hexdigest()[:12]
    path = artifact_dir(scale) / "classifiers" / f"train-style-{key}.pt"
    config = replace(config, num_styles=len(data.styles))
    if path.exists():
        model = load_style_classifier(path)
    else:
        model = train_style_classifier([c.motion for c in data.style["train"]], [c.style for c in data.style["train"]],
                                       config, path, scale.seed, device)
    test = data.style["test"]
    return model.to(device), accuracy(model.to(device), [c.motion for c in test], [c.style for c in test], device)


def train_vista(scale: Scale, config: Stage2Config | None = None, out: str | Path | None = None, device: str = "cpu",
                progress: bool = False, stage1_checkpoint: Path | None = None, data: Stage2Data | None = None,
                snapshot_every: int = 0, until: int | None = None, trunk: Path | None = None):
    """Train (or resume, or load a finished) VISTA. Returns (trainer, data, report).

    snapshot_every > 0 keeps the weights every so many steps (`training.snapshot_path`) for learning
    curves. The whole state at the end of the content-first steps is kept (`trunk_path`), and a run
    given `trunk` (a run of the same model and tokens) starts from it instead of training those
    steps again. `until` stops at that step, checkpointed; a later call resumes."""
    config = config or STAGE2_PRESETS[scale.name]
    config = replace(config, train=replace(config.train, device=device, seed=scale.seed))
    stage1_checkpoint = Path(stage1_checkpoint or stage1_run_dir(scale) / "checkpoint.pt")
    dualae, features = stage1_model(scale, device, progress, stage1_checkpoint)
    if data is None:
        data = prepare_data(scale, dualae, make_text_encoder(config.text_encoder), features)
    vista_config = replace(config.vista, token_dim=dualae.config.latent_dim, text_dim=data.content["train"][0].text.shape[1],
                           pooled_dim=2 * dualae.config.latent_dim if dualae.config.pooling == "meanstd" else dualae.config.latent_dim,
                           style_dim=dualae.config.style_token_dim)
    torch.manual_seed(config.train.seed)  # the initial weights too: each process's generator starts from a seed of its own
    model = VISTA(vista_config, dualae, data.latent_mean, data.latent_std)
    classifier, classifier_accuracy = style_classifier(scale, data, config.classifier, device)
    out = Path(out) if out else run_dir(scale, config=config, stage1=stage1_checkpoint)
    run_config = {"stage2": json.loads(json.dumps(asdict(replace(config, train=None)))),
                  "vista": json.loads(json.dumps(asdict(vista_config))), "stage1_checkpoint": str(stage1_checkpoint),
                  "dualae": json.loads(json.dumps(asdict(dualae.config)))}
    if trunk is not None:
        run_config["trunk"] = str(trunk)
    trainer = Trainer(model, config.train, out / "checkpoint.pt", run_config=run_config, snapshot_every=snapshot_every,
                      keep_states_at=(config.content_first_steps,) if config.content_first_steps else ())
    if trunk is not None and trainer.step == 0:
        state = load_checkpoint(trunk)
        if state["step"] != config.content_first_steps:
            raise ValueError(f"trunk {trunk} is at step {state['step']}, not at this run's content_first_steps "
                             f"({config.content_first_steps}): train the trunk's run to that step first")
        trainer.start_from(state)
    guard = TermGuard()
    content, style = data.content["train"], data.style["train"]
    by_style: dict[int, list[TokenClip]] = {}
    for clip in style:
        by_style.setdefault(clip.style, []).append(clip)
    content_only = replace(config, use_style_pass=False, use_cycle_pass=False)
    generator = torch.Generator(trainer.device)

    def step(index: int, progress_fraction: float) -> dict:
        # Every step draws from generators seeded by (seed, step): a run stopped and resumed, or
        # continued from a trunk, draws what one uninterrupted run draws.
        rng = np.random.default_rng([scale.seed, index])
        generator.manual_seed(scale.seed * 1_000_003 + index)

        def pick(clips, size):
            return [clips[int(i)] for i in rng.integers(len(clips), size=size)]
        before = guard.skipped
        if index < config.content_first_steps:
            batch = {"content": collate(pick(content, config.content_batch), rng, trainer.device)}
            losses = stage2_step(model, content_only, batch, classifier, guard, False, generator)
        else:
            styled = pick(style, config.style_batch)
            batches = {"content": collate(pick(content, config.content_batch), rng, trainer.device),
                       "style": collate(styled, rng, trainer.device),
                       "reference": collate(pick(style, config.content_batch), rng, trainer.device)}
            if config.style_reference == "other":
                batches["style"]["pooled_video"] = other_references(styled, by_style, rng).to(trainer.device)
            losses = stage2_step(model, config, batches, classifier, guard, bool(rng.random() < config.cycle_probability), generator)
        losses["skipped_terms"] = torch.tensor(float(guard.skipped - before))
        return losses

    trainer.fit(step, progress=progress, description="VISTA", until=until)
    report = {"style_classifier_test_top1": classifier_accuracy, "skipped_terms": guard.skipped}
    return trainer, data, report


def trunk_path(run: str | Path, config: Stage2Config) -> Path:
    """The kept state of a run's folder at the end of its content-first steps: where other runs start."""
    return kept_state_path(Path(run) / "checkpoint.pt", config.content_first_steps)


def load_vista(path: str | Path, device: str = "cpu", state: dict | None = None) -> VISTA:
    """A trained VISTA (EMA weights) from its checkpoint (or its already loaded `state`); the DualAE is inside."""
    state = state or load_checkpoint(path)
    for needed in ("vista", "dualae"):
        if needed not in state["run_config"]:
            raise ValueError(f"{path} is not a VISTA checkpoint (no {needed!r} in its config): "
                             "was it made by train-dualae? Train Stage 2 with: python -m minivista train")

    def tuples(d):
        return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
    dualae = DualAE(DualAEConfig(**tuples(state["run_config"]["dualae"])))
    vista_config = state["run_config"]["vista"]
    vista_config = VISTAConfig(**{**vista_config, "diffusion": DiffusionConfig(**vista_config["diffusion"])})
    model = VISTA(vista_config, dualae)
    model.load_state_dict(state["ema"] if state["ema"] is not None else state["model"])
    return model.to(device).eval()
