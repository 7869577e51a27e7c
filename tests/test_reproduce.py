"""`evaluate` and `reproduce` end to end at the CI scale, in an artifacts folder of their own.

This is the slowest test (a few minutes): it builds the CI world, renders it, makes the frozen
backbone, trains Stage 1 twice and Stage 2 five times at the CI scale, trains the evaluators and
fills both tables. What it checks is the shape and sanity of the results, not their values.
"""

import json

import numpy as np
import pytest
import torch

from minivista.__main__ import main


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory):
    folder = tmp_path_factory.mktemp("artifacts")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MINIVISTA_ARTIFACTS", str(folder))
        patch.setenv("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
        yield folder


def _close_rows(row: dict, other: dict) -> bool:
    """Two Table 1 rows of one run sampled in two processes: the same keys; rates of motions (SRA, R-P3,
    joint) equal; FID and MPJPE within 1e-3 relative; foot skating (a share of frames over a speed
    threshold, where a few frames flip) within 0.005; None (not measured) in both or neither."""
    def close(key):
        if row[key] is None or other[key] is None:
            return row[key] is other[key]
        if key.endswith(("_sra", "_rp3", "_joint")):
            return row[key] == other[key]
        return row[key] == pytest.approx(other[key], abs=0.005 if "skating" in key else 0, rel=1e-3)
    return set(row) == set(other) and all(close(key) for key in row)


@pytest.mark.slow
def test_reproduce_and_evaluate_write_well_formed_results(artifacts, tmp_path):
    out = tmp_path / "results"
    main(["reproduce", "--scale", "ci", "--out", str(out)])
    results = json.loads((out / "results.json").read_text())
    metrics = {"styled_sra", "styled_rp3", "styled_fid", "styled_skating", "transfer_sra", "transfer_rp3", "transfer_joint",
               "transfer_fid", "transfer_mpjpe_cm", "transfer_skating", "base_fid", "base_rp3", "base_skating"}
    keys = metrics | {f"{key}_interval" for key in metrics}
    rows = {"GT", "VISTA-2way", "VISTA-3way", "VISTA-3way s_style=0", "ablation: none", "ablation: no cycle", "ablation: mean pooling",
            "ablation: early fusion", "ablation: no schedule", "ablation: other reference", "VISTA-recommended", "SMooDi",
            "LoRA-MDM"}
    assert set(results["table1"]) == rows
    extra = {"GT": {"styled_fid_floor", "transfer_fid_floor", "base_fid_floor"}, "VISTA-recommended": {"guidance"}}
    for name, row in results["table1"].items():
        assert set(row) == keys | extra.get(name, set()), name
        for key in ("styled_sra", "transfer_sra"):
            assert 0 <= row[key] <= 1, (name, key)
        assert row["styled_fid"] >= 0 and (row["base_fid"] is None or row["base_fid"] >= 0)
        # both at once is rarer than either alone
        assert row["transfer_joint"] <= min(row["transfer_sra"], row["transfer_rp3"]) + 1e-9, name
    assert [row["s_style"] for row in results["table2"]] == [1, 2, 3, 4, 5]
    assert set(results["table2"][0]) == {"s_style", "styled_sra", "styled_rp3", "styled_fid", "transfer_sra", "transfer_rp3", "skating"}
    assert results["versions"]["torch"].startswith("2.13") and results["seconds"]["total"] > 0
    trained = results["seconds"]["each_run_when_trained"]  # every run, cached or not, with what it took
    assert set(trained) == {"VISTA", "content trunk", "none", "no cycle", "mean pooling", "mean pooling (its DualAE)", "early fusion",
                            "no schedule", "other reference", "SMooDi", "LoRA-MDM"}
    assert results["steps"] == {"VISTA": 60, "content_first": 30, "ablations_after_content_first": 20}
    assert results["recipe"] == {"stage1_randomised_copies": 2, "stage1_randomisation": "file-path", "stage1_view_dropout": 0.25,
                                 "content_first_steps": 30, "mixed_lr_restart": True}
    assert results["processes"]["workers"] == 2
    candidates = [candidate["guidance"] for candidate in results["recommended"]["candidates"]]
    assert results["table1"]["VISTA-recommended"]["guidance"] == results["recommended"]["guidance"] in candidates
    assert len(candidates) == 6 and all(set(t) == {"value", "threshold", "met"} for t in results["targets"].values())
    assert all(value > 0 for value in trained.values())
    markdown = (out / "results.md").read_text()
    assert markdown.startswith("# minivista reproduction") and "| SMooDi | 68.1 / " in markdown  # the paper's number beside ours
    assert (out / "table2_sweep.png").stat().st_size > 1000
    assert 0 <= results["evaluators"]["style"]["ground_truth_sra"] <= 1
    from minivista.config import get_scale
    from minivista.reproduce import reproduction_jobs
    units = {name for name in reproduction_jobs(get_scale("ci"), "cpu", False) if name.startswith("sample ")}
    stored_units = {json.loads(path.read_text())["unit"] for path in (artifacts / "ci-seed0" / "sampled-units").iterdir()}
    assert units <= stored_units, "every sampled unit is kept, so that a stopped reproduction resumes"

    # A row sampled again into the full run's file (reproduce --rows) is the row the full run sampled:
    # its units are read back from the unit store, so bit for bit (sampled afresh in a new worker,
    # float rounding moved MPJPE by 3e-6 and flipped a few frames of foot skating).
    stored = json.loads((out / "results.json").read_text())
    row = stored["table1"].pop("SMooDi")
    (out / "results.json").write_text(json.dumps(stored))
    main(["reproduce", "--scale", "ci", "--out", str(out), "--rows", "SMooDi"])
    merged = json.loads((out / "results.json").read_text())
    assert merged["table1"]["SMooDi"] == row and list(merged["table1"]) == list(results["table1"])
    assert merged["table1"]["VISTA-2way"] == results["table1"]["VISTA-2way"] and merged["table2"] == results["table2"]
    assert 0 < merged["seconds"]["added_rows_work"] and set(merged["seconds"]["added_rows"]) == {"SMooDi"}
    assert merged["targets"]["reproduce minutes <= 90"]["value"] > results["seconds"]["total"] / 60
    assert "Rows added later by `reproduce --rows`" in (out / "results.md").read_text()
    row_gt_base_fid = merged["table1"]["GT"]["base_fid"]
    merged["table1"]["GT"]["base_fid"] += 0.01  # as if the file came from another world or DualAE
    (out / "results.json").write_text(json.dumps(merged))
    with pytest.raises(ValueError, match="does not reproduce the stored results.*GT row.*rows-not-merged.json"):
        main(["reproduce", "--scale", "ci", "--out", str(out), "--rows", "SMooDi"])
    kept = json.loads((out / "rows-not-merged.json").read_text())  # the sampling is not lost
    assert _close_rows(kept["table1"]["SMooDi"], row) and kept["GT"]["base_fid"] == row_gt_base_fid
    assert json.loads((out / "results.json").read_text())["table1"]["GT"]["base_fid"] == row_gt_base_fid + 0.01  # left as it was
    with pytest.raises(ValueError, match="does not reproduce the stored results.*processes"):  # before any work
        main(["reproduce", "--scale", "ci", "--out", str(out), "--rows", "SMooDi", "--workers", "1"])

    baseline = tmp_path / "smoodi.json"
    main(["evaluate", "--scale", "ci", "--method", "smoodi", "--out", str(baseline)])
    scored = json.loads(baseline.read_text())
    assert scored["method"] == "smoodi" and scored["guidance"] == {"mode": "3way-text-first", "s_text": 7.5, "s_style": 1.5}
    assert scored["styled/sra"][0] == pytest.approx(results["table1"]["SMooDi"]["styled_sra"])  # the same run, seeds, samples
    from minivista.report import reproduced_table1_rows
    stored, first_seed = reproduced_table1_rows(out / "results.json", "ci", 0)["SMooDi"]
    assert _close_rows(stored, results["table1"]["SMooDi"])  # notebook 10 reads these rows instead of sampling again
    assert first_seed == scored["styled/sra_per_style"]       # and checks them by sampling this seed again

    evaluated = tmp_path / "evaluate.json"
    main(["evaluate", "--scale", "ci", "--cfg", "2way", "--out", str(evaluated)])
    single = json.loads(evaluated.read_text())
    assert {"styled/sra", "styled/fid", "transfer/mpjpe_cm", "base/fid", "base/r_precision"} <= set(single)
    assert len(single["styled/fid"]) == 2          # mean and 95% half-width

    swept = tmp_path / "sweep.json"
    main(["evaluate", "--scale", "ci", "--s-style-sweep", "1,3,5", "--out", str(swept)])
    sweep = json.loads(swept.read_text())
    assert [row["s_style"] for row in sweep["table2"]] == [1, 3, 5]
    assert set(sweep["table2"][0]) == set(results["table2"][0])
    from minivista.metrics import spearman
    expected = spearman([1, 3, 5], [row["transfer_rp3"] for row in sweep["table2"]])
    written = sweep["spearman"]["transfer_rp3"]
    if np.isnan(expected):  # a flat column has no order; JSON has no NaN, so it is written as null
        assert written is None
    else:
        assert written == pytest.approx(expected)


@pytest.mark.slow
def test_sample_reads_a_video_file_and_writes_what_the_model_saw(artifacts, tmp_path):
    """`sample --style-video clip.mp4` at the CI scale: a style clip filmed wide and written as H.264
    gives a motion, and the 64x64 frames the model read are written beside it."""
    from PIL import Image

    from minivista import pipeline
    from minivista.config import RenderConfig, get_scale
    from minivista.render import Renderer
    from minivista.video_file import write_video

    scale = get_scale("ci")
    pipeline.vista(scale)                                   # trained by the first test, or here when run alone
    clip_joints = np.load(sorted((pipeline.world_dir(scale) / "style" / "new_joints").glob("*.npy"))[0])
    with Renderer(RenderConfig(resolution=120, camera_distance=8.0)) as renderer:
        clip = write_video(tmp_path / "clip.mp4", renderer.render(clip_joints, stride=1), fps=20)
    out = tmp_path / "walk.gif"
    main(["sample", "--scale", "ci", "--text", "a person walks forward", "--style-video", str(clip), "--length", "80",
          "--out", str(out), "--joints", str(tmp_path / "walk.npy")])
    assert out.stat().st_size > 0 and np.load(tmp_path / "walk.npy").shape == (80, 22, 3)
    strip = np.asarray(Image.open(tmp_path / "walk_reference.png"))
    assert strip.shape == (64, 8 * 64, 3) and strip.std() > 10          # eight frames, a figure in them


@pytest.mark.slow
def test_main_writes_the_world_animation_the_renders_and_nine_samples(artifacts, tmp_path, capsys):
    """The README's main job (`scripts/main.sh` runs `python -m minivista main`) at the CI scale: the
    walk of each paper style as one 3 x 2 animation, both views of each as a strip, then every
    prompt in every style sampled as its own animation, and a summary that names them all."""
    from PIL import Image

    from data_synth.styles import PAPER_STYLES
    from minivista.__main__ import MAIN_PROMPTS, MAIN_STYLES

    out = tmp_path / "outputs"
    main(["main", "--scale", "ci", "--out", str(out)])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scale"] == "ci" and summary["rendered_clips"] == [f"{s}_FW_000" for s in ("neutral",) + PAPER_STYLES]
    walk = Image.open(out / "styles_walk.gif")
    assert walk.n_frames > 10 and walk.info["duration"] == 100                      # 10 fps
    assert walk.width > walk.height                                                 # three panels across, two down
    strip = np.asarray(Image.open(out / "styles_front_left.png"))
    assert strip.shape == (2 * 64, len(summary["rendered_clips"]) * 64, 3)          # front above left, one column a style
    samples = summary["samples"]
    assert [(s["text"], s["style"]) for s in samples] == [(t, style) for style in MAIN_STYLES for t in MAIN_PROMPTS]
    for sample in samples:
        movie = Image.open(sample["gif"])
        assert movie.n_frames == 60 and sample["seed"] == 0                            # 120 frames at 10 fps
    assert str(out / "summary.json") in capsys.readouterr().out


@pytest.mark.slow
def test_stage1_and_stage2_runs_start_from_their_seed_whatever_ran_before(artifacts, tmp_path):
    """Each process's torch generator starts from a seed of its own, so a network built before
    seeding differs from process to process (two 1000-step VISTAs of one seed did)."""
    from dataclasses import replace

    from minivista.config import get_scale
    from minivista.dualae_training import STAGE1_PRESETS
    from minivista import pipeline
    from minivista.vista_training import STAGE2_PRESETS
    main(["features", "--scale", "ci"])  # the world, its renders and features, when run alone
    scale = get_scale("ci")
    stage1, stage2 = STAGE1_PRESETS["ci"], STAGE2_PRESETS["ci"]
    stage1 = replace(stage1, train=replace(stage1.train, steps=1))
    stage2 = replace(stage2, train=replace(stage2.train, steps=1))
    weights = {"stage1": [], "stage2": []}
    for state in (1, 2):
        torch.manual_seed(state)  # stands for whatever else this process drew before
        weights["stage1"].append(pipeline.dualae_run(scale, stage1, out=tmp_path / f"dualae-{state}")[0].model.state_dict())
        torch.manual_seed(state)
        weights["stage2"].append(pipeline.vista(scale, stage2, out=tmp_path / f"vista-{state}")[0].model.state_dict())
    for stage, (first, second) in weights.items():
        assert all(torch.equal(first[name], second[name]) for name in first), stage


@pytest.mark.slow
def test_train_dualae_paper_stage1_trains_on_the_clean_renders_alone(artifacts, tmp_path, capsys):
    """`train-dualae --paper-stage1`: the run records no randomisation, where the default run records
    its filmings, and the default's video branch standardises by statistics that cover the randomised
    filmings (wider than the clean renders': 1.4 times at the small scale, 3.8 at the CI scale, median
    over channels)."""
    from minivista import pipeline
    from minivista.config import get_scale
    from minivista.dualae_training import load_dualae
    from minivista.training import load_checkpoint
    main(["train-dualae", "--scale", "ci", "--paper-stage1", "--out", str(tmp_path / "paper")])
    assert "DUALAE_SUMMARY" in capsys.readouterr().out
    assert "randomised_copies" not in load_checkpoint(tmp_path / "paper" / "checkpoint.pt")["run_config"]["stage1"]
    default = load_checkpoint(pipeline.dualae_run_dir(get_scale("ci")) / "checkpoint.pt")["run_config"]["stage1"]
    assert (default["randomised_copies"], default["view_dropout"]) == (2, 0.25)
    randomised, clean = pipeline.dualae(get_scale("ci"))[0], load_dualae(tmp_path / "paper" / "checkpoint.pt")
    ratio = (randomised.video_encoder.feature_std / clean.video_encoder.feature_std).median()
    assert ratio > 1.2, ratio


@pytest.mark.slow
def test_train_dualae_contrastive_learns_the_style_without_heads(artifacts, tmp_path, capsys):
    """`train-dualae --contrastive`: the run records its objective, its DualAE has no style heads, and
    its style token still tells the styles apart on held-out clips (at twice chance or better, notebook 04's check of the default)."""
    from minivista.dualae_training import load_dualae
    from minivista.training import load_checkpoint
    main(["train-dualae", "--scale", "ci", "--contrastive", "--out", str(tmp_path / "contrastive")])
    summary = dict(item.split("=") for item in capsys.readouterr().out.split("DUALAE_SUMMARY ")[1].split())
    state = load_checkpoint(tmp_path / "contrastive" / "checkpoint.pt")
    assert state["run_config"]["dualae"]["style_objective"] == "contrastive"
    assert not hasattr(load_dualae(tmp_path / "contrastive" / "checkpoint.pt"), "style_head")
    styles = state["run_config"]["dualae"]["num_styles"]
    assert float(summary["style_probe_top1"]) > 2 / styles, summary


@pytest.mark.slow
def test_torchrun_trains_both_stages_on_the_ci_scale_as_one_process_with_micro_batches(artifacts, tmp_path):
    """`torchrun --nproc_per_node=2 -m minivista train-dualae|train` against one process computing the
    same two shards in turn: rank 0 alone reports, the runs end at their steps, and the first two
    logged losses (the sharded batch, then the first averaged update) agree. Under bf16 autocast
    (this preset's "auto" on a chip with bf16 units) rounding makes longer runs drift apart
    (about 1e-3 in weights after 120 Stage 1 steps); the fp32 equivalence is tests/test_data_parallel.py's."""
    import os
    import subprocess
    import sys

    from minivista.training import load_checkpoint
    main(["features", "--scale", "ci"])
    environment = {**os.environ, "OMP_NUM_THREADS": "1"}
    for command in ("train-dualae", "train"):
        done = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", "-m",
                               "minivista", command, "--scale", "ci", "--out", str(tmp_path / f"{command}-2")],
                              capture_output=True, text=True, env=environment, timeout=900)
        assert done.returncode == 0, done.stderr[-3000:]
        assert done.stdout.count('"processes": 2') == 1                    # rank 0 alone prints
        main([command, "--scale", "ci", "--micro-batches", "2", "--out", str(tmp_path / f"{command}-1")])
        two, one = (load_checkpoint(tmp_path / f"{command}-{n}" / "checkpoint.pt") for n in (2, 1))
        assert two["step"] == one["step"] == two["run_config"]["train"]["steps"]
        for step in (0, 1):
            assert two["history"][step]["total"] == pytest.approx(one["history"][step]["total"], rel=1e-3), (command, step)


@pytest.mark.slow
def test_content_first_steps_run_pass_1_alone_and_other_references_train(artifacts, tmp_path):
    from dataclasses import replace

    from minivista.config import get_scale
    from minivista import pipeline
    from minivista.vista_training import STAGE2_PRESETS
    main(["features", "--scale", "ci"])
    config = STAGE2_PRESETS["ci"]
    config = replace(config, content_first_steps=3, style_reference="other", cycle_probability=1.0,
                     train=replace(config.train, steps=5))
    trainer, _, report = pipeline.vista(get_scale("ci"), config, out=tmp_path / "content-first")
    assert [("style/diffusion" in h, "cycle/recovery" in h) for h in trainer.history] == [(False, False)] * 3 + [(True, True)] * 2
    assert all("content/diffusion" in h for h in trainer.history) and report["skipped_terms"] == 0


@pytest.mark.slow
def test_a_run_stopped_and_resumed_or_continued_from_its_trunk_trains_what_one_run_does(artifacts, tmp_path):
    """Every step draws from generators seeded by (seed, step), and the trunk is the whole state
    at the end of the content-first steps, so sharing it between runs changes nothing they learn."""
    from dataclasses import replace

    from minivista.config import get_scale
    from minivista import pipeline
    from minivista.training import learning_rate_factor
    from minivista.vista_training import STAGE2_PRESETS, trunk_path
    main(["features", "--scale", "ci"])
    scale = get_scale("ci")
    config = STAGE2_PRESETS["ci"]
    config = replace(config, content_first_steps=2, cycle_probability=1.0, mixed_lr_restart=False, train=replace(config.train, steps=4))
    straight = pipeline.vista(scale, config, out=tmp_path / "straight")[0]
    stopped = pipeline.vista(scale, config, out=tmp_path / "stopped", until=2)[0]
    assert stopped.step == 2 and trunk_path(tmp_path / "stopped", config).exists()
    resumed = pipeline.vista(scale, config, out=tmp_path / "stopped")[0]
    continued = pipeline.vista(scale, config, out=tmp_path / "continued", trunk=trunk_path(tmp_path / "stopped", config))[0]
    for other in (resumed, continued):
        assert other.step == 4 and len(other.history) == 4
        weights = other.model.state_dict()
        assert all(torch.allclose(tensor, weights[name], atol=1e-6) for name, tensor in straight.model.state_dict().items())
    reseeded = pipeline.vista(scale, config, out=tmp_path / "reseeded", trunk=trunk_path(tmp_path / "stopped", config), seed=1)[0]
    assert reseeded.step == 4 and any(not torch.equal(tensor, reseeded.model.state_dict()[name])  # the mixed steps' own draws
                                      for name, tensor in straight.model.state_dict().items())
    restarted = pipeline.vista(scale, replace(config, mixed_lr_restart=True), out=tmp_path / "restarted",
                               trunk=trunk_path(tmp_path / "stopped", config), until=3)[0]
    assert restarted.optimizer.param_groups[0]["lr"] == pytest.approx(config.train.lr * learning_rate_factor(3, 4, 2))
    assert learning_rate_factor(3, 4, 2) > 2 * learning_rate_factor(3, 4)     # the mixed steps' rate begins again
    shorter = replace(config, train=replace(config.train, steps=3))  # another schedule: continues, on its own learning rate
    assert pipeline.vista(scale, shorter, out=tmp_path / "shorter", trunk=trunk_path(tmp_path / "stopped", config))[0].step == 3
    with pytest.raises(ValueError, match="content_first_steps"):
        pipeline.vista(scale, replace(config, content_first_steps=1), out=tmp_path / "wrong", trunk=trunk_path(tmp_path / "stopped", config))


@pytest.mark.slow
def test_the_operating_point_is_chosen_on_transfer_sources_that_the_transfer_setting_never_reads(artifacts):
    from minivista.config import get_scale
    from minivista import pipeline
    from minivista.reproduce import prepared_data, run_plan
    main(["features", "--scale", "ci"])
    scale = get_scale("ci")
    settings = pipeline.settings(scale, prepared_data(scale, run_plan(scale)["VISTA"].stage1, "cpu"))
    test, val = ({motion.tobytes() for motion in settings[name].real_motions} for name in ("transfer", "transfer_val"))
    assert test and val and not test & val
    assert len(settings["transfer_val"].texts) == len(settings["transfer_val"].references) == len(settings["transfer_val"].frames)


def test_evaluate_refuses_a_malformed_style_sweep(capsys):
    for text in ("1,two,3", "2", "1,-1"):
        with pytest.raises(SystemExit):
            main(["evaluate", "--scale", "ci", "--s-style-sweep", text])
        assert "--s-style-sweep" in capsys.readouterr().err


@pytest.mark.slow
def test_evaluate_refuses_a_missing_checkpoint(artifacts, tmp_path):
    with pytest.raises(FileNotFoundError, match="python -m minivista train"):
        main(["evaluate", "--scale", "ci", "--checkpoint", str(tmp_path / "none.pt"), "--out", str(tmp_path / "r.json")])


def test_ablation_runs_differ_from_their_reference_by_one_switch_only():
    from dataclasses import replace

    from minivista.config import get_scale
    from minivista.pipeline import ABLATION_STEPS
    from minivista.reproduce import FROM_TRUNK, run_plan
    from minivista.vista_training import trunk_path
    scale = get_scale("ci")
    plan = run_plan(scale)
    vista, reference = plan["VISTA"].config, plan["none"].config
    assert reference.train.steps == vista.content_first_steps + ABLATION_STEPS["ci"] != vista.train.steps
    assert reference == replace(vista, train=replace(vista.train, steps=reference.train.steps))
    assert plan["no cycle"].config == replace(reference, use_cycle_pass=False)
    assert plan["early fusion"].config.vista == replace(reference.vista, style_routing="early")
    assert plan["no schedule"].config.vista == replace(reference.vista, weight_schedule=False)
    assert reference.style_reference == "own" and plan["other reference"].config == replace(reference, style_reference="other")
    assert plan["mean pooling"].config == reference and "mean-pooling" in str(plan["mean pooling"].stage1)
    assert len({run.folder for run in plan.values()}) == len(plan)  # no two runs share a folder
    # the runs of VISTA's model and tokens continue its content trunk; the others train their own
    assert {name for name, run in plan.items() if run.trunk} == set(FROM_TRUNK)
    assert all(run.trunk == trunk_path(plan["VISTA"].folder, vista) for run in plan.values() if run.trunk)


def test_a_plan_on_another_stage1_moves_every_run_but_the_mean_pooling_ablation(tmp_path):
    from minivista.config import get_scale
    from minivista.reproduce import run_plan
    from minivista.vista_training import trunk_path
    scale = get_scale("ci")
    default, lesson = run_plan(scale), run_plan(scale, tmp_path / "shorter.pt")
    for name, run in lesson.items():
        assert run.config == default[name].config, "the Stage 1 changes no Stage 2 setting"
        if name == "mean pooling":
            assert run == default[name], "the mean-pooling ablation reads its own Stage 1"
        else:
            assert run.stage1 == tmp_path / "shorter.pt" and run.folder != default[name].folder
    assert all(run.trunk == trunk_path(lesson["VISTA"].folder, lesson["VISTA"].config) for run in lesson.values() if run.trunk)


def test_the_evaluation_data_and_evaluators_read_the_stage1_they_are_given(monkeypatch, tmp_path):
    """Notebook 08 on a cold start has only notebook 04's shorter Stage 1: its evaluation must not
    build the scale's full Stage 1 (23 min on a CPU without bf16 units) for its tokens."""
    from minivista import pipeline, reproduce
    from minivista.config import get_scale
    read = []
    monkeypatch.setattr(reproduce, "_CACHE", {})
    monkeypatch.setattr(pipeline, "dualae", lambda scale, device, checkpoint: (read.append(checkpoint), None))
    monkeypatch.setattr(pipeline, "text_encoder", lambda *args: None)
    monkeypatch.setattr(pipeline, "tokens", lambda *args: "data")
    monkeypatch.setattr(pipeline, "settings", lambda scale, data: {"transfer": data})
    monkeypatch.setattr(pipeline, "evaluators", lambda scale, data, device: ("evaluators", data))
    scale, shorter = get_scale("ci"), tmp_path / "shorter.pt"
    assert reproduce.data_and_settings(scale, "VISTA", "cpu", shorter) == ("data", {"transfer": "data"})
    assert reproduce.process_evaluators(scale, "cpu", shorter) == ("evaluators", "data")
    assert read == [shorter], "one DualAE, the one given, read once and cached"
    reproduce.data_and_settings(scale, "VISTA", "cpu")
    assert read == [shorter, pipeline.dualae_run_dir(scale) / "checkpoint.pt"], "without it: the scale's default Stage 1"


def test_every_sampling_unit_is_scheduled_once_after_its_run_and_the_evaluators():
    from minivista.config import get_scale
    from minivista.pipeline import evaluation_config
    from minivista.report import RECOMMENDED_ROW
    from minivista.reproduce import (MEAN_POOLING_DUALAE, TRUNK, candidate_units, evaluation_tasks, reproduction_jobs, row_units,
                                     run_plan, unit_name)
    from minivista.schedule import critical_paths
    scale = get_scale("small")  # the costs are the small scale's
    config = evaluation_config(scale)
    jobs = reproduction_jobs(scale, "cpu", progress=False)
    rows = {task[0]: row_units(task) for task in evaluation_tasks(config)}
    units = {unit_name(unit): unit for row in rows.values() for setting in row.values() for unit in setting}
    units.update({unit_name(unit): unit for unit in candidate_units(config)})
    samples = {name: job for name, job in jobs.items() if name.startswith("sample ")}
    assert set(samples) == set(units)
    for name, unit in units.items():
        assert set(samples[name].needs) == {unit[0], "evaluators"}
        assert samples[name].args[1] == unit
    # rows that sample the same thing share it, and it is sampled once
    sweep = config.sweep_replications
    assert rows["VISTA-3way"]["base"] == rows["VISTA-2way"]["base"]
    assert rows["s_style=2"]["styled"] == rows["VISTA-3way"]["styled"][:sweep] and rows["s_style=2"]["transfer"] == rows["VISTA-3way"]["transfer"][:sweep]
    sampled_once_for_two_rows = 3 + 2 * sweep  # 3-way's 3 bases, s_style=2's 2 settings of the sweep's seeds
    assert len(samples) == sum(len(setting) for row in rows.values() for setting in row.values()) + len(candidate_units(config)) - sampled_once_for_two_rows
    assert [len(setting) for setting in rows["VISTA-2way"].values()] == [3, 3, 3] and len(rows["ablation: none"]["styled"]) == sweep
    assert set(jobs) - set(samples) == set(run_plan(scale)) | {"classifier", MEAN_POOLING_DUALAE, "evaluators", "GT", TRUNK, RECOMMENDED_ROW,
                                                               "SMooDi", "LoRA-MDM"}
    assert rows["SMooDi"]["styled"][0][1].mode == "3way-text-first" and rows["LoRA-MDM"]["styled"][0][1].s_text == 2.5
    assert MEAN_POOLING_DUALAE in jobs["mean pooling"].needs and "classifier" in jobs["early fusion"].needs
    assert all(jobs[name].needs == (TRUNK,) for name, run in run_plan(scale).items() if run.trunk or name == "VISTA")
    assert jobs[TRUNK].needs == ("classifier",)
    assert set(jobs[RECOMMENDED_ROW].needs) == {unit_name(unit) for unit in candidate_units(config)} and jobs[RECOMMENDED_ROW].given_needs
    paths = critical_paths(jobs)  # every run waits on the classifier, so it goes first though it is cheap
    assert paths["classifier"] == max(paths.values()) and jobs["classifier"].cost < jobs["evaluators"].cost


def test_the_recommended_point_has_the_highest_joint_then_the_highest_rp3():
    from minivista.guidance import Guidance
    from minivista.reproduce import recommended_operating_point

    def run(joint, rp3):
        return {"joint": joint, "r_precision": [0.0, 0.0, rp3]}
    low, high, tie = Guidance("2way", 4.5), Guidance("3way", 2.0, 3.0), Guidance("3way", 3.0, 4.0)
    assert recommended_operating_point({low: [run(0.2, 0.9), run(0.3, 0.9)], high: [run(0.3, 0.4), run(0.3, 0.4)]}) == high
    assert recommended_operating_point({high: [run(0.3, 0.4)], tie: [run(0.3, 0.5)]}) == tie


def test_the_classifier_job_makes_the_tokens_on_the_workers_threads_and_trains_on_the_asked_ones(monkeypatch):
    """Every worker makes the DualAE's tokens on its own threads (their bits depend on the count), so
    a run's weights do not depend on which worker trained it; the classifier trains on a
    one-process run's threads, so both read the same classifier."""
    from minivista import pipeline, reproduce
    from minivista.config import get_scale
    seen = {}
    monkeypatch.setattr(reproduce, "_CACHE", {})
    monkeypatch.setattr(pipeline, "dualae", lambda *args, **kwargs: (None, None))
    monkeypatch.setattr(pipeline, "text_encoder", lambda *args: None)
    monkeypatch.setattr(pipeline, "tokens", lambda *args: seen.setdefault("tokens", torch.get_num_threads()) and "data")
    monkeypatch.setattr(pipeline, "training_classifier",
                        lambda scale, data, *args, **kwargs: (seen.setdefault("classifier", torch.get_num_threads()), 0.9))
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        assert reproduce.classifier_job(get_scale("ci"), "cpu", threads=2) == {"test_top1": 0.9}
        assert seen == {"tokens": 1, "classifier": 2} and torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)


def test_a_claim_holds_only_where_the_intervals_separate():
    from minivista.report import verdict

    def row(value, spread):
        return {"sra": value, "sra_interval": spread}
    assert verdict(row(0.8, 0.05), row(0.6, 0.05), "sra") == "holds"
    assert verdict(row(0.6, 0.05), row(0.8, 0.05), "sra") == "reversed"
    assert verdict(row(0.7, 0.05), row(0.65, 0.05), "sra").startswith("undecided (the intervals overlap")
    assert verdict(row(0.9, 0.0), row(0.1, 0.05), "sra").startswith("undecided (an interval of zero width")
    assert verdict(row(0.9, float("nan")), row(0.1, 0.05), "sra").startswith("undecided")


def test_a_reproduction_is_read_back_as_its_table1_rows_only_at_its_own_scale_and_seed(tmp_path):
    from minivista.atomic_io import atomic_write_json, json_ready
    from minivista.evaluation_protocol import table1_row
    from minivista.report import reproduced_table1_rows

    per_style = {"Chicken": {"count": 3, "top1": 2 / 3}, "Robot": {"count": 2, "top1": 1.0}}
    result = {"styled": {"sra": (0.7, 0.05), "sra_per_style": per_style, "r_precision": [(0.2, 0.1), (0.3, 0.1), (0.4, 0.1)],
                         "fid": (0.3, 0.02), "skating": (0.1, 0.01)},
              "transfer": {"sra": (0.5, 0.04), "r_precision": [(0.1, 0.1), (0.2, 0.1), (0.25, 0.1)], "joint": (0.1, 0.02),
                           "fid": (0.4, 0.03), "mpjpe_cm": (13.0, 0.5), "skating": (0.05, 0.01)},
              "base": {"r_precision": [(0.1, 0.1), (0.15, 0.1), (0.2, 0.1)], "fid": (0.6, 0.04), "skating": (0.04, 0.01)}}
    path = tmp_path / "results.json"
    atomic_write_json(path, json_ready({"scale": "small", "seed": 0, "table1": {"SMooDi": table1_row(result)},
                                        "details": {"SMooDi": result}}))
    row, first_seed = reproduced_table1_rows(path, "small", 0)["SMooDi"]
    assert row == pytest.approx(json_ready(table1_row(result))) and row["transfer_sra"] == 0.5 and first_seed == per_style
    assert reproduced_table1_rows(path, "ci", 0) == {}      # another scale: evaluate the rows again
    assert reproduced_table1_rows(path, "small", 1) == {}   # another seed
    assert reproduced_table1_rows(tmp_path / "missing.json", "small", 0) == {}
    path.write_text('{"scale": "small", "tab')  # cut short
    with pytest.raises(ValueError, match="not valid JSON.*reproduce --scale small"):
        reproduced_table1_rows(path, "small", 0)


def test_reproduce_rows_schedules_only_what_the_rows_read_and_refuses_what_it_cannot_add(tmp_path):
    from minivista.config import get_scale
    from minivista.pipeline import evaluation_config
    from minivista.reproduce import TRUNK, jobs_for_rows, reproduction_jobs, stored_reproduction
    scale = get_scale("small")
    config = evaluation_config(scale)
    jobs = reproduction_jobs(scale, "cpu", progress=False)
    smoodi = jobs_for_rows(jobs, config, ("SMooDi",))
    samples = {name for name in smoodi if name.startswith("sample ")}
    assert set(smoodi) - samples == {"SMooDi", "classifier", "evaluators", "GT"}
    assert len(samples) == 3 * config.replications and all(name.startswith("sample SMooDi ") for name in samples)
    ablation = jobs_for_rows(jobs, config, ("ablation: no cycle",))  # from the trunk, which it needs
    assert {"no cycle", TRUNK, "classifier"} <= set(ablation) and "VISTA" not in ablation and "SMooDi" not in ablation
    with pytest.raises(ValueError, match="unknown rows.*choose from"):
        jobs_for_rows(jobs, config, ("s_style=2",))  # Table 2's rows are not Table 1's
    with pytest.raises(FileNotFoundError, match="without --rows first"):
        stored_reproduction(tmp_path / "results.json")
    (tmp_path / "results.json").write_text('{"table1": {"GT"')  # cut short
    with pytest.raises(ValueError, match="not valid JSON.*without --rows"):
        stored_reproduction(tmp_path / "results.json")


def test_a_stored_reproduction_differs_where_its_gt_row_or_its_settings_do():
    from minivista.reproduce import differences_from_stored
    gt = {"base_fid": 0.034, "base_fid_interval": None, "styled_sra": 1.0}
    stored = {"scale": "small", "seed": 0, "steps": {"VISTA": 2500}, "table1": {"GT": dict(gt)}}
    assert differences_from_stored(stored, {"scale": "small", "seed": 0, "steps": {"VISTA": 2500}, "GT": dict(gt)}) == []
    assert differences_from_stored(stored, {"GT": {**gt, "base_fid": 0.034 * (1 + 1e-12)}}) == []  # the last digit of a float
    assert differences_from_stored(stored, {"GT": {**gt, "base_fid": 0.035}}) == ["the GT row (another world, DualAE or evaluator)"]
    assert differences_from_stored(stored, {"GT": {**gt, "base_fid_floor": 0.07}})  # another set of keys
    assert differences_from_stored(stored, {"steps": {"VISTA": 3000}}) == ["steps: stored {'VISTA': 2500}, now {'VISTA': 3000}"]
