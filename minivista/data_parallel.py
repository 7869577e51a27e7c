"""Data-parallel training with torchrun: processes, shards of the global batch, PyTorch's DDP.

    torchrun --nproc_per_node=2 -m minivista train --scale small     # 2 processes, gloo on a CPU
    torchrun --nproc_per_node=8 -m minivista train --scale paper --device cuda   # NCCL, one GPU each

A step's global batch (the presets' `content_batch`, `motion_batch`, ...) is cut into
`shards = processes x micro_batches` equal parts. Each process computes the losses of its own
parts in turn, backpropagates each divided by `micro_batches`, and `DistributedDataParallel`
averages the gradients over the processes during the last part's backward pass; so the update is
the gradient of the mean loss over all parts, whatever the split:

    g = (1 / N) sum_{r < N} (1 / M) sum_{m < M} grad L_(r M + m)             N processes, M micro-batches

which makes one process with M = N micro-batches the same run as N processes: the equivalence the
tests check. A shard draws its clips, crops, noise and condition dropout from seeds of (seed, step,
shard), so each process draws its own, and a run resumed on another number of processes (same
global batch) reads the same seeds for the same shard count. What a whole step decides (pass 3 or
not, a crop length) is drawn from (seed, step) alone, so every shard agrees on it. With one shard
(one process, one micro-batch) the seeds are those of the single-process runs before this module.

Only rank 0 writes checkpoints, logs and progress bars; the other ranks wait at a barrier where
rank 0 builds what every rank reads (the world, renders, features, tokens, the training classifier).
The frozen parts (ViViT and the text encoder, whose outputs are cached before training, and the
evaluators) never enter DDP; parameters without gradients get no hooks.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from datetime import timedelta

import numpy as np
import torch
import torch.distributed as dist
from torch import nn

# How long a rank waits at a barrier for rank 0 (building renders or features can take hours at
# the paper scale); $MINIVISTA_BARRIER_MINUTES overrides it.
BARRIER_MINUTES = 360


@dataclass(frozen=True)
class Shard:
    index: int                         # which part of the step's global batch, 0 <= index < count
    count: int                         # parts the global batch is cut into: processes x micro-batches

    def size(self, global_batch: int, name: str = "batch") -> int:
        """This shard's share of a global batch; the batch must split evenly."""
        if global_batch % self.count:
            raise ValueError(f"the global {name} of {global_batch} does not split into {self.count} equal parts "
                             "(processes x micro-batches): choose a number of processes that divides it")
        return global_batch // self.count

    def numpy_rng(self, seed: int, step: int) -> np.random.Generator:
        """The shard's generator of clips and crops at `step`; one shard keeps the single-process seed."""
        return np.random.default_rng([seed, step] if self.count == 1 else [seed, step, self.index, self.count])

    def torch_seed(self, seed: int, step: int) -> int:
        """The shard's seed of torch's noise and dropout at `step`; one shard keeps the single-process seed."""
        if self.count == 1:
            return seed * 1_000_003 + step
        return int(np.random.SeedSequence([seed, step, self.index, self.count]).generate_state(1)[0])


@dataclass(frozen=True)
class Processes:
    rank: int = 0                      # this process, 0 <= rank < world_size (torchrun's RANK)
    world_size: int = 1                # processes training together (torchrun's WORLD_SIZE)
    local_rank: int = 0                # this process on its node: its GPU (torchrun's LOCAL_RANK)
    micro_batches: int = 1             # parts each process computes in turn before the update (gradient accumulation)

    def __post_init__(self):
        if self.world_size < 1 or self.micro_batches < 1 or not 0 <= self.rank < self.world_size:
            raise ValueError(f"rank {self.rank} of {self.world_size} processes with {self.micro_batches} micro-batches is not a split")

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    def shards(self) -> list[Shard]:
        """This process's parts of every step's global batch, in the order it computes them."""
        count = self.world_size * self.micro_batches
        return [Shard(self.rank * self.micro_batches + m, count) for m in range(self.micro_batches)]

    # -----------------------------------------------------------------------------------------

    def barrier(self) -> None:
        if self.distributed:
            dist.barrier()

    @contextlib.contextmanager
    def main_first(self):
        """Rank 0 runs the block first (building what is missing) while the others wait; then they run
        it (and only load)."""
        if not self.is_main:
            self.barrier()
        yield
        if self.is_main:
            self.barrier()

    def all_finite(self, value: torch.Tensor) -> bool:
        """Whether `value` is finite on every process: they must agree to skip a step, or DDP's
        gradient averaging would wait for a rank that skipped it."""
        finite = torch.isfinite(value.detach()).all().float().reshape(1)
        if self.distributed:
            dist.all_reduce(finite, op=dist.ReduceOp.MIN)
        return bool(finite.item())

    def mean(self, values: torch.Tensor) -> torch.Tensor:
        """The mean of `values` over the processes (the logged losses of a step's whole batch)."""
        if self.distributed:
            values = values.clone()
            dist.all_reduce(values)
            values /= self.world_size
        return values

    def average_gradients(self, parameters) -> None:
        """Average gradients over the processes by hand, for a second network outside DDP (Stage 1's
        critic, whose graph the generator's backward pass also reaches)."""
        if not self.distributed:
            return
        grads = [p.grad for p in parameters if p.grad is not None]
        flat = torch.cat([g.reshape(-1) for g in grads])
        dist.all_reduce(flat)
        flat /= self.world_size
        offset = 0
        for grad in grads:
            grad.copy_(flat[offset:offset + grad.numel()].view_as(grad))
            offset += grad.numel()


SINGLE = Processes()


def from_environment(device: str = "cpu", micro_batches: int = 1) -> tuple[Processes, str]:
    """This process's place among torchrun's processes and its device, the process group started
    (gloo on a CPU, NCCL on CUDA, one GPU per local rank); without torchrun, one process."""
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    if world_size == 1:
        return Processes(micro_batches=micro_batches), device
    rank, local_rank = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise RuntimeError("--device cuda was asked for but CUDA is not available; use --device cpu (gloo)")
        if local_rank >= torch.cuda.device_count():
            raise RuntimeError(f"local rank {local_rank} has no GPU of its own ({torch.cuda.device_count()} visible): "
                               "start at most that many processes per node")
        device = f"cuda:{local_rank}"
        torch.cuda.set_device(local_rank)
    if not dist.is_initialized():
        minutes = float(os.environ.get("MINIVISTA_BARRIER_MINUTES", BARRIER_MINUTES))
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo", timeout=timedelta(minutes=minutes))
    return Processes(rank, world_size, local_rank, micro_batches), device


def finish(processes: Processes) -> None:
    """Leave the process group (at the end of a command)."""
    if processes.distributed and dist.is_initialized():
        dist.destroy_process_group()


class StepModule(nn.Module):
    """The model with a step's loss as its forward pass: DDP averages the gradients of what runs
    through its forward, and a stage's step calls many of the model's methods, not one forward."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, step_fn, index: int, fraction: float, shard: Shard) -> dict:
        return step_fn(index, fraction, shard)


def wrap(model: nn.Module, processes: Processes, device: torch.device) -> nn.Module:
    """DDP around the model's step. `find_unused_parameters`: a step leaves parts unused (pass 3 in
    half the steps, the style pathway in the content-first steps), which DDP must mark done."""
    return nn.parallel.DistributedDataParallel(StepModule(model), device_ids=[device.index] if device.type == "cuda" else None,
                                               find_unused_parameters=True)
