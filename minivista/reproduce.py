"""`python -m minivista reproduce`: train what is missing, evaluate, write the Table 1 and 2 analogues.

Runs (each cached in its own run folder, so a second call only evaluates):
    VISTA            the scale's Stage 2 preset on the default DualAE
    content trunk    VISTA's own state at the end of its content-first steps (pass 1 alone), kept
    ablation: none   the full method for the ablations' budget (pipeline.ablation_steps after the trunk)
    no cycle         pass 3 off                                } each continues the trunk
    no schedule      every style block at weight 1             } for those steps
    other reference  pass 2's token from another clip of the style }
    mean pooling     a DualAE with mean-only pooling, and Stage 2 on it   } other tokens or another
    early fusion     style through the transformer's adaLN                } model: each trains its
                                                                          } own content-first steps
The ablations concern the style pathway; those that share VISTA's model and tokens share its
content-first work, and every ablation is read against "ablation: none".

Baselines (baselines/), trained on the same DualAE tokens, captions and frozen video features:
    SMooDi           a frozen latent prior with a ControlNet style adaptor, its decomposed guidance (7.5 / 1.5)
    LoRA-MDM         a frozen MDM with rank-5 LoRA and video prefix tokens, MDM's guidance (2.5)

Table 1 rows: GT (held-out ground truth), SMooDi and LoRA-MDM at their own guidance, VISTA-2way (s = 4.5), VISTA-3way (s_text 4.5,
s_style 2.0), VISTA-recommended (of OPERATING_POINTS, the one with the highest transfer joint on
transfer_val: the transfer set's val sources, disjoint from the test sources that the transfer
setting reads), VISTA-3way with s_style 0 (the style dial at zero), and the ablation rows at 2-way
s = 4.5. Table 2: s_style 1..5 at s_text 4.5 (3-way). VISTA's rows are sampled from `replications`
seeds; ablations, Table 2 and the candidates from `sweep_replications`. A run's training seconds
include those of the trunk it continues. Outputs: results.json, results.md and two plots in --out,
with seeds, sample counts, package versions and wall time.

On a CPU the runs and the evaluators train, and the rows are sampled, in `workers` processes of
cores / workers threads each: two single-thread processes do 1.2x the work of one process on
two threads, because these small matrices keep a second thread only partly busy. One schedule
holds all of it (`run_schedule`), from Stage 2's training classifier that every run reads to the
last sampling unit: a row's units are sampled as soon as its run and the evaluators are trained,
so no worker waits idle for the other to finish the last training, and a unit two rows share is
sampled once (`row_units`).

Each sampled unit's scores are kept too (unit_store.py, under the artifacts' sampled-units/), named
by the code, weights, prompts and settings that made them: a reproduction stopped at any point and
called again trains and samples only what it had not finished.

`reproduce --rows SMooDi LoRA-MDM` trains and samples only those rows (`jobs_for_rows`) and puts them
into the full run's results.json, but only where this call reproduces that run's GT row and its
evaluators' accuracy (the same world, DualAE, tokens and evaluators): rows scored by other
evaluators would not compare. Otherwise they are kept in rows-not-merged.json beside it.
"""

from __future__ import annotations

import math
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import nullcontext
from dataclasses import asdict, dataclass, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from .config import Scale
from . import pipeline
from .evaluation_protocol import ground_truth_scores, sample_setting, setting_guidance, summarise, table1_row
from .guidance import Guidance
from .atomic_io import atomic_write_json, atomic_write_text, json_ready, read_json
from .report import BASELINE_ROWS, NO_STYLE_ROW, RECOMMENDED_ROW, markdown, plot, table2_row, table2_spearman, versions
from .schedule import Job, default_workers, run_schedule
from .training import resolve_precision
from .unit_store import setting_digest, source_digest, stored_scores, weights_digest
from .dualae_training import Stage1Config
from .pipeline import evaluation_config, stage1_config, stage2_config
from .vista_training import Stage2Config, load_vista, trunk_path

ABLATIONS = ("no cycle", "mean pooling", "early fusion", "no schedule", "other reference")
FROM_TRUNK = ("none", "no cycle", "no schedule", "other reference")  # VISTA's model and tokens: they continue its content trunk
TRUNK = "content trunk"
TABLE2_STYLE_SCALES = (1.0, 2.0, 3.0, 4.0, 5.0)
# Where the recommended operating point is looked for (on transfer_val): the paper's 2-way s = 4.5,
# a gentler 2-way, and 3-way points that trade text guidance for style guidance.
OPERATING_POINTS = (Guidance("2way", 2.5), Guidance("2way", 4.5), Guidance("3way", 2.0, 3.0), Guidance("3way", 2.0, 5.0),
                    Guidance("3way", 3.0, 4.0), Guidance("3way", 4.5, 5.0))


def ablation_config(name: str, config: Stage2Config) -> Stage2Config:
    if name == "no cycle":
        return replace(config, use_cycle_pass=False)
    if name == "early fusion":
        return replace(config, vista=replace(config.vista, style_routing="early"))
    if name == "no schedule":
        return replace(config, vista=replace(config.vista, weight_schedule=False))
    if name == "other reference":
        return replace(config, style_reference="other")
    return config  # mean pooling changes Stage 1, not Stage 2; "none" changes nothing


def mean_pooling_stage1(scale: Scale) -> tuple[Stage1Config, Path]:
    stage1 = stage1_config(scale)
    stage1 = replace(stage1, dualae=replace(stage1.dualae, pooling="mean"))
    return stage1, pipeline.dualae_run_dir(scale, "dualae-mean-pooling", stage1) / "checkpoint.pt"


@dataclass(frozen=True)
class PlannedRun:
    config: Stage2Config
    folder: Path                       # its run folder (checkpoint.pt inside)
    stage1: Path                       # the DualAE checkpoint it reads
    trunk: Path | None = None          # the kept state it starts from (None: it trains from step 0)


def run_plan(scale: Scale, stage1: Path | None = None) -> dict[str, PlannedRun]:
    """Every run the tables need, by name, on the scale's default Stage 1 (or the checkpoint `stage1`,
    as a notebook's cold start passes `pipeline.lesson_stage1`; the mean-pooling ablation keeps its own)."""
    config = stage2_config(scale)
    short = replace(config, train=replace(config.train, steps=config.content_first_steps + pipeline.ablation_steps(scale)))
    stage1_checkpoint = Path(stage1 or pipeline.dualae_run_dir(scale) / "checkpoint.pt")
    vista_folder = pipeline.vista_run_dir(scale, "vista", config, stage1_checkpoint)
    plan = {"VISTA": PlannedRun(config, vista_folder, stage1_checkpoint)}
    for name in ("none",) + ABLATIONS:
        variant = ablation_config(name, short)
        run_stage1 = mean_pooling_stage1(scale)[1] if name == "mean pooling" else stage1_checkpoint
        trunk = trunk_path(vista_folder, config) if name in FROM_TRUNK and config.content_first_steps else None
        folder = pipeline.vista_run_dir(scale, "vista-" + name.replace(" ", "-") + ("-from-trunk" if trunk else ""), variant, run_stage1)
        plan[name] = PlannedRun(variant, folder, run_stage1, trunk)
    return plan


def train_run(scale: Scale, name: str, device: str = "cpu", progress: bool = False, until: int | None = None,
              stage1: Path | None = None):
    """Train (or load) one run of the plan (`run_plan(scale, stage1)`), from its trunk where it has one; its Trainer."""
    run = run_plan(scale, stage1)[name]
    trainer, _, _ = pipeline.vista(scale, run.config, out=run.folder, device=device, progress=progress, stage1_checkpoint=run.stage1,
                                data=prepared_data(scale, run.stage1, device), until=until, trunk=run.trunk)
    return trainer


# ---------------------------------------------------------------------------------------------
# Work done in the worker processes
# ---------------------------------------------------------------------------------------------

_CACHE: dict = {}  # per process: each DualAE's tokens and prompts, the evaluators, each loaded run, made once


def cached(key: tuple, make: Callable):
    if key not in _CACHE:
        _CACHE[key] = make()
    return _CACHE[key]


def process_text_encoder(scale: Scale):
    return cached(("text encoder", scale.name), lambda: pipeline.text_encoder(scale))


def prepared_data(scale: Scale, stage1_checkpoint: Path, device: str):
    def make():
        dualae, features = pipeline.dualae(scale, device, checkpoint=stage1_checkpoint)
        return pipeline.tokens(scale, dualae, features, process_text_encoder(scale))
    return cached(("data", scale, str(stage1_checkpoint)), make)


def classifier_job(scale: Scale, device: str, threads: int) -> dict:
    """Stage 2's training classifier, which every run reads, trained (or loaded) on `threads` threads.

    Its weights depend on the thread count, so it trains on as many as a one-process run has: then
    `python -m minivista train` and this pool read the same classifier. The DualAE's tokens depend
    on it too, so they are made first, on this worker's own threads, as every other worker makes
    them: a run's weights must not depend on which worker trained it."""
    data = prepared_data(scale, run_plan(scale)["VISTA"].stage1, device)
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        _, accuracy = pipeline.training_classifier(scale, data, device=device)
    finally:
        torch.set_num_threads(before)
    return {"test_top1": accuracy}


def mean_pooling_dualae_job(scale: Scale, device: str, progress: bool) -> dict[str, float]:
    """The mean-pooling ablation's own DualAE (Stage 1): it needs neither the classifier nor a run."""
    config, checkpoint = mean_pooling_stage1(scale)
    trainer, _ = pipeline.dualae_run(scale, config, "dualae-mean-pooling", device, progress)
    return {"mean pooling (its DualAE)": round(trainer.seconds, 1)}


def train_job(scale: Scale, name: str, device: str, progress: bool) -> dict[str, float]:
    """Train one Stage 2 run of the plan; its training seconds by name (its trunk's included)."""
    return {name: round(train_run(scale, name, device, progress).seconds, 1)}


def baseline_job(scale: Scale, row: str, device: str, progress: bool) -> dict[str, float]:
    """Train (or load) one baseline on the default DualAE's tokens: its training seconds by row name."""
    _, _, report = pipeline.baseline(scale, BASELINE_ROWS[row], device, progress,
                                     data=prepared_data(scale, run_plan(scale)["VISTA"].stage1, device))
    return {row: round(report["prior_seconds"] + report["adaptor_seconds"], 1)}


def trunk_job(scale: Scale, device: str, progress: bool) -> dict[str, float]:
    """VISTA's run up to the end of its content-first steps, where it keeps its state for the ablations."""
    trainer = train_run(scale, "VISTA", device, progress, until=stage2_config(scale).content_first_steps)
    return {TRUNK: round(trainer.seconds, 1)}


def data_and_settings(scale: Scale, run: str, device: str, stage1: Path | None = None):
    """A run's DualAE tokens and prompts, and the evaluation settings drawn from them (the run as
    `run_plan(scale, stage1)` plans it)."""
    stage1_checkpoint = run_plan(scale, stage1)["VISTA" if run in BASELINE_ROWS else run].stage1
    data = prepared_data(scale, stage1_checkpoint, device)
    return data, cached(("settings", scale, str(stage1_checkpoint)), lambda: pipeline.settings(scale, data))


def process_evaluators(scale: Scale, device: str, stage1: Path | None = None):
    """Trained (or loaded from their cache) on the ground truth's motions and captions, which no Stage 1
    changes: `stage1` names the DualAE whose token data carries them (default: the scale's), so that a
    cold start that has only notebook 04's shorter Stage 1 does not train the full one for them."""
    data = prepared_data(scale, run_plan(scale, stage1)["VISTA"].stage1, device)
    return cached(("evaluators", scale), lambda: pipeline.evaluators(scale, data, device=device))


def evaluators_job(scale: Scale, device: str) -> dict:
    """Train the evaluators beside the runs: the seconds it took and their own held-out accuracy."""
    start = time.perf_counter()
    evaluators = process_evaluators(scale, device)
    return {"seconds": round(time.perf_counter() - start, 1), "report": evaluators.report}


def ground_truth_job(scale: Scale, device: str) -> dict:
    """The GT row: every setting's metrics on its prompts' own held-out motions, and the sample counts."""
    data, settings = data_and_settings(scale, "VISTA", device)
    scores = ground_truth_scores(settings, process_evaluators(scale, device), process_text_encoder(scale), data,
                                 evaluation_config(scale).group)
    return {"scores": scores, "samples": {name: len(setting.texts) for name, setting in settings.items()}}


def sample_job(scale: Scale, unit: tuple, device: str) -> dict:
    """Sample and score one unit (run, guidance, setting, replication): that replication's metrics,
    read back instead where this code scored it before on the same weights and prompts (unit_store.py)."""
    run, guidance, setting, replication = unit
    data, settings = data_and_settings(scale, run, device)
    if run in BASELINE_ROWS:
        key = ("baseline", run)
        model = cached(key, lambda: pipeline.trained_baseline(scale, BASELINE_ROWS[run], device))
    else:
        folder = run_plan(scale)[run].folder
        key = ("run", str(folder))
        model = cached(key, lambda: load_vista(folder / "checkpoint.pt", device))
    evaluators, text_encoder, config = process_evaluators(scale, device), process_text_encoder(scale), evaluation_config(scale)
    described = {"unit": unit_name(unit), "scale": scale.name, "seed": scale.seed, "protocol": asdict(config), "device": device,
                 "threads": torch.get_num_threads(), "precision": resolve_precision(config.precision, torch.device(device)),
                 "versions": versions(), "source": cached(("source",), source_digest),
                 "model": cached(("weights",) + key, lambda: weights_digest(model)),
                 "evaluators": cached(("weights", "evaluators"), lambda: weights_digest(evaluators.text_motion, evaluators.style)),
                 "setting": cached(("setting digest", run, setting), lambda: setting_digest(settings[setting], text_encoder))}
    return stored_scores(pipeline.unit_store_dir(scale), unit_name(unit), described,
                         lambda: sample_setting(model, settings[setting], guidance, evaluators, text_encoder, data, config,
                                                scale.seed, replication))


def candidate_units(config) -> list[tuple]:
    """The sampling units of the operating-point search: each candidate on transfer_val."""
    return [("VISTA", guidance, "transfer_val", replication) for guidance in OPERATING_POINTS
            for replication in range(config.sweep_replications)]


def recommended_operating_point(candidates: dict[Guidance, list[dict]]) -> Guidance:
    """The candidate with the highest mean transfer joint (content and style of one motion at once);
    ties go to the higher R-P3, then to the earlier candidate."""
    def merit(guidance):
        runs = candidates[guidance]
        return (round(float(np.mean([r["joint"] for r in runs])), 9), round(float(np.mean([r["r_precision"][2] for r in runs])), 9))
    return max(candidates, key=merit)


def recommended_job(scale: Scale, device: str, needed: dict) -> dict:
    """Choose the operating point on transfer_val from the candidates' units, then sample VISTA's
    three settings at it from the Table 1 seeds: the VISTA-recommended row's replications."""
    config = evaluation_config(scale)
    candidates: dict[Guidance, list[dict]] = {}
    for unit in candidate_units(config):
        candidates.setdefault(unit[1], []).append(needed[unit_name(unit)])
    chosen = recommended_operating_point(candidates)
    runs = {name: [sample_job(scale, ("VISTA", setting_guidance(name, chosen), name, replication), device)
                   for replication in range(config.replications)] for name in ("styled", "transfer", "base")}
    selection = [{"guidance": asdict(guidance), "transfer_val_joint": float(np.mean([r["joint"] for r in results])),
                  "transfer_val_rp3": float(np.mean([r["r_precision"][2] for r in results])),
                  "transfer_val_sra": float(np.mean([r["sra"]["top1"] for r in results]))} for guidance, results in candidates.items()]
    return {"guidance": asdict(chosen), "runs": runs, "selection": selection}


def evaluation_tasks(config) -> list[tuple]:
    """(row, run, guidance, settings, replications) of every sampled row but the recommended one."""
    two_way, table1, sweep = Guidance("2way", 4.5), config.replications, config.sweep_replications
    tasks = [(row, row, pipeline.baseline_guidance(method), ("styled", "transfer", "base"), table1)
             for row, method in BASELINE_ROWS.items()]
    tasks += [("VISTA-2way", "VISTA", two_way, ("styled", "transfer", "base"), table1),
             ("VISTA-3way", "VISTA", Guidance("3way", 4.5, 2.0), ("styled", "transfer", "base"), table1),
             (NO_STYLE_ROW, "VISTA", Guidance("3way", 4.5, 0.0), ("styled", "transfer"), table1)]
    tasks += [(f"ablation: {name}", name, two_way, ("styled", "transfer", "base"), sweep) for name in ("none",) + ABLATIONS]
    return tasks + [table2_task(s_style, sweep) for s_style in TABLE2_STYLE_SCALES]


def table2_task(s_style: float, replications: int, s_text: float = 4.5) -> tuple:
    """Table 2's recipe at one s_style: 3-way at s_text, the styled and transfer settings."""
    return (f"s_style={s_style:g}", "VISTA", Guidance("3way", s_text, s_style), ("styled", "transfer"), replications)


def row_units(task: tuple) -> dict[str, list[tuple]]:
    """Each setting of a row -> its sampling units (run, guidance, setting, replication).

    A unit is what `evaluate_model` samples for one setting and seed, so rows that share one share
    its samples: VISTA-3way's base is VISTA-2way's (setting_guidance), and Table 2 at s_style 2 is
    VISTA-3way's first replications. The schedule samples each unit once."""
    _, run, guidance, which, replications = task
    return {name: [(run, setting_guidance(name, guidance), name, replication) for replication in range(replications)]
            for name in which}


def unit_name(unit: tuple) -> str:
    run, guidance, setting, replication = unit
    scales = f"{guidance.s_text:g}" + (f"/{guidance.s_style:g}" if guidance.mode.startswith("3way") else "")
    return f"sample {run} {guidance.mode} {scales} {setting} #{replication}"


# ---------------------------------------------------------------------------------------------
# One schedule for training and sampling
# ---------------------------------------------------------------------------------------------

# Measured on one thread here (2026-12-13): a Stage 2 step of the full method 1.3 s, the evaluators
# 640 s, sampling 96 prompts of one setting 20 s (2-way; 3-way runs three branches to two), the
# classifier's tokens and 600 steps (on two threads) about 50 s; a DualAE step costs about a quarter of a
# Stage 2 step.
EVALUATORS_COST = 500
SAMPLING_COST = 16
CLASSIFIER_COST = 40
PASS1_COST = 0.3  # a step of pass 1 alone, in full steps (0.37 s against 1.14 s with the cycle half the time)
MEAN_POOLING_DUALAE = "mean pooling DualAE"
BASELINE_COST = 0.4  # a baseline's step in full Stage 2 steps: 0.2-0.6 (prior, adaptor) by benchmarks/bench_baselines.py


def sampling_cost(unit: tuple) -> float:
    return SAMPLING_COST * (1.5 if unit[1].mode.startswith("3way") else 1.0)


def reproduction_jobs(scale: Scale, device: str, progress: bool, classifier_threads: int = 1) -> dict[str, Job]:
    """Every run (after the classifier; the trunk's continuations after it), the evaluators, the GT
    row, and each sampling unit of the tables, which waits for its run and the evaluators."""
    config = evaluation_config(scale)
    content_first = stage2_config(scale).content_first_steps
    jobs = {"classifier": Job(classifier_job, (scale, device, classifier_threads), CLASSIFIER_COST),
            MEAN_POOLING_DUALAE: Job(mean_pooling_dualae_job, (scale, device, progress), stage1_config(scale).train.steps / 4),
            "evaluators": Job(evaluators_job, (scale, device), EVALUATORS_COST),
            "GT": Job(ground_truth_job, (scale, device), SAMPLING_COST, needs=("evaluators",))}
    if content_first:
        jobs[TRUNK] = Job(trunk_job, (scale, device, progress), content_first * PASS1_COST, ("classifier",))
    for name, run in run_plan(scale).items():
        needs = ("classifier", MEAN_POOLING_DUALAE) if name == "mean pooling" else ("classifier",)
        cost = run.config.train.steps - content_first  # its full steps, then its own content-first ones, if any
        if (name == "VISTA" or run.trunk is not None) and content_first:
            needs = (TRUNK,)
        else:
            cost += PASS1_COST * content_first
        jobs[name] = Job(train_job, (scale, name, device, progress), cost, needs)
    for row, method in BASELINE_ROWS.items():
        preset = pipeline.baseline_config(scale, method)
        jobs[row] = Job(baseline_job, (scale, row, device, progress), BASELINE_COST * (preset.prior_train.steps + preset.adaptor_train.steps),
                        ("classifier",))
    units = [unit for task in evaluation_tasks(config) for rows in row_units(task).values() for unit in rows]
    for unit in units + candidate_units(config):
        jobs[unit_name(unit)] = Job(sample_job, (scale, unit, device), sampling_cost(unit), needs=(unit[0], "evaluators"))
    jobs[RECOMMENDED_ROW] = Job(recommended_job, (scale, device), 9 * 1.5 * SAMPLING_COST,
                                needs=tuple(unit_name(unit) for unit in candidate_units(config)), given_needs=True)
    return jobs


def addable_rows(config) -> tuple[str, ...]:
    """The Table 1 rows that `reproduce --rows` can sample into a full run's results.json."""
    return tuple(task[0] for task in evaluation_tasks(config) if not task[0].startswith("s_style="))


def jobs_for_rows(jobs: dict[str, Job], config, rows: tuple[str, ...]) -> dict[str, Job]:
    """The jobs that the Table 1 rows `rows` read (their sampling units, the GT row that checks the
    stored file, and what those wait on, transitively), in the order of `jobs`."""
    tasks = {task[0]: task for task in evaluation_tasks(config)}
    unknown = [row for row in rows if row not in addable_rows(config)]
    if unknown:
        raise ValueError(f"reproduce --rows: unknown rows {unknown}; choose from {list(addable_rows(config))}")
    wanted = ["GT"] + [unit_name(unit) for row in rows for units in row_units(tasks[row]).values() for unit in units]
    kept: set[str] = set()
    while wanted:
        name = wanted.pop()
        if name not in kept:
            kept.add(name)
            wanted.extend(jobs[name].needs)
    return {name: job for name, job in jobs.items() if name in kept}


def reproduce(scale: Scale, out: Path, device: str = "cpu", progress: bool = False, workers: int | None = None,
              rows: tuple[str, ...] = ()) -> dict:
    """Train what is missing, sample every row, write results.json, results.md and the plots in `out`.
    With `rows`, only those Table 1 rows (and what they need) are trained and sampled, and they are
    merged into `out`/results.json of a full run, after its GT row is reproduced exactly (`add_rows`)."""
    start = time.perf_counter()
    config = evaluation_config(scale)
    workers = workers or default_workers(device)
    threads = max(1, torch.get_num_threads() // workers) if workers > 1 else None
    plan = run_plan(scale)
    jobs = reproduction_jobs(scale, device, progress and workers == 1,  # one bar at a time
                             classifier_threads=torch.get_num_threads())
    processes = {"workers": workers, "threads_each": threads or torch.get_num_threads()}
    if rows:  # refuse unknown rows, a missing full run or one of other settings early, before hours of training
        jobs, stored = jobs_for_rows(jobs, config, rows), stored_reproduction(out / "results.json")
        differences = differences_from_stored(stored, reproduction_settings(scale, processes))
        if differences:
            raise refusal(differences)
    pipeline.dualae(scale, device)  # the default DualAE (trained here if missing), before workers read it

    def report(name, seconds):
        if progress:
            print(f"{seconds / 60:5.1f} min  {name} done", flush=True)
    # One pool for training and sampling: its processes keep what they prepared (_CACHE).
    pool = (ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=torch.set_num_threads, initargs=(threads,))
            if workers > 1 else None)
    scheduled = time.perf_counter() - start
    with pool or nullcontext():
        done, finished_at, ran = run_schedule(jobs, pool, workers, on_done=lambda name, seconds: report(name, scheduled + seconds))
    if rows:
        results = add_rows(stored, scale, rows, done, ran, round(time.perf_counter() - start, 1), out)
    else:
        training_jobs = [MEAN_POOLING_DUALAE, *plan, *BASELINE_ROWS] + ([TRUNK] if TRUNK in jobs else [])
        seconds = {"training": round(scheduled + max(finished_at[job] for job in training_jobs), 1),
                   "total": round(time.perf_counter() - start, 1), "evaluators_in_this_call": done["evaluators"]["seconds"]}
        results = full_results(scale, device, done, processes, seconds)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "results.json", json_ready(results))
    atomic_write_text(out / "results.md", markdown(results))
    plot(results, out)
    return results


def sampled_rows(config, done: dict, rows) -> dict:
    """Each named row's evaluation ({setting: summary over its seeds}) from the finished sampling units."""
    return {task[0]: {setting: summarise([done[unit_name(unit)] for unit in units]) for setting, units in row_units(task).items()}
            for task in evaluation_tasks(config) if task[0] in rows}


def trained_seconds(scale: Scale, done: dict) -> dict[str, float]:
    """Training seconds of every run among the finished jobs, by run name (its trunk's included)."""
    training_jobs = [MEAN_POOLING_DUALAE, TRUNK, *run_plan(scale), *BASELINE_ROWS]
    return {name: seconds for job in training_jobs if job in done for name, seconds in done[job].items()}


def ground_truth_row(done: dict) -> dict:
    """The GT row: its Table 1 keys, and each setting's split-half FID of the real motions (the floor)."""
    scores = done["GT"]["scores"]
    row = table1_row(scores)
    row.update({f"{name}_fid_floor": scores[name]["fid_split_half"] for name in ("styled", "transfer", "base") if name in scores})
    return row


def full_results(scale: Scale, device: str, done: dict, processes: dict, seconds: dict) -> dict:
    """results.json of a full reproduction, from every finished job."""
    config, plan = evaluation_config(scale), run_plan(scale)
    evaluations = {"GT": done["GT"]["scores"]}
    evaluations.update(sampled_rows(config, done, [task[0] for task in evaluation_tasks(config)]))
    recommended = done[RECOMMENDED_ROW]
    evaluations[RECOMMENDED_ROW] = {setting: summarise(runs) for setting, runs in recommended["runs"].items()}
    table2 = [table2_row(s_style, evaluations.pop(f"s_style={s_style:g}")) for s_style in TABLE2_STYLE_SCALES]
    table1 = {name: table1_row(result) for name, result in evaluations.items()}
    table1["GT"] = ground_truth_row(done)
    table1[RECOMMENDED_ROW]["guidance"] = recommended["guidance"]
    report_of_evaluators = done["evaluators"]["report"]
    seconds = {**seconds, "each_run_when_trained": trained_seconds(scale, done)}
    return {
        "scale": scale.name, "seed": scale.seed, "device": device, "machine": platform.platform(),
        "date": time.strftime("%Y-%m-%d"),
        "samples": done["GT"]["samples"], "replications": {"table1": config.replications, "sweeps": config.sweep_replications},
        "steps": steps_of(plan, scale), "recipe": recipe_of(plan, scale),
        "recommended": {"guidance": recommended["guidance"], "chosen_on": "transfer_val (highest joint)",
                        "candidates": recommended["selection"]},
        "evaluators": report_of_evaluators, "table1": table1, "table2": table2, "details": evaluations,
        "targets": targets(table1, table2, report_of_evaluators, seconds["total"] / 60), "versions": versions(),
        "processes": processes, "seconds": seconds, "config": asdict(config),
    }


def recipe_of(plan: dict[str, PlannedRun], scale: Scale) -> dict:
    """What the presets add to the paper's recipe, as the runs were trained (vista_training.py, dualae_training.py)."""
    stage1, stage2 = stage1_config(scale), plan["VISTA"].config
    return {"stage1_randomised_copies": stage1.randomised_copies, "stage1_randomisation": stage1.randomisation,
            "stage1_view_dropout": stage1.view_dropout, "content_first_steps": stage2.content_first_steps,
            "mixed_lr_restart": stage2.mixed_lr_restart}


def steps_of(plan: dict[str, PlannedRun], scale: Scale) -> dict:
    return {"VISTA": plan["VISTA"].config.train.steps, "content_first": plan["VISTA"].config.content_first_steps,
            "ablations_after_content_first": pipeline.ablation_steps(scale)}


# ---------------------------------------------------------------------------------------------
# Rows added to a full run's results.json (reproduce --rows)
# ---------------------------------------------------------------------------------------------

def stored_reproduction(path: Path) -> dict:
    """A full reproduction's results.json, which `reproduce --rows` adds rows to."""
    if not path.exists():
        raise FileNotFoundError(f"reproduce --rows adds rows to a full reproduction's {path}, and there is none: "
                                f"run python -m minivista reproduce --out {path.parent} without --rows first")
    return read_json(path, "a reproduction's results", f"run python -m minivista reproduce --out {path.parent} without --rows "
                                                       "to write it again")


def reproduction_settings(scale: Scale, processes: dict) -> dict:
    """What a full run's results.json records of the settings its rows were made with."""
    config = evaluation_config(scale)
    return json_ready({"scale": scale.name, "seed": scale.seed, "config": asdict(config), "steps": steps_of(run_plan(scale), scale),
                       "processes": processes})


def differences_from_stored(stored: dict, current: dict) -> list[str]:
    """What of the stored run differs from this call's (empty: the same reproduction). The GT row and the
    evaluators' own accuracy reproduce only from the same world, DualAE, tokens and evaluators."""
    found = []
    for key, value in current.items():
        if key == "GT":
            row, before = value, stored["table1"].get("GT", {})
            if set(row) != set(before) or not all(row[k] == before[k] if row[k] is None or before[k] is None
                                                  else math.isclose(row[k], before[k], rel_tol=1e-9, abs_tol=1e-12) for k in row):
                found.append("the GT row (another world, DualAE or evaluator)")
        elif stored.get(key) != value:
            found.append(f"{key}: stored {stored.get(key)!r}, now {value!r}")
    return found


def refusal(differences: list[str], kept: str = "") -> ValueError:
    return ValueError("reproduce --rows: this call does not reproduce the stored results (" + "; ".join(differences) +
                      "), so its rows would not compare with the stored ones; run python -m minivista reproduce without "
                      "--rows" + kept)


def add_rows(stored: dict, scale: Scale, rows: tuple[str, ...], done: dict, ran: dict, wall_seconds: float, out: Path) -> dict:
    """`stored` (a full run's results) with the Table 1 rows `rows` sampled in this call put in or
    replaced, after checking that this call reproduced the stored run's GT row and its evaluators'
    accuracy (else its rows go to `out`/rows-not-merged.json, so the sampling is not lost). The
    targets are read again; the time budget's with the added rows' own work shared by the workers."""
    config = evaluation_config(scale)
    evaluations, before = json_ready(sampled_rows(config, done, rows)), set(stored["table1"])
    added = {row: json_ready(table1_row(result)) for row, result in evaluations.items()}
    own_truth = json_ready({"evaluators": done["evaluators"]["report"], "GT": ground_truth_row(done)})
    differences = differences_from_stored(stored, own_truth)
    if differences:  # keep what was sampled beside this call's own GT row, then refuse
        kept = out / "rows-not-merged.json"
        atomic_write_json(kept, {"date": time.strftime("%Y-%m-%d"), "why": differences, **own_truth, "table1": added,
                                 "details": evaluations})
        raise refusal(differences, f"; its rows and its own GT row are in {kept}")
    stored["details"].update(evaluations)
    order = ["GT"] + list(addable_rows(config)) + [RECOMMENDED_ROW]
    stored["table1"] = {row: added.get(row, stored["table1"].get(row)) for row in order if row in added or row in stored["table1"]}
    # The work of rows new to the file (their runs' training and their sampling, in worker-seconds) is
    # what the full run lacked; a row replaced was already in its time.
    tasks = {task[0]: task for task in evaluation_tasks(config)}
    new_rows = [row for row in rows if row not in before]
    runs = {tasks[row][1] for row in rows}
    own = {tasks[row][1] for row in new_rows} | {unit_name(unit) for row in new_rows for units in row_units(tasks[row]).values()
                                                 for unit in units}
    stored["seconds"]["each_run_when_trained"].update({name: value for name, value in trained_seconds(scale, done).items()
                                                       if name in runs})
    stored["seconds"]["added_rows"] = {**stored["seconds"].get("added_rows", {}),
                                       **{row: {"date": time.strftime("%Y-%m-%d"), "call_wall_seconds": wall_seconds}
                                          for row in rows}}
    stored["seconds"]["added_rows_work"] = round(stored["seconds"].get("added_rows_work", 0.0) +
                                                 sum(ran[name] for name in own if name in ran), 1)
    minutes = projected_minutes(stored)
    stored["targets"] = targets(stored["table1"], stored["table2"], stored["evaluators"], minutes)
    return stored


def projected_minutes(results: dict) -> float:
    """The full run's wall minutes, plus the added rows' own work shared by its workers: what a full
    run with those rows would take, if their work packs into the schedule as the rest did."""
    return (results["seconds"]["total"] + results["seconds"].get("added_rows_work", 0.0) / results["processes"]["workers"]) / 60


def target(value, threshold: float, at_least: bool = True) -> dict:
    met = None if value is None else (value >= threshold if at_least else value <= threshold)
    return {"value": value, "threshold": threshold, "met": met}


def targets(table1: dict, table2: list, report: dict, minutes: float) -> dict:
    """The small scale's targets (issues 5 and 17), each with its value, threshold and whether it is met."""
    truth, correlation = table1["GT"], table2_spearman(table2)
    out = {"gt_sra >= 0.95": target(report["style"]["ground_truth_sra"], 0.95),
           "VISTA-2way base_rp3 >= 0.85 GT": target(table1["VISTA-2way"]["base_rp3"], 0.85 * truth["base_rp3"])}
    for row in ("VISTA-2way", RECOMMENDED_ROW):
        figures = table1[row]
        out.update({f"{row} transfer_rp3 >= 0.75 GT": target(figures["transfer_rp3"], 0.75 * truth["transfer_rp3"]),
                    f"{row} transfer_sra >= 0.70": target(figures["transfer_sra"], 0.70),
                    f"{row} transfer_joint >= 0.60 GT": target(figures["transfer_joint"], 0.60 * truth["transfer_joint"]),
                    f"{row} styled_rp3 >= 0.75 GT": target(figures["styled_rp3"], 0.75 * truth["styled_rp3"]),
                    f"{row} styled_sra >= 0.80": target(figures["styled_sra"], 0.80)})
    skating = [table1[row][f"{setting}_skating"] for row in ("VISTA-2way", "VISTA-3way", RECOMMENDED_ROW)
               for setting in ("styled", "transfer", "base")]
    sweep = [row["styled_sra"] for row in table2]
    out.update({"skating of VISTA's rows, every setting <= 0.08": target(max(skating), 0.08, at_least=False),
                "spearman(styled_sra, s_style) >= 0.9": target(correlation["styled_sra"], 0.9),
                "spearman(styled_rp3, s_style) < 0": target(correlation["styled_rp3"], 0.0, at_least=False),
                "Table 2 styled SRA span >= 0.20": target(max(sweep) - min(sweep), 0.20),
                "reproduce minutes <= 90": target(minutes, 90, at_least=False)})
    return out
