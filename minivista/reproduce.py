"""`python -m minivista reproduce`: train what is missing, evaluate, write the Table 1 and 2 analogues.

Runs (each cached in its own run folder, so a second call only evaluates):
    VISTA            the scale's Stage 2 preset on the default DualAE
    no cycle         pass 3 off
    mean pooling     a DualAE with mean-only pooling of the video latent, and Stage 2 on it
    early fusion     style through the transformer's adaLN instead of Dual-AdaLN
    no schedule      every style block at weight 1

Table 1 rows: GT (held-out ground truth), VISTA-2way (s = 4.5), VISTA-3way (s_text 4.5,
s_style 2.0), VISTA-3way with s_style 0 (the same model with its style dial at zero), and the
ablations at 2-way s = 4.5. Table 2: s_style 1..5 at s_text 4.5 (3-way).
Outputs: results.json, results.md and two plots in --out, with seeds, sample counts, package
versions and wall time.
"""

from __future__ import annotations

import platform
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from .config import Scale
from .evaluation import (evaluate_model, evaluation_config, evaluators_for, ground_truth_scores, settings_for,
                         table1_row)
from .guidance import Guidance
from .io import atomic_write_json, atomic_write_text
from .stage1 import STAGE1_PRESETS, run_dir as stage1_run_dir, train_dualae
from .stage2 import STAGE2_PRESETS, Stage2Config, make_text_encoder, run_dir, train_vista

ABLATIONS = ("no cycle", "mean pooling", "early fusion", "no schedule")
NO_STYLE_ROW = "VISTA-3way s_style=0"  # the style dial at zero: where "no style" sits
TABLE2_STYLE_SCALES = (1.0, 2.0, 3.0, 4.0, 5.0)


def ablation_config(name: str, config: Stage2Config) -> Stage2Config:
    if name == "no cycle":
        return replace(config, use_cycle_pass=False)
    if name == "early fusion":
        return replace(config, vista=replace(config.vista, style_routing="early"))
    if name == "no schedule":
        return replace(config, vista=replace(config.vista, weight_schedule=False))
    return config  # mean pooling changes Stage 1, not Stage 2


def train_runs(scale: Scale, device: str = "cpu", progress: bool = False) -> tuple[dict, dict]:
    """Every run the tables need, name -> (trainer, data), and each run's training seconds
    (as recorded in its checkpoint, so a cached run counts what it once took)."""
    config = STAGE2_PRESETS[scale.name]
    runs = {"VISTA": train_vista(scale, config, device=device, progress=progress)[:2]}
    seconds = {}
    for name in ABLATIONS:
        variant = ablation_config(name, config)
        stage1_checkpoint = None
        if name == "mean pooling":
            stage1 = STAGE1_PRESETS[scale.name]
            stage1 = replace(stage1, dualae=replace(stage1.dualae, pooling="mean"))
            stage1_checkpoint = stage1_run_dir(scale, "dualae-mean-pooling", stage1) / "checkpoint.pt"
            dualae_trainer, _ = train_dualae(scale, stage1, out=stage1_checkpoint.parent, device=device, progress=progress)
            seconds["mean pooling (its DualAE)"] = round(dualae_trainer.seconds, 1)
        tag = "vista-" + name.replace(" ", "-")
        stage1_path = stage1_checkpoint or stage1_run_dir(scale) / "checkpoint.pt"
        out = run_dir(scale, tag, variant, stage1_path)
        runs[name] = train_vista(scale, variant, out=out, device=device, progress=progress,
                                 stage1_checkpoint=stage1_checkpoint,
                                 data=runs["VISTA"][1] if stage1_checkpoint is None else None)[:2]
    seconds.update({name: round(trainer.seconds, 1) for name, (trainer, _) in runs.items()})
    return runs, seconds


def versions() -> dict:
    import torch
    import numpy
    out = {"python": platform.python_version(), "torch": torch.__version__, "numpy": numpy.__version__}
    for name in ("sentence_transformers", "pyvista", "einops"):
        try:
            out[name] = __import__(name).__version__
        except ImportError:
            out[name] = None
    return out


def reproduce(scale: Scale, out: Path, device: str = "cpu", progress: bool = False) -> dict:
    start = time.perf_counter()
    config = evaluation_config(scale)
    runs, run_seconds = train_runs(scale, device, progress)
    trained = time.perf_counter()
    data = runs["VISTA"][1]
    text_encoder = make_text_encoder(STAGE2_PRESETS[scale.name].text_encoder)
    evaluators = evaluators_for(scale, data, config.evaluator, device)
    settings = settings_for(scale, data, config)
    two_way, three_way = Guidance("2way", 4.5), Guidance("3way", 4.5, 2.0)
    evaluations = {"GT": ground_truth_scores(settings, evaluators, text_encoder, data, config.group)}
    model = runs["VISTA"][0].inference_model
    evaluations["VISTA-2way"] = evaluate_model(model, settings, two_way, evaluators, text_encoder, data, config, scale.seed)
    evaluations["VISTA-3way"] = evaluate_model(model, settings, three_way, evaluators, text_encoder, data, config, scale.seed)
    evaluations[NO_STYLE_ROW] = evaluate_model(model, settings, Guidance("3way", 4.5, 0.0), evaluators, text_encoder, data,
                                               config, scale.seed, which=("styled", "transfer"), replications=1)
    for name in ABLATIONS:
        trainer, run_data = runs[name]
        run_settings = settings if run_data is data else settings_for(scale, run_data, config)
        evaluations[f"ablation: {name}"] = evaluate_model(trainer.inference_model, run_settings, two_way, evaluators, text_encoder,
                                                          run_data, config, scale.seed, replications=1)
    table1 = {name: table1_row(result) for name, result in evaluations.items()}
    table2 = []
    for s_style in TABLE2_STYLE_SCALES:
        result = evaluate_model(model, settings, Guidance("3way", 4.5, s_style), evaluators, text_encoder, data, config,
                                scale.seed, which=("styled", "transfer"), replications=1)
        row = table1_row(result)
        table2.append({"s_style": s_style, "styled_sra": row["styled_sra"], "styled_rp3": rp3(result["styled"]),
                       "styled_fid": row["styled_fid"], "transfer_sra": row["transfer_sra"], "transfer_rp3": row["transfer_rp3"],
                       "skating": result["transfer"]["skating"][0]})
    results = {
        "scale": scale.name, "seed": scale.seed, "device": device, "machine": platform.platform(), "date": time.strftime("%Y-%m-%d"),
        "samples": {name: len(s.texts) for name, s in settings.items()}, "replications": config.replications,
        "evaluators": evaluators.report, "table1": table1, "table2": table2, "details": evaluations,
        "targets": targets(table1, table2, evaluators.report), "versions": versions(),
        "seconds": {"training": round(trained - start, 1), "total": round(time.perf_counter() - start, 1),
                    "each_run_when_trained": run_seconds},
        "config": asdict(config),
    }
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "results.json", _plain(results))
    atomic_write_text(out / "results.md", markdown(results))
    plot(results, out)
    return results


def rp3(summary: dict):
    return summary["r_precision"][2][0] if "r_precision" in summary else None


def spearman(x, y) -> float:
    rank = lambda v: np.argsort(np.argsort(v))  # noqa: E731
    return float(np.corrcoef(rank(np.asarray(x)), rank(np.asarray(y)))[0, 1])


def targets(table1: dict, table2: list, report: dict) -> dict:
    """Issue 5's targets at the small scale, each with its value."""
    sra = [row["styled_sra"] for row in table2]
    precision = [row["styled_rp3"] for row in table2]
    scales = [row["s_style"] for row in table2]
    return {
        "gt_sra >= 0.95": report["style"]["ground_truth_sra"],
        "vista_2way_styled_sra >= 0.80": table1["VISTA-2way"]["styled_sra"],
        "vista_2way_transfer_sra >= 0.60": table1["VISTA-2way"]["transfer_sra"],
        "spearman(sra, s_style) >= 0.9": spearman(scales, sra),
        "spearman(rp3, s_style) < 0": spearman(scales, precision) if None not in precision else None,
    }


def _plain(value):
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


def markdown(results: dict) -> str:
    def cell(value, percent=False):
        if value is None:
            return "–"
        return f"{100 * value:.1f}" if percent else f"{value:.2f}"
    lines = [f"# minivista reproduction ({results['scale']} scale, seed {results['seed']}, {results['date']})", "",
             f"Samples per setting: {results['samples']}; replications (VISTA rows): {results['replications']}.", "",
             "## Table 1 analogue", "",
             "| row | styled SRA % | styled FID | transfer SRA % | transfer R-P3 % | transfer FID | transfer MPJPE cm | base FID | base R-P3 % |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, row in results["table1"].items():
        lines.append(f"| {name} | {cell(row['styled_sra'], True)} | {cell(row['styled_fid'])} | {cell(row['transfer_sra'], True)} | "
                     f"{cell(row['transfer_rp3'], True)} | {cell(row['transfer_fid'])} | {cell(row['transfer_mpjpe_cm'])} | "
                     f"{cell(row['base_fid'])} | {cell(row['base_rp3'], True)} |")
    lines += ["", "## Table 2 analogue (3-way, s_text 4.5)", "",
              "| s_style | styled SRA % | styled R-P3 % | styled FID | transfer SRA % | transfer R-P3 % | skating |", "|---|---|---|---|---|---|---|"]
    for row in results["table2"]:
        lines.append(f"| {row['s_style']:.0f} | {cell(row['styled_sra'], True)} | {cell(row['styled_rp3'], True)} | {cell(row['styled_fid'])} | "
                     f"{cell(row['transfer_sra'], True)} | {cell(row['transfer_rp3'], True)} | {cell(row['skating'])} |")
    lines += ["", "## Targets", ""] + [f"- {name}: {cell(value)}" for name, value in results["targets"].items()]
    each = ", ".join(f"{name} {value / 60:.1f}" for name, value in results["seconds"]["each_run_when_trained"].items())
    lines += ["", f"Wall time: {results['seconds']['total'] / 60:.1f} min ({results['seconds']['training'] / 60:.1f} min training "
              f"in this call); each run's training when it was made, min: {each}; versions: {results['versions']}", ""]
    return "\n".join(lines)


def plot(results: dict, out: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    table2 = results["table2"]
    scales = [row["s_style"] for row in table2]
    fig, axis = plt.subplots(figsize=(5, 3))
    axis.plot(scales, [row["styled_sra"] for row in table2], "o-", label="styled SRA")
    axis.plot(scales, [row["styled_rp3"] for row in table2], "s--", label="styled R-P3")
    axis.plot(scales, [row["transfer_sra"] for row in table2], "^-", label="transfer SRA")
    axis.set_xlabel("s_style (s_text 4.5)"); axis.set_ylim(0, 1); axis.legend(fontsize=7)
    fig.tight_layout(); fig.savefig(out / "table2_sweep.png", dpi=100); plt.close(fig)
    rows = [name for name in results["table1"] if results["table1"][name]["styled_sra"] is not None]
    fig, axis = plt.subplots(figsize=(6, 3))
    axis.barh(rows, [results["table1"][r]["styled_sra"] for r in rows])
    axis.set_xlabel("styled SRA"); axis.set_xlim(0, 1)
    fig.tight_layout(); fig.savefig(out / "table1_sra.png", dpi=100); plt.close(fig)
