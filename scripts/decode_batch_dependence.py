"""How much a sampled motion depended on the other prompts of its batch through the decoder.

    python scripts/decode_batch_dependence.py --scale small [--replications 1] [--out FILE.json]

Until 2026-12-25 `VISTA.generate` decoded the padded token batch of a setting at once. The DualAE
decoder's convolutions see about 100 frames (dualae_training.py), so a motion's last frames also
read the tokens past its end: the mean token where a shorter prompt is padded to the batch's
longest. Stage 1 decoded every crop alone, and now `generate` does too (`DualAE.decode_each`).
This script samples each setting of the evaluation (2-way, s = 4.5, the default run) once, keeps
the sampled tokens, decodes each motion both ways (alone at its own length, as `generate` does,
and in its padded batch, as it did) and prints how far the joints move and the setting's metrics
scored both ways, on the same tokens.
"""

import argparse
from pathlib import Path

import numpy as np
import torch

from minivista import pipeline, reproduce
from minivista.atomic_io import atomic_write_json
from minivista.config import get_scale
from minivista.evaluation_protocol import sample_motions, score, setting_guidance
from minivista.guidance import Guidance
from minivista.training import resolve_precision
from minivista.vista_training import load_vista

TAIL_FRAMES = 16


def joint_distance_cm(model, first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
    """Per-frame mean joint distance (T,) in cm between two (T, 67) normalised feature tensors."""
    joints = model.dualae.to_joints(torch.stack([first, second]).float())    # (2, T, 22, 3)
    return 100 * (joints[0] - joints[1]).norm(dim=-1).mean(-1)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--scale", default="small")
    parser.add_argument("--replications", type=int, default=1)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    scale = get_scale(args.scale, 0)
    data, settings = reproduce.data_and_settings(scale, "VISTA", "cpu")
    evaluators, text_encoder = reproduce.process_evaluators(scale, "cpu"), reproduce.process_text_encoder(scale)
    config = pipeline.evaluation_config(scale)
    model = load_vista(reproduce.run_plan(scale)["VISTA"].folder / "checkpoint.pt", "cpu")
    sample_tokens, recorded = model.sample_tokens, []

    def sample_and_record(*arguments, **keywords):
        tokens = sample_tokens(*arguments, **keywords)                       # (B, L, C), the padded batch
        recorded.append(tokens)
        return tokens
    model.sample_tokens = sample_and_record
    autocast = torch.autocast("cpu", dtype=torch.bfloat16, enabled=resolve_precision(config.precision, torch.device("cpu")) == "bf16")
    report = {"scale": scale.name, "guidance": "2way 4.5", "tail_frames": TAIL_FRAMES, "settings": {}}
    for name in ("styled", "transfer", "base"):
        setting, guidance = settings[name], setting_guidance(name, Guidance("2way", 4.5))
        for replication in range(args.replications):
            seed = scale.seed + 1000 * replication
            alone = sample_motions(model, setting, guidance, text_encoder, config, seed)   # each decoded alone
            tokens = recorded.pop()
            with torch.no_grad(), autocast:
                in_batch = [motion[: len(m)].float().cpu() for motion, m in zip(model.decode(tokens), alone)]
            with torch.no_grad():
                distances = [joint_distance_cm(model, a, b) for a, b in zip(in_batch, alone)]
            whole = np.array([float(d.mean()) for d in distances])
            tail = np.array([float(d[-TAIL_FRAMES:].mean()) for d in distances])
            scores = {way: score(motions, setting, evaluators, text_encoder, data, config.group, scale.seed + replication)
                      for way, motions in (("in batch", in_batch), ("alone", alone))}
            summary = {way: {"sra": s["sra"]["top1"] if "sra" in s else None, "rp3": s["r_precision"][2], "fid": s["fid"],
                             "skating": s["skating"]} for way, s in scores.items()}
            entry = {"motions": len(in_batch), "unchanged": int((whole == 0).sum()),
                     "whole_cm": {"median": float(np.median(whole)), "max": float(whole.max())},
                     "tail_cm": {"median": float(np.median(tail)), "max": float(tail.max())}, "scores": summary}
            report["settings"].setdefault(name, []).append(entry)
            print(f"{name} #{replication}: {entry['unchanged']} of {entry['motions']} motions unchanged; joints moved "
                  f"{entry['whole_cm']['median']:.2f} cm median, {entry['whole_cm']['max']:.2f} max over a motion, "
                  f"{entry['tail_cm']['median']:.2f} / {entry['tail_cm']['max']:.2f} cm over its last {TAIL_FRAMES} frames")
            for way, s in summary.items():
                print(f"  {way:8s} " + "  ".join(f"{k} {v:.4f}" for k, v in s.items() if v is not None))
    if args.out:
        atomic_write_json(args.out, report)


if __name__ == "__main__":
    main()
