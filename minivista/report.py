"""Reporting a reproduction: the Table 1 and 2 analogues as JSON-ready rows, results.md, two plots.

reproduce.py measures; this file only lays out what it measured. Row names are here because both
the experiment and its report refer to them.
"""

from __future__ import annotations

import platform
from pathlib import Path

import numpy as np
import torch

from .atomic_io import read_json
from .evaluation_protocol import table1_row
from .metrics import spearman

FULL_METHOD_ROW = "ablation: none"  # the full method at the ablations' budget: what each ablation is read against
NO_STYLE_ROW = "VISTA-3way s_style=0"  # the style dial at zero: where "no style" sits
RECOMMENDED_ROW = "VISTA-recommended"
BASELINE_ROWS = {"SMooDi": "smoodi", "LoRA-MDM": "lora-mdm"}  # row -> method (baselines/)
# The paper's Table 1 (real HumanML3D and rendered 100STYLE, its evaluators): styled SRA % and FID,
# transfer SRA % and R-P3 %, base FID. Trends compare with ours; the numbers are of another world.
PAPER_TABLE1 = {"SMooDi": (68.1, 9.74, 48.0, 75.0, 0.80), "LoRA-MDM": (55.3, 12.67, 14.0, 60.4, 4.42),
                "VISTA-2way": (77.8, 4.74, 70.0, 60.4, 2.49), "VISTA-3way": (59.7, 4.27, 50.0, 68.8, 2.49)}
PAPER_COLUMNS = (("styled_sra", True), ("styled_fid", False), ("transfer_sra", True), ("transfer_rp3", True), ("base_fid", False))


def verdict(higher: dict, lower: dict, key: str) -> str:
    """Whether Table 1 row `higher` is above row `lower` on `key`, read by their 95% intervals: "holds"
    where they separate that way, "reversed" where they separate the other way, "undecided" where they
    overlap. An interval of zero width (its seeds agreed exactly, as two seeds of 96 prompts can) or
    none (one seed) does not measure its spread, so it decides nothing."""
    spreads = [row.get(f"{key}_interval") for row in (higher, lower)]
    if any(spread is None or not np.isfinite(spread) or spread == 0 for spread in spreads):
        return "undecided (an interval of zero width or none: its spread is not measured)"
    (high_low, high_high), (low_low, low_high) = ((row[key] - spread, row[key] + spread) for row, spread in zip((higher, lower), spreads))
    return "holds" if high_low > low_high else "reversed" if high_high < low_low else "undecided (the intervals overlap)"


def flat_evaluation(result: dict) -> dict:
    """`evaluate_model`'s {setting: {metric: value}} as the flat "setting/metric" keys of `evaluate`'s JSON."""
    return {f"{setting}/{metric}": value for setting, metrics in result.items() for metric, value in metrics.items()}


def reproduced_table1_rows(path: Path, scale_name: str, seed: int) -> dict[str, tuple[dict, dict]]:
    """The Table 1 rows of `python -m minivista reproduce --out path.parent` at this scale and seed, each
    with its first styled seed's per-style SRA, so a reader can sample that seed again and check that the
    file scored the model it holds; {} where there is no such file (the caller evaluates the rows itself)."""
    path = Path(path)
    if not path.exists():
        return {}
    stored = read_json(path, "a reproduction's results", f"delete it, or write it again with python -m minivista reproduce "
                                                          f"--scale {scale_name} --out {path.parent}")
    if stored.get("scale") != scale_name or stored.get("seed") != seed:
        return {}
    return {row: (values, stored["details"][row]["styled"]["sra_per_style"]) for row, values in stored["table1"].items()}


def versions() -> dict:
    import numpy
    out = {"python": platform.python_version(), "torch": torch.__version__, "numpy": numpy.__version__}
    for name in ("sentence_transformers", "pyvista", "einops"):
        try:
            out[name] = __import__(name).__version__
        except ImportError:
            out[name] = None
    return out


def table2_row(s_style: float, result: dict) -> dict:
    """One row of the Table 2 analogue from a 3-way evaluation at this s_style."""
    row = table1_row(result)
    return {"s_style": s_style, "styled_sra": row["styled_sra"], "styled_rp3": rp3(result["styled"]),
            "styled_fid": row["styled_fid"], "transfer_sra": row["transfer_sra"], "transfer_rp3": row["transfer_rp3"],
            "skating": result["transfer"]["skating"][0]}


def rp3(summary: dict):
    return summary["r_precision"][2][0] if "r_precision" in summary else None


def table2_spearman(table2: list) -> dict:
    """ρ against s_style of Table 2's SRA and R-P3 columns; None where a column has no value (R-P3 needs 32 prompts)."""
    scales = [row["s_style"] for row in table2]
    columns = {name: [row[name] for row in table2] for name in ("styled_sra", "styled_rp3", "transfer_sra", "transfer_rp3")}
    return {name: spearman(scales, values) if None not in values else None for name, values in columns.items()}


TABLE1_COLUMNS = (  # key, header, shown in percent
    ("styled_sra", "styled SRA %", True), ("styled_rp3", "styled R-P3 %", True), ("styled_fid", "styled FID", False),
    ("transfer_sra", "transfer SRA %", True), ("transfer_rp3", "transfer R-P3 %", True), ("transfer_joint", "transfer joint %", True),
    ("transfer_fid", "transfer FID", False), ("transfer_mpjpe_cm", "transfer MPJPE cm", False),
    ("base_fid", "base FID", False), ("base_rp3", "base R-P3 %", True),
    ("styled_skating", "styled skating", False), ("transfer_skating", "transfer skating", False), ("base_skating", "base skating", False),
)


def markdown(results: dict) -> str:
    def cell(value, percent=False, interval=None):
        if value is None:
            return "–"
        scale, digits = (100, 1) if percent else (1, 2)
        spread = f" ± {scale * interval:.{digits}f}" if interval is not None and np.isfinite(interval) else ""
        return f"{scale * value:.{digits}f}{spread}"
    steps = results["steps"]
    lines = [f"# minivista reproduction ({results['scale']} scale, seed {results['seed']}, {results['date']})", "",
             f"Samples per setting: {results['samples']}; sampling seeds: {results['replications']['table1']} for VISTA's "
             f"rows, {results['replications']['sweeps']} for the ablations and Table 2. VISTA trained {steps['VISTA']} Stage 2 "
             f"steps, the first {steps['content_first']} of them pass 1 alone; every ablation row, \"{FULL_METHOD_ROW}\" (the full "
             f"method) included, {steps['ablations_after_content_first']} full steps after those. VISTA-recommended: "
             f"{results['recommended']['guidance']}, chosen on {results['recommended']['chosen_on']}. "
             f"GT's FID floor (split-half FID of the real motions): " +
             ", ".join(f"{name} {results['table1']['GT'].get(f'{name}_fid_floor', float('nan')):.2f}" for name in ("styled", "transfer", "base")) + ".", "",
             "## Table 1 analogue", "",
             "Each figure is the mean over the sampling seeds ± the half-width of its 95% Student's t interval (none from one seed).", "",
             "| row | " + " | ".join(header for _, header, _ in TABLE1_COLUMNS) + " |", "|---" * (len(TABLE1_COLUMNS) + 1) + "|"]
    for name, row in results["table1"].items():
        lines.append(f"| {name} | " + " | ".join(cell(row[key], percent, row.get(f"{key}_interval"))
                                                for key, _, percent in TABLE1_COLUMNS) + " |")
    lines += ["", "## The paper's Table 1 beside ours", "",
              "Paper / ours. The paper's world is real motion capture scored by its own evaluators; ours is the synthetic "
              "world and this project's evaluators, so the orderings compare, not the values.", "",
              "| row | styled SRA % | styled FID | transfer SRA % | transfer R-P3 % | base FID |", "|---|---|---|---|---|---|"]
    for name, paper in PAPER_TABLE1.items():
        ours = results["table1"].get(name)
        if ours is not None:
            lines.append(f"| {name} | " + " | ".join(f"{value:g} / {cell(ours[key], percent)}"
                                                    for value, (key, percent) in zip(paper, PAPER_COLUMNS)) + " |")
    lines += ["", "## Table 2 analogue (3-way, s_text 4.5)", "",
              "| s_style | styled SRA % | styled R-P3 % | styled FID | transfer SRA % | transfer R-P3 % | skating |", "|---|---|---|---|---|---|---|"]
    for row in results["table2"]:
        lines.append(f"| {row['s_style']:.0f} | {cell(row['styled_sra'], True)} | {cell(row['styled_rp3'], True)} | {cell(row['styled_fid'])} | "
                     f"{cell(row['transfer_sra'], True)} | {cell(row['transfer_rp3'], True)} | {cell(row['skating'])} |")
    lines += ["", "## Targets", ""] + [f"- {name}: {cell(t['value'])} (threshold {cell(t['threshold'])}): "
                                        f"{'met' if t['met'] else 'MISSED'}" for name, t in results["targets"].items()]
    each = ", ".join(f"{name} {value / 60:.1f}" for name, value in results["seconds"]["each_run_when_trained"].items())
    processes = results["processes"]
    lines += ["", f"Wall time: {results['seconds']['total'] / 60:.1f} min (the last run trained by {results['seconds']['training'] / 60:.1f} "
              f"min, sampling the finished runs beside it; {processes['workers']} worker processes of {processes['threads_each']} "
              f"threads); each run's "
              f"training when it was made, min: {each}; versions: {results['versions']}", ""]
    added = results["seconds"].get("added_rows")
    if added:
        lines += ["Rows added later by `reproduce --rows` (sampled after reproducing the GT row above exactly): " +
                  ", ".join(f"{row} ({entry['date']})" for row, entry in added.items()) +
                  f". Their own training and sampling took {results['seconds']['added_rows_work'] / 60:.1f} worker-min; the time "
                  f"budget's target reads the full run's wall time plus that work shared by the {processes['workers']} workers: "
                  f"{results['targets']['reproduce minutes <= 90']['value']:.1f} min.", ""]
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
