"""What SCHED_BATCH for the plant's readers is worth (``--reader-scheduling batch``
against ``normal``): whole lockstep commands with node processes, grouped and six
processes, the two settings taking turns, one run of each per round. What it shows is why
a lockstep run with node processes defaults to ``batch``
(:attr:`flexarm_ros.runs.request.RunRequest.readers_batched`)."""

from __future__ import annotations

from commands import side_by_side

LAYOUTS = (("grouped (2 processes)", ["--grouped"]), ("six processes", []))
SETTINGS = (("batch", ["--reader-scheduling", "batch"]),
            ("normal", ["--reader-scheduling", "normal"]))


def reader_scheduling(repeats: int = 3, duration: float = 30.0) -> list[str]:
    """Median of ``repeats`` per layout and setting: the whole command and its stepping."""
    return ["## The plant's readers under SCHED_BATCH (`flexarm run --reader-scheduling`)", "",
            f"`flexarm run pd_appf --duration {duration:g}` (lockstep), median of {repeats}, "
            "the two settings taking turns (whole commands, from outside the process; the "
            "stepping from the plant's summary). With `batch` every node process but the "
            "plant's runs under SCHED_BATCH (`flexarm_ros/ros/realtime.py`).", "",
            *side_by_side(LAYOUTS, SETTINGS, repeats, duration), ""]
