"""Stage 2: its config and presets, run names, training VISTA on the DualAE's tokens, loading it.

A step is the three cross-batch passes (cross_batch.py) on batches of the two sets' tokens
(tokens.py); the small and ci presets run pass 1 alone for their first `content_first_steps`.
The whole state at the end of those steps is kept, so that other runs of the same model and tokens
(the ablations of reproduce.py) can continue it instead of training it again.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from .atomic_io import cache_key, described
from .cross_batch import TermGuard, other_references, cross_batch_step
from .data_parallel import SINGLE, Processes
from .diffusion import DiffusionConfig
from .dualae import DualAE, DualAEConfig
from .style_feature_classifier import (StyleClassifierConfig, accuracy, load_style_classifier, train_style_classifier)
from .tokens import TokenData, TokenClip, collate
from .training import TrainConfig, Trainer, kept_state_path, load_checkpoint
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
    mixed_lr_restart: bool = False     # the mixed steps begin the cosine decay again from the peak rate: they alone
                                       # teach a styled clip's neighbours (docs/content_style.md §14)
    style_reference: str = "own"       # pass 2's style token from the clip's "own" video (the paper) or from "other"
                                       # clips of its style, so that the token cannot tell the denoiser the clip's action
    drop_both: float = 0.05            # pass 2 CFG dropout (docs/background.md §4)
    drop_text: float = 0.10
    drop_style: float = 0.10
    classifier: StyleClassifierConfig = field(default_factory=StyleClassifierConfig)

    def __post_init__(self):
        if self.style_reference not in ("own", "other"):
            raise ValueError(f"style_reference must be 'own' or 'other', got {self.style_reference!r}")
        if self.mixed_lr_restart and not self.content_first_steps:
            raise ValueError("mixed_lr_restart restarts the learning rate where the content-first steps end: "
                             "set content_first_steps too")


# The small and ci presets add two things to the paper's recipe, which docs/content_style.md
# measured: a content-first phase (pass 1 alone; text-only transfer R-P3 56 -> 77% at the small
# scale), and a warm restart of the learning rate where it ends, because the mixed steps otherwise
# fall in the cosine's tail (§14: styled foot skating 0.105 -> 0.079). Pass 2 reads the clip's own
# video, as in the paper: after the content-first steps, style tokens from other clips of the style
# cost more style than the leak they stop (§8; the "other reference" ablation of reproduce.py
# measures it again). The paper preset keeps the paper's recipe.
STAGE2_PRESETS = {
    "ci": Stage2Config(vista=VISTA_PRESETS["ci"], train=stage2_training(steps=60, lr=1e-3, ema_decay=0.9, checkpoint_every=30),
                       content_batch=8, style_batch=8, classifier=StyleClassifierConfig(steps=60, batch=16),
                       content_first_steps=30, mixed_lr_restart=True),
    "small": Stage2Config(vista=VISTA_PRESETS["small"], train=stage2_training(steps=2500, lr=5e-4, ema_decay=0.995),
                          content_first_steps=1500, mixed_lr_restart=True),
    "dryrun": Stage2Config(vista=VISTA_PRESETS["ci"], train=stage2_training(steps=8, lr=1e-3, ema_decay=0.9, checkpoint_every=4),
                           content_batch=8, style_batch=8, classifier=StyleClassifierConfig(steps=20, batch=16),
                           content_first_steps=4),
    # CLIP's text tower ($MINIVISTA_CLIP_WEIGHTS); steps and batches are our guesses for one GPU.
    "paper": Stage2Config(vista=VISTA_PRESETS["paper"], text_encoder="clip", content_batch=64, style_batch=64,
                          train=stage2_training(steps=100_000, lr=2e-4, ema_decay=0.9999, checkpoint_every=5000)),
}


# ---------------------------------------------------------------------------------------------
# Training and loading
# ---------------------------------------------------------------------------------------------

def run_name(config: Stage2Config, stage1_checkpoint: Path, name: str = "vista") -> str:
    """A run's folder name: `name` and 8 hex digits of its config (training seed and device aside)
    and of the Stage 1 checkpoint it reads, so that either changed trains afresh."""
    recorded = described_stage2(replace(config, train=replace(config.train, seed=0, device="cpu")))
    return f"{name}-{cache_key([{**recorded, 'vista': described_vista(config.vista)}, str(stage1_checkpoint)], 8)}"


def described_stage2(config: Stage2Config) -> dict:
    return described(config, ("mixed_lr_restart",))


def described_vista(config: VISTAConfig) -> dict:
    return described(config, ("attention_bias",))


def style_classifier(data: TokenData, config: StyleClassifierConfig, folder: Path, seed: int = 0, device: str = "cpu"):
    """The training-only classifier, trained once per data and config (cached in `folder`), and its
    held-out accuracy."""
    key = cache_key([asdict(config), [c.id for c in data.style["train"]], seed], 12, sort_keys=False)
    path = Path(folder) / f"train-style-{key}.pt"
    config = replace(config, num_styles=len(data.styles))
    if path.exists():
        model = load_style_classifier(path)
    else:
        model = train_style_classifier([c.motion for c in data.style["train"]], [c.style for c in data.style["train"]],
                                       config, path, seed, device)
    test = data.style["test"]
    return model.to(device), accuracy(model.to(device), [c.motion for c in test], [c.style for c in test], device)


def train_vista(config: Stage2Config, dualae: DualAE, data: TokenData, classifier, out: str | Path,
                stage1_checkpoint: Path, seed: int = 0, device: str = "cpu", progress: bool = False,
                snapshot_every: int = 0, until: int | None = None, trunk: Path | None = None, processes: Processes = SINGLE):
    """Train (or resume, or load a finished) VISTA on the frozen `dualae`'s tokens `data` into the folder
    `out`, with the training-only style `classifier` (of pass 2's style term). Returns (trainer, report).

    `stage1_checkpoint` is recorded as the DualAE's source. snapshot_every > 0 keeps the weights every so many steps (`training.snapshot_path`) for learning
    curves. The whole state at the end of the content-first steps is kept (`trunk_path`), and a run
    given `trunk` (a run of the same model and tokens) starts from it instead of training those
    steps again. `until` stops at that step, checkpointed; a later call resumes. Under torchrun,
    `processes` (data_parallel.from_environment) splits each step's batches between them."""
    config = replace(config, train=replace(config.train, device=device, seed=seed))
    vista_config = replace(config.vista, token_dim=dualae.config.latent_dim, text_dim=data.content["train"][0].text.shape[1],
                           pooled_dim=2 * dualae.config.latent_dim if dualae.config.pooling == "meanstd" else dualae.config.latent_dim,
                           style_dim=dualae.config.style_token_dim)
    torch.manual_seed(config.train.seed)  # the initial weights too: each process's generator starts from a seed of its own
    model = VISTA(vista_config, dualae, data.latent_mean, data.latent_std)
    run_config = {"stage2": {**described_stage2(replace(config, train=None)), "vista": described_vista(config.vista)},
                  "vista": described_vista(vista_config), "stage1_checkpoint": str(stage1_checkpoint),
                  "dualae": json.loads(json.dumps(asdict(dualae.config)))}
    if trunk is not None:
        run_config["trunk"] = str(trunk)
    trainer = Trainer(model, config.train, Path(out) / "checkpoint.pt", run_config=run_config, snapshot_every=snapshot_every,
                      keep_states_at=(config.content_first_steps,) if config.content_first_steps else (), processes=processes,
                      restart_at=config.content_first_steps if config.mixed_lr_restart else None)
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

    def step(index: int, progress_fraction: float, shard) -> dict:
        # Every step draws from generators seeded by (seed, step, shard): a run stopped and resumed, or
        # continued from a trunk, draws what one uninterrupted run draws, and each shard of the
        # global batch (each process) draws its own clips, noise and condition dropout.
        rng = shard.numpy_rng(seed, index)
        generator.manual_seed(shard.torch_seed(seed, index))
        # Whether pass 3 runs is the step's choice, the same in every shard (one shard: as before DDP).
        whole_step = rng if shard.count == 1 else np.random.default_rng([seed, index])

        def pick(clips, size, name):
            return [clips[int(i)] for i in rng.integers(len(clips), size=shard.size(size, name))]
        before = guard.skipped
        if index < config.content_first_steps:
            batch = {"content": collate(pick(content, config.content_batch, "content_batch"), rng, trainer.device)}
            losses = cross_batch_step(model, content_only, batch, classifier, guard, False, generator)
        else:
            styled = pick(style, config.style_batch, "style_batch")
            batches = {"content": collate(pick(content, config.content_batch, "content_batch"), rng, trainer.device),
                       "style": collate(styled, rng, trainer.device),
                       "reference": collate(pick(style, config.content_batch, "content_batch"), rng, trainer.device)}
            if config.style_reference == "other":
                batches["style"]["pooled_video"] = other_references(styled, by_style, rng).to(trainer.device)
            run_cycle = bool(whole_step.random() < config.cycle_probability)
            losses = cross_batch_step(model, config, batches, classifier, guard, run_cycle, generator)
        losses["skipped_terms"] = torch.tensor(float(guard.skipped - before))
        return losses

    trainer.fit(step, progress=progress, description="VISTA", until=until)
    return trainer, {"skipped_terms": guard.skipped}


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
