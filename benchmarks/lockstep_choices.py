"""What two lockstep defaults are worth, each against its alternative, in whole lockstep
commands with node processes (grouped and six processes), the two settings taking
turns, one run of each per round:

- ``batch``: the plant's readers under SCHED_BATCH (``--reader-scheduling batch``
  against ``normal``; :attr:`flexarm_ros.runs.request.RunRequest.readers_batched`);
- ``transport``: a lockstep plant on shared memory (``--plant-transport shared-memory``
  against ``udp``; :attr:`flexarm_ros.runs.request.RunRequest.plant_shared_memory`).
"""

from __future__ import annotations

from commands import side_by_side

LAYOUTS = (("grouped (2 processes)", ["--grouped"]), ("six processes", []))


def _section(title: str, why: str, settings: tuple[tuple[str, list[str]], ...],
             repeats: int, duration: float) -> list[str]:
    """A results.md section: ``title``, what was run, ``why``, and the table."""
    return [title, "",
            f"`flexarm run pd_appf --duration {duration:g}` (lockstep), median of {repeats}, "
            "the two settings taking turns (whole commands, from outside the process; the "
            f"stepping from the plant's summary). {why}", "",
            *side_by_side(LAYOUTS, settings, repeats, duration), ""]


def reader_scheduling(repeats: int = 3, duration: float = 30.0) -> list[str]:
    """Median of ``repeats`` per layout and setting: the whole command and its stepping."""
    return _section("## The plant's readers under SCHED_BATCH (`flexarm run "
                    "--reader-scheduling`)",
                    "With `batch` every node process but the plant's runs under SCHED_BATCH "
                    "(`flexarm_ros/ros/realtime.py`).",
                    (("batch", ["--reader-scheduling", "batch"]),
                     ("normal", ["--reader-scheduling", "normal"])), repeats, duration)


def plant_transport(repeats: int = 3, duration: float = 30.0) -> list[str]:
    """Median of ``repeats`` per layout and setting: the whole command and its stepping."""
    return _section("## The plant's transport in lockstep (`flexarm run --plant-transport`)",
                    "The other node processes keep Fast DDS's shared memory either way "
                    "(`flexarm_ros/ros/dds_profile.py`).",
                    (("shared memory", ["--plant-transport", "shared-memory"]),
                     ("UDP", ["--plant-transport", "udp"])), repeats, duration)
