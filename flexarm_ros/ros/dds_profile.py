"""Fast DDS settings of the project's processes, from its own profile files.

- :data:`GRAPH` (``graph_dds.xml``): every node, the orchestrator's process and what it
  starts. Participants announce themselves every 250 ms and reliable writers send a
  heartbeat every 50 ms (the defaults, 3 s each, cost a six-process run 1.5-3.5 s of
  discovery and the plant up to 3 s in its final wait for acknowledgements).
- :data:`REPLAY` (``replay_writers.xml``): ``flexarm replay``'s process, whose writers
  send a heartbeat every 1 ms, so that ``--fast`` hears its readers' acknowledgements
  at once.

A profile goes in through Fast DDS's own ``FASTRTPS_DEFAULT_PROFILES_FILE``, read when a
process makes its first participant (``rclpy.init``). A user's own profile file, or
another RMW than Fast DDS, is left alone.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping
from pathlib import Path

GRAPH = Path(__file__).with_name("graph_dds.xml")
REPLAY = Path(__file__).with_name("replay_writers.xml")
VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"
_USER_VARS = (VARIABLE, "FASTDDS_DEFAULT_PROFILES_FILE")
_OURS = {str(GRAPH), str(REPLAY)}


def use_profile(profile: Path = GRAPH, env: MutableMapping[str, str] | None = None) -> bool:
    """Point Fast DDS at ``profile`` in ``env`` (default: this process's environment, so
    call it before ``rclpy.init``), unless the user chose a profile of their own or
    another RMW. Return whether it was set."""
    env = os.environ if env is None else env
    if env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") != "rmw_fastrtps_cpp":
        return False
    if any(env.get(v) and env.get(v) not in _OURS for v in _USER_VARS):
        return False
    env[VARIABLE] = str(profile)
    return True


def use_fast_acknowledgements() -> bool:
    """:func:`use_profile` with :data:`REPLAY`, for ``flexarm replay``."""
    return use_profile(REPLAY)
