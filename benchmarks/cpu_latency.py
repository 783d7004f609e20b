"""What the run's CPU wake-up latency request is worth (``--cpu-latency 0`` against
``--cpu-latency off``): whole lockstep commands per layout, and the deadlines of a
realtime run at 1 kHz. The two settings take turns, one run of each per round. What
they show is why the default (``auto``) holds 0 us with node processes and nothing in
one process (:attr:`flexarm_ros.runs.request.RunRequest.cpu_latency_asked`)."""

from __future__ import annotations

import tempfile
from statistics import median

from commands import _timed, taking_turns

LOCKSTEP = (("in process", ["--in-process"]), ("grouped (2 processes)", ["--grouped"]),
            ("six processes", []))
"""Layout name and options, for ``flexarm run pd_appf --duration 30``."""
SETTINGS = (("held at 0 us", ["--cpu-latency", "0"]), ("off", ["--cpu-latency", "off"]))
REALTIME = ["--realtime", "--rate", "1000", "--grouped", "--rt-priority", "80",
            "--lock-memory"]
"""The realtime case: grouped at 1 kHz under SCHED_FIFO 80 and mlockall, as the
realtime section's best layout (``flexarm_ros.runs.graph.realtime_scheduling``)."""


def cpu_latency(repeats: int = 3, duration: float = 30.0, rt_duration: float = 20.0
                ) -> list[str]:
    """Median of ``repeats`` per layout and setting, the settings taking turns."""
    got = taking_turns(LOCKSTEP, SETTINGS, repeats, duration)
    rows = []
    for name, _ in LOCKSTEP:
        held, off = (median(r["wall"] for r in got[(name, s)]) for s, _ in SETTINGS)
        rows.append(f"| {name} | {held:.2f} | {duration / held:.2f} | {off:.2f} | "
                    f"{duration / off:.2f} | {off / held:.2f} |")
    rt: dict[str, list[dict]] = {}
    for _ in range(repeats):
        for setting, options in SETTINGS:
            with tempfile.TemporaryDirectory() as tmp:
                _, out = _timed(["run", "zvd_p50_is_appf", "--duration", f"{rt_duration:g}",
                                 "--json", "--bag-dir", tmp, *REALTIME, *options])
            rt.setdefault(setting, []).append(out)
    rt_rows = []
    for setting, _ in SETTINGS:
        runs = rt[setting]
        missed = [100.0 * r["deadline_misses"] / r["steps"] for r in runs]
        trip = {q: median(r["round_trip_us"][q] for r in runs) for q in ("p50", "p99", "p99.9")}
        rt_rows.append(f"| {setting} | {median(missed):.3f} | "
                       f"{' / '.join(f'{m:.3f}' for m in missed)} | {trip['p50']:.0f} | "
                       f"{trip['p99']:.0f} | {trip['p99.9']:.0f} |")
    return ["## CPU wake-up latency (`flexarm run --cpu-latency`)", "",
            f"Median of {repeats}, the two settings taking turns (whole commands, from "
            "outside the process). Held, the run keeps `/dev/cpu_dma_latency` at 0 us "
            "while its nodes run: idle CPUs poll instead of halting "
            "(`flexarm_ros/ros/cpu_latency.py`).", "",
            f"`flexarm run pd_appf --duration {duration:g}` (lockstep):", "",
            "| layout | held: wall [s] | held: real-time factor | off: wall [s] "
            "| off: real-time factor | off / held |", "|---|---:|---:|---:|---:|---:|",
            *rows, "",
            f"`flexarm run zvd_p50_is_appf --duration {rt_duration:g} "
            f"{' '.join(REALTIME)}` (median of the medians of each run's round trip):", "",
            "| setting | deadlines missed [%] | each run [%] | round trip p50 [us] | p99 [us] "
            "| p99.9 [us] |", "|---|---:|---|---:|---:|---:|", *rt_rows, ""]
