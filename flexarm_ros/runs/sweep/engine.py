"""Run a sweep's points on Dask ``distributed``: a LocalCluster on this machine's cores, or
a running scheduler reached by address (``dask scheduler`` / ``dask worker``, SSH,
Kubernetes, or SLURM/PBS through ``dask-jobqueue``).

The points are sent in chunks (one task each, so that the scheduler's cost per task is
small against the runs); each finished chunk's rows go to the folder's Parquet parts at
once. A worker lost mid-sweep has its tasks rerun elsewhere by the scheduler, and each
task's rows are written once, when its result arrives: no point is lost or written twice.
"""

from __future__ import annotations

import logging
import math
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flexarm_ros.model.schema import UsageError
from flexarm_ros.runs.sweep.point import run_points
from flexarm_ros.runs.sweep.spec import Point, SweepSpec
from flexarm_ros.runs.sweep.store import PartWriter, done_indices, prepare

ADDRESS = re.compile(r"^((tcp|tls|ws|wss|ucx)://)?[A-Za-z0-9_.\-\[\]:]+:\d{1,5}$")
CONNECT_TIMEOUT_S = 10.0
QUIET_WORKERS_S = 2.0
"""How long an interrupted sweep waits for its LocalCluster's workers to quiet their
loggers before it closes the cluster anyway."""
FORK = "fork" if sys.platform.startswith("linux") else "spawn"
"""How the LocalCluster starts its workers (fork: with what this process has loaded)."""
MAX_CHUNK = 25
"""Points per task at most: a 30 s paper run takes some 0.03 s, so 25 of them keep the
scheduler's cost per task (milliseconds) small, and the parts still come every second."""


@dataclass
class SweepSummary:
    """What ``flexarm sweep`` prints."""

    name: str
    out: str
    points: int
    done_before: int
    """Points found in ``out`` and not run again (a resumed sweep)."""
    run_now: int
    failed: int
    """Rows with an ``error`` (a point whose configuration is refused, a failed graph)."""
    workers: int
    scheduler: str
    mode: str
    wall_s: float
    runs_per_s: float


def check_address(address: str) -> str:
    """``address`` if it looks like a scheduler's (``tcp://host:port`` or ``host:port``).

    Raises
    ------
    UsageError
        Else, in one line.
    """
    if not ADDRESS.match(address):
        raise UsageError(f"--scheduler {address!r}: not an address; allowed: "
                         "tcp://HOST:PORT or HOST:PORT of a running `dask scheduler`")
    return address


ENGINE_LOGGERS = ("distributed", "tornado", "asyncio")
"""The loggers a sweep's end by Ctrl-C or failure silences, with every logger below them."""


def engine_loggers() -> list[logging.Logger]:
    """The loggers named in :data:`ENGINE_LOGGERS` and every logger created below them.

    The ones below count: distributed's logging configuration gives
    ``tornado.application`` (the one that logs "Exception in callback") a level and a
    handler of its own, so that quieting ``tornado`` alone leaves it speaking."""
    names = set(ENGINE_LOGGERS) | {
        n for n in list(logging.root.manager.loggerDict)   # a copy: the loop's thread
        if any(n.startswith(p + ".") for p in ENGINE_LOGGERS)}
    return [logging.getLogger(n) for n in sorted(names)]


def quiet_engine() -> None:
    """Silence what the engine logs while a sweep is torn down mid-task (tornado's
    "Exception in callback" tracebacks): not the user's news; the command says
    "interrupted" in one line."""
    for lg in engine_loggers():
        lg.setLevel(logging.CRITICAL)


def quiet_workers(c: Any) -> None:
    """Quiet the engine's loggers in each worker process of ``c`` too, before the cluster
    is closed: a worker whose heartbeat meets the scheduler already gone logs "Failed to
    communicate with scheduler during heartbeat" with its traceback, from its own process,
    where :func:`quiet_engine` in this one does not reach. A worker that does not answer
    within :data:`QUIET_WORKERS_S` is closed as it is."""
    try:
        c.run(quiet_engine, callback_timeout=QUIET_WORKERS_S, on_error="ignore")
    except Exception:              # the sweep is ending either way
        pass


_forking_workers = False
"""True while this process holds a LocalCluster: a process forked meanwhile is one of its
workers (a sweep's parent forks nothing else)."""


def _worker_ignores_ctrl_c() -> None:
    """In a process just forked from a sweep that holds a LocalCluster: ignore SIGINT.

    A terminal's Ctrl-C reaches the whole foreground process group, the workers too; each
    raised KeyboardInterrupt in its event loop and printed its traceback. The parent ends
    the sweep and closes its workers; a worker whose parent dies exits on its own
    (distributed's parent-alive pipe). The flag is cleared in the child, so that what a
    worker forks in turn (a graph point's nodes) keeps SIGINT as it sets it."""
    global _forking_workers
    if _forking_workers:
        _forking_workers = False
        signal.signal(signal.SIGINT, signal.SIG_IGN)


os.register_at_fork(after_in_child=_worker_ignores_ctrl_c)


@contextmanager
def _workers_forked_ignoring_ctrl_c() -> Iterator[None]:
    """Within the block, the processes this one forks (the LocalCluster's workers, at its
    start and when it replaces a lost one) ignore SIGINT."""
    global _forking_workers
    _forking_workers = True
    try:
        yield
    finally:
        _forking_workers = False


@contextmanager
def quiet_on_ctrl_c() -> Iterator[None]:
    """Within the block, Ctrl-C silences the engine before it raises KeyboardInterrupt.

    distributed 2026.8.0's ``sync`` answers a Ctrl-C by scheduling a cancel on its event
    loop's thread, which fails (a NameError logged with its traceback) when the Ctrl-C
    came before its task began: silencing after the KeyboardInterrupt arrives is too late
    for that thread. A SIGINT that is ignored, or handled by the user's own program, is
    left alone; so is a block outside the main thread."""
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield
        return

    def interrupt(signum: int, frame: Any) -> None:
        quiet_engine()
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@contextmanager
def client(scheduler: str | None, workers: int | None,
           warm: Callable[[], None] | None = None) -> Iterator[Any]:
    """A Dask client: on a new LocalCluster of ``workers`` processes (default: one per
    core), or on the scheduler at ``scheduler``.

    The LocalCluster's workers are forked from this process after ``warm()`` has imported
    the loop and loaded its compiled kernels, so that each starts with them (spawned
    workers import everything again: some 3 s each here, measured in ``make bench``)."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        check_address(scheduler)
        try:
            c = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise UsageError(f"--scheduler {scheduler}: cannot reach it within "
                             f"{CONNECT_TIMEOUT_S:g} s ({type(exc).__name__}); allowed: the "
                             "address of a running `dask scheduler`") from None
        try:
            yield c
        finally:
            c.close()
        return
    n = workers or os.cpu_count() or 1
    if warm is not None:
        warm()                      # imported and compiled once, here, before the fork
    import dask

    with _workers_forked_ignoring_ctrl_c():
        with dask.config.set({"distributed.worker.multiprocessing-method": FORK}):
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.ERROR)
        c = Client(cluster)
        try:
            yield c
        except BaseException:
            quiet_engine()             # Ctrl-C (or a failure) ends the sweep
            quiet_workers(c)           # this machine's workers are ours: they end with it
            raise
        finally:
            c.close()
            cluster.close()


def chunks(points: list[Point], workers: int, size: int | None = None) -> list[list[Point]]:
    """``points`` in tasks of ``size`` (default: some 16 tasks per worker, at most
    :data:`MAX_CHUNK` points each)."""
    if size is None:
        size = max(1, min(MAX_CHUNK, math.ceil(len(points) / max(1, workers * 16))))
    return [points[i:i + size] for i in range(0, len(points), size)]


def warm_loop(spec: SweepSpec) -> None:
    """Import the loop and load its kernels by running the first point for a moment."""
    import dataclasses

    from flexarm_ros.runs.sweep.point import run_loop_point

    first = spec.points()[0]
    run_loop_point(spec.config_path, dataclasses.replace(first, duration_s=0.01))


def _task(config_path: Path, points: list[Point], graph: bool) -> list[dict[str, Any]]:
    from distributed import get_worker

    rows = run_points(config_path, points, graph)
    try:
        name = get_worker().address
    except ValueError:
        name = "local"
    for r in rows:
        r["worker"] = name
    return rows


def run_sweep(spec: SweepSpec, out: Path, scheduler: str | None = None,
              workers: int | None = None, graph: bool = False, chunk: int | None = None,
              progress: Callable[[int, int], Any] | None = None) -> SweepSummary:
    """Run the points of ``spec`` not yet in ``out``; stream their rows there.

    ``progress(done, total)`` is called as chunks finish.
    """
    from distributed import as_completed

    start = time.perf_counter()
    prepare(out, spec, graph)
    points = spec.points()
    done = done_indices(out)
    todo = [p for p in points if p.index not in done]
    writer = PartWriter(out, spec.text_axes)
    failed = 0
    with quiet_on_ctrl_c(), client(scheduler, workers,
                                   None if graph else lambda: warm_loop(spec)) as c:
        n_workers = max(1, len(c.scheduler_info(n_workers=-1).get("workers", {})))
        address = scheduler or c.scheduler.address
        seen: set[int] = set()
        futures = [c.submit(_task, spec.config_path, group, graph, pure=False)
                   for group in chunks(todo, n_workers, chunk)]
        try:
            for future in as_completed(futures):
                rows = [r for r in future.result() if r["index"] not in seen]
                seen.update(r["index"] for r in rows)
                failed += sum(1 for r in rows if r.get("error"))
                writer.add(rows)
                if progress is not None:
                    progress(len(seen), len(todo))
        finally:
            writer.close()
            for f in futures:
                f.cancel()
    wall = time.perf_counter() - start
    return SweepSummary(spec.name, str(out), len(points), len(done), writer.written, failed,
                        n_workers, address, "graph" if graph else "loop", wall,
                        writer.written / wall if wall > 0 else 0.0)
