"""data_parallel.py: torchrun's processes train what one process does with the same global batch.

Two gloo processes run a few steps of Stage 1 and Stage 2 through their real training functions
(tests/distributed_worker.py) and are compared with one process that computes the same two shards
in turn (`micro_batches=2`). In fp32 only the order of the gradient sums differs, so the weights
agree to TOLERANCE; without DDP's averaging (the negative control) they differ by over 100 times that.
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from minivista.data_parallel import SINGLE, Processes, Shard, from_environment

WORKER = Path(__file__).parent / "distributed_worker.py"
TOLERANCE = 1e-6  # largest weight difference allowed; measured 1.5e-8 (Stage 1) and 0 (Stage 2)


def run_worker(out: Path, processes: int = 1, *flags: str) -> list[dict]:
    """The worker under torchrun (`processes` > 1) or alone; what each process trained."""
    out.mkdir(parents=True, exist_ok=True)
    launch = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={processes}"] \
        if processes > 1 else [sys.executable]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run([*launch, str(WORKER), "--out", str(out), *flags], capture_output=True, text=True, timeout=240, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    return [torch.load(out / f"weights-rank{rank}.pt", weights_only=False) for rank in range(processes)]


def largest_difference(first: dict, second: dict) -> float:
    return max((first[name].double() - second[name].double()).abs().max().item() for name in first
               if first[name].is_floating_point())


@pytest.fixture(scope="module")
def one_process(tmp_path_factory):
    """Both stages, 4 steps, one process computing the global batch as two shards in turn."""
    return run_worker(tmp_path_factory.mktemp("one"), 1, "--micro-batches", "2")[0]


def test_two_processes_train_the_weights_of_one_and_not_without_averaging(one_process, tmp_path):
    ranks = run_worker(tmp_path / "ddp", 2)
    alone = run_worker(tmp_path / "no-average", 2, "--no-average")
    for stage in ("stage1", "stage2"):
        assert largest_difference(ranks[0][stage], one_process[stage]) < TOLERANCE, stage
        assert largest_difference(ranks[1][stage], ranks[0][stage]) < TOLERANCE, stage   # the replicas stay equal
        assert largest_difference(alone[0][stage], one_process[stage]) > 100 * TOLERANCE, stage
        logged = [step["total"] for step in ranks[0][f"{stage}_history"]]
        assert np.allclose(logged, [step["total"] for step in one_process[f"{stage}_history"]], rtol=1e-5)  # the whole batch's loss
        assert len(logged) == 4 and ranks[0][f"{stage}_skipped"] == 0


def test_only_rank_0_writes_checkpoints(one_process, tmp_path):
    ranks = run_worker(tmp_path / "ddp", 2, "--stages", "2")
    assert ranks[1]["checkpoint_writes"] == []
    assert any(path.endswith("checkpoint.pt") for path in ranks[0]["checkpoint_writes"])
    assert any("state-000002" in path for path in ranks[0]["checkpoint_writes"])   # the content-first trunk
    assert len(one_process["checkpoint_writes"]) > 0


def test_a_run_resumes_on_another_number_of_processes(one_process, tmp_path):
    """Stopped at step 2 in one process, resumed by two: the same global batch's shards read the same
    seeds, so the run ends where the uninterrupted one did."""
    run_worker(tmp_path, 1, "--micro-batches", "2", "--stages", "2", "--until", "2")
    resumed = run_worker(tmp_path, 2, "--stages", "2")
    assert largest_difference(resumed[0]["stage2"], one_process["stage2"]) < TOLERANCE


def test_a_diverged_shard_skips_the_step_on_every_process_without_hanging(tmp_path):
    ranks = run_worker(tmp_path, 2, "--stages", "2", "--nan-on-rank", "1")
    assert ranks[0]["stage2_skipped"] == ranks[1]["stage2_skipped"] == 1
    assert largest_difference(ranks[0]["stage2"], ranks[1]["stage2"]) < TOLERANCE
    assert all(torch.isfinite(value).all() for value in ranks[0]["stage2"].values() if value.is_floating_point())


# ---------------------------------------------------------------------------------------------

def test_the_shards_of_a_step_cover_the_global_batch_once():
    count = 2 * 3
    indices = [shard.index for rank in range(2) for shard in Processes(rank, 2, micro_batches=3).shards()]
    assert indices == list(range(count)) and {s.count for s in Processes(1, 2, micro_batches=3).shards()} == {count}
    assert sum(Shard(i, 4).size(16) for i in range(4)) == 16
    with pytest.raises(ValueError, match="does not split into 3 equal parts"):
        Shard(0, 3).size(16, "content_batch")
    with pytest.raises(ValueError, match="not a split"):
        Processes(rank=2, world_size=2)


def test_one_shard_draws_what_the_single_process_runs_drew():
    """One process without micro-batches keeps the seeds of the runs made before DDP (their run names and weights)."""
    (shard,) = SINGLE.shards()
    assert shard.numpy_rng(7, 12).integers(1 << 30) == np.random.default_rng([7, 12]).integers(1 << 30)
    assert shard.torch_seed(7, 12) == 7 * 1_000_003 + 12
    first, second = Processes(0, 2).shards()[0], Processes(1, 2).shards()[0]
    assert first.torch_seed(7, 12) != second.torch_seed(7, 12)            # each process its own dropout and noise
    assert first.numpy_rng(7, 12).integers(1 << 30) != second.numpy_rng(7, 12).integers(1 << 30)


def test_without_torchrun_the_command_is_one_process(monkeypatch):
    for name in ("WORLD_SIZE", "RANK", "LOCAL_RANK"):
        monkeypatch.delenv(name, raising=False)
    processes, device = from_environment("cpu", micro_batches=2)
    assert (processes.world_size, processes.micro_batches, processes.is_main, device) == (1, 2, True, "cpu")
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "0")
    if not torch.cuda.is_available():
        with pytest.raises(RuntimeError, match="CUDA is not available"):
            from_environment("cuda")
