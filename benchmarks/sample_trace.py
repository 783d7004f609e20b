"""Where a lockstep sample's time goes across processes, callback by callback, and what
the machine's two CPUs give two busy processes.

A run with node processes (``flexarm run pd_appf --grouped``: the plant's process and
the controllers'; without ``--grouped``, six) is a loop in lockstep: the plant publishes
a sample, the controllers answer with the commands, the plant steps on both.
:mod:`plugins.trace_callbacks` (a ``sitecustomize`` on PYTHONPATH) records each
subscription callback and each publish in every process, on the monotonic clock they
share. From the records: what each callback costs per sample, and the sample's path from
the plant's first publish to the next sample. The tracer slows the run a little; runs
with and without it take turns, and the table says by how much.

The second table times a pure-Python loop alone and two copies at once: on a machine
with two whole cores the pair takes as long as one alone. What each layout across
processes can gain from running its processes side by side depends on it.
"""

from __future__ import annotations

import bisect
import os
import subprocess
import sys
import tempfile
from collections import defaultdict
from pathlib import Path
from statistics import median

from commands import _run as run_command

REPO = Path(__file__).resolve().parents[1]
TRACER = Path(__file__).resolve().parent / "plugins" / "trace_callbacks"
SENSOR, HUB, CLOCK = "/flexarm/pzt/sensor", "/flexarm/hub/state", "/clock"
TORQUE, ACTUATOR = "/flexarm/hub/torque_command", "/flexarm/pzt/actuator_command"
Record = tuple[str, str, str, int, int]
"""kind (S: a subscription callback, P: a publish), node, topic, start and end [ns]."""


LAYOUTS = (("grouped (2 processes)", ["--grouped"]), ("six processes", []))
"""Name and ``flexarm run`` options of the layouts traced."""


def _run(duration: float, layout: list[str], trace_dir: Path | None) -> tuple[float, int]:
    """One ``flexarm run pd_appf`` in ``layout`` (traced into ``trace_dir``, if given): its
    stepping wall time [s] and steps."""
    env = {} if trace_dir is None else {
        "PYTHONPATH": os.pathsep.join(filter(None, [str(TRACER), str(REPO),
                                                    os.environ.get("PYTHONPATH", "")])),
        "FLEXARM_TRACE_DIR": str(trace_dir)}
    got = run_command("pd_appf", duration, layout, env)
    return got["stepping"], int(got["steps"])


def _load(path: Path) -> list[Record]:
    rows = []
    for line in path.read_text().splitlines():
        kind, node, topic, t0, t1 = line.split()
        rows.append((kind, node, topic, int(t0), int(t1)))
    return rows


def _processes(trace_dir: Path) -> dict[str, list[Record]]:
    """Each node process's records, named by its nodes (``plant`` for the one that
    publishes /clock); the command's (the orchestrator's node) and the zygote's (no
    callback) are left out."""
    found: dict[str, list[Record]] = {}
    for path in trace_dir.glob("trace-*.txt"):
        rows = _load(path)
        nodes = sorted({r[1] for r in rows if r[0] == "S"} - {"flexarm_orchestrator"})
        if any(r[0] == "P" and r[2] == CLOCK for r in rows):
            found["plant"] = rows
        elif nodes:
            found[", ".join(n.removesuffix("_node") for n in nodes)] = rows
    if "plant" not in found or len(found) < 2:
        raise RuntimeError(f"no plant or controllers trace in {trace_dir}")
    return found


def _costs(rows: list[Record], samples: int) -> list[tuple[str, float, float, float]]:
    """(what, calls a sample, median [us], us a sample), costliest first; publishes
    inside a callback are in that callback's time too."""
    spans: dict[str, list[float]] = defaultdict(list)
    for kind, node, topic, t0, t1 in rows:
        what = f"{node} {topic}" if kind == "S" else f"publish {topic}"
        spans[what].append((t1 - t0) / 1e3)
    out = [(what, len(v) / samples, median(v), sum(v) / samples) for what, v in spans.items()]
    return sorted(out, key=lambda r: -r[3])


def _path(plant: list[Record], controllers: list[Record]) -> dict[str, list[float]]:
    """For each sample (the middle 60 %), times [us] from the plant's publish of its
    sensor voltage to the steps of its round trip; ``controllers``: the records of every
    other process, together."""
    sensor = sorted(r[3] for r in plant if r[0] == "P" and r[2] == SENSOR)
    clock_end = sorted(r[4] for r in plant if r[0] == "P" and r[2] == CLOCK)
    got = {t: sorted(r[3] for r in plant if r[0] == "S" and r[2] == t)
           for t in (TORQUE, ACTUATOR)}
    events = sorted((r[3], r[4], r[0], r[2]) for r in controllers)
    starts = [e[0] for e in events]
    steps: dict[str, list[float]] = defaultdict(list)
    n = len(sensor)
    for k in range(n // 5, n * 4 // 5):
        a, b = sensor[k], sensor[k + 1]
        mine = events[bisect.bisect_left(starts, a):bisect.bisect_left(starts, b)]
        out = {t: next((e[1] for e in mine if e[2] == "P" and e[3] == t), None)
               for t in (TORQUE, ACTUATOR)}
        heard = {t: _first_within(got[t], a, b) for t in (TORQUE, ACTUATOR)}
        if not mine or None in out.values() or None in heard.values():
            continue
        steps["plant's three publishes done"].append(clock_end[k] - a)
        steps["controllers' first callback begins"].append(mine[0][0] - a)
        steps["actuator command sent"].append(out[ACTUATOR] - a)  # type: ignore[operator]
        steps["torque command sent"].append(out[TORQUE] - a)      # type: ignore[operator]
        steps["plant has the actuator command"].append(heard[ACTUATOR] - a)  # type: ignore[operator]
        steps["plant has the torque command"].append(heard[TORQUE] - a)  # type: ignore[operator]
        steps["next sample begins"].append(b - a)
        steps["controllers' callbacks, summed"].append(
            sum(e[1] - e[0] for e in mine if e[2] == "S"))
    return {k: [x / 1e3 for x in v] for k, v in steps.items()}


def _first_within(times: list[int], a: int, b: int) -> int | None:
    """The first of the sorted ``times`` in [a, b), or None."""
    i = bisect.bisect_left(times, a)
    return times[i] if i < len(times) and times[i] < b else None


def _pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


LOOP = ("import time\nt = time.perf_counter()\ns = 0\nfor i in range(10**7):\n"
        "    s += i * i\nprint(time.perf_counter() - t)")
"""A fixed pure-Python loop that prints its own wall time [s]."""


def _spin() -> float:
    """Wall time [s] of :data:`LOOP` in a fresh process."""
    return float(subprocess.run([sys.executable, "-c", LOOP], capture_output=True,
                                text=True, check=True).stdout)


def _pair() -> float:
    """Wall time [s] of the later of two copies of :data:`LOOP` started at once."""
    procs = [subprocess.Popen([sys.executable, "-c", LOOP], stdout=subprocess.PIPE,
                              text=True) for _ in range(2)]
    return max(float(p.communicate()[0]) for p in procs)


def _layout(name: str, layout: list[str], repeats: int, duration: float) -> list[str]:
    """One layout's part of the section."""
    plain, traced, counts = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            wall, steps = _run(duration, layout, None)
            plain.append(wall / steps * 1e6)
            (Path(tmp) / str(i)).mkdir()
            wall, steps = _run(duration, layout, Path(tmp) / str(i))
            traced.append(wall / steps * 1e6)
            counts.append(steps)
        middle = sorted(range(repeats), key=lambda i: traced[i])[repeats // 2]
        found = _processes(Path(tmp) / str(middle))
    steps = counts[middle]
    rows = [f"| {proc} | {what} | {calls:.2f} | {med:.1f} | {per:.1f} |"
            for proc, rs in sorted(found.items(), key=lambda kv: kv[0] != "plant")
            for what, calls, med, per in _costs(rs, steps) if per >= 1.0]
    others = sorted((r for proc, rs in found.items() if proc != "plant" for r in rs),
                    key=lambda r: r[3])
    path_rows = [f"| {what} | {median(v):.0f} | {_pct(v, 0.9):.0f} |"
                 for what, v in _path(found["plant"], others).items()]
    return [f"### {name}", "",
            f"`flexarm run pd_appf --duration {duration:g} {' '.join(layout)}`".replace(
                " `", "`"), "",
            f"Stepping per sample, medians of {repeats}: {median(plain):.0f} us without the "
            f"tracer, {median(traced):.0f} us with it "
            f"({median(traced) / median(plain):.2f}x). The tables are the traced run of "
            "median stepping.", "",
            "| process (its nodes) | callback or publish | calls a sample | median [us] | "
            "us a sample |", "|---|---|---:|---:|---:|", *rows, "",
            "The path of one sample, from the plant's publish of its sensor voltage "
            "(samples of the middle 60 % of the run; the controllers' callbacks summed over "
            "their processes):", "", "| step | p50 [us] | p90 [us] |", "|---|---:|---:|",
            *path_rows, ""]


def sample_trace(repeats: int = 3, duration: float = 10.0) -> list[str]:
    """The section: each layout's traced run, the tracer's cost, the machine's pair."""
    parts = [line for name, layout in LAYOUTS
             for line in _layout(name, layout, repeats, duration)]
    alone, pair = [], []
    for _ in range(5):
        alone.append(_spin())
        pair.append(_pair())
    capacity = 2 * median(alone) / median(pair)
    return ["## Where a lockstep sample's time goes across processes (`pd_appf`, 1 kHz, "
            "callback by callback)", "",
            f"Per layout, {repeats} runs with the tracer (`benchmarks/plugins/"
            "trace_callbacks`) and as many without, taking turns. A callback's time holds "
            "what it publishes.", "", *parts,
            "### The machine's two CPUs", "",
            "Two busy processes side by side: a pure-Python loop of 10^7 squares, median of "
            f"5, {median(alone):.2f} s alone and {median(pair):.2f} s for the later of two "
            f"started at once: the two CPUs do {capacity:.2f} times the work of one (2.00 "
            "on two whole cores).", ""]
