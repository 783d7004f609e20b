"""What a user waits for: whole ``flexarm`` commands, timed from outside the process.

Each command runs as a user runs it (a fresh ``python -m flexarm_ros ...`` process);
the layouts take turns, one run of each per round, so that a busy minute on this
shared machine falls on all of them alike. From the plant's summary (its wall-clock
start and end) each run splits into the time to the first sample, the stepping, and
the time from the last sample to the exit.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from statistics import median

REPO = Path(__file__).resolve().parents[1]
LAYOUTS = (("in process", ["--in-process"], {}),
           ("in process, every message through Fast DDS", ["--in-process"],
            {"FLEXARM_HANDOFF": "dds"}),
           ("grouped (2 processes)", ["--grouped"], {}),
           ("six processes", [], {}),
           ("grouped, nodes by exec", ["--grouped"], {"FLEXARM_ZYGOTE": "0"}),
           ("six processes, nodes by exec", [], {"FLEXARM_ZYGOTE": "0"}))
"""Name, options, environment. The processes are forked from the zygote unless
FLEXARM_ZYGOTE=0 (each node started with exec, as before it), and the nodes of one
process hand each other their messages unless FLEXARM_HANDOFF=dds (all through Fast DDS,
as before :mod:`flexarm_ros.ros.handoff`); each pair timed side by side."""


def _timed(args: list[str], env: dict[str, str] | None = None) -> tuple[float, dict]:
    """Wall time of ``flexarm ARGS`` [s], and its --json output (or {})."""
    t0 = time.time()
    res = subprocess.run([sys.executable, "-m", "flexarm_ros", *args], capture_output=True,
                         text=True, cwd=REPO, timeout=900, env={**os.environ, **(env or {})})
    wall = time.time() - t0
    if res.returncode != 0:
        raise RuntimeError(f"flexarm {' '.join(args)}: exit {res.returncode}: "
                           f"{res.stderr[-500:]}")
    return wall, (json.loads(res.stdout) if "--json" in args else {}) | {"_t0": t0,
                                                                          "_t1": t0 + wall}


def _run(scenario: str, duration: float, layout: list[str],
         env: dict[str, str]) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        wall, out = _timed(["run", scenario, "--duration", str(duration), "--json",
                            "--bag-dir", tmp, *layout], env)
        summary = json.loads((Path(out["bag"]) / "plant_summary.json").read_text())
    first = summary["started_unix"] - out["_t0"]
    tail = out["_t1"] - summary["finished_unix"]
    return {"wall": wall, "first": first, "tail": tail, "rtf": duration / wall,
            "stepping": summary["finished_unix"] - summary["started_unix"],
            "steps": summary["steps"]}


def taking_turns(layouts: Sequence[tuple[str, list[str]]],
                 settings: Sequence[tuple[str, list[str]]], repeats: int, duration: float,
                 scenario: str = "pd_appf") -> dict[tuple[str, str], list[dict[str, float]]]:
    """``flexarm run SCENARIO`` in each layout with each setting, one run of each per
    round for ``repeats`` rounds: (layout, setting) -> each run's :func:`_run` figures."""
    got: dict[tuple[str, str], list[dict[str, float]]] = {}
    for _ in range(repeats):
        for name, layout in layouts:
            for setting, options in settings:
                got.setdefault((name, setting), []).append(
                    _run(scenario, duration, [*layout, *options], {}))
    return got


def side_by_side(layouts: Sequence[tuple[str, list[str]]],
                 settings: Sequence[tuple[str, list[str]]], repeats: int, duration: float
                 ) -> list[str]:
    """A markdown table of two settings of ``flexarm run pd_appf``, taking turns
    (:func:`taking_turns`): per layout, each setting's median whole command, real-time
    factor and stepping, and the second's over the first's."""
    (first, _), (second, _) = settings
    got = taking_turns(layouts, settings, repeats, duration)
    rows = []
    for name, _ in layouts:
        (aw, as_), (bw, bs) = ((median(r["wall"] for r in got[(name, s)]),
                                median(r["stepping"] for r in got[(name, s)]))
                               for s, _ in settings)
        rows.append(f"| {name} | {aw:.2f} | {duration / aw:.2f} | {as_:.2f} | {bw:.2f} | "
                    f"{duration / bw:.2f} | {bs:.2f} | {bw / aw:.2f} | {bs / as_:.2f} |")
    return [f"| layout | {first}: wall [s] | RTF | stepping [s] | {second}: wall [s] | RTF | "
            f"stepping [s] | wall {second} / {first} | stepping {second} / {first} |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|", *rows]


def whole_commands(repeats: int = 5, duration: float = 30.0) -> list[str]:
    """Median of ``repeats`` of each command, per layout (issue 18's table)."""
    cases = [(f"`flexarm run pd_appf --duration {duration:g}`", "pd_appf", duration),
             ("`flexarm run pd --duration 0.5`", "pd", 0.5)]
    got: dict[tuple[str, str], list[dict[str, float]]] = {}
    for _ in range(repeats):
        for label, scenario, dur in cases:
            for name, layout, env in LAYOUTS:
                got.setdefault((label, name), []).append(_run(scenario, dur, layout, env))
    helps = [_timed(["--help"])[0] for _ in range(repeats)]
    rows = []
    for (label, name), runs in got.items():
        m = {k: median(r[k] for r in runs) for k in runs[0]}
        rows.append(f"| {label} | {name} | {m['wall']:.2f} | {m['first']:.2f} | "
                    f"{m['tail']:.2f} | {m['rtf']:.2f} |")
    rows.append(f"| `flexarm --help` | - | {median(helps):.2f} | - | - | - |")
    return ["## Whole commands (what the user waits for)", "",
            f"Median of {repeats}, layouts taking turns; from outside the process.", "",
            "| command | layout | wall [s] | to first sample [s] | last sample to exit [s] "
            "| real-time factor |", "|---|---|---:|---:|---:|---:|", *rows, "",
            "The real-time factor is the simulated duration over the whole command's wall "
            "time, start-up and shut-down included.", ""]


SUITE_CASES = (("in process", ["--in-process"], None),
               ("grouped (2 processes)", ["--grouped"], 10.0),
               ("six processes", [], 10.0))
"""Layout, options, ``--duration`` (None: the scenarios' 30 s). The layouts with node
processes run 10 s scenarios, to keep the section to some ten minutes."""


def suite_jobs(repeats: int = 3) -> list[str]:
    """``flexarm suite paper`` (14 runs) one run at a time and two at a time, per layout;
    the two taking turns, median of ``repeats``: what ``--jobs`` is worth, and why its
    default is one per core in process and 1 with node processes."""
    rows = []
    for name, layout, duration in SUITE_CASES:
        walls: dict[int, list[float]] = {1: [], 2: []}
        for _ in range(repeats):
            for jobs in (1, 2):
                with tempfile.TemporaryDirectory() as tmp:
                    args = ["suite", "paper", "--json", "--bag-dir", tmp, "--jobs", str(jobs),
                            *layout, *(["--duration", f"{duration:g}"] if duration else [])]
                    walls[jobs].append(_timed(args)[0])
        one, two = median(walls[1]), median(walls[2])
        rows.append(f"| {name} | {duration or 30:g} | {one:.1f} | {two:.1f} | "
                    f"{one / two:.2f} |")
    return ["## A suite's runs side by side (`flexarm suite paper --jobs N`)", "",
            f"The 14 runs of the paper's suite, whole command, median of {repeats}; "
            "`--jobs 1` and `--jobs 2` taking turns. With 2 the runs go in two Dask "
            "workers (`flexarm_ros/runs/suite_jobs.py`).", "",
            "| layout | scenario length [s] | --jobs 1 [s] | --jobs 2 [s] | speed-up |",
            "|---|---:|---:|---:|---:|", *rows, ""]
