"""The graph: real-time factor, per-step latency, executors, realtime deadlines."""

from __future__ import annotations

import contextlib
import dataclasses
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from statistics import median
from typing import Any

from flexarm_ros.model.paths import default_config
from flexarm_ros.ros import spin
from flexarm_ros.runs import orchestrator
from flexarm_ros.runs.orchestrator import RunRequest, RunResult, run
from flexarm_ros.runs.scenarios import load_scenario

SCENARIO = "zvd_p50_is_appf"   # every node runs: shaper, PD, RLS, PPF, recorder


@contextmanager
def _single_threaded() -> Iterator[None]:
    """In this block, in-process runs spin rclpy's SingleThreadedExecutor (the benchmark's
    own variant; the nodes always use the EventsExecutor)."""
    from rclpy.executors import SingleThreadedExecutor

    original = spin.make_executor
    spin.make_executor = lambda context=None: SingleThreadedExecutor(context=context)
    try:
        yield
    finally:
        spin.make_executor = original


def _run(duration: float, *, in_process: bool, realtime: bool = False,
         rate: float | None = None, executor: str = "events",
         scenario: str = SCENARIO, grouped: bool = False,
         scheduling: dict[str, Any] | None = None) -> RunResult:
    if executor == "single" and not in_process:
        raise ValueError("the SingleThreadedExecutor variant runs in process only")
    with tempfile.TemporaryDirectory() as tmp, (
            _single_threaded() if executor == "single" else contextlib.nullcontext()):
        r = run(RunRequest(load_scenario(scenario), default_config(), Path(tmp),
                           duration_s=duration, in_process=in_process,
                           grouped=grouped, realtime=realtime, rate_hz=rate,
                           scheduling=scheduling or {}))
    if r.status != 0:
        raise RuntimeError(f"benchmark run failed: {r.reason}")
    return r


def lockstep(repeats: int = 5, duration: float = 30.0) -> list[str]:
    """RTF and per-step latency of a full 30 s scenario, in process and in processes.

    The three EventsExecutor layouts take turns (one run of each per round), so that a
    busy minute on this shared machine falls on all of them alike."""
    layouts = (("one process, EventsExecutor", True, False),
               ("two processes (plant; controllers + recorder), EventsExecutor", False, True),
               ("six processes (one per node), EventsExecutor", False, False))
    results: dict[str, list[RunResult]] = {label: [] for label, _, _ in layouts}
    for _ in range(repeats):
        for label, in_process, grouped in layouts:
            results[label].append(_run(duration, in_process=in_process, grouped=grouped))
    single = "one process, SingleThreadedExecutor"
    results[single] = [_run(5.0, in_process=True, executor="single")]
    rows = []
    for label, runs in results.items():
        ranked = sorted(runs, key=lambda r: r.realtime_factor)
        mid = ranked[len(ranked) // 2]
        rtf = median(r.realtime_factor for r in runs)
        spread = (f"{ranked[0].realtime_factor:.2f}-{ranked[-1].realtime_factor:.2f}"
                  if len(runs) > 1 else "-")
        step = mid.step_us
        msgs = sum(runs[0].message_counts.values()) / runs[0].steps
        rows.append(f"| {label} | {runs[0].sim_time_s:.0f} | {rtf:.2f} | {spread} | "
                    f"{rtf * 1000:.0f} | {step.get('median', 0):.0f} | "
                    f"{step.get('p99', 0):.0f} | {msgs:.1f} |")
    return ["## Graph in lockstep (1 kHz, scenario zvd_p50_is_appf: all six nodes)", "",
            "| layout and executor | simulated [s] | real-time factor (median) | range "
            "| steps/s | step median [us] | step p99 [us] | messages recorded per step |",
            "|---|---|---|---|---|---|---|---|", *rows, "",
            f"Real-time factor: simulated time over the plant's wall time from start to the "
            f"last step; median and range of {repeats} runs, the layouts taking turns (one "
            "5 s run for the SingleThreadedExecutor). A step is the wall time from one "
            "sample going out to the next (of the median run). Two processes is "
            "`flexarm run --grouped`: the plant (or a driver) alone, the controllers and the "
            "recorder in `flexarm_ros.runs.container`.", ""]


@contextmanager
def _writer_process(on: bool) -> Iterator[None]:
    """Runs in this block give the recorder ``writer_process:=on`` in every layout."""
    original = orchestrator.compose

    def compose(*args: Any, **kwargs: Any) -> list[Any]:
        return [dataclasses.replace(n, params={**n.params, "writer_process": on})
                if n.name == "recorder_node" else n for n in original(*args, **kwargs)]

    orchestrator.compose = compose      # type: ignore[assignment]
    try:
        yield
    finally:
        orchestrator.compose = original  # type: ignore[assignment]


def recorder_writer(repeats: int = 3, duration: float = 30.0) -> list[str]:
    """Where the recorder writes the bag, side by side in each layout (runs alternate)."""
    rows = []
    for label, in_process, grouped in (("one process", True, False),
                                       ("two processes (grouped)", False, True)):
        rtf: dict[bool, list[float]] = {False: [], True: []}
        for _ in range(repeats):
            for on in (False, True):
                with _writer_process(on):
                    rtf[on].append(_run(duration, in_process=in_process,
                                        grouped=grouped).realtime_factor)
        off, on = median(rtf[False]), median(rtf[True])
        rows.append(f"| {label} | {off:.2f} | {on:.2f} | {on / off:.2f} |")
    return [f"## Where the recorder writes the bag (lockstep, 1 kHz, {duration:g} s)", "",
            "| layout | RTF, written in the callback | RTF, helper process | ratio |",
            "|---|---|---|---|", *rows, "",
            f"Median of {repeats} runs each, alternating. The orchestrator uses the helper "
            "process in one process only.", ""]


FIFO = {"rt_priority": 80, "lock_memory": True}
"""The realtime benchmark's SCHED_FIFO setting (``flexarm run --rt-priority 80
--lock-memory``)."""


def realtime(rates: tuple[float, ...] = (250.0, 500.0, 1000.0),
             duration: float = 30.0, at_1khz: float = 60.0) -> list[str]:
    """Deadline misses and the command round trip's distribution at several rates, per
    layout, with the normal scheduler and with SCHED_FIFO + mlockall (wall clock)."""
    from flexarm_ros.runs.graph import realtime_scheduling

    rows, held = [], []
    for label, grouped in (("grouped", True), ("six processes", False)):
        fifo = realtime_scheduling(FIFO, grouped)
        split = {n: {**v, "cpus": "0" if n == "plant_node" else "1"} for n, v in fifo.items()}
        for sched_label, sched in (("normal", {}), ("SCHED_FIFO 80 + mlockall", fifo),
                                   ("SCHED_FIFO 80 + mlockall, plant on CPU 0, the rest on 1",
                                    split)):
            best, held_so_far = None, True
            for rate in rates:
                try:
                    r = _run(at_1khz if rate >= 1000 else duration, in_process=False,
                             realtime=True, rate=rate, grouped=grouped, scheduling=sched)
                except RuntimeError as exc:       # a run that failed is a result too
                    rows.append(f"| {label} | {sched_label} | {rate:g} | - | - | {exc} "
                                "| - | - | - | - | - |")
                    held_so_far = False
                    continue
                share = r.deadline_misses / max(1, r.steps)
                trip, late = r.round_trip_us, r.tick_late_us
                q = " | ".join(f"{trip.get(k, float('nan')):.0f}"
                               for k in ("p50", "p99", "p99.9", "max"))
                rows.append(f"| {label} | {sched_label} | {rate:g} | {r.steps} | "
                            f"{r.deadline_misses} | {share * 100:.3f} % | {q} | "
                            f"{late.get('p99', float('nan')):.0f} / "
                            f"{late.get('max', float('nan')):.0f} |")
                held_so_far = held_so_far and share < 1e-3
                if held_so_far:          # the highest rate that held, as did all below it
                    best = rate
            held.append(f"{label}, {sched_label}: "
                        + (f"{best:g} Hz" if best else "none of the rates tried"))
    return ["## Realtime mode (separate processes, scenario zvd_p50_is_appf)", "",
            f"{duration:g} s per run ({at_1khz:g} s at 1000 Hz).", "",
            "| layout | scheduling | rate [Hz] | samples | deadline misses | share | "
            "round trip p50 [us] | p99 | p99.9 | max | ticks late p99 / max [us] |",
            "|---|---|---|---|---|---|---|---|---|---|---|", *rows, "",
            f"Highest rate with fewer than 0.1 % missed deadlines: {'; '.join(held)}. A miss "
            "is a tick at which a command answering the previous sample had not arrived. "
            "The round trip is measured at the plant, from a sample going out to the last "
            "of its commands coming back. A tick's lateness is how far the plant's timer "
            "tick fell behind the grid of the earliest tick; a tick the timer skipped (it "
            "came more than a period late) makes every later one a period later, so the "
            "largest figure is how far the plant's samples fell behind the wall clock.", ""]
