"""Fast DDS settings for a process that must hear acknowledgements at once (``flexarm
replay --fast``): its writers' heartbeat period, from ``replay_writers.xml``.

The profile goes in through Fast DDS's own ``FASTRTPS_DEFAULT_PROFILES_FILE``, read when
the process's first participant is made (``rclpy.init``). A user's own profile file, or
another RMW than Fast DDS, is left alone.
"""

from __future__ import annotations

import os
from pathlib import Path

PROFILE = Path(__file__).with_name("replay_writers.xml")
_USER_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def use_fast_acknowledgements() -> bool:
    """Point Fast DDS at :data:`PROFILE` unless the user chose a profile or another RMW;
    call before ``rclpy.init``. Return whether it was set."""
    rmw = os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if rmw != "rmw_fastrtps_cpp" or any(os.environ.get(v) for v in _USER_VARS):
        return False
    os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(PROFILE)
    return True
