"""Fast DDS settings of the project's processes, from its own profile files.

- :data:`GRAPH` (``graph_dds.xml``): every node, the orchestrator's process and what it
  starts. Participants announce themselves every 250 ms and reliable writers send a
  heartbeat every 50 ms (the defaults, 3 s each, cost a six-process run 1.5-3.5 s of
  discovery and the plant up to 3 s in its final wait for acknowledgements).
- :data:`GRAPH_UDP` (``graph_dds_udp.xml``): the plant's process
  (``use_profile(shared_memory=False)``), unless :data:`PLANT_TRANSPORT_VARIABLE` says
  ``shared-memory``, as the orchestrator's does in a lockstep run (below). With
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` rmw_fastrtps always adds Fast DDS's
  shared-memory transport, whatever a profile or ``FASTDDS_BUILTIN_TRANSPORTS`` says;
  this profile sets up the same localhost discovery over UDP alone, and the range
  becomes ``SYSTEM_DEFAULT`` (rmw_fastrtps then leaves the profile's transports as they
  are). Under another range the plant's built-in transports become ``UDPv4``
  (``FASTDDS_BUILTIN_TRANSPORTS``). With ``ROS_STATIC_PEERS`` set, LOCALHOST is left as
  it is (the peers are rmw's to add). Why: a reader's process that stops while it holds
  its shared-memory port's mutex blocks every writer that opens that port. A realtime
  plant was caught in that wait (a futex on shared memory) while the PD process was
  stopped, and stopped stepping; over UDP a stopped reader only misses datagrams, and
  the plant's watchdog acts. In lockstep the plant waits for its readers anyway (for the
  commands, and every 500 messages for their acknowledgements,
  :mod:`flexarm_ros.ros.pacing`), and a stopped reader's port holds it only until the
  reader goes on; there UDP only costs time: a 30 s ``pd_appf`` with six processes took
  13.98 s on shared memory against 18.23 s on UDP (median of 3 taking turns, 2026-12-25;
  ``benchmarks/results.md``, "The plant's transport in lockstep"). So the orchestrator starts a
  lockstep run's plant with ``FLEXARM_PLANT_TRANSPORT=shared-memory``
  (:attr:`flexarm_ros.runs.request.RunRequest.plant_shared_memory`).
- :data:`REPLAY` (``replay_writers.xml``): ``flexarm replay``'s process, whose writers
  send a heartbeat every 1 ms, so that ``--fast`` hears its readers' acknowledgements
  at once.

A profile goes in through Fast DDS's own ``FASTRTPS_DEFAULT_PROFILES_FILE``, read when a
process makes its first participant (``rclpy.init``). A user's own profile file, or
another RMW than Fast DDS, is left alone.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, MutableMapping
from pathlib import Path

from flexarm_ros.model.schema import ConfigError

GRAPH = Path(__file__).with_name("graph_dds.xml")
GRAPH_UDP = Path(__file__).with_name("graph_dds_udp.xml")
REPLAY = Path(__file__).with_name("replay_writers.xml")
VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"
RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"
BUILTIN_TRANSPORTS = "FASTDDS_BUILTIN_TRANSPORTS"
_USER_VARS = (VARIABLE, "FASTDDS_DEFAULT_PROFILES_FILE")
_OURS = {str(GRAPH), str(GRAPH_UDP), str(REPLAY)}
PLANT_TRANSPORT_VARIABLE = "FLEXARM_PLANT_TRANSPORT"
"""Environment variable: the plant process's transport, one of :data:`PLANT_TRANSPORTS`
(unset: ``udp``)."""
PLANT_TRANSPORTS = ("udp", "shared-memory")


def plant_shared_memory(env: Mapping[str, str] | None = None) -> bool:
    """Whether the plant's process keeps Fast DDS's shared memory, as
    :data:`PLANT_TRANSPORT_VARIABLE` in ``env`` (default: this process's environment) says.

    Raises
    ------
    ConfigError
        For a value not in :data:`PLANT_TRANSPORTS`.
    """
    value = (os.environ if env is None else env).get(PLANT_TRANSPORT_VARIABLE, "udp")
    if value not in PLANT_TRANSPORTS:
        raise ConfigError(f"{PLANT_TRANSPORT_VARIABLE}={value!r}; allowed: "
                          f"{' or '.join(PLANT_TRANSPORTS)}")
    return value == "shared-memory"


def use_profile(profile: Path = GRAPH, env: MutableMapping[str, str] | None = None,
                shared_memory: bool = True) -> bool:
    """Point Fast DDS at ``profile`` in ``env`` (default: this process's environment, so
    call it before ``rclpy.init``), unless the user chose a profile of their own or
    another RMW. Return whether it was set.

    ``shared_memory=False`` (the plant's process) keeps Fast DDS's shared-memory
    transport out of the participant, as the module's docstring says, unless the user
    chose the built-in transports (``FASTDDS_BUILTIN_TRANSPORTS``) themselves."""
    env = os.environ if env is None else env
    if env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") != "rmw_fastrtps_cpp":
        return False
    if any(env.get(v) and env.get(v) not in _OURS for v in _USER_VARS):
        return False
    if not shared_memory and not env.get(BUILTIN_TRANSPORTS):
        if env.get(RANGE) != "LOCALHOST":
            env[BUILTIN_TRANSPORTS] = "UDPv4"
        elif not env.get("ROS_STATIC_PEERS"):       # with peers, LOCALHOST is rmw's
            profile, env[RANGE] = GRAPH_UDP, "SYSTEM_DEFAULT"
    env[VARIABLE] = str(profile)
    return True


def use_fast_acknowledgements() -> bool:
    """:func:`use_profile` with :data:`REPLAY`, for ``flexarm replay``."""
    return use_profile(REPLAY)
