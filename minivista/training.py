"""A small training loop that every stage reuses.

    trainer = Trainer(model, TrainConfig(...), checkpoint="run/ckpt.pt", run_config={...})
    history = trainer.fit(step_fn)       # step_fn(step, progress, shard) -> {"total": loss, "name": loss, ...}

It does what every stage needs and nothing more: AdamW, gradient-norm clipping, an optional EMA of
the weights, bf16 mixed precision where the chip computes bf16 natively, a tqdm progress bar, a
loss history that notebooks plot, seeds, device placement, and atomic checkpoints (temporary
file, then rename) holding the run's config, from which `fit` resumes. Extra modules and
optimisers (a GAN's discriminator) are checkpointed alongside.
Non-finite losses skip the step and are counted, never silently trained on.

A step's global batch is cut into shards (data_parallel.py): one, the whole batch, in a lone process;
under torchrun, parts that the processes compute in turn (gradient accumulation) and DDP averages,
rank 0 alone writing. The step function is told which shard it computes.
"""

from __future__ import annotations

import contextlib
import copy
import pickle
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import torch
from torch import nn

from .atomic_io import atomic_torch_save
from .data_parallel import SINGLE, Processes, wrap


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 3000                  # optimiser steps in all
    lr: float = 2e-4                   # AdamW learning rate, cosine-decayed to 10%
    weight_decay: float = 1e-5         # AdamW weight decay (docs/background.md §5)
    betas: tuple = (0.9, 0.99)         # AdamW betas (docs/background.md §5)
    grad_clip: float = 1.0             # gradient-norm clip
    ema_decay: float | None = 0.99     # EMA of the weights; None for none
    checkpoint_every: int = 500        # steps between checkpoints (and one at the end)
    seed: int = 0                      # torch's seed for the run
    device: str = "cpu"                # "cpu" or "cuda"
    precision: str = "fp32"            # "fp32", "bf16" (autocast), or "auto": bf16 where the chip has bf16 units


def resolve_device(device: str) -> torch.device:
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise RuntimeError(f"device {device!r} was asked for but CUDA is not available; use --device cpu")
    return torch.device(device)


PRECISIONS = ("auto", "fp32", "bf16")


def native_bf16(device: torch.device) -> bool:
    """Whether the chip multiplies bf16 natively (Intel AMX or AVX512-BF16; CUDA from Ampere on).

    Elsewhere bf16 is emulated and slower than fp32, so "auto" keeps fp32 there.
    """
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    return torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported()


def resolve_precision(precision: str, device: torch.device) -> str:
    """"fp32" or "bf16" for a run. bf16 autocast runs convolutions and matrix products in bf16
    (1.6x faster for the DualAE on this repository's AMX CPU); weights, optimiser state, EMA and
    every loss stay fp32. Evaluation samples under its own `EvaluationConfig.precision` and scores in fp32."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    if precision == "auto":
        return "bf16" if native_bf16(device) else "fp32"
    return precision


class EMA:
    """θ_ema <- d θ_ema + (1 - d) θ after every step; buffers are copied."""

    def __init__(self, model: nn.Module, decay: float):
        self.decay = decay
        self.model = copy.deepcopy(model).eval().requires_grad_(False)

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        for averaged, current in zip(self.model.parameters(), model.parameters()):
            averaged.lerp_(current, 1 - self.decay)
        for averaged, current in zip(self.model.buffers(), model.buffers()):
            averaged.copy_(current)


def learning_rate_factor(step: int, steps: int, restart_at: int | None = None) -> float:
    """The learning rate at `step` over the peak: a cosine from 1 down to 0.1 at `steps`. From
    `restart_at` on (where given) a new cosine from 1 over the steps left, a warm restart
    (Loshchilov & Hutter 2017, SGDR): the steps before it keep the schedule of a run without one."""
    start = restart_at if restart_at is not None and step >= restart_at else 0
    progress = min((step - start) / max(steps - start, 1), 1.0)
    return 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * progress))


class Trainer:
    def __init__(self, model: nn.Module, config: TrainConfig, checkpoint: str | Path | None = None,
                 run_config: dict | None = None, extra_modules: dict | None = None, extra_optimizers: dict | None = None,
                 parameters=None, snapshot_every: int = 0, keep_states_at: tuple = (), processes: Processes = SINGLE,
                 restart_at: int | None = None):
        self.config = config
        self.processes = processes     # who trains together (data_parallel.SINGLE: this process alone) and how the batch splits
        self.snapshot_every = snapshot_every  # steps between kept copies of the weights (0: none), for learning curves
        self.keep_states_at = tuple(keep_states_at)  # steps whose whole state is kept (`kept_state_path`): runs start from it
        self.device = resolve_device(config.device)
        self.precision = resolve_precision(config.precision, self.device)
        torch.manual_seed(config.seed)
        self.model = model.to(self.device)
        self.extra_modules = {name: module.to(self.device) for name, module in (extra_modules or {}).items()}
        self.extra_optimizers = extra_optimizers or {}
        trainable = [p for p in (parameters if parameters is not None else model.parameters()) if p.requires_grad]
        self.optimizer = torch.optim.AdamW(trainable, lr=config.lr, betas=config.betas, weight_decay=config.weight_decay)
        self.schedule = torch.optim.lr_scheduler.LambdaLR(
            self.optimizer, lambda step: learning_rate_factor(step, config.steps, restart_at))
        self.ema = EMA(self.model, config.ema_decay) if config.ema_decay else None
        self.checkpoint = Path(checkpoint) if checkpoint else None
        self.run_config = {"train": asdict(config), "precision": self.precision, **(run_config or {})}
        self.step = 0
        self.history: list[dict] = []
        self.skipped = 0
        self.seconds = 0.0
        if self.checkpoint and self.checkpoint.exists():
            self._resume()
        # DDP around the step (data_parallel.wrap) where several processes train together; every
        # process has loaded the same checkpoint, and DDP copies rank 0's weights to the others.
        self._ddp = wrap(self.model, processes, self.device) if processes.distributed else None

    # -----------------------------------------------------------------------------------------

    def state(self) -> dict:
        return {
            "run_config": self.run_config, "step": self.step, "history": self.history, "skipped": self.skipped,
            "seconds": self.seconds, "model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(),
            "schedule": self.schedule.state_dict(), "ema": self.ema.model.state_dict() if self.ema else None,
            "extra_modules": {n: m.state_dict() for n, m in self.extra_modules.items()},
            "extra_optimizers": {n: o.state_dict() for n, o in self.extra_optimizers.items()},
            "torch_rng": torch.get_rng_state(),
        }

    def weights_state(self) -> dict:
        """What sampling needs of the state (the config and the weights), without the optimiser: a snapshot."""
        return {"run_config": self.run_config, "step": self.step, "model": None if self.ema else self.model.state_dict(),
                "ema": self.ema.model.state_dict() if self.ema else None}

    @property
    def writes(self) -> bool:
        """Whether this process writes checkpoints (rank 0 of a data-parallel run, or a lone process)."""
        return self.processes.is_main

    def save(self) -> None:
        if self.checkpoint and self.writes:
            atomic_torch_save(self.checkpoint, self.state())

    def _resume(self) -> None:
        state = load_checkpoint(self.checkpoint)
        stored = {k: v for k, v in state["run_config"].items() if k not in ("train", "precision")}
        asked = {k: v for k, v in self.run_config.items() if k not in ("train", "precision")}
        if stored != asked:
            raise ValueError(f"{self.checkpoint} was made by another run (its config differs: {stored} vs {asked}); "
                             "use another --out folder or delete the checkpoint")
        self._load_training(state)
        self.schedule.load_state_dict(state["schedule"])
        for name, module in self.extra_modules.items():
            module.load_state_dict(state["extra_modules"][name])
        for name, optimizer in self.extra_optimizers.items():
            optimizer.load_state_dict(state["extra_optimizers"][name])
        torch.set_rng_state(state["torch_rng"])

    def _load_training(self, state: dict) -> None:
        """What resuming and starting from another run's state share: weights, EMA, optimiser moments, counters."""
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        if self.ema and state["ema"] is not None:
            self.ema.model.load_state_dict(state["ema"])
        self.step, self.history, self.skipped, self.seconds = state["step"], list(state["history"]), state["skipped"], state["seconds"]

    def start_from(self, state: dict) -> None:
        """Continue another run's kept state (`keep_states_at`) under this run's own config: weights,
        EMA, optimiser moments, step, history and seconds carry over; the learning rate follows this
        run's schedule from that step on. The model must have the same parameters (names and shapes)."""
        if self.step:
            raise ValueError(f"{self.checkpoint} has already trained {self.step} steps: it cannot start from another run")
        self._load_training(state)
        self.schedule.last_epoch = self.step  # this run's schedule from here on, and its learning rate now:
        for group, base_lr, rule in zip(self.optimizer.param_groups, self.schedule.base_lrs, self.schedule.lr_lambdas):
            group["lr"] = base_lr * rule(self.step)

    # -----------------------------------------------------------------------------------------

    def fit(self, step_fn: Callable, progress: bool = False, description: str = "training",
            after_step: Callable[[list[dict]], None] | None = None, until: int | None = None) -> list[dict]:
        """Run until config.steps (or stop at step `until`, checkpointed, to resume later); step_fn(step,
        fraction_done, shard) returns a dict of losses with "total", the losses of that shard of the
        step's global batch (a lone process has one shard: the whole batch).

        after_step(losses of each shard), when given, runs after the optimiser step: the place to update
        a second network (a GAN's critic) whose weights the generator's graph still needed.
        """
        last = self.config.steps if until is None else min(until, self.config.steps)
        iterator = range(self.step, last)
        if progress and self.writes:
            from tqdm.auto import tqdm
            iterator = tqdm(iterator, desc=description, initial=self.step, total=last)
        processes = self.processes
        shards = processes.shards()
        forward = self._distributed_forward(step_fn)
        start = time.perf_counter()
        self.model.train()
        autocast = torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.precision == "bf16")
        for step in iterator:
            self.optimizer.zero_grad(set_to_none=True)
            shard_losses, finite = [], True
            for k, shard in enumerate(shards):
                last_shard = k == len(shards) - 1  # DDP averages the accumulated gradients in the last backward pass
                accumulating = self._ddp is not None and not last_shard
                with self._ddp.no_sync() if accumulating else contextlib.nullcontext():
                    with autocast:
                        losses = forward(step, step / max(self.config.steps, 1), shard)
                    shard_losses.append(losses)
                    # Every process must agree to skip, or DDP's averaging would wait for one that skipped.
                    finite = processes.all_finite(losses["total"])
                    if not finite:
                        break
                    (losses["total"] / len(shards)).backward()   # g = (1/M) sum_m grad L_m, averaged over processes by DDP
            if not finite:
                self.skipped += 1
                self.optimizer.zero_grad(set_to_none=True)
            else:
                torch.nn.utils.clip_grad_norm_(self.optimizer.param_groups[0]["params"], self.config.grad_clip)
                self.optimizer.step()
                if self.ema:
                    self.ema.update(self.model)
                if after_step:
                    with autocast:
                        after_step(shard_losses)
                self.schedule.step()
            self.step = step + 1
            self.history.append(self._logged(shard_losses))
            if progress and self.writes and self.step % 10 == 0:
                iterator.set_postfix(loss=f"{self.history[-1]['total']:.4f}")
            if self.checkpoint and self.writes and self.snapshot_every and self.step % self.snapshot_every == 0:
                atomic_torch_save(snapshot_path(self.checkpoint, self.step), self.weights_state())
            kept = self.step in self.keep_states_at
            if self.checkpoint and (self.step % self.config.checkpoint_every == 0 or self.step in (self.config.steps, last) or kept):
                self.seconds += time.perf_counter() - start
                start = time.perf_counter()
                self.save()
                if kept and self.writes:
                    atomic_torch_save(kept_state_path(self.checkpoint, self.step), self.state())
        self.seconds += time.perf_counter() - start
        self.model.eval()
        processes.barrier()  # no process reads the checkpoint before rank 0 has written it
        return self.history

    def _distributed_forward(self, step_fn: Callable) -> Callable:
        """step_fn run inside DDP's forward, so that its backward pass averages the gradients over the
        processes; a lone process calls it as it is."""
        if self._ddp is None:
            return step_fn
        return lambda step, fraction, shard: self._ddp(step_fn, step, fraction, shard)

    def _logged(self, shard_losses: list[dict]) -> dict:
        """A step's scalar losses for the history: the mean over its shards, on every process alike."""
        names = sorted(name for name, value in shard_losses[0].items() if torch.is_tensor(value) and value.dim() == 0)
        values = torch.stack([torch.stack([losses[name].detach().float() for name in names]) for losses in shard_losses]).mean(0)
        values = self.processes.mean(values)   # every process computed as many shards: they agree on a skip
        return dict(zip(names, values.tolist()))

    @property
    def inference_model(self) -> nn.Module:
        """The EMA weights when there are any, else the trained ones."""
        return self.ema.model if self.ema else self.model


def fit_classifier(model: nn.Module, batch_loss: Callable[[], torch.Tensor], steps: int, lr: float) -> nn.Module:
    """The scorers' and the training classifier's loop: AdamW at a constant rate, weight decay 1e-4,
    no clipping, EMA or checkpoint; `batch_loss()` draws a batch and returns its loss. They train
    for seconds and are saved whole by their callers, so Trainer's resumable run is not needed."""
    optimizer = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4)
    for _ in range(steps):
        loss = batch_loss()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    return model


def snapshot_path(checkpoint: str | Path, step: int) -> Path:
    """Where a run keeps its weights at `step` (Trainer's snapshot_every): beside its checkpoint."""
    return Path(checkpoint).parent / "snapshots" / f"step-{step:06d}.pt"


def kept_state_path(checkpoint: str | Path, step: int) -> Path:
    """Where a run keeps its whole state at `step` (Trainer's keep_states_at), for runs that continue from it."""
    return Path(checkpoint).parent / f"state-{step:06d}.pt"


def load_checkpoint(path: str | Path, mmap: bool = False) -> dict:
    """A run's saved state. With `mmap` the tensors stay on disk until read (a look at the step or the
    config parses only the pickle: 0.18 s against 0.41 for the small Stage 1's 112 MB)."""
    path = Path(path)
    try:
        return torch.load(path, map_location="cpu", weights_only=False, mmap=mmap)
    except FileNotFoundError:
        raise FileNotFoundError(f"checkpoint {path} not found: train first (python -m minivista train-dualae)") from None
    except (RuntimeError, EOFError, ValueError, OSError, pickle.UnpicklingError) as error:
        raise ValueError(f"checkpoint {path} is corrupt or incomplete ({error}); delete it and train again") from None
