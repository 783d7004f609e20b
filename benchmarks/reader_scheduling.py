"""What SCHED_BATCH for the plant's readers is worth (``--reader-scheduling batch``
against ``normal``): whole lockstep commands with node processes, grouped and six
processes, the two settings taking turns, one run of each per round. What it shows is why
a lockstep run with node processes defaults to ``batch``
(:attr:`flexarm_ros.runs.request.RunRequest.readers_batched`)."""

from __future__ import annotations

from statistics import median

from commands import taking_turns

LAYOUTS = (("grouped (2 processes)", ["--grouped"]), ("six processes", []))
SETTINGS = (("SCHED_BATCH", ["--reader-scheduling", "batch"]),
            ("normal", ["--reader-scheduling", "normal"]))


def reader_scheduling(repeats: int = 3, duration: float = 30.0) -> list[str]:
    """Median of ``repeats`` per layout and setting: the whole command and its stepping."""
    got = taking_turns(LAYOUTS, SETTINGS, repeats, duration)
    rows = []
    for name, _ in LAYOUTS:
        (bw, bs), (nw, ns) = ((median(r["wall"] for r in got[(name, s)]),
                               median(r["stepping"] for r in got[(name, s)]))
                              for s, _ in SETTINGS)
        rows.append(f"| {name} | {bw:.2f} | {duration / bw:.2f} | {bs:.2f} | {nw:.2f} | "
                    f"{duration / nw:.2f} | {ns:.2f} | {nw / bw:.2f} | {ns / bs:.2f} |")
    return ["## The plant's readers under SCHED_BATCH (`flexarm run --reader-scheduling`)", "",
            f"`flexarm run pd_appf --duration {duration:g}` (lockstep), median of {repeats}, "
            "the two settings taking turns (whole commands, from outside the process; the "
            "stepping from the plant's summary). With `batch` every node process but the "
            "plant's runs under SCHED_BATCH (`flexarm_ros/ros/realtime.py`).", "",
            "| layout | batch: wall [s] | RTF | stepping [s] | normal: wall [s] | RTF | "
            "stepping [s] | wall normal / batch | stepping normal / batch |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|", *rows, ""]
