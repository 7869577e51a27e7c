"""Content beside style: what a stylised motion keeps of its prompt, and where the rest goes.

A style reference is a video of somebody *doing something* in a style. The style token should
carry the style and not the action; if it carries the action too, the denoiser can read the
action from the token instead of from the text, and a transfer output performs the video's
action in the video's style: a high SRA, a low R-Precision. These measurements tell the cases
apart (notebooks 07-09, `scripts/content_style.py`):

    token_probes      linear probes (train -> test clips of the style set) of the clip's style and
                      of its action (its 100STYLE content code: FW, BW, FR, BR, SW, SR, ID) from
                      the pooled video latent and from VISTA's style token
    reference_leak    the share of outputs that the text–motion evaluator places nearer the
                      reference clip's own caption than the prompt: the video's action taking over
    operating_points  SRA, R-P3, both at once and the leak over guidance settings, in transfer (the
                      content–style plane) or the styled setting, with the ground truth's point to
                      read them against
    learning_curve    the same figures (and base R-P3) for a run's snapshots along training
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from .evaluation_protocol import Evaluators, EvaluationConfig, Setting, sample_motions, score, setting_guidance
from .evaluators import embed_motions
from .guidance import Guidance
from .probes import linear_probe
from .vista_training import load_vista
from .tokens import TokenData
from .text import TextEncoder


@torch.no_grad()
def token_probes(model, data: TokenData) -> dict:
    """{representation: {label: held-out top-1}} with each label's chance (its most common test value)."""
    train, test = data.style["train"], data.style["test"]
    labels = {"style": lambda clip: data.styles[clip.style], "content_code": lambda clip: clip.meta["content_code"]}
    pooled = {split: np.stack([clip.pooled_video for clip in clips]) for split, clips in (("train", train), ("test", test))}
    tokens = {split: model.style_token(torch.from_numpy(x).to(model.latent_mean.device)).cpu().float().numpy()
              for split, x in pooled.items()}
    out = {}
    for representation, x in (("pooled_video", pooled), ("style_token", tokens)):
        out[representation] = {name: linear_probe(x["train"], [label(c) for c in train], x["test"], [label(c) for c in test])["top1"]
                               for name, label in labels.items()}
    out["chance"] = {name: max(np.unique([label(c) for c in test], return_counts=True)[1]) / len(test)
                     for name, label in labels.items()}
    return out


def reference_captions(data: TokenData) -> dict[str, str]:
    """Each style-set clip's first caption, by id: what the reference video shows being done."""
    return {clip.id: clip.captions[0] for clips in data.style.values() for clip in clips}


@torch.no_grad()
def reference_leak(motions: list[np.ndarray], setting: Setting, evaluators: Evaluators, text_encoder: TextEncoder,
                   data: TokenData) -> float:
    """Share of motions nearer, in the evaluator's space, to their reference's own caption than to their prompt."""
    captions = reference_captions(data)
    motion = embed_motions(evaluators.text_motion, motions)
    prompt = evaluators.text_motion.embed_text(text_encoder.encode(setting.texts)).numpy()
    reference = evaluators.text_motion.embed_text(text_encoder.encode([captions[r.clip_id] for r in setting.references])).numpy()
    return float((np.linalg.norm(motion - reference, axis=1) < np.linalg.norm(motion - prompt, axis=1)).mean())


def point(scores: dict, leak: float) -> dict:
    """The plane's figures of one scored sample of a styled or transfer setting (MPJPE where it has paired truth)."""
    paired = {"mpjpe_cm": scores["mpjpe_cm"]} if "mpjpe_cm" in scores else {}
    return {"sra": scores["sra"]["top1"], "rp3": scores["r_precision"][2], "joint": scores["joint"], "leak": leak,
            "skating": scores["skating"], **paired}


def ground_truth_point(setting: Setting, evaluators: Evaluators, text_encoder: TextEncoder, data: TokenData,
                       config: EvaluationConfig) -> dict:
    """The true motions' own point: transfer's true styled motions, or the styled setting's held-out clips."""
    truth = [torch.from_numpy(m) for m in setting.prompt_motions]
    scores = score(truth, setting, evaluators, text_encoder, data, config.group, seed=0)
    return point(scores, reference_leak(setting.prompt_motions, setting, evaluators, text_encoder, data))


def operating_points(model, setting: Setting, guidances: list[Guidance], evaluators: Evaluators, text_encoder: TextEncoder,
                     data: TokenData, config: EvaluationConfig, seed: int = 0) -> list[dict]:
    """The figures of one sampling seed at each guidance, in transfer or the styled setting: one point each."""
    points = []
    for guidance in guidances:
        generated = sample_motions(model, setting, guidance, text_encoder, config, seed)
        scores = score(generated, setting, evaluators, text_encoder, data, config.group, seed)
        leak = reference_leak([g.numpy() for g in generated], setting, evaluators, text_encoder, data)
        points.append({"mode": guidance.mode, "s_text": guidance.s_text, "s_style": guidance.s_style, **point(scores, leak)})
    return points


def learning_curve(snapshots: list[Path], settings: dict[str, Setting], guidance: Guidance, evaluators: Evaluators,
                   text_encoder: TextEncoder, data: TokenData, config: EvaluationConfig, seed: int = 0) -> list[dict]:
    """Base R-P3 and the transfer point of each snapshot (`training.snapshot_path`), one sampling seed."""
    curve = []
    for path in snapshots:
        model = load_vista(path)
        base = score(sample_motions(model, settings["base"], setting_guidance("base", guidance), text_encoder, config, seed),
                     settings["base"], evaluators, text_encoder, data, config.group, seed)
        transfer = operating_points(model, settings["transfer"], [guidance], evaluators, text_encoder, data, config, seed)[0]
        step = int(path.stem.split("-")[-1])
        curve.append({"step": step, "base_rp3": base["r_precision"][2], "base_skating": base["skating"], **transfer})
    return curve
