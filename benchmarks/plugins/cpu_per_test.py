"""A pytest plugin that counts each test's CPU: ``-p cpu_per_test`` with ``benchmarks/plugins``
on ``PYTHONPATH`` and ``FLEXARM_CPU_PER_TEST`` naming a directory (``benchmarks/test_cpu.py``
runs it; nothing happens without the variable).

A test's CPU is its pytest process's own (``getrusage(RUSAGE_SELF)``), that of the
children it waited for (``RUSAGE_CHILDREN``: a ``flexarm`` command with its zygote and
nodes, which each wait for theirs) and that of the process's own zygote, which lives
across tests (:func:`flexarm_ros.runs.forked.shared_pids`; utime, stime, cutime and
cstime from ``/proc/PID/stat``); when that zygote ends, what it had used by the test's
start is taken off the children's, where its reaping puts it. Another child that
outlives its test is counted in the test that reaps it. One JSON line per test goes to
``<dir>/cpu-<pid>.jsonl``.
"""

from __future__ import annotations

import json
import os
import resource
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

VARIABLE = "FLEXARM_CPU_PER_TEST"
TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def _zygotes() -> dict[int, float]:
    """This process's zygote (if any): pid -> its CPU so far [s], its reaped children's
    included."""
    from flexarm_ros.runs.forked import shared_pids

    out = {}
    for pid in shared_pids():
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out[pid] = sum(int(f) for f in fields[11:15]) * TICK_S
    return out


def _cpu_s() -> tuple[float, float]:
    """(own, waited children's) CPU [s], user + system."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, kids.ru_utime + kids.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: Any) -> Iterator[None]:
    """Time ``item`` (setup, call and teardown) and write its line."""
    folder = os.environ.get(VARIABLE)
    if not folder:
        yield
        return
    wall, (own, kids), before = time.monotonic(), _cpu_s(), _zygotes()
    yield
    (own2, kids2), after = _cpu_s(), _zygotes()
    zygote = sum(cpu - before.get(pid, 0.0) for pid, cpu in after.items())
    # a zygote that ended in this test was reaped here: its CPU up to the test's start,
    # counted in earlier tests, is in RUSAGE_CHILDREN now
    reaped_earlier = sum(cpu for pid, cpu in before.items() if pid not in after)
    line = {"id": item.nodeid, "wall_s": time.monotonic() - wall, "own_s": own2 - own,
            "children_s": max(0.0, kids2 - kids - reaped_earlier), "zygote_s": zygote}
    with open(Path(folder) / f"cpu-{os.getpid()}.jsonl", "a") as out:
        out.write(json.dumps(line) + "\n")
