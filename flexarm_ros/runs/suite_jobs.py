"""A suite's runs, several at a time: each in a worker process of a Dask LocalCluster.

The runs of a suite are independent lockstep runs, each on a private ROS domain
(:func:`flexarm_ros.runs.domains.allocate_domain`, shared by every process of the
machine), so they can go side by side; a lockstep run's bag does not depend on what else
the machine does, and ``tests/test_concurrency_and_drivers.py`` checks that runs side by
side record the values one after the other records.

The workers are forked from this process (:func:`flexarm_ros.runs.sweep.engine.client`,
as a sweep's are) after :func:`warm` has imported the graph's modules and loaded the
kernels, so that a run in a worker starts as fast as one here. A worker ignores the
terminal's Ctrl-C; on a Ctrl-C (or a failure) here, each worker is told to stop its run
(:func:`_stop_runs`), which ends as a Ctrl-C ends a run in this process: its bag closed
with what it recorded. Only then is the cluster closed.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from flexarm_ros.runs import orchestrator
from flexarm_ros.runs.request import RunRequest, RunResult

STOP_WAIT_S = 60.0
"""How long a stopped suite waits for its workers' runs to close their bags [s]."""

_STOP = threading.Event()
"""Set in a worker process by :func:`_stop_runs`: its run stops at its next progress."""


def default_jobs(in_process: bool, runs: int) -> int:
    """How many runs go side by side unless ``--jobs`` says: in process, one per core
    (a run keeps one core busy and its bag writer part of another); with node processes,
    one (a run's processes already keep both cores of this machine busy:
    ``benchmarks/results.md``, "A suite's runs side by side")."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
        os.cpu_count() or 1)
    return max(1, min(runs, cores if in_process else 1))


@dataclass(frozen=True)
class Finished:
    """What :func:`run_all` reports as each run ends: its place in the suite and result."""

    index: int
    result: RunResult


def warm() -> None:
    """Import what an in-process run imports and load the kernels (before the fork)."""
    from flexarm_ros.runs import in_process, processes  # noqa: F401
    from flexarm_ros.runs.warm import warm as warm_kernels

    warm_kernels()


def _stop_runs() -> None:
    _STOP.set()


def _task(request: RunRequest) -> RunResult | None:
    """One run in a worker; None if it was stopped (its bag closed as a Ctrl-C closes it)."""
    def progress(_sim_time_s: float) -> None:
        if _STOP.is_set():
            raise KeyboardInterrupt

    if _STOP.is_set():
        return None
    try:
        return orchestrator.run(request, progress)
    except KeyboardInterrupt:
        return None


def run_all(requests: Sequence[RunRequest], jobs: int,
            done: Callable[[Finished], None] = lambda _f: None) -> list[RunResult]:
    """Run ``requests``, ``jobs`` at a time; return their results in order. ``done`` is
    called as each ends. With ``jobs`` 1 they run here, one after the other.

    Raises
    ------
    KeyboardInterrupt
        On a Ctrl-C, once every run under way has stopped and closed its bag.
    ConfigError
        A run's configuration refused, once the runs under way have stopped.
    """
    if jobs <= 1 or len(requests) <= 1:
        results = []
        for i, request in enumerate(requests):
            results.append(orchestrator.run(request))
            done(Finished(i, results[-1]))
        return results
    from distributed import as_completed, wait

    from flexarm_ros.runs.sweep.engine import client, quiet_on_ctrl_c

    out: list[RunResult | None] = [None] * len(requests)
    with quiet_on_ctrl_c(), client(None, min(jobs, len(requests)), warm) as c:
        futures = [c.submit(_task, r, pure=False) for r in requests]
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for future in as_completed(futures):
                result = future.result()
                if result is not None:
                    out[index[future.key]] = result
                    done(Finished(index[future.key], result))
        except BaseException:
            c.run(_stop_runs, on_error="ignore")     # each run closes its bag
            wait(futures, timeout=STOP_WAIT_S)
            raise
    return [r for r in out if r is not None]
