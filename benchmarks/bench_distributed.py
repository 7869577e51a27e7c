"""Stage 2 steps per second: one process of 2 threads against torchrun's two processes of 1 thread each.

    python benchmarks/bench_distributed.py [--scale small] [--steps 24] [--warmup 4]

Both runs call `vista_training.train_vista` on the scale's preset (model, batches of 16 + 16 a step,
every step the three passes with the cycle half the time) with the same global batch: two processes
take 8 + 8 each and DDP (gloo) averages their gradients. The data are made-up tokens with the
scale's shapes (the DualAE's latent and token sizes, 384-d text, 10 to 49 tokens a clip), so no
artifact is needed; a step's cost does not depend on their values. Time is read between the starts
of the steps after `--warmup` on rank 0. It says how this code scales over two cores, not how a GPU
cluster would. Run it alone: another job on the cores changes both figures.
Last line: one_process_steps_per_s=<x> two_processes_steps_per_s=<y> ratio=<y/x>
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from minivista import data_parallel, pipeline, vista_training
from minivista.config import get_scale
from minivista.dualae import DualAE
from minivista.motion import Normalizer
from minivista.style_feature_classifier import StyleClassifier, StyleClassifierConfig
from minivista.tokens import TokenClip, TokenData
from minivista.training import resolve_precision

STYLES = 10
TEXT_DIM = 384  # MiniLM's width, the small preset's text encoder


def made_up_tokens(latent_dim: int, count: int = 96, seed: int = 0) -> TokenData:
    rng = np.random.default_rng(seed)

    def clip(k: int, styled: bool) -> TokenClip:
        length = int(rng.integers(10, 50))
        return TokenClip(f"{'s' if styled else 'c'}{k}", rng.standard_normal((length, latent_dim)).astype(np.float32),
                         rng.standard_normal((4 * length, 67)).astype(np.float32), ["a caption"],
                         rng.standard_normal((2, TEXT_DIM)).astype(np.float32), k % STYLES if styled else -1,
                         rng.standard_normal(2 * latent_dim).astype(np.float32) if styled else None)
    normalizer = Normalizer(np.zeros(67, np.float32), np.ones(67, np.float32))
    return TokenData(normalizer, [f"style{k}" for k in range(STYLES)], np.zeros(latent_dim, np.float32),
                     np.ones(latent_dim, np.float32), {"train": [clip(k, False) for k in range(count)]},
                     {"train": [clip(k, True) for k in range(count)]})


def worker(args) -> None:
    """One run of train_vista under torchrun or alone; rank 0 prints its steps per second as JSON."""
    torch.set_num_threads(args.threads)
    processes, device = data_parallel.from_environment("cpu")
    scale = get_scale(args.scale, 0)
    config = pipeline.stage2_config(scale)
    config = replace(config, content_first_steps=0, train=replace(config.train, steps=args.steps, checkpoint_every=10 ** 9))
    dualae_config = replace(pipeline.stage1_config(scale).dualae, num_styles=STYLES)
    torch.manual_seed(0)
    dualae = DualAE(dualae_config).requires_grad_(False)
    classifier = StyleClassifier(StyleClassifierConfig(num_styles=STYLES)).requires_grad_(False)
    starts = []
    step = vista_training.cross_batch_step

    def timed_step(*arguments, **keywords):
        starts.append(time.perf_counter())
        return step(*arguments, **keywords)
    vista_training.cross_batch_step = timed_step
    with tempfile.TemporaryDirectory() as folder:
        vista_training.train_vista(config, dualae, made_up_tokens(dualae_config.latent_dim), classifier, Path(folder),
                                   Path("made-up"), processes=processes)
        processes.barrier()  # rank 0's last write done before the folder goes
    if processes.is_main:
        timed = starts[args.warmup:]
        print(json.dumps({"steps_per_s": (len(timed) - 1) / (timed[-1] - timed[0]), "processes": processes.world_size,
                          "threads": torch.get_num_threads(), "precision": resolve_precision(config.train.precision, torch.device(device))}))
    data_parallel.finish(processes)


def launch(command: list[str], threads: int) -> dict:
    environment = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    done = subprocess.run(command, capture_output=True, text=True, env=environment)
    if done.returncode:
        raise SystemExit(done.stderr[-3000:])
    return json.loads([line for line in done.stdout.splitlines() if line.startswith("{")][-1])


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--scale", default="small")
    parser.add_argument("--steps", type=int, default=24)
    parser.add_argument("--warmup", type=int, default=4, help="steps left out of the timing")
    parser.add_argument("--threads", type=int, default=2, help="(worker) torch threads")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        return worker(args)
    common = [str(Path(__file__).resolve()), "--worker", "--scale", args.scale, "--steps", str(args.steps),
              "--warmup", str(args.warmup)]
    one = launch([sys.executable, *common, "--threads", "2"], threads=2)
    two = launch([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", *common,
                  "--threads", "1"], threads=1)
    print(f"Stage 2 at {args.scale}, {one['precision']}, global batch as the preset's: one process x {one['threads']} threads "
          f"{one['steps_per_s']:.3f} steps/s; two processes x {two['threads']} thread {two['steps_per_s']:.3f} steps/s")
    print(f"one_process_steps_per_s={one['steps_per_s']:.3f} two_processes_steps_per_s={two['steps_per_s']:.3f} "
          f"ratio={two['steps_per_s'] / one['steps_per_s']:.2f}")


if __name__ == "__main__":
    main()
