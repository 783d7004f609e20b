"""What shared memory for a lockstep plant is worth (``--plant-transport shared-memory``
against ``udp``): whole lockstep commands with node processes, grouped and six processes,
the two settings taking turns, one run of each per round. What it shows is why a lockstep
run's plant defaults to shared memory
(:attr:`flexarm_ros.runs.request.RunRequest.plant_shared_memory`)."""

from __future__ import annotations

from commands import side_by_side

LAYOUTS = (("grouped (2 processes)", ["--grouped"]), ("six processes", []))
SETTINGS = (("shared memory", ["--plant-transport", "shared-memory"]),
            ("UDP", ["--plant-transport", "udp"]))


def plant_transport(repeats: int = 3, duration: float = 30.0) -> list[str]:
    """Median of ``repeats`` per layout and setting: the whole command and its stepping."""
    return ["## The plant's transport in lockstep (`flexarm run --plant-transport`)", "",
            f"`flexarm run pd_appf --duration {duration:g}` (lockstep), median of {repeats}, "
            "the two settings taking turns (whole commands, from outside the process; the "
            "stepping from the plant's summary). The other node processes keep Fast DDS's "
            "shared memory either way (`flexarm_ros/ros/dds_profile.py`).", "",
            *side_by_side(LAYOUTS, SETTINGS, repeats, duration), ""]
