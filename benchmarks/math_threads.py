"""Whole commands with the linear algebra on one thread (flexarm's default) against the
libraries' own default (a thread per CPU), taking turns.

The ``flexarm`` command, the node processes and the in-process layout give OpenBLAS one
thread unless the user set ``OPENBLAS_NUM_THREADS`` (:func:`flexarm_ros.runs.launch.
one_math_thread`); the other side of each pair sets it, and ``OMP_NUM_THREADS``, to the
number of CPUs, which is what OpenBLAS takes when nothing is set. CPU time is the
command's and its children's (``os.wait4``), so a thread that spins on another CPU
counts although it adds nothing to the wall time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from statistics import median

from flexarm_ros.runs.launch import ONE_THREAD

REPO = Path(__file__).resolve().parents[1]


def _timed(args: list[str], env: dict[str, str]) -> tuple[float, float, str]:
    """Wall [s], CPU [s] (user + system, with children) and stdout of ``flexarm ARGS``."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "flexarm_ros", *args], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    assert proc.stdout is not None
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"flexarm {' '.join(args)}: exit {proc.returncode}")
    return wall, usage.ru_utime + usage.ru_stime, out


def compare(repeats: int = 3) -> list[str]:
    """Median wall and CPU of each command, one thread against one per CPU."""
    base = {k: v for k, v in os.environ.items() if k not in ONE_THREAD}
    n = str(len(os.sched_getaffinity(0)))
    sides = {"one thread (default)": base,
             f"{n} threads (one per CPU)": base | {"OPENBLAS_NUM_THREADS": n,
                                                   "OMP_NUM_THREADS": n}}
    with tempfile.TemporaryDirectory() as tmp:
        made = json.loads(_timed(["run", "identify", "--duration", "30", "--in-process",
                                  "--config", str(REPO / "config" / "rig.yaml"), "--json",
                                  "--bag-dir", tmp], base)[2])
        cases = {
            "`flexarm run pd_appf --duration 10 --in-process`":
                ["run", "pd_appf", "--duration", "10", "--in-process", "--bag-dir", tmp],
            "`flexarm run pd --duration 0.5 --in-process`":
                ["run", "pd", "--duration", "0.5", "--in-process", "--bag-dir", tmp],
            "`flexarm identify` (a 30 s bag)":
                ["identify", made["bag"], "--out", str(Path(tmp) / "modal.yaml")],
        }
        got: dict[tuple[str, str], list[tuple[float, float]]] = {}
        for _ in range(repeats):
            for label, args in cases.items():
                for side, env in sides.items():
                    wall, cpu, _ = _timed(args, env)
                    got.setdefault((label, side), []).append((wall, cpu))
    rows = [f"| {label} | {side} | {median(w for w, _ in runs):.2f} | "
            f"{median(c for _, c in runs):.2f} |" for (label, side), runs in got.items()]
    return ["## Linear algebra threads (whole commands)", "",
            f"Median of {repeats}, the two sides taking turns; from outside the process.", "",
            "| command | BLAS threads | wall [s] | CPU, with children [s] |",
            "|---|---|---:|---:|", *rows, "",
            "In an in-process run the nodes run on one thread on both sides (the runner "
            "limits it with threadpoolctl while they run), so there the difference is the "
            "start-up's.", ""]
