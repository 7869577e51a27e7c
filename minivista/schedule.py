"""Infrastructure: run jobs that wait on each other in a pool of worker processes.

Nothing here knows about motion or models. A `Job` is a function, its arguments, a cost and the
names of the jobs it needs; `run_schedule` starts, whenever a worker frees, the ready job whose
start unlocks the most work (its critical path). reproduce.py builds its jobs and hands them over.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import FIRST_COMPLETED, Executor, Future, wait
from dataclasses import dataclass
from typing import Callable


@dataclass(frozen=True)
class Job:
    function: Callable
    args: tuple
    cost: float                        # its work, in Stage 2 steps of the full method on one thread
    needs: tuple = ()                  # names of the jobs that must finish before it starts
    given_needs: bool = False          # whether it is called with {need: result} after its args


def _run_here(function: Callable, *args) -> Future:
    future = Future()
    future.set_result(function(*args))
    return future


def critical_paths(jobs: dict[str, Job]) -> dict[str, float]:
    """Each job's cost plus the costliest chain of jobs that wait on it: the work its start unlocks.

    Starting the job with the longest such path first is the classic list-scheduling rule: a cheap
    job that every long run waits on (the classifier) goes before a costlier one that nothing waits on."""
    waiting_on = {name: [other for other, job in jobs.items() if name in job.needs] for name in jobs}
    paths: dict[str, float] = {}

    def path(name: str, chain: tuple) -> float:
        if name in chain:
            raise ValueError(f"jobs {sorted(chain[chain.index(name):])} wait on each other")
        if name not in paths:
            paths[name] = jobs[name].cost + max((path(other, chain + (name,)) for other in waiting_on[name]), default=0.0)
        return paths[name]
    for name in jobs:
        path(name, ())
    return paths


def run_schedule(jobs: dict[str, Job], pool: Executor | None = None, workers: int = 1,
                 on_done: Callable | None = None) -> tuple[dict, dict, dict]:
    """Run every job, at most `workers` at once (in the pool's processes, or here one by one without
    one); each job's result, the seconds from the start at which it finished, and the seconds it
    ran (its work, which `reproduce --rows` adds up), by name.

    Whenever a worker frees, of the jobs whose needs are done the one with the longest critical
    path starts. Sampling a run thus begins as soon as it and the evaluators are trained, and fills
    the time a worker would otherwise sit idle while the other trains the last run."""
    start = time.perf_counter()
    unknown = {need for job in jobs.values() for need in job.needs} - set(jobs)
    if unknown:
        raise ValueError(f"jobs need {sorted(unknown)}, which are not in the schedule")
    priority = critical_paths(jobs)
    submit, workers = (pool.submit, workers) if pool is not None else (_run_here, 1)
    waiting, running, results, finished_at, started_at = dict(jobs), {}, {}, {}, {}
    while waiting or running:
        ready = sorted((name for name, job in waiting.items() if set(job.needs) <= set(results)), key=lambda name: -priority[name])
        for name in ready[:workers - len(running)]:
            job = waiting.pop(name)
            args = job.args + ({need: results[need] for need in job.needs},) if job.given_needs else job.args
            started_at[name] = time.perf_counter() - start
            running[submit(job.function, *args)] = name
        done, _ = wait(running, return_when=FIRST_COMPLETED)
        for future in done:
            name = running.pop(future)
            results[name], finished_at[name] = future.result(), round(time.perf_counter() - start, 1)
            if on_done:
                on_done(name, finished_at[name])
    return results, finished_at, {name: round(finished_at[name] - started_at[name], 1) for name in finished_at}


def default_workers(device: str) -> int:
    return 1 if device != "cpu" else max(1, min(2, os.cpu_count() or 1))
