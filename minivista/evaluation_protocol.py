"""Evaluating a trained VISTA: the Table 1 and Table 2 analogues on the synthetic world.

Three settings (docs/background.md §6, the paper's Experiments), each prompting the model and scoring with
the frozen evaluators of `evaluators.py`, never with Stage 2's training classifier:

    styled    a seeded sample of the style set's test captions (every style can be drawn), each
              with the video of *another* held-out clip of its style: SRA (the reference's style)
              and FID against the style set's test motions
    transfer  the transfer set's held-out content captions with a reference video of a style: SRA,
              R-Precision, and against the world's paired ground truth (the same content performed
              in that style): transfer FID and MPJPE; foot skating
    base      a seeded sample of the content set's test captions, no style: FID against the
              content set, R-Precision

Every setting is sampled `replications` times with different seeds; a figure is the mean and the
half-width of its 95% interval. The evaluators report their own accuracy on held-out ground truth.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from .data import seeded_subset, transfer_pairs
from .evaluators import (EvaluatorConfig, classify_styles, embed_motions, load_evaluator, save_evaluator,
                         train_style_evaluator, train_text_motion, version_key)
from .guidance import Guidance
from .metrics import (diversity, fid, foot_skating_ratio, mean_interval, mm_distance, mpjpe, precision_at_ranks, r_precision,
                      retrieval_ranks, style_recognition)
from .sampling import StyleReference, features_to_motion, generate_features
from .tokens import TokenData
from .text import TextEncoder
from .training import resolve_precision


@dataclass(frozen=True)
class EvaluationConfig:
    styled_count: int = 96             # styled prompts per replication
    transfer_count: int = 96           # transfer pairs per replication
    base_count: int = 96               # content prompts per replication
    replications: int = 3              # sampling seeds per Table 1 figure of VISTA
    sweep_replications: int = 3        # sampling seeds per ablation row, Table 2 point and operating-point candidate
    group: int = 32                    # R-Precision group size
    precision: str = "auto"            # of sampling (training.py): bf16 where the chip has bf16 units; scoring is fp32
    evaluator: EvaluatorConfig = EvaluatorConfig()


EVALUATION_PRESETS = {
    "ci": EvaluationConfig(styled_count=32, transfer_count=32, base_count=32, replications=1, sweep_replications=1, group=8,
                           evaluator=EvaluatorConfig(steps=150, batch=32)),
    "small": EvaluationConfig(),
}


@dataclass
class Evaluators:
    text_motion: object
    style: object
    report: dict


# ---------------------------------------------------------------------------------------------
# The evaluators, trained once on ground truth
# ---------------------------------------------------------------------------------------------

def evaluators_for(data: TokenData, config: EvaluatorConfig, folder: Path, seed: int = 0, device: str = "cpu") -> Evaluators:
    """Train (or load from `folder`) the evaluators on the ground truth of `data`; report their own held-out accuracy."""
    config = EvaluatorConfig(**{**asdict(config), "text_dim": data.content["train"][0].text.shape[1],
                                "num_styles": len(data.styles)})
    folder = Path(folder)
    content, style = data.content, data.style
    text_path = folder / f"text_motion-{version_key('text_motion', config, [c.id for c in content['train']], seed)}.pt"
    style_path = folder / f"style-{version_key('style', config, [c.id for c in style['train']], seed)}.pt"
    if text_path.exists():
        text_motion, text_report = load_evaluator(text_path, "text_motion")
    else:
        text_motion = train_text_motion([c.motion for c in content["train"]], [c.text for c in content["train"]], config,
                                        seed, device)
        test = content["test"]
        text_embedding = text_motion.embed_text(torch.from_numpy(np.stack([c.text[0] for c in test])).to(device)).cpu().numpy()
        motion_embedding = embed_motions(text_motion, [c.motion for c in test], device=device)
        text_report = {"ground_truth_r_precision": r_precision(text_embedding, motion_embedding, min(len(test), 32)).tolist(),
                       "clips": len(test)}
        save_evaluator(text_path, text_motion, "text_motion", text_report)
    if style_path.exists():
        style_model, style_report = load_evaluator(style_path, "style")
    else:
        style_model = train_style_evaluator([c.motion for c in style["train"]], [c.style for c in style["train"]], config,
                                            seed, device)
        predicted = classify_styles(style_model, [c.motion for c in style["test"]], device=device)
        sra = style_recognition(predicted, np.array([c.style for c in style["test"]]), data.styles)
        style_report = {"ground_truth_sra": sra["top1"], "per_style": sra["per_style"], "clips": len(style["test"])}
        save_evaluator(style_path, style_model, "style", style_report)
    return Evaluators(text_motion.to(device), style_model.to(device), {"text_motion": text_report, "style": style_report})


# ---------------------------------------------------------------------------------------------
# Prompts of each setting
# ---------------------------------------------------------------------------------------------

@dataclass
class Setting:
    texts: list[str]
    references: list[StyleReference | None]
    frames: list[int]
    style_labels: np.ndarray | None        # the reference's style per prompt (None: no style)
    real_motions: list[np.ndarray]         # normalised features of the ground truth to compare with
    truth_joints: list[np.ndarray] | None  # paired true motion (transfer only)
    prompt_motions: list[np.ndarray]       # each prompt's own ground-truth features (the GT row scores these)


def clip_frames(length: int) -> int:
    return min(length // 4 * 4, 196)


def settings_for(data: TokenData, config: EvaluationConfig, features: dict, transfer_set: Path, seed: int = 0) -> dict[str, Setting]:
    """The four settings' prompts, references (from the style set's cached video `features`) and truths;
    the transfer settings read the world's paired transfer set (the folder `transfer_set`)."""
    by_style: dict[int, list] = {}
    for clip in data.style["test"]:
        by_style.setdefault(clip.style, []).append(clip)

    def reference(style_index: int, avoid: str | None, k: int) -> StyleReference:
        candidates = [c for c in by_style[style_index] if c.id != avoid] or by_style[style_index]
        clip = candidates[k % len(candidates)]
        return StyleReference(data.styles[style_index], clip.id, features[clip.id])

    # Seeded samples of the held-out splits: every style (and action) can be drawn, not just the
    # ones that happen to come first in the split's order.
    styled_clips = seeded_subset(data.style["test"], config.styled_count, seed)
    styled = Setting([c.captions[0] for c in styled_clips], [reference(c.style, c.id, k) for k, c in enumerate(styled_clips)],
                     [clip_frames(len(c.motion)) for c in styled_clips], np.array([c.style for c in styled_clips]),
                     [c.motion for c in data.style["test"]], None, [c.motion for c in styled_clips])
    # The transfer set is never trained on. Its test sources are the transfer setting; its val
    # sources (every fifth, data_synth/world.py) are transfer_val, where an operating point is chosen.
    def transfer_setting(split):
        transfer, pairs = transfer_pairs(transfer_set, split, tuple(data.styles))
        pairs = [p for p in pairs if data.styles.index(p[1].style) in by_style]
        pairs = seeded_subset(pairs, config.transfer_count, seed)  # the list is ordered source by source
        truths = [data.normalizer.normalize(truth.features).astype(np.float32) for _, truth in pairs]
        return Setting([source.captions[0].text for source, _ in pairs],
                       [reference(data.styles.index(truth.style), None, k) for k, (_, truth) in enumerate(pairs)],
                       [clip_frames(len(truth.features)) for _, truth in pairs],
                       np.array([data.styles.index(truth.style) for _, truth in pairs]),
                       truths, [transfer.joints(truth.id) for _, truth in pairs], truths)
    base_clips = seeded_subset(data.content["test"], config.base_count, seed)
    base = Setting([c.captions[0] for c in base_clips], [None] * len(base_clips), [clip_frames(len(c.motion)) for c in base_clips],
                   None, [c.motion for c in data.content["test"]], None, [c.motion for c in base_clips])
    return {"styled": styled, "transfer": transfer_setting("test"), "base": base, "transfer_val": transfer_setting("val")}


# ---------------------------------------------------------------------------------------------
# Scoring
# ---------------------------------------------------------------------------------------------

def score(generated: list[torch.Tensor], setting: Setting, evaluators: Evaluators, text_encoder: TextEncoder, data: TokenData,
          group: int, seed: int) -> dict:
    """Every metric that applies to one sampled setting (R-Precision needs at least `group` prompts)."""
    motions = [g.numpy() for g in generated]
    embeddings = embed_motions(evaluators.text_motion, motions)
    real = embed_motions(evaluators.text_motion, setting.real_motions)
    text = evaluators.text_motion.embed_text(text_encoder.encode(setting.texts)).numpy()
    rng = np.random.default_rng(seed)
    out = {"fid": fid(embeddings, real), "diversity": diversity(embeddings, rng=rng), "mm_dist": mm_distance(text, embeddings)}
    ranks = retrieval_ranks(text, embeddings, group, rng=rng) if len(motions) >= group else None
    if ranks is not None:
        out["r_precision"] = precision_at_ranks(ranks).tolist()
    if setting.style_labels is not None:
        predicted = classify_styles(evaluators.style, motions)
        out["sra"] = style_recognition(predicted, setting.style_labels, data.styles)
        if ranks is not None:
            # Content and style of the same motion at once: its style recognised and its caption in the top 3.
            both = (predicted == setting.style_labels) & (ranks >= 0) & (ranks < 3)
            out["joint"] = float(both[ranks >= 0].mean())
    joints = [features_to_motion(g, data.normalizer) for g in generated]
    out["skating"] = float(np.mean([foot_skating_ratio(j) for j in joints]))
    if setting.truth_joints is not None:
        out["mpjpe_cm"] = 100 * float(np.mean([mpjpe(j, t) for j, t in zip(joints, setting.truth_joints)]))
    return out


def ground_truth_scores(settings: dict[str, Setting], evaluators: Evaluators, text_encoder: TextEncoder, data: TokenData,
                        group: int) -> dict:
    """The same metrics on each prompt's own held-out ground truth: the floor every model is read
    against. `fid_split_half` is FID between two random halves of the setting's real motions: what
    FID reads between two samples of one distribution at this sample size, the floor of FID."""
    scores = {}
    for name, setting in settings.items():
        scores[name] = summarise([score([torch.from_numpy(m) for m in setting.prompt_motions], setting, evaluators, text_encoder,
                                        data, group, seed=0)])
        real = embed_motions(evaluators.text_motion, setting.real_motions)
        halves = np.array_split(np.random.default_rng(0).permutation(len(real)), 2)
        scores[name]["fid_split_half"] = fid(real[halves[0]], real[halves[1]])
    return scores


def setting_guidance(name: str, guidance: Guidance) -> Guidance:
    """The guidance a setting is sampled with: base has no style, so 3-way's style term is zero and
    it is 2-way at s_text (the same samples, two branches instead of three)."""
    return Guidance("2way", guidance.s_text) if name == "base" and guidance.mode.startswith("3way") else guidance


def sample_setting(model, setting: Setting, guidance: Guidance, evaluators: Evaluators, text_encoder: TextEncoder,
                   data: TokenData, config: EvaluationConfig, seed: int, replication: int) -> dict:
    """One replication of one setting, sampled from seed + 1000 · replication and scored: its metrics."""
    generated = sample_motions(model, setting, guidance, text_encoder, config, seed + 1000 * replication)
    return score(generated, setting, evaluators, text_encoder, data, config.group, seed + replication)


def sample_motions(model, setting: Setting, guidance: Guidance, text_encoder: TextEncoder, config: EvaluationConfig,
                   seed: int) -> list[torch.Tensor]:
    """A setting's prompts sampled once from `seed`: normalised features (4L, 67) per prompt."""
    device = next(model.parameters()).device
    # bf16 sampling is 1.6-1.8x faster on this repository's AMX CPU and moved styled SRA and FID of
    # 96 samples by at most 0.001; the evaluators then score the float32 motions.
    autocast = torch.autocast(device.type, dtype=torch.bfloat16, enabled=resolve_precision(config.precision, device) == "bf16")
    with autocast:
        return generate_features(model, text_encoder, setting.texts, setting.references, setting.frames, guidance, seed,
                                 device=str(device))


def evaluate_model(model, settings: dict[str, Setting], guidance: Guidance, evaluators: Evaluators, text_encoder: TextEncoder,
                   data: TokenData, config: EvaluationConfig, seed: int = 0, which=("styled", "transfer", "base"),
                   replications: int | None = None) -> dict:
    """{setting: {metric: (mean, half-width)}} over replications; base runs without style whatever the guidance."""
    replications = replications or config.replications
    return {name: summarise([sample_setting(model, settings[name], setting_guidance(name, guidance), evaluators, text_encoder,
                                            data, config, seed, replication) for replication in range(replications)])
            for name in which}


def summarise(runs: list[dict]) -> dict:
    """Mean and 95% half-width of each scalar metric over replications (R-Precision per k)."""
    out = {}
    for metric in runs[0]:
        if metric == "sra":
            out["sra"] = mean_interval([r["sra"]["top1"] for r in runs])
            out["sra_per_style"] = runs[0]["sra"]["per_style"]
        elif metric == "r_precision":
            out["r_precision"] = [mean_interval([r["r_precision"][k] for r in runs]) for k in range(3)]
        else:
            out[metric] = mean_interval([r[metric] for r in runs])
    return out


TABLE1_METRICS = {  # key -> (setting, metric, R-Precision's k index or None)
    "styled_sra": ("styled", "sra", None), "styled_rp3": ("styled", "r_precision", 2), "styled_fid": ("styled", "fid", None),
    "styled_skating": ("styled", "skating", None),
    "transfer_sra": ("transfer", "sra", None), "transfer_rp3": ("transfer", "r_precision", 2),
    "transfer_joint": ("transfer", "joint", None), "transfer_fid": ("transfer", "fid", None),
    "transfer_mpjpe_cm": ("transfer", "mpjpe_cm", None), "transfer_skating": ("transfer", "skating", None),
    "base_fid": ("base", "fid", None), "base_rp3": ("base", "r_precision", 2), "base_skating": ("base", "skating", None),
}


def table1_row(result: dict) -> dict:
    """The Table 1 keys from an evaluation: each mean, and beside it `<key>_interval`, the half-width
    of its 95% interval over the sampling seeds (NaN from one seed; None where a setting was not run)."""
    row = {}
    for key, (setting, metric, k) in TABLE1_METRICS.items():
        value = result.get(setting, {}).get(metric)
        if value is not None and k is not None:
            value = value[k]
        row[key], row[f"{key}_interval"] = (None, None) if value is None else value
    return row
