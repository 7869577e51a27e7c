"""The build order (minivista/pipeline.py): where a scale's artifacts live, how runs are named, and
that no other module maps a scale to folders or presets."""

import re
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from minivista import pipeline
from minivista.config import get_scale
from minivista.dualae import DualAEConfig
from minivista.vista import VISTAConfig

PACKAGE = Path(pipeline.__file__).parent
# The modules that train, encode, score or sample what they are given: they never see a Scale.
GIVEN_WHAT_THEY_USE = ("dualae_training", "vista_training", "tokens", "video_features", "evaluation_protocol", "sampling",
                       "own_words", "cross_batch", "style_feature_classifier", "evaluators", "training",
                       "baselines/smoodi", "baselines/lora_mdm", "baselines/denoiser")


def test_a_scale_and_seed_have_a_folder_of_their_own(tmp_path, monkeypatch):
    monkeypatch.setenv(pipeline.ARTIFACTS_ENV, str(tmp_path))
    ci, other_seed = get_scale("ci"), get_scale("ci", seed=3)
    assert pipeline.artifact_dir(ci) == tmp_path / "ci-seed0" and pipeline.artifact_dir(other_seed) == tmp_path / "ci-seed3"
    assert pipeline.world_dir(ci).parent == pipeline.video_dir(ci).parents[1] == pipeline.artifact_dir(ci)
    assert pipeline.dualae_run_dir(ci).parent == pipeline.vista_run_dir(ci).parent == tmp_path / "ci-seed0" / "runs"


def test_run_folders_are_named_by_what_trains_them_not_by_the_seed_or_device(tmp_path, monkeypatch):
    monkeypatch.setenv(pipeline.ARTIFACTS_ENV, str(tmp_path))
    scale = get_scale("ci")
    stage1, stage2 = pipeline.stage1_config(scale), pipeline.stage2_config(scale)
    longer = replace(stage2, train=replace(stage2.train, steps=stage2.train.steps + 1))
    assert pipeline.vista_run_dir(scale, config=longer) != pipeline.vista_run_dir(scale)
    assert pipeline.vista_run_dir(scale, stage1=tmp_path / "other.pt") != pipeline.vista_run_dir(scale)
    on_cuda = replace(stage2, train=replace(stage2.train, seed=7, device="cuda"))
    assert pipeline.vista_run_dir(scale, config=on_cuda) == pipeline.vista_run_dir(scale)
    mean = replace(stage1, dualae=replace(stage1.dualae, pooling="mean"))
    assert pipeline.dualae_run_dir(scale, config=mean) != pipeline.dualae_run_dir(scale)
    assert re.fullmatch(r"dualae-[0-9a-f]{8}", pipeline.dualae_run_dir(scale).name)


def test_scales_without_a_preset_say_so():
    with pytest.raises(ValueError, match="paired transfer set"):
        pipeline.evaluation_config(get_scale("paper"))
    with pytest.raises(ValueError, match="step budgets"):
        pipeline.ablation_steps(get_scale("paper"))


def test_only_the_pipeline_maps_a_scale_to_folders_and_presets():
    for module in GIVEN_WHAT_THEY_USE:
        source = (PACKAGE / f"{module}.py").read_text()
        assert not re.search(r"\bScale\b|\bscale\.|artifact_dir|world_dir|video_dir\(", source), module
    for path in PACKAGE.rglob("*.py"):
        if path.name != "pipeline.py":
            source = path.read_text()
            assert not re.search(r"PRESETS\[scale|def (artifact_dir|world_dir|video_dir)\b", source), path.name


def test_baseline_runs_are_named_by_method_config_and_stage1(tmp_path, monkeypatch):
    monkeypatch.setenv(pipeline.ARTIFACTS_ENV, str(tmp_path))
    scale = get_scale("ci")
    smoodi, lora = pipeline.baseline_run_dir(scale, "smoodi"), pipeline.baseline_run_dir(scale, "lora-mdm")
    assert re.fullmatch(r"smoodi-[0-9a-f]{8}", smoodi.name) and re.fullmatch(r"lora-mdm-[0-9a-f]{8}", lora.name)
    preset = pipeline.baseline_config(scale, "smoodi")
    longer = replace(preset, adaptor_train=replace(preset.adaptor_train, steps=preset.adaptor_train.steps + 1))
    assert pipeline.baseline_run_dir(scale, "smoodi", longer) != smoodi
    assert pipeline.baseline_run_dir(scale, "smoodi", stage1=tmp_path / "other.pt") != smoodi
    with pytest.raises(ValueError, match="unknown baseline"):
        pipeline.baseline_config(scale, "stylemotif")
    with pytest.raises(ValueError, match="presets for"):
        pipeline.baseline_config(get_scale("paper"), "smoodi")
    assert pipeline.baseline_guidance("smoodi").mode == "3way-text-first"


def test_a_notebook_teaches_with_the_full_stage1_once_finished_and_a_shorter_one_before(tmp_path, monkeypatch):
    monkeypatch.setenv(pipeline.ARTIFACTS_ENV, str(tmp_path))
    small, ci = get_scale("small"), get_scale("ci")
    config, name = pipeline.lesson_stage1_config(small)
    assert name == f"dualae-{pipeline.COLD_STAGE1_STEPS['small']}-steps"
    preset = pipeline.stage1_config(small)
    assert config.train.steps == pipeline.COLD_STAGE1_STEPS["small"] < preset.train.steps
    assert replace(config, train=replace(config.train, steps=preset.train.steps)) == preset, "only the steps are shortened"
    full = pipeline.dualae_run_dir(small) / "checkpoint.pt"
    full.parent.mkdir(parents=True)
    steps = preset.train.steps
    torch.save({"step": steps - 1, "run_config": {"train": {"steps": steps}}}, full)
    assert pipeline.lesson_stage1_config(small)[1] != "dualae", "an unfinished full run is not the lesson's"
    assert pipeline.lesson_loss_ablation(small) == pipeline.COLD_LOSS_ABLATION == ("all losses", "no alignment")
    torch.save({"step": steps, "run_config": {"train": {"steps": steps}}}, full)
    assert pipeline.lesson_stage1_config(small) == (preset, "dualae")
    assert pipeline.lesson_loss_ablation(small) == tuple(pipeline.LOSS_ABLATION), "every row once the full run is built"
    assert pipeline.lesson_stage1_config(ci) == (pipeline.stage1_config(ci), "dualae"), "the ci preset is short already"
    assert pipeline.lesson_loss_ablation(ci) == tuple(pipeline.LOSS_ABLATION)


def test_the_lesson_stage2_reads_the_lesson_stage1_and_is_the_default_run_once_stage1_is_built(tmp_path, monkeypatch):
    monkeypatch.setenv(pipeline.ARTIFACTS_ENV, str(tmp_path))
    small = get_scale("small")
    full = pipeline.dualae_run_dir(small) / "checkpoint.pt"
    full.parent.mkdir(parents=True)
    steps = pipeline.stage1_config(small).train.steps
    torch.save({"step": steps, "run_config": {"train": {"steps": steps}}}, full)
    assert pipeline.lesson_stage1(small) == full, "a built full Stage 1 is the lesson's, not trained again"
    assert pipeline.vista_run_dir(small, stage1=pipeline.lesson_stage1(small)) == pipeline.vista_run_dir(small)
    calls = []
    monkeypatch.setattr(pipeline, "lesson_stage1", lambda scale: tmp_path / f"{scale.name}-lesson.pt")
    monkeypatch.setattr(pipeline, "vista", lambda scale, **arguments: calls.append(arguments))
    pipeline.lesson_vista(small, until=600)
    assert calls == [{"stage1_checkpoint": tmp_path / "small-lesson.pt", "until": 600}]


def test_a_baseline_trains_on_the_stage1_it_is_given_in_a_folder_of_its_own(tmp_path, monkeypatch):
    """Notebook 10 on a cold start passes notebook 04's Stage 1: the baselines read its DualAE and video
    latents (not the scale's full run, which would be trained for them) and keep their runs apart."""
    monkeypatch.setenv(pipeline.ARTIFACTS_ENV, str(tmp_path))
    small, shorter = get_scale("small"), tmp_path / "shorter.pt"
    read, trained = [], []
    monkeypatch.setattr(pipeline, "dualae", lambda scale, device, progress, checkpoint: (read.append(checkpoint), "features"))
    monkeypatch.setattr(pipeline, "text_encoder", lambda scale: None)
    monkeypatch.setattr(pipeline, "train_smoodi", lambda config, dualae, data, features, out, stage1, *rest: (trained.append((out, stage1)), {}))
    pipeline.baseline(small, "smoodi", data="tokens", stage1_checkpoint=shorter)
    pipeline.baseline(small, "smoodi", data="tokens")
    default = pipeline.dualae_run_dir(small) / "checkpoint.pt"
    assert read == [shorter, default]
    assert trained == [(pipeline.baseline_run_dir(small, "smoodi", stage1=shorter), shorter),
                       (pipeline.baseline_run_dir(small, "smoodi"), default)]
    assert trained[0][0] != trained[1][0], "each Stage 1's baseline in its own folder"


def test_each_loss_ablation_row_changes_one_loss_on_a_tenth_of_the_steps_and_half_the_batch():
    small = get_scale("small")
    preset = pipeline.stage1_config(small, "paper")   # the clean renders: notebook 04's finding needs them
    assert preset != pipeline.stage1_config(small), "the paper's recipe differs from the randomised preset"
    config, name = pipeline.loss_ablation_config(small, "no alignment")
    assert name == "ablation-no-alignment"
    assert (config.train.steps, config.train.checkpoint_every) == (preset.train.steps // 10,) * 2
    assert config.motion_batch == config.video_batch == preset.motion_batch // 2
    assert replace(config, motion_batch=preset.motion_batch, video_batch=preset.video_batch, train=preset.train,
                   dualae=replace(config.dualae, use_alignment=True)) == preset, "one loss, the steps and the batch change"
    names = {pipeline.loss_ablation_config(small, row)[1] for row in pipeline.LOSS_ABLATION}
    assert len(names) == len(pipeline.LOSS_ABLATION) == 6
    narrow, _ = pipeline.loss_ablation_config(small, "mean pooling", steps=140, batch=32, width=96)
    assert (narrow.train.steps, narrow.motion_batch, narrow.dualae.width, narrow.dualae.pooling) == (140, 32, 96, "mean")
    assert pipeline.loss_ablation_config(get_scale("ci"), "all losses")[0].train.steps == 20, "at least 20 steps"
    with pytest.raises(ValueError, match="unknown loss ablation row"):
        pipeline.loss_ablation_config(small, "no decoder")


def test_a_shortened_stage2_changes_its_step_counts_and_rate_only():
    small = get_scale("small")
    preset = pipeline.stage2_config(small)
    config = pipeline.shortened_stage2_config(small, 600, 300)
    assert (config.content_first_steps, config.train.steps) == (600, 900)
    assert replace(config, content_first_steps=preset.content_first_steps,
                   train=replace(config.train, steps=preset.train.steps)) == preset
    assert pipeline.vista_run_dir(small, config=config) != pipeline.vista_run_dir(small), "a shortened run trains in its own folder"
    faster = pipeline.shortened_stage2_config(small, 600, 300, lr=1e-3)
    assert faster.train.lr == 1e-3 and replace(faster, train=replace(faster.train, lr=preset.train.lr)) == config
    assert pipeline.vista_run_dir(small, config=faster) != pipeline.vista_run_dir(small, config=config)
    narrower = pipeline.shortened_stage2_config(small, 600, 300, mar_width=128)
    assert narrower.vista == replace(preset.vista, mar_width=128) and narrower.train == config.train
    assert pipeline.vista_run_dir(small, config=narrower) != pipeline.vista_run_dir(small, config=config)


def test_model_fields_from_the_command_line_are_integers_of_the_config():
    assert pipeline.integer_fields(VISTAConfig, ["mar_width=128", "batch_multiplier=1"]) == {"mar_width": 128, "batch_multiplier": 1}
    assert pipeline.integer_fields(VISTAConfig, []) == {}
    for wrong in (["style_routing=early"], ["mar_width=wide"], ["width=128"], ["mar_width"], ["token_dim=64"]):
        with pytest.raises(ValueError, match="FIELD=INTEGER with FIELD one of"):
            pipeline.integer_fields(VISTAConfig, wrong)
    assert pipeline.integer_fields(DualAEConfig, ["width=96", "video_width=192"]) == {"width": 96, "video_width": 192}
    for wrong in (["mar_width=128"], ["pooling=mean"], ["video_dim=64"], ["num_styles=3"]):
        with pytest.raises(ValueError, match="FIELD=INTEGER with FIELD one of"):
            pipeline.integer_fields(DualAEConfig, wrong)
