"""The job scheduler (schedule.py): needs before their jobs, the longest critical path first, no more
than `workers` at once, and refusals of schedules that cannot run."""

import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from minivista.schedule import Job, run_schedule


def _log_job(log, name, seconds):
    log.append(("start", name))
    time.sleep(seconds)
    log.append(("end", name))
    return name.upper()


def test_schedule_starts_a_job_after_its_needs_and_the_longest_critical_path_first():
    log = []
    jobs = {"train a": Job(_log_job, (log, "train a", 0.2), cost=10), "train b": Job(_log_job, (log, "train b", 0.05), cost=5),
            "train c": Job(_log_job, (log, "train c", 0.05), cost=4),
            "sample a": Job(_log_job, (log, "sample a", 0.01), cost=1, needs=("train a", "train b")),
            "sample c": Job(_log_job, (log, "sample c", 0.01), cost=2, needs=("train c",))}
    with ThreadPoolExecutor(2) as pool:
        results, finished_at, ran = run_schedule(jobs, pool, workers=2)
    assert results == {name: name.upper() for name in jobs} and set(finished_at) == set(jobs)
    assert 0.2 <= ran["train a"] <= finished_at["train a"] and ran["sample a"] < 0.2  # each job's own seconds, not its wait
    for name, job in jobs.items():
        for need in job.needs:
            assert log.index(("end", need)) < log.index(("start", name)), (need, name)
    running = 0
    for event, _ in log:
        running += 1 if event == "start" else -1
        assert running <= 2
    assert [name for event, name in log if event == "start"][:2] == ["train a", "train b"]
    assert log.index(("start", "sample c")) < log.index(("end", "train a"))  # sampling fills the wait for a long run

    log.clear()
    results, _, _ = run_schedule(jobs)  # no pool: one by one, here
    assert [name for event, name in log if event == "start"] == ["train a", "train b", "train c", "sample c", "sample a"]

    log.clear()  # a cheap job that a costly one waits on goes before a costlier one that nothing waits on
    gated = {"other": Job(_log_job, (log, "other", 0), cost=5), "gate": Job(_log_job, (log, "gate", 0), cost=1),
             "long": Job(_log_job, (log, "long", 0), cost=10, needs=("gate",))}
    run_schedule(gated)
    assert [name for event, name in log if event == "start"] == ["gate", "long", "other"]


def test_schedule_refuses_needs_it_cannot_meet():
    with pytest.raises(ValueError, match="not in the schedule"):
        run_schedule({"sample": Job(print, (), 1, needs=("train",))})
    with pytest.raises(ValueError, match="wait on each other"):
        run_schedule({"a": Job(print, (), 1, needs=("b",)), "b": Job(print, (), 1, needs=("a",))})


def test_a_job_given_its_needs_receives_their_results():
    jobs = {"a": Job(str.upper, ("a",), 1), "b": Job(str.upper, ("b",), 1),
            "both": Job(lambda prefix, needed: prefix + needed["a"] + needed["b"], ("+",), 1, needs=("a", "b"), given_needs=True)}
    results, _, _ = run_schedule(jobs)
    assert results["both"] == "+AB"
