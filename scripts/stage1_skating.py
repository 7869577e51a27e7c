"""Foot skating that Stage 1 itself adds: held-out clips encoded and decoded by a DualAE, no Stage 2.

    python scripts/stage1_skating.py --scale small [--stage1 full|short] [--out FILE.json]

Stage 2 generates DualAE latents and the DualAE's decoder turns them into motion, so whatever the
decoder does to the feet, every generated motion carries. This script measures it apart from any
generator: each held-out clip of the content and style sets (their test splits) goes through the
motion encoder and the decoder, and the foot skating ratio of the reconstruction is printed beside
the ground truth's, for all clips and, in the style set, split into running and other gaits (docs/course.md reads it).
`--stage1 full` is the scale's default Stage 1, `--stage1 short` the cold start's shorter run
(`pipeline.COLD_STAGE1_STEPS`); either must be trained already.
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from minivista import pipeline
from minivista.atomic_io import atomic_write_json
from minivista.config import get_scale
from minivista.metrics import foot_skating_ratio, mpjpe
from minivista.sampling import features_to_motion
from minivista.skating import running_split


@torch.no_grad()
def reconstruction_skating(dualae, clips, normalizer) -> dict:
    """Skating of the truths and of their reconstructions (all, running, other) and the reconstructions' MPJPE (cm)."""
    truth, decoded, errors = [], [], []
    for clip in clips:
        motion = torch.as_tensor(clip.motion, dtype=torch.float32)[None]              # (1, 4L, 67)
        joints = features_to_motion(motion[0], normalizer)                            # (4L, 22, 3) metres
        rebuilt = features_to_motion(dualae.decode(dualae.encode_motion(motion))[0, : motion.shape[1]], normalizer)
        truth.append(foot_skating_ratio(joints))
        decoded.append(foot_skating_ratio(rebuilt))
        errors.append(100 * float(mpjpe(rebuilt, joints)))
    codes = [clip.meta.get("content_code") for clip in clips]   # the style set's gait codes; the content set has none

    def summary(skating: list) -> dict:
        return running_split(np.array(skating), codes) if all(codes) else {"all": float(np.mean(skating))}
    return {"clips": len(clips), "ground_truth": summary(truth), "reconstructed": summary(decoded),
            "mpjpe_cm": float(np.mean(errors))}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scale", default="small")
    parser.add_argument("--stage1", choices=("full", "short"), default="full")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    scale = get_scale(args.scale, 0)
    if args.stage1 == "full":
        checkpoint = pipeline.dualae_run_dir(scale) / "checkpoint.pt"
    elif scale.name in pipeline.COLD_STAGE1_STEPS:
        config, name = pipeline.shortened_stage1_config(scale, pipeline.COLD_STAGE1_STEPS[scale.name])
        checkpoint = pipeline.dualae_run_dir(scale, name, config) / "checkpoint.pt"
    else:
        raise SystemExit(f"error: the {scale.name} scale has no shorter Stage 1 (pipeline.COLD_STAGE1_STEPS): use --stage1 full")
    if pipeline.finished_state(checkpoint, mmap=True) is None:
        raise SystemExit(f"error: Stage 1 checkpoint {checkpoint} is missing or unfinished: train it first "
                         f"(python -m minivista train-dualae --scale {scale.name}, or notebook 04 for the shorter run)")
    start = time.perf_counter()
    dualae, features = pipeline.dualae(scale, checkpoint=checkpoint)                   # loaded once: its tokens and clips too
    data = pipeline.tokens(scale, dualae, features, pipeline.text_encoder(scale))
    dualae.eval()
    report = {"scale": scale.name, "stage1": args.stage1, "stage1_checkpoint": str(checkpoint), "date": time.strftime("%Y-%m-%d"),
              "content test": reconstruction_skating(dualae, data.content["test"], data.normalizer),
              "style test": reconstruction_skating(dualae, data.style["test"], data.normalizer)}
    report["seconds"] = round(time.perf_counter() - start, 1)
    if args.out:
        atomic_write_json(args.out, report)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
