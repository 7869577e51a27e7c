"""A few steps of Stage 1 and Stage 2 through their real training functions, on small made-up data:
run by tests/test_data_parallel.py under torchrun (or as one process) to compare data-parallel runs.

    python -m torch.distributed.run --standalone --nproc_per_node=2 tests/distributed_worker.py --out DIR
    python tests/distributed_worker.py --out DIR --micro-batches 2        # the same global batch, one process

Each process writes what it trained to DIR/weights-rank{R}.pt (both stages' weights and histories,
steps skipped, and how many checkpoint files it wrote).
--no-average replaces DDP by a plain call, so that each process keeps the gradient of its own shard:
the negative control that shows the comparison can fail.
"""

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from helpers import DUALAE, VISTA_CONFIG, classifier, clips  # noqa: E402

from minivista import data_parallel, training, vista_training  # noqa: E402
from minivista.dualae import DualAE, DualAEConfig  # noqa: E402
from minivista.dualae_training import STAGE1_PRESETS, Stage1Data, TrainingClip, train_dualae  # noqa: E402
from minivista.motion import Normalizer  # noqa: E402
from minivista.tokens import TokenData  # noqa: E402
from minivista.vista_training import STAGE2_PRESETS, train_vista  # noqa: E402

STEPS = 4
# The ci presets' batches (8 a step) and learning rates, in fp32 so that only the order of the
# gradient sums differs between the runs compared; every phase within 4 steps.
STAGE1 = replace(STAGE1_PRESETS["ci"], dualae=DualAEConfig(width=32, latent_dim=16, video_width=32, style_token_dim=24,
                                                            adversarial_from=0.25, cycle_from=0.5),
                 train=replace(STAGE1_PRESETS["ci"].train, steps=STEPS, precision="fp32", checkpoint_every=2),
                 crop_frames=(16, 24))
STAGE2 = replace(STAGE2_PRESETS["ci"], vista=VISTA_CONFIG, content_first_steps=2, cycle_probability=1.0,
                 train=replace(STAGE2_PRESETS["ci"].train, steps=STEPS, precision="fp32", checkpoint_every=2))


def stage1_data(seed=0) -> Stage1Data:
    rng = np.random.default_rng(seed)

    def made(count, with_video):  # paired clips carry the ci preset's two randomised filmings too
        return [TrainingClip(f"{'s' if with_video else 'c'}{k}", rng.standard_normal((48, 67)).astype(np.float32),
                             rng.standard_normal((2, 12, 8)).astype(np.float32) if with_video else None, k % 3,
                             rng.standard_normal((STAGE1.randomised_copies, 2, 12, 8)).astype(np.float32) if with_video else None)
                for k in range(count)]
    normalizer = Normalizer(np.zeros(67, np.float32), np.ones(67, np.float32))
    return Stage1Data(normalizer, ["A", "B", "C"], {"train": made(12, False)}, {"train": made(12, True)})


def token_data() -> TokenData:
    normalizer = Normalizer(np.zeros(67, np.float32), np.ones(67, np.float32))
    return TokenData(normalizer, ["A", "B", "C"], np.zeros(16, np.float32), np.ones(16, np.float32),
                     {"train": clips(12, seed=3, style=False)}, {"train": clips(12, seed=4)})


def nan_on(rank: int, call: int):
    """cross_batch_step whose `call`-th call on process `rank` returns a NaN loss (a diverged shard)."""
    calls = []
    original = vista_training.cross_batch_step

    def step(*args, **kwargs):
        losses = original(*args, **kwargs)
        calls.append(1)
        if data_parallel_rank() == rank and len(calls) == call:
            losses["total"] = losses["total"] * float("nan")
        return losses
    return step


def data_parallel_rank() -> int:
    return torch.distributed.get_rank() if torch.distributed.is_initialized() else 0


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--micro-batches", type=int, default=1)
    parser.add_argument("--until", type=int, default=None, help="stop Stage 2 at this step (to resume later)")
    parser.add_argument("--stages", default="12")
    parser.add_argument("--no-average", action="store_true")
    parser.add_argument("--nan-on-rank", type=int, default=None, help="Stage 2's second step diverges on this process")
    args = parser.parse_args()
    torch.set_num_threads(1)
    processes, device = data_parallel.from_environment("cpu", args.micro_batches)
    if args.no_average:
        training.wrap = lambda model, processes, device: data_parallel.StepModule(model)
    if args.nan_on_rank is not None:
        vista_training.cross_batch_step = nan_on(args.nan_on_rank, call=2)
    writes = []
    save = training.atomic_torch_save
    training.atomic_torch_save = lambda path, state: (writes.append(str(path)), save(path, state))
    result = {}
    if "1" in args.stages:
        trainer = train_dualae(STAGE1, stage1_data(), args.out / "stage1", "made-up", processes=processes)
        result["stage1"], result["stage1_skipped"] = trainer.model.state_dict(), trainer.skipped
        result["stage1_history"] = trainer.history
    if "2" in args.stages:
        torch.manual_seed(0)
        dualae = DualAE(DUALAE)
        trainer, _ = train_vista(STAGE2, dualae, token_data(), classifier(), args.out / "stage2", Path("made-up"),
                                 until=args.until, processes=processes)
        result["stage2"], result["stage2_skipped"] = trainer.model.state_dict(), trainer.skipped
        result["stage2_history"] = trainer.history
    result["checkpoint_writes"] = writes
    torch.save(result, args.out / f"weights-rank{processes.rank}.pt")
    data_parallel.finish(processes)


if __name__ == "__main__":
    main()
