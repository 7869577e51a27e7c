"""The build order: each artifact is loaded where it is already built, and built from the ones above it where not.

    step        folder (under artifact_dir(scale))   made by
    world       world/                               data_synth, or real data linked by `link-world` (real_world.py)
    renders     videos/style/                        render.py: both views of every style-set clip
    backbone    vivit/                               video_features.py: the frozen ViViT
    features    features/KEY/                        video_features.py: its features of every style clip
    randomised  features/KEY/style-randomised-K.npz  domain_randomisation.py: training clips filmed at random (the synthetic presets)
    dualae      runs/dualae-TAG/                     dualae_training.py: Stage 1
    tokens      text/                                tokens.py: both sets as the DualAE's tokens, captions embedded
    classifier  classifiers/                         vista_training.py: Stage 2's training-only style classifier
    vista       runs/vista-TAG/                      vista_training.py: Stage 2
    baselines   runs/smoodi-TAG/, runs/lora-mdm-TAG/ baselines/: the paper's SMooDi and LoRA-MDM on the same tokens
    evaluators  evaluators/                          evaluation_protocol.py: the frozen scorers
    units       sampled-units/                       unit_store.py: each sampled unit's scores, for `reproduce` to resume

Each step calls the one above it first, so asking for any artifact builds whatever it needs and
nothing more, and a second call only loads. This is the only module that maps a scale to folders
and to presets: the modules it calls train the model they are given on the data they are given,
and the commands, benchmarks and notebooks ask here. KEY and TAG are `atomic_io.cache_key`s of what
made the artifact, so a changed config or weight builds afresh.
"""

from __future__ import annotations

import functools
from dataclasses import fields, replace
import os
from pathlib import Path

from .atomic_io import cache_key
from .baselines.denoiser import described_baseline
from .baselines.lora_mdm import LORA_MDM_PRESETS, load_lora_mdm, train_lora_mdm
from .baselines.smoodi import SMOODI_GUIDANCE, SMOODI_PRESETS, load_smoodi, train_smoodi
from .config import Scale
from .data import read_meta
from .data_parallel import SINGLE, Processes
from .domain_randomisation import RANGES, randomised_features as film_at_random, randomised_key
from .dualae import DualAEConfig
from .guidance import Guidance
from .dualae_training import STAGE1_PRESETS, Stage1Config, Stage1Data, load_data, load_dualae, run_name as dualae_run_name, train_dualae
from .evaluation_protocol import EVALUATION_PRESETS, EvaluationConfig, Evaluators, evaluators_for, settings_for
from .motion import Normalizer
from .own_words import action_classifier as own_words_action_classifier
from .real_world import prepare_world
from .render import render_dataset
from .sampling import StyleReference, style_by_name
from .text import make_text_encoder
from .tokens import TokenData, prepare_data
from .training import load_checkpoint
from .video_features import compute_features, feature_path, frozen_backbone, load_features
from .vista import VISTAConfig
from .vista_training import STAGE2_PRESETS, Stage2Config, load_vista, run_name as vista_run_name, style_classifier, train_vista

# ---------------------------------------------------------------------------------------------
# Folders and presets of a scale
# ---------------------------------------------------------------------------------------------

ARTIFACTS_ENV = "MINIVISTA_ARTIFACTS"


def artifact_dir(scale: Scale) -> Path:
    """Where datasets, renders and checkpoints of a scale are built (ignored by git).

    $MINIVISTA_ARTIFACTS, or artifacts/ at the repository root; one folder per scale and seed.
    """
    root = Path(os.environ.get(ARTIFACTS_ENV) or Path(__file__).resolve().parents[1] / "artifacts")
    return root / f"{scale.name}-seed{scale.seed}"


def unit_store_dir(scale: Scale) -> Path:
    """Where `reproduce` keeps each sampled unit's scores (unit_store.py); delete it to sample them all again."""
    return artifact_dir(scale) / "sampled-units"


def world_dir(scale: Scale) -> Path:
    """The world's three datasets (content/, style/, transfer/) for a scale."""
    return artifact_dir(scale) / "world"


def video_dir(scale: Scale, dataset: str = "style") -> Path:
    """Rendered front/left videos of a dataset, one .npz per clip."""
    return artifact_dir(scale) / "videos" / dataset


# Stage 1 recipes beside the scale's preset, each a change of it trained into a run folder of its
# own, `dualae-<variant>`:
STAGE1_VARIANTS = {
    # the paper's recipe: the clean renders alone, both views always, without the presets' domain
    # randomisation (docs/in_the_wild.md §6): what a real video's shifts are measured against
    "paper": lambda preset: replace(preset, randomised_copies=0, view_dropout=0.0),
    # the paper's proposed contrastive objective in place of the style classification (docs/in_the_wild.md §7)
    "contrastive": lambda preset: replace(preset, dualae=replace(preset.dualae, style_objective="contrastive")),
}


def stage1_config(scale: Scale, variant: str | None = None) -> Stage1Config:
    """The scale's Stage 1 preset, or a `variant` of it (a key of STAGE1_VARIANTS)."""
    preset = STAGE1_PRESETS[scale.name]
    if variant is None:
        return preset
    if variant not in STAGE1_VARIANTS:
        raise ValueError(f"unknown Stage 1 variant {variant!r}; choose one of {sorted(STAGE1_VARIANTS)}")
    return STAGE1_VARIANTS[variant](preset)


def stage2_config(scale: Scale) -> Stage2Config:
    return STAGE2_PRESETS[scale.name]


def evaluation_config(scale: Scale) -> EvaluationConfig:
    """The scale's evaluation preset; the real-data scale has none (its transfer has no paired truth)."""
    if scale.name not in EVALUATION_PRESETS:
        raise ValueError(f"evaluation reads the synthetic world's paired transfer set and has presets for "
                         f"{sorted(EVALUATION_PRESETS)}, not {scale.name!r}")
    return EVALUATION_PRESETS[scale.name]


# Steps of every ablation run of reproduce.py and of its reference after the content-first steps:
# 300 full steps (about 6 min on one thread) keep the whole reproduction within 90 minutes on two cores.
ABLATION_STEPS = {"ci": 20, "small": 300}


def ablation_steps(scale: Scale) -> int:
    if scale.name not in ABLATION_STEPS:
        raise ValueError(f"the reproduction's ablations have step budgets for {sorted(ABLATION_STEPS)}, not {scale.name!r}")
    return ABLATION_STEPS[scale.name]


def dualae_run_dir(scale: Scale, name: str = "dualae", config: Stage1Config | None = None) -> Path:
    return artifact_dir(scale) / "runs" / dualae_run_name(config or stage1_config(scale), name)


BASELINE_PRESETS = {"smoodi": SMOODI_PRESETS, "lora-mdm": LORA_MDM_PRESETS}


def baseline_config(scale: Scale, method: str):
    """The scale's preset of a baseline ("smoodi" or "lora-mdm")."""
    if method not in BASELINE_PRESETS:
        raise ValueError(f"unknown baseline {method!r}; choose one of {sorted(BASELINE_PRESETS)}")
    presets = BASELINE_PRESETS[method]
    if scale.name not in presets:
        raise ValueError(f"{method} has presets for the {sorted(presets)} scales, not {scale.name!r}")
    return presets[scale.name]


def baseline_guidance(method: str) -> Guidance:
    """Each baseline's own guidance at its authors' defaults: SMooDi's decomposed 7.5 / 1.5, MDM's 2.5."""
    smoodi, lora_mdm = SMOODI_PRESETS["small"], LORA_MDM_PRESETS["small"]
    return {"smoodi": Guidance(SMOODI_GUIDANCE, smoodi.s_text, smoodi.s_style),
            "lora-mdm": Guidance("2way", lora_mdm.guidance_scale, 0.0)}[method]


def baseline_run_dir(scale: Scale, method: str, config=None, stage1: Path | None = None, seed: int | None = None) -> Path:
    """A baseline's folder, named by its config and the Stage 1 checkpoint whose tokens (and video latents) it
    reads; a training seed other than the scale's adds `-train-seedK`."""
    config = config or baseline_config(scale, method)
    stage1 = stage1 or dualae_run_dir(scale) / "checkpoint.pt"
    name = f"{method}-{cache_key([described_baseline(config), str(stage1)], 8)}"
    return artifact_dir(scale) / "runs" / (name if seed is None or seed == scale.seed else f"{name}-train-seed{seed}")


def vista_run_dir(scale: Scale, name: str = "vista", config: Stage2Config | None = None, stage1: Path | None = None) -> Path:
    """A Stage 2 run's folder, named by its config and the Stage 1 checkpoint it reads (default: the scale's)."""
    stage1 = stage1 or dualae_run_dir(scale) / "checkpoint.pt"
    return artifact_dir(scale) / "runs" / vista_run_name(config or stage2_config(scale), stage1, name)


# ---------------------------------------------------------------------------------------------
# The build order
# ---------------------------------------------------------------------------------------------

def world(scale: Scale) -> Path:
    return prepare_world(world_dir(scale), scale)


def renders(scale: Scale, progress: bool = False) -> dict:
    """Renders every style-set clip not rendered yet; returns render_dataset's summary."""
    return render_dataset(world(scale) / "style", video_dir(scale), scale.render, progress=progress)


def backbone(scale: Scale, device: str = "cpu", progress: bool = False):
    """(the frozen ViViT, its report: which candidate was kept and why, and each candidate's feature key)."""
    renders(scale, progress)
    return frozen_backbone(artifact_dir(scale) / "vivit", world_dir(scale) / "style", video_dir(scale),
                           artifact_dir(scale) / "features", scale.video, scale.render, scale.seed, device, progress)


def features(scale: Scale, device: str = "cpu", progress: bool = False) -> tuple[Path, str, dict]:
    """The style set's features under the frozen backbone, cached: (their file, its key, the backbone's report)."""
    model, report = backbone(scale, device, progress)
    key = report["keys"][report["choice"]]
    path = feature_path(artifact_dir(scale) / "features", key)
    if not path.exists():
        compute_features(model, world_dir(scale) / "style", video_dir(scale), path, key, scale.video.feature_batch,
                         device, progress)
    return path, key, report


def style_set_features(scale: Scale, device: str = "cpu", progress: bool = False) -> dict:
    """Clip id -> (2, S, D) features of the style set: built where missing, then loaded once per process
    (sampling asks for one reference at a time)."""
    return _loaded_features(scale, artifact_dir(scale), device, progress)[1]


@functools.lru_cache(maxsize=4)
def _loaded_features(scale: Scale, folder: Path, device: str, progress: bool) -> tuple[str, dict]:
    """(the features' key, the features): `folder` is in the cache's key, so another $MINIVISTA_ARTIFACTS
    is another entry; a feature file is named by its backbone's weights, so what one holds never changes."""
    path, key, _ = features(scale, device, progress)
    return key, load_features(path, key)


def randomised_features(scale: Scale, copies: int, ranges: str = "file-path", device: str = "cpu", progress: bool = False) -> dict:
    """Clip id -> (copies, 2, S, D): the style set's training clips filmed `copies` times at random under
    `RANGES[ranges]`, cached beside their clean features."""
    model, report = backbone(scale, device, progress)
    key = report["keys"][report["choice"]]
    randomised = randomised_key(key, copies, scale.seed, RANGES[ranges])
    ids = [m["id"] for m in read_meta(world_dir(scale) / "style") if m["split"] == "train"]
    return film_at_random(model, ids, world_dir(scale) / "style" / "new_joints", scale.render, copies, scale.seed,
                          feature_path(artifact_dir(scale) / "features", key, f"style-randomised-{randomised}"), randomised,
                          RANGES[ranges], scale.video.feature_batch, device, progress)


def dualae_data(scale: Scale, device: str = "cpu", progress: bool = False, config: Stage1Config | None = None) -> Stage1Data:
    """Stage 1's data; with the randomised filmings where `config` asks for them."""
    config = config or stage1_config(scale)
    randomised = randomised_features(scale, config.randomised_copies, config.randomisation, device, progress) \
        if config.randomised_copies else None
    return load_data(world_dir(scale), style_set_features(scale, device, progress), randomised)


def dualae_run(scale: Scale, config: Stage1Config | None = None, name: str = "dualae", device: str = "cpu",
               progress: bool = False, data: Stage1Data | None = None, out: Path | None = None,
               processes: Processes = SINGLE):
    """Stage 1 trained (or resumed, or loaded when finished) into its run folder (or `out`): (trainer, data).
    `data` (from an earlier call) saves reloading the sets when several variants are trained. Under
    torchrun (`processes`), rank 0 builds the features first and the others then load them."""
    config = config or stage1_config(scale)
    with processes.main_first():
        key, _ = _loaded_features(scale, artifact_dir(scale), device, progress)
        data = data or dualae_data(scale, device, progress, config)
    trainer = train_dualae(config, data, out or dualae_run_dir(scale, name, config), key, scale.seed, device, progress,
                           processes)
    return trainer, data


def variant_dualae_run(scale: Scale, variant: str, device: str = "cpu", progress: bool = False, out: Path | None = None,
                       processes: Processes = SINGLE):
    """Stage 1 of a `variant` (`stage1_config(scale, variant)`), as `dualae_run` trains the default one: (trainer, data)."""
    return dualae_run(scale, stage1_config(scale, variant), f"dualae-{variant}", device, progress, out=out, processes=processes)


def finished_state(checkpoint: Path, mmap: bool = False) -> dict | None:
    """A run's checkpoint state where the run has taken all its steps; None where it is missing or unfinished
    (`mmap`: its tensors left on disk, for a look at whether it is finished)."""
    state = load_checkpoint(checkpoint, mmap) if checkpoint.exists() else None
    return state if state is not None and state["step"] >= state["run_config"]["train"]["steps"] else None


def dualae(scale: Scale, device: str = "cpu", progress: bool = False, checkpoint: Path | None = None,
           processes: Processes = SINGLE):
    """(the trained DualAE, the style set's features it reads); the scale's default run is trained if missing."""
    default = dualae_run_dir(scale) / "checkpoint.pt"
    checkpoint = Path(checkpoint or default)
    state = finished_state(checkpoint)
    if state is None:
        if checkpoint != default:
            raise FileNotFoundError(f"Stage 1 checkpoint {checkpoint} is missing or unfinished: train it first "
                                    "(pipeline.dualae_run with its config and name)")
        dualae_run(scale, device=device, progress=progress, processes=processes)
        state = None  # trained just now: read the finished checkpoint
    return load_dualae(checkpoint, state), style_set_features(scale, device, progress)


# The notebooks' cold start (issue 20): a notebook that needs Stage 1 uses the scale's full run where
# `python -m minivista train` or an earlier notebook finished it, and otherwise trains the preset with
# fewer steps (its curriculum's phases shrink with it). 2800 steps take 26-42 min in fp32 on two cores;
# 600 take 5.6, keep the style probe at 1.000 and the motion MPJPE within its 3 cm, and show what
# notebooks 04 and 05 teach (docs/course.md, "The cold start").
COLD_STAGE1_STEPS = {"small": 600}


def shortened_stage1_config(scale: Scale, steps: int) -> tuple[Stage1Config, str]:
    """(config, run name) of the scale's Stage 1 preset trained for `steps` steps instead."""
    preset = stage1_config(scale)
    return replace(preset, train=replace(preset.train, steps=steps)), f"dualae-{steps}-steps"


def lesson_stage1_config(scale: Scale) -> tuple[Stage1Config, str]:
    """(config, run name) of the Stage 1 a notebook teaches with: the scale's preset ("dualae") where
    its run is finished or the scale has no shorter run, else the preset with COLD_STAGE1_STEPS."""
    if scale.name not in COLD_STAGE1_STEPS or finished_state(dualae_run_dir(scale) / "checkpoint.pt", mmap=True) is not None:
        return stage1_config(scale), "dualae"
    return shortened_stage1_config(scale, COLD_STAGE1_STEPS[scale.name])


def lesson_stage1(scale: Scale, device: str = "cpu", progress: bool = False) -> Path:
    """The checkpoint of the Stage 1 run `lesson_stage1_config` names, trained where missing."""
    config, name = lesson_stage1_config(scale)
    checkpoint = dualae_run_dir(scale, name, config) / "checkpoint.pt"
    if finished_state(checkpoint, mmap=True) is None:
        dualae_run(scale, config, name, device, progress)
    return checkpoint


# Notebook 04's loss ablation (section 6): each row is the scale's Stage 1 in the paper's recipe (the clean
# renders alone) with these DualAEConfig fields changed, trained for a tenth of the preset's steps (140 lose
# the alignment loss's finding) on half its batch. Early in training a step's progress is bought by steps
# more than by crops: 16 crops of each kind keep every row's finding in 0.6 of the preset's time, where 8
# crops or a half-width model lose some (docs/course.md, "Notebook 04's loss ablation on half the batch").
# The clean renders, not the presets' randomised filmings: on those, a tenth of the steps leaves every row
# that keeps the style loss 150-180 cm off on the video path, and the alignment's effect drowns (notebook 04).
LOSS_ABLATION = {"all losses": {}, "no alignment": {"use_alignment": False}, "no style loss": {"use_style": False},
                 "no adversarial": {"use_adversarial": False}, "no cycle": {"use_cycle": False},
                 "mean pooling": {"pooling": "mean"}}


def loss_ablation_config(scale: Scale, row: str, steps: int | None = None, batch: int | None = None,
                         **dualae_fields: int) -> tuple[Stage1Config, str]:
    """(config, run name) of the loss ablation's `row` (a key of LOSS_ABLATION) on the paper's Stage 1 recipe:
    `steps` (default a tenth of the preset's, at least 20), `batch` motion and paired crops a step (default
    half the preset's), and `dualae_fields` changed in every row (a smaller model, for
    scripts/lesson_stage1_ablation.py)."""
    if row not in LOSS_ABLATION:
        raise ValueError(f"unknown loss ablation row {row!r}; choose one of {list(LOSS_ABLATION)}")
    preset = stage1_config(scale, "paper")
    steps = steps or max(preset.train.steps // 10, 20)
    batch = batch or max(preset.motion_batch // 2, 1)
    config = replace(preset, motion_batch=batch, video_batch=batch,
                     dualae=replace(preset.dualae, **dualae_fields, **LOSS_ABLATION[row]),
                     train=replace(preset.train, steps=steps, checkpoint_every=steps))
    return config, "ablation-" + row.replace(" ", "-")


# On a cold start notebook 04 trains only the two rows that carry the ablation's main finding (the
# alignment loss carries the video branch): the six took 10.6 of its 16.6 cold minutes on a 2-core CPU
# without bf16 units, the two 2.7 of 8.3 (docs/course.md).
COLD_LOSS_ABLATION = ("all losses", "no alignment")


def lesson_loss_ablation(scale: Scale) -> tuple[str, ...]:
    """The LOSS_ABLATION rows notebook 04 trains: every row where its Stage 1 is the full run
    (`lesson_stage1_config`), the COLD_LOSS_ABLATION rows where it is the cold start's shorter one."""
    _, stage1_run = lesson_stage1_config(scale)
    return tuple(LOSS_ABLATION) if stage1_run == "dualae" else COLD_LOSS_ABLATION


def shortened_stage2_config(scale: Scale, content_first_steps: int, mixed_steps: int, lr: float | None = None,
                            **vista_fields: int) -> Stage2Config:
    """The scale's Stage 2 preset with `content_first_steps` of pass 1 alone, then `mixed_steps` of all
    passes, at the peak learning rate `lr` (None: the preset's), its model's `vista_fields` changed
    (for example mar_width=128). What a cold start could teach with: scripts/lesson_stage2.py
    measures it, docs/course.md reads it."""
    preset = stage2_config(scale)
    return replace(preset, content_first_steps=content_first_steps, vista=replace(preset.vista, **vista_fields),
                   train=replace(preset.train, steps=content_first_steps + mixed_steps, lr=preset.train.lr if lr is None else lr))


# The widths that the data, Stage 1 or the text encoder fix (train_dualae and train_vista set them):
# not for a command line to change.
FIXED_ELSEWHERE = {DualAEConfig: {"feature_dim", "video_dim", "views", "num_styles"},
                   VISTAConfig: {"token_dim", "text_dim", "pooled_dim", "style_dim"}}


def integer_fields(config_class, pairs: list[str]) -> dict[str, int]:
    """FIELD=VALUE strings of a command line as integer fields of `config_class` (DualAEConfig or
    VISTAConfig), refused with the names it knows; the widths FIXED_ELSEWHERE are not among them."""
    known = {f.name for f in fields(config_class) if f.type in (int, "int")} - FIXED_ELSEWHERE[config_class]
    changed = {}
    for pair in pairs:
        name, _, value = pair.partition("=")
        if name not in known or not value.isdigit():
            raise ValueError(f"expected FIELD=INTEGER with FIELD one of {sorted(known)}, got {pair!r}")
        changed[name] = int(value)
    return changed


def text_encoder(scale: Scale, config: Stage2Config | None = None):
    return make_text_encoder((config or stage2_config(scale)).text_encoder)


def tokens(scale: Scale, dualae_model, features: dict, encoder) -> TokenData:
    """Both sets as the frozen DualAE's tokens, their captions embedded by `encoder` (cached in text/)."""
    return prepare_data(world_dir(scale), dualae_model, encoder, features, artifact_dir(scale) / "text")


def training_classifier(scale: Scale, data: TokenData, config: Stage2Config | None = None, device: str = "cpu"):
    """Stage 2's training-only style classifier (pass 2's style term) and its held-out accuracy."""
    return style_classifier(data, (config or stage2_config(scale)).classifier, artifact_dir(scale) / "classifiers",
                            scale.seed, device)


def vista(scale: Scale, config: Stage2Config | None = None, out: str | Path | None = None, device: str = "cpu",
          progress: bool = False, stage1_checkpoint: Path | None = None, data: TokenData | None = None,
          snapshot_every: int = 0, until: int | None = None, trunk: Path | None = None, processes: Processes = SINGLE,
          seed: int | None = None):
    """Stage 2 trained (or resumed, or loaded when finished): (trainer, tokens, report). The folder is
    the config's run folder unless `out` is given; the other arguments are vista_training.train_vista's,
    its training `seed` the scale's unless given (the folder's name does not record it: give `out` too).
    Under torchrun (`processes`), rank 0 builds the tokens and the training classifier first."""
    config = config or stage2_config(scale)
    stage1_checkpoint = Path(stage1_checkpoint or dualae_run_dir(scale) / "checkpoint.pt")
    dualae_model, clip_features = dualae(scale, device, progress, stage1_checkpoint, processes)
    with processes.main_first():
        data = data or tokens(scale, dualae_model, clip_features, text_encoder(scale, config))
        classifier, classifier_accuracy = training_classifier(scale, data, config, device)
    out = Path(out) if out else vista_run_dir(scale, config=config, stage1=stage1_checkpoint)
    trainer, report = train_vista(config, dualae_model, data, classifier, out, stage1_checkpoint,
                                  scale.seed if seed is None else seed, device, progress,
                                  snapshot_every, until, trunk, processes)
    return trainer, data, {"style_classifier_test_top1": classifier_accuracy, **report}


def lesson_vista(scale: Scale, **vista_arguments):
    """`vista` on the Stage 1 the notebooks teach with (`lesson_stage1`): the default Stage 2 run where
    the full Stage 1 is built, else the same preset on the cold start's shorter Stage 1. Trained there,
    the preset keeps the text and the style (base R-P3 0.90, styled SRA 0.98) but its decoder adds foot
    skating of its own (docs/course.md, "Stage 2 on the cold start's Stage 1")."""
    return vista(scale, stage1_checkpoint=lesson_stage1(scale), **vista_arguments)


def variant_runs(scale: Scale, variant: str, device: str = "cpu", progress: bool = False):
    """A Stage 1 variant's two stages, trained where missing (Stage 1 as `variant_dualae_run`, Stage 2
    on its tokens with the scale's preset): (the Stage 1 checkpoint, Stage 2's trainer, its tokens)."""
    stage1, _ = variant_dualae_run(scale, variant, device, progress)
    stage2, data, _ = vista(scale, device=device, progress=progress, stage1_checkpoint=stage1.checkpoint)
    return stage1.checkpoint, stage2, data


def baseline(scale: Scale, method: str, device: str = "cpu", progress: bool = False, data: TokenData | None = None,
             config=None, stage1_checkpoint: Path | None = None, seed: int | None = None):
    """A baseline trained (or resumed, or loaded when finished) on a DualAE's tokens (the scale's, or the
    checkpoint `stage1_checkpoint`, as a notebook's cold start passes `lesson_stage1`), the captions and
    the frozen video features, as VISTA is: (model, tokens, report). `data` must be that DualAE's tokens;
    `seed` trains at another seed than the scale's (its own folder, `baseline_run_dir`)."""
    config = config or baseline_config(scale, method)
    seed = scale.seed if seed is None else seed
    stage1_checkpoint = Path(stage1_checkpoint or dualae_run_dir(scale) / "checkpoint.pt")
    dualae_model, clip_features = dualae(scale, device, progress, stage1_checkpoint)
    encoder = text_encoder(scale)
    data = data or tokens(scale, dualae_model, clip_features, encoder)
    out = baseline_run_dir(scale, method, config, stage1_checkpoint, seed)
    if method == "smoodi":
        model, report = train_smoodi(config, dualae_model, data, clip_features, out, stage1_checkpoint, seed, device, progress)
    else:
        model, report = train_lora_mdm(config, data, clip_features, encoder, artifact_dir(scale) / "text", out, seed, device,
                                       progress)
    return model, data, report


def trained_baseline(scale: Scale, method: str, device: str = "cpu"):
    """A finished baseline of the scale's default run folder, for sampling (train it with `baseline`)."""
    folder = baseline_run_dir(scale, method)
    checkpoint = folder / "adaptor.pt"
    if not checkpoint.exists():
        raise FileNotFoundError(f"no trained {method} at {folder}: python -m minivista evaluate --method {method} "
                                f"--scale {scale.name} trains it")
    return (load_smoodi if method == "smoodi" else load_lora_mdm)(checkpoint, device)


def evaluators(scale: Scale, data: TokenData, config: EvaluationConfig | None = None, device: str = "cpu") -> Evaluators:
    """The frozen evaluators, trained once on the ground truth of `data` (cached in evaluators/)."""
    return evaluators_for(data, (config or evaluation_config(scale)).evaluator, artifact_dir(scale) / "evaluators",
                          scale.seed, device)


def action_classifier(scale: Scale, data: TokenData, config: EvaluationConfig | None = None, device: str = "cpu"):
    """The own-words check's classifier of the 19 single actions (own_words.py), cached in evaluators/."""
    return own_words_action_classifier(data, (config or evaluation_config(scale)).evaluator, artifact_dir(scale) / "evaluators",
                                       scale.seed, device)


def settings(scale: Scale, data: TokenData, config: EvaluationConfig | None = None) -> dict:
    """The evaluation's settings (styled, transfer, base, transfer_val): prompts, references, truths."""
    return settings_for(data, config or evaluation_config(scale), style_set_features(scale), world_dir(scale) / "transfer",
                        scale.seed)


# ---------------------------------------------------------------------------------------------
# What sampling reads
# ---------------------------------------------------------------------------------------------

def style_reference(name: str, scale: Scale, index: int = 0) -> StyleReference:
    """The index-th reference clip of a style (held-out clips first), through the cached ViViT features."""
    return style_by_name(name, world_dir(scale), style_set_features(scale), index)


def trained_vista(scale: Scale, checkpoint: Path | None = None, device: str = "cpu"):
    """(model, text encoder, normaliser, run config) of a trained Stage 2 run (default: the scale's run)."""
    checkpoint = Path(checkpoint or vista_run_dir(scale) / "checkpoint.pt")
    if not checkpoint.exists():
        raise FileNotFoundError(f"no trained model at {checkpoint}: train one with python -m minivista train "
                                f"--scale {scale.name} (or pass --checkpoint)")
    state = load_checkpoint(checkpoint)
    model = load_vista(checkpoint, device, state)
    encoder = make_text_encoder(state["run_config"]["stage2"]["text_encoder"], device=device)
    return model, encoder, Normalizer.load(world_dir(scale) / "content"), state["run_config"]
