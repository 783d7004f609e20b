"""What ``make test`` costs: its two pytest sessions as the Makefile runs them, with each
test's CPU counted (``benchmarks/plugins/cpu_per_test.py``), summed by test module.

The sessions are those of ``make test``: the other tests on pytest-xdist (one worker per
CPU, at most 4, a file on one worker), and beside them the tests marked ``realtime``
under ``SCHED_FIFO`` 1 where this user may use it (else after them). A session's CPU is
its process tree's (``os.wait4``); a test's is what the plugin counted, so the two
columns' sums differ by pytest's own start and collection.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
PLUGINS = HERE / "plugins"
"""Where the plugin is: alone on ``PYTHONPATH``, which every process of the tests inherits
(``benchmarks/`` itself holds modules named like common ones: ``commands``, ``graph``)."""
LONGEST = 10
"""Single tests listed by CPU."""


def _workers() -> int:
    return min(4, len(os.sched_getaffinity(0)))


def _start(args: list[str], env: dict[str, str], fifo: bool) -> tuple[subprocess.Popen[bytes],
                                                                        float]:
    command = [sys.executable, "-m", "pytest", "-q", "-p", "cpu_per_test", *args]
    if fifo:
        command = ["chrt", "-f", "1", *command]
    return subprocess.Popen(command, cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL), time.monotonic()


def _wait(proc: subprocess.Popen[bytes], t0: float) -> tuple[int, float, float]:
    """(exit status, wall [s], CPU of the process tree [s])."""
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, time.monotonic() - t0, usage.ru_utime + usage.ru_stime


def measure() -> list[str]:
    """Run both sessions and return the section's lines."""
    folder = Path(tempfile.mkdtemp(prefix="flexarm-cpu-"))
    env = {**os.environ, "FLEXARM_CPU_PER_TEST": str(folder),
           "PYTHONPATH": os.pathsep.join(filter(None, [str(PLUGINS),
                                                       os.environ.get("PYTHONPATH")]))}
    beside = shutil.which("chrt") is not None and subprocess.run(
        ["chrt", "-f", "1", "true"], capture_output=True).returncode == 0
    others_args = ["-n", str(_workers()), "--dist", "loadfile", "--no-loadscope-reorder",
                   "-m", "not realtime"]
    realtime_args = ["-m", "realtime", "-o", "cache_dir=.pytest_cache/realtime"]
    try:
        t0 = time.monotonic()
        if beside:
            rt = _start(realtime_args, env, fifo=True)
            ended: list[tuple[int, float, float]] = []
            waiter = threading.Thread(target=lambda: ended.append(_wait(*rt)))
            waiter.start()                      # its own end, not when the others end
            others = _wait(*_start(others_args, env, fifo=False))
            waiter.join()
            realtime = ended[0]
        else:
            others = _wait(*_start(others_args, env, fifo=False))
            realtime = _wait(*_start(realtime_args, env, fifo=False))
        wall = time.monotonic() - t0
        rows = [json.loads(line) for f in sorted(folder.glob("cpu-*.jsonl"))
                for line in f.read_text().splitlines()]
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return _table(rows, others, realtime, wall, beside)


def _table(rows: list[dict[str, float | str]], others: tuple[int, float, float],
           realtime: tuple[int, float, float], wall: float, beside: bool) -> list[str]:
    def cpu(r: dict[str, float | str]) -> float:
        return float(r["own_s"]) + float(r["children_s"]) + float(r["zygote_s"])

    modules: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0, 0.0])
    for r in rows:
        m = modules[str(r["id"]).split("::")[0]]
        m[0] += cpu(r)
        m[1] += float(r["wall_s"])
        m[2] += 1
    total = sum(cpu(r) for r in rows)
    lines = ["## What make test costs (its two sessions, CPU counted test by test)", "",
             f"The other tests on {_workers()} workers, the realtime ones "
             + ("beside them under SCHED_FIFO 1" if beside else "after them") + ".", "",
             "| session | exit | wall [s] | CPU [s] (process tree) |", "|---|---:|---:|---:|",
             f"| other tests | {others[0]} | {others[1]:.1f} | {others[2]:.1f} |",
             f"| realtime tests | {realtime[0]} | {realtime[1]:.1f} | {realtime[2]:.1f} |",
             f"| both | - | {wall:.1f} | {others[2] + realtime[2]:.1f} |", "",
             f"Counted test by test: {total:.1f} CPU-s in {len(rows)} tests.", "",
             "| test module | CPU [s] | share | wall [s] (its tests, summed) | tests |",
             "|---|---:|---:|---:|---:|"]
    for name, (c, w, n) in sorted(modules.items(), key=lambda kv: -kv[1][0]):
        lines.append(f"| {name} | {c:.1f} | {c / total * 100:.1f} % | {w:.1f} | {int(n)} |")
    lines += ["", f"The {LONGEST} tests that took the most CPU:", "",
              "| test | CPU [s] | wall [s] |", "|---|---:|---:|"]
    for r in sorted(rows, key=cpu, reverse=True)[:LONGEST]:
        lines.append(f"| `{r['id']}` | {cpu(r):.1f} | {float(r['wall_s']):.1f} |")
    lines += ["", "A test's CPU is its pytest process's own, its waited children's and its "
              "process's zygote's (`benchmarks/plugins/cpu_per_test.py`); a child reaped in "
              "a later test counts there. On two CPUs the suite cannot end before its CPU "
              "over two.", ""]
    return lines
