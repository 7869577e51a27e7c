"""The baselines' training and sampling time: a few steps of each stage on the scale's real batches, projected to the preset.

    python benchmarks/bench_baselines.py --scale small [--steps 20] [--threads 1] [--method smoodi|lora-mdm]

Each baseline trains `--steps` prior steps and as many adaptor steps into a temporary folder, by
the same code that trains the preset (baselines/), and the seconds per step of each stage are
projected to the preset's step counts; then one evaluation setting (96 transfer prompts at the
method's own guidance) is sampled once. `--threads 1` is what each of `reproduce`'s two worker
processes gets. Budget (issue 19): each baseline trains within 15 minutes at the small scale.
Last line per method: <method> projected_training_min=<x> sampling_s_per_setting=<x>
"""

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import torch

from minivista import pipeline
from minivista.config import get_scale
from minivista.evaluation_protocol import sample_motions


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--scale", default="small")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's own choice)")
    parser.add_argument("--method", choices=("smoodi", "lora-mdm"), action="append", default=None)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    scale = get_scale(args.scale, 0)
    print(scale.describe(), f"threads={torch.get_num_threads()}")
    dualae, features = pipeline.dualae(scale, args.device, progress=True)
    encoder = pipeline.text_encoder(scale)
    data = pipeline.tokens(scale, dualae, features, encoder)
    setting = pipeline.settings(scale, data)["transfer"]
    evaluation = pipeline.evaluation_config(scale)
    for method in args.method or ("smoodi", "lora-mdm"):
        preset = pipeline.baseline_config(scale, method)
        short = replace(preset, prior_train=replace(preset.prior_train, steps=args.steps),
                        adaptor_train=replace(preset.adaptor_train, steps=args.steps))
        with tempfile.TemporaryDirectory() as folder:
            if method == "smoodi":
                from minivista.baselines.smoodi import train_smoodi
                model, report = train_smoodi(short, dualae, data, features, Path(folder), Path(folder) / "stage1.pt",
                                             device=args.device)
            else:
                from minivista.baselines.lora_mdm import train_lora_mdm
                model, report = train_lora_mdm(short, data, features, encoder, pipeline.artifact_dir(scale) / "text",
                                               Path(folder), device=args.device)
        prior_step, adaptor_step = report["prior_seconds"] / args.steps, report["adaptor_seconds"] / args.steps
        projected = prior_step * preset.prior_train.steps + adaptor_step * preset.adaptor_train.steps
        start = time.perf_counter()
        sample_motions(model, setting, pipeline.baseline_guidance(method), encoder, evaluation, seed=0)
        sampling = time.perf_counter() - start
        print(f"{method}: prior {1000 * prior_step:.0f} ms/step x {preset.prior_train.steps}, adaptor {1000 * adaptor_step:.0f} "
              f"ms/step x {preset.adaptor_train.steps}; {len(setting.texts)} transfer prompts sampled in {sampling:.1f} s; "
              f"trainable adaptor parameters {report['trainable_adaptor_parameters']}, frozen {report['frozen_parameters']}")
        print(f"{method} projected_training_min={projected / 60:.1f} sampling_s_per_setting={sampling:.1f}")


if __name__ == "__main__":
    main()
