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

import contextlib
import os
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flexarm_ros.runs import orchestrator
from flexarm_ros.runs.request import RunRequest, RunResult

STOP_WAIT_S = 60.0
"""How long a stopped suite waits for its workers' runs to close their bags [s]."""

_STOP = threading.Event()
"""Set in a worker process by :func:`_stop_runs`: its run stops at its next progress."""


def default_jobs(in_process: bool, grouped: bool, runs: int) -> int:
    """How many runs go side by side unless ``--jobs`` says: one per core in process and
    grouped, one with six processes (at most one per run).

    The paper's suite on 2 cores, whole command, median of 3 taking turns
    (``benchmarks/results.md``, "A suite's runs side by side", 2026-12-25): in process
    (30 s runs) 58.4 s one at a time, 48.7 s two at a time; grouped (10 s runs) 47.2 s
    and 35.9 s; six processes 127.1 s and 152.5 s (a run's six processes already keep
    both cores busy, and two runs' twelve wait for each other's round trips). In process
    the gain moves with the machine: four more rounds the same morning, medians 50.5 s
    and 49.6 s (two at a time never more than a second slower)."""
    cores = len(os.sched_getaffinity(0))
    return max(1, min(runs, cores if in_process or grouped else 1))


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


def lost(request: RunRequest) -> RunResult:
    """The result of a run whose worker process died under it (a crash, the OOM killer):
    failed, and not run again (a second run would find its bag directory taken; the
    cluster's ``allowed-failures`` is 0). Its bag holds what reached it; ``flexarm bag
    recover`` rewrites a bag left so as a complete MCAP."""
    cfg, _, _ = orchestrator.check(request)
    bag = Path(request.bag_root) / (request.run_id or request.scenario.name)
    (bag / orchestrator.KEY_FILE).unlink(missing_ok=True)      # the run's key dies with it
    return RunResult(request.scenario.name, 1, "the worker process running it died", str(bag),
                     str(Path(request.base_config).resolve()), request.layout, "lockstep",
                     cfg.plant.rate_hz)


def run_all(requests: Sequence[RunRequest], jobs: int,
            done: Callable[[Finished], None] = lambda _f: None,
            begun: Callable[[int], None] = lambda _i: None) -> list[RunResult]:
    """Run ``requests``, ``jobs`` at a time; return their results in order. ``begun(i)``
    is called as run ``i`` goes to a worker (here: as it starts), ``done`` as each ends.
    With ``jobs`` 1 they run here, one after the other.

    Raises
    ------
    KeyboardInterrupt
        On a Ctrl-C, once every run under way has stopped and closed its bag.
    ConfigError
        A run's configuration refused, once the runs under way have stopped.

    A run whose worker dies is reported failed (:func:`lost`); the others go on.
    """
    if jobs <= 1 or len(requests) <= 1:
        results = []
        for i, request in enumerate(requests):
            begun(i)
            results.append(orchestrator.run(request))
            done(Finished(i, results[-1]))
        return results
    import dask
    from distributed import KilledWorker, as_completed, wait

    from flexarm_ros.runs.sweep.engine import client, quiet_on_ctrl_c

    out: list[RunResult | None] = [None] * len(requests)
    workers = min(jobs, len(requests))
    with quiet_on_ctrl_c(), dask.config.set({"distributed.scheduler.allowed-failures": 0}), \
            client(None, workers, warm) as c:
        # a run is submitted as another ends, so that a worker holds only the run under
        # way: a worker that dies takes no waiting run with it, and a stop has none left
        index: dict[str, int] = {}
        futures = []

        def submit(i: int) -> Any:
            begun(i)
            future = c.submit(_task, requests[i], pure=False)
            index[future.key] = i
            futures.append(future)
            return future

        pending = iter(range(workers, len(requests)))
        running = as_completed([submit(i) for i in range(workers)])
        try:
            for future in running:
                i = index[future.key]
                try:
                    result = future.result()
                except KilledWorker:
                    result = lost(requests[i])
                if result is not None:
                    out[i] = result
                    done(Finished(i, result))
                if (nxt := next(pending, None)) is not None:
                    running.add(submit(nxt))
        except BaseException:
            c.run(_stop_runs, on_error="ignore")     # each run closes its bag
            with contextlib.suppress(Exception):     # a run still going: the cluster's
                wait(futures, timeout=STOP_WAIT_S)   # close ends it
            raise
    return [r for r in out if r is not None]
