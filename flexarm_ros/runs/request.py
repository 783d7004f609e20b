"""What a run is asked to do (:class:`RunRequest`) and what it reports (:class:`RunResult`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from flexarm_ros.runs.scenarios import Scenario

REALTIME_DEFAULT_HZ = 500.0
READER_SCHEDULING = ("batch", "normal")
"""The policies the plant's readers may run under (:attr:`RunRequest.reader_scheduling`)."""
PLANT_TRANSPORT = ("auto", "shared-memory", "udp")
"""What the plant's process may talk over (:attr:`RunRequest.plant_transport`)."""


@dataclass(frozen=True)
class RunRequest:
    """What to run, and how."""

    scenario: Scenario
    base_config: Path
    bag_root: Path
    duration_s: float | None = None
    in_process: bool = False
    grouped: bool = False
    """Separate processes, but the controllers and the recorder share one
    (:mod:`flexarm_ros.runs.container`); the plant keeps its own."""
    realtime: bool = False
    rate_hz: float | None = None
    overrides: Mapping[str, Any] = field(default_factory=dict)
    run_id: str | None = None
    discovery_timeout_s: float = 60.0
    estimator_start_s: float = 0.0
    """rls_node ignores the samples stamped before this [s] (it joins a run already under
    way), as the ROS-free loop's ``estimator_start_s``."""
    domain_id: int | None = None
    """Run on this ROS domain (the caller holds it); None: a free one, allocated."""
    estop_at_s: float | None = None
    """Engage the e-stop at this plant time [s] (for tests and demonstrations); the run
    goes on to its duration with the inputs at zero and ends with status 1."""
    command_key: Path | None = None
    """The run's command key file (:mod:`flexarm_ros.ros.authority`); None: a fresh one
    per run (with a driver: none, unless given, as the driver must verify with it)."""
    also_allowed: tuple[str, ...] = ()
    """Node names whose signed commands the plant applies besides the graph's own
    commanders (a user's own controller holding the run's key)."""
    live_port: int | None = None
    """Serve the run's topics on a Foxglove WebSocket on this port (0: any free one;
    :mod:`flexarm_ros.runs.live`); None: no live view."""
    scheduling: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    """Node name -> its :class:`~flexarm_ros.ros.realtime.SchedulingParams` values
    (``rt_priority``, ``cpus``, ``lock_memory``): how a realtime run's processes are
    scheduled. In one process every node shares the orchestrator's."""
    external_plant: bool = False
    """A hardware driver (or any node honouring the contract) replaces plant_node: the
    graph runs in realtime, and the run lasts ``duration_s`` of wall time."""
    max_missed_percent: float | None = None
    """A realtime run that missed more than this share of its deadlines [%] ends with
    status 1 (:func:`~flexarm_ros.runs.orchestrator.over_budget`); None: reported only."""
    cpu_latency_us: int | Literal["auto"] | None = "auto"
    """The CPU wake-up latency the run asks the kernel for while its nodes run [us]
    (:mod:`flexarm_ros.ros.cpu_latency`; 0: idle CPUs poll); None: nothing asked; auto:
    0 with node processes, nothing in one process (:attr:`cpu_latency_asked`)."""

    reader_scheduling: Literal["batch", "normal"] = "batch"
    """The scheduling policy of the plant's readers in a lockstep run with node
    processes (every node process but the plant's): ``batch`` (``SCHED_BATCH``) or
    ``normal``; in one process, or in realtime, the nodes keep theirs whatever it says
    (:attr:`readers_batched`)."""

    @property
    def readers_batched(self) -> bool:
        """Whether the node processes but the plant's run under ``SCHED_BATCH``: in a
        lockstep run with node processes unless ``reader_scheduling`` is ``normal``.
        Their wake-ups then leave the plant its CPU while it sends a sample: a 30 s
        ``pd_appf`` with six processes took 18.1 s against 22.2 s (median of 3; 10 s of
        it stepped in 5.76 s against 7.87 s, median of 5), grouped 12.8 s against 12.7 s
        (``benchmarks/results.md``, "The plant's readers under SCHED_BATCH"). Realtime
        runs are not changed: their scheduling is measured apart (``--rt-priority``)."""
        return self.reader_scheduling == "batch" and not (self.in_process or self.realtime)

    plant_transport: Literal["auto", "shared-memory", "udp"] = "auto"
    """What plant_node's own process talks over with node processes: ``shared-memory``
    (Fast DDS's, beside UDP), ``udp`` (UDP alone), or ``auto``: shared memory in lockstep,
    UDP in realtime (:attr:`plant_shared_memory`). In one process, and with a driver,
    it says nothing."""

    @property
    def plant_shared_memory(self) -> bool:
        """Whether plant_node's process keeps Fast DDS's shared memory
        (:func:`flexarm_ros.ros.dds_profile.plant_shared_memory`): with ``auto``, in
        lockstep. A reader's process stopped while it held its shared-memory port's
        lock holds every writer to that port until it goes on. A realtime plant must
        step on through that (a stopped PD: its watchdog zeroes the torque), so in
        realtime it talks UDP alone. A lockstep plant waits for its readers in any
        case, and there UDP only costs time: a 30 s ``pd_appf`` with six processes took
        13.98 s on shared memory against 18.23 s on UDP, grouped 11.43 s against 12.71 s
        (medians of 3 taking turns; ``benchmarks/results.md``, "The plant's transport in
        lockstep")."""
        if self.plant_transport == "auto":
            return not self.realtime
        return self.plant_transport == "shared-memory"

    @property
    def cpu_latency_asked(self) -> int | None:
        """The latency asked for [us], or None: ``auto`` is 0 with node processes (their
        samples cross between processes, each crossing a wake-up: a 30 s grouped
        ``pd_appf`` ran 1.32x faster held, six processes 1.04x, realtime grouped at 1 kHz
        missed 0.14 % of its deadlines against 0.55 %) and nothing in one process (0.90x
        held, lockstep; no difference in realtime), ``benchmarks/results.md``, "CPU
        wake-up latency"."""
        if self.cpu_latency_us == "auto":
            return None if self.in_process else 0
        return self.cpu_latency_us

    @property
    def layout(self) -> str:
        """The layout's name in the run's summary: in-process, grouped or processes."""
        return ("in-process" if self.in_process else
                "grouped" if self.grouped else "processes")


@dataclass
class RunResult:
    """The summary printed by ``flexarm run`` (and written as ``run.json``)."""

    scenario: str
    status: int
    reason: str
    bag: str
    config: str
    """The base configuration file the scenario's overrides were merged into."""
    layout: str
    mode: str
    rate_hz: float
    steps: int = 0
    sim_time_s: float = 0.0
    wall_s: float = 0.0
    realtime_factor: float = 0.0
    estimates_hz: list[float] = field(default_factory=list)
    flag_time_s: float | None = None
    rejected: dict[str, int] | str = field(default_factory=dict)
    """The plant's rejected inputs by kind ("unknown" with a driver)."""
    deadline_misses: int | str = 0
    """Realtime: samples the plant stepped without a fresh command; with a driver, the
    commands that reached the graph's monitor more than a period after their sample."""
    round_trip_us: dict[str, float] = field(default_factory=dict)
    """Realtime: from a sample going out to its last command coming back, at the plant:
    p50, p99, p99.9, max [us], answered, unanswered."""
    tick_late_us: dict[str, float] = field(default_factory=dict)
    """Realtime: how far the plant's timer ticks fell behind the grid of the earliest tick
    (a skipped tick makes every later one a period later): p50, p99, p99.9, max [us]."""
    message_counts: dict[str, int] = field(default_factory=dict)
    step_us: dict[str, float] | str = field(default_factory=dict)
    """Lockstep wall time per step: median, p99, max [us] ("unknown" with a driver)."""
    failure_detected_unix: float | None = None
    driver: str = "plant_node"
    """Who stepped the plant: plant_node, or "external" (a hardware driver)."""
    command_lateness_ms: dict[str, float] | str = field(default_factory=dict)
    """With a driver: each command's arrival after its sample's, at the graph's monitor:
    median, p99, max [ms]."""
    stamp_gaps: int | str = 0
    """With a driver: gaps of more than 1.5 periods in its sample stamps."""
    largest_stamp_gap_s: float = 0.0
    estop_at_s: float | None = None
    """When the e-stop held the inputs at zero [s of plant time], or None."""
    limit_hits: int = 0
    """Samples whose torque the hub's travel limits changed."""
    cpu_latency: str = "not asked"
    """The CPU wake-up latency held while the run went ("0 us, held"), or why none was
    (:class:`~flexarm_ros.ros.cpu_latency.CpuLatency`)."""
    reader_scheduling: str = "normal"
    """The plant's readers' policy: SCHED_BATCH (lockstep with node processes), or
    normal."""
    plant_transport: str = ""
    """What plant_node's process talked over: "shared memory" (lockstep), "UDP"
    (realtime), or "" (in one process, or a driver)."""

    def as_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return dataclasses.asdict(self)
