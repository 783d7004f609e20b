"""How a plant takes its commands and when it steps, without ROS.

A rig's drive holds the latest command of each input (ZOH) and protects itself. This
module is that logic, shared by ``plant_node`` and anything else that stands in for
the rig:

* :class:`CommandInputs`: the two inputs (hub torque [N m], actuator voltage [V]).
  A value that is not finite, or beyond ``PLAUSIBLE_FACTOR`` times its limit, is
  corrupt: it is refused and is not a command. A value beyond the limit is counted
  as clipped and passed on; the plant's own limits (:func:`~flexarm_ros.model.plant.
  limit_inputs`, the one protection layer) clip it.
* :class:`LockstepGate`: simulated time. Sample k steps once every awaited input has
  a command stamped k.
* :class:`Watchdog`: wall clock. Each tick holds the latest commands; an input
  without a fresh command for ``samples`` ticks is driven to zero.
* :class:`PlantRun`: a plant stepped by its commands, in either mode, timed, and
  summed up in a :class:`PlantSummary` (written by the plant node, read by the
  orchestrator).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flexarm_ros.model.config import PlantParams
from flexarm_ros.model.latency import RoundTrip, percentiles_us
from flexarm_ros.model.schema import same_spec, spec, spec_default

if TYPE_CHECKING:       # only named here: the summary's readers (flexarm run) load no numba
    from flexarm_ros.model.plant import Plant

INPUTS = ("torque", "voltage")
"""The plant's inputs, in the order of :data:`~flexarm_ros.model.modal.INPUTS`."""
PLAUSIBLE_FACTOR = 10.0
"""Commands beyond this many times the limit are corrupt (refused), not saturated."""
FIRST_MISSES = 100
"""How many missed samples a summary lists by index."""


@dataclass(frozen=True)
class PlantRunParams:
    """How a plant run is operated (the plant node's parameters besides the model)."""

    mode: str = spec("1", "lockstep (simulated time) or realtime (wall clock)",
                     choices=("lockstep", "realtime"))
    rate_hz: float = same_spec(PlantParams, "rate_hz")
    modes: int | str = same_spec(PlantParams, "modes")
    duration_s: float = spec("s", "simulated duration; 0 runs until stopped", low=0.0)
    command_timeout_s: float = same_spec(PlantParams, "command_timeout_s")
    watchdog_samples: int = same_spec(PlantParams, "watchdog_samples")
    inputs: tuple[str, ...] = spec("1", "commands expected every sample (lockstep: awaited; "
                                   "realtime: a late one is a deadline miss)", choices=INPUTS)
    summary_file: str = spec("1", "write a JSON summary of the run here at the end ('': no)")
    autostart: bool = spec("1", "start by itself (lockstep: once the awaited inputs have "
                           "publishers); else wait for the ~/start service")
    estop_at_s: float = spec_default(0.0, "s", "engage the e-stop at this plant time and "
                                     "announce it on /flexarm/estop (0: never; for tests "
                                     "and demonstrations)", low=0.0)

    @property
    def steps(self) -> int | None:
        """Samples to run (None: until stopped)."""
        return round(self.duration_s * self.rate_hz) if self.duration_s > 0 else None


def run_defaults(plant: PlantParams) -> dict[str, Any]:
    """Defaults of :class:`PlantRunParams`: the configuration's plant section, lockstep,
    until stopped, every input awaited, no summary, starting by itself."""
    return {"mode": "lockstep", "duration_s": 0.0, "inputs": INPUTS, "summary_file": "",
            "autostart": True, "estop_at_s": 0.0, **{f.name: getattr(plant, f.name)
                                  for f in dataclasses.fields(PlantParams)}}


@dataclass
class CommandInputs:
    """The latest command of each input, and what was refused or clipped."""

    limits: dict[str, float]
    """Input -> limit: torque [N m], voltage [V]."""
    latest: dict[str, float] = field(default_factory=lambda: dict.fromkeys(INPUTS, 0.0))
    fresh: dict[str, bool] = field(default_factory=lambda: dict.fromkeys(INPUTS, False))
    """A command came since the last tick (realtime)."""
    ever: dict[str, bool] = field(default_factory=lambda: dict.fromkeys(INPUTS, False))
    clipped: dict[str, int] = field(default_factory=dict)

    def check(self, name: str, value: float) -> str | None:
        """Why ``value`` is not a command of input ``name`` (None: it is one)."""
        limit = self.limits[name]
        if not math.isfinite(value) or abs(value) > PLAUSIBLE_FACTOR * limit:
            return (f"{name} command {value!r}; allowed: finite, within "
                    f"+-{PLAUSIBLE_FACTOR * limit:g} (clipped to +-{limit:g})")
        return None

    def take(self, name: str, value: float) -> bool:
        """Hold a checked command; True on the first one clipped (to log it once)."""
        self.latest[name] = value
        self.fresh[name] = True
        self.ever[name] = True
        if abs(value) <= self.limits[name]:
            return False
        self.clipped[name] = self.clipped.get(name, 0) + 1
        return self.clipped[name] == 1

    def held(self) -> tuple[float, float]:
        """The commands to hold over the next period: (torque [N m], voltage [V])."""
        return self.latest["torque"], self.latest["voltage"]


@dataclass
class LockstepGate:
    """Simulated time: sample k steps once every awaited input answered sample k."""

    awaited: tuple[str, ...]
    pending: dict[str, float] = field(default_factory=dict)

    def offer(self, name: str, sample: int, current: int, value: float) -> bool:
        """A command stamped ``sample`` while the plant is at ``current``; True once the
        step is complete. A late duplicate or a stray stamp is not this step's."""
        if sample != current:
            return False
        self.pending[name] = value
        return all(i in self.pending for i in self.awaited)

    def take(self, inputs: CommandInputs) -> tuple[float, float]:
        """This step's commands (an input not awaited holds its latest) and reset."""
        tau = self.pending.get("torque", inputs.latest["torque"])
        v = self.pending.get("voltage", inputs.latest["voltage"])
        self.pending.clear()
        return tau, v

    def missing(self) -> list[str]:
        """The awaited inputs without a command for this step."""
        return [i for i in self.awaited if i not in self.pending]


@dataclass
class Watchdog:
    """Wall clock: count missed samples and drive a silent input to zero."""

    samples: int
    """Ticks without a fresh command before an input is driven to zero."""
    awaited: tuple[str, ...]
    """Inputs whose absence at a tick is a deadline miss."""
    misses: dict[str, int] = field(default_factory=lambda: dict.fromkeys(INPUTS, 0))
    deadline_misses: int = 0
    first_missed: list[int] = field(default_factory=list)

    def tick(self, k: int, inputs: CommandInputs) -> list[str]:
        """Account for sample ``k``; return the inputs that have just been zeroed."""
        if any(not inputs.fresh[i] for i in self.awaited):
            self.deadline_misses += 1
            if len(self.first_missed) < FIRST_MISSES:
                self.first_missed.append(k)
        stopped = []
        for name in INPUTS:
            self.misses[name] = 0 if inputs.fresh[name] else self.misses[name] + 1
            if self.misses[name] >= self.samples:
                if self.misses[name] == self.samples and inputs.ever[name]:
                    stopped.append(name)
                inputs.latest[name] = 0.0
            inputs.fresh[name] = False
        return stopped


WALL_HZ = 4.0
"""Natural frequency of the travel limits' virtual wall [Hz]."""
WALL_ZETA = 2.0
"""Its damping ratio (overdamped: the hub creeps to the limit, never past it)."""
LIMIT_MARGIN_RAD = 1e-3
"""The wall stands this far inside each limit [rad]."""


@dataclass
class HubGuard:
    """Travel limits ``[low, high]`` of the hub [rad]: the torque driving further out is
    refused near a limit, and the hub is braked.

    The most outward torque allowed is that of a stiff overdamped wall inside the limit,
    ``K (high - margin - theta) - D theta'`` (``K = J w^2``, ``D = 2 zeta J w`` with the
    hub's whole inertia ``J``): far from a limit it allows anything; approaching one it
    brakes in time; at it, it holds. Each sample whose torque it changed is counted.
    """

    low: float
    high: float
    inertia: float
    """The rigid body's inertia about the hub [kg m^2]."""
    limited: int = 0

    def torque(self, tau: float, angle: float, rate: float) -> float:
        """The torque to apply instead of ``tau`` [N m] at ``angle`` [rad], ``rate``."""
        w = 2.0 * math.pi * WALL_HZ
        k, d = self.inertia * w * w, 2.0 * WALL_ZETA * self.inertia * w
        top = k * (self.high - LIMIT_MARGIN_RAD - angle) - d * rate
        bottom = k * (self.low + LIMIT_MARGIN_RAD - angle) - d * rate
        out = min(max(tau, bottom), top)
        if out != tau:
            self.limited += 1
        return out


def step_statistics(walls_s: list[float]) -> dict[str, float]:
    """Median, 99th percentile and largest of step wall times [s] -> [us]."""
    if not walls_s:
        return {}
    us = np.array(walls_s) * 1e6
    return {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)),
            "max": float(us.max())}


@dataclass
class PlantSummary:
    """What a plant's run did: written by the plant node, read by the orchestrator."""

    steps: int = 0
    sim_time_s: float = 0.0
    exit_status: int = 0
    error: str = ""
    rejected: dict[str, int] = field(default_factory=dict)
    clipped: dict[str, int] = field(default_factory=dict)
    deadline_misses: int = 0
    first_missed_samples: list[int] = field(default_factory=list)
    mode: str = ""
    wall_s: float = 0.0
    step_us: dict[str, float] = field(default_factory=dict)
    """Lockstep wall time per step: median, p99, max [us]."""
    rate_hz: float = 0.0
    estop_at_s: float | None = None
    """When the e-stop first held the inputs at zero [s of plant time], or None."""
    estop_samples: int = 0
    """Samples stepped with both inputs held at zero by the e-stop."""
    limit_hits: int = 0
    """Samples whose torque the travel limits changed."""
    started_unix: float = 0.0
    """Wall-clock time of sample 0 [s since the epoch] (0: never started)."""
    finished_unix: float = 0.0
    """Wall-clock time the run ended [s since the epoch]."""
    round_trip_us: dict[str, float] = field(default_factory=dict)
    """Realtime: from a sample going out to its last awaited command coming back: p50,
    p99, p99.9, max [us], and the samples answered and not
    (:class:`~flexarm_ros.model.latency.RoundTrip`)."""
    tick_late_us: dict[str, float] = field(default_factory=dict)
    """Realtime: how far the timer's ticks fell behind the grid of the earliest tick (a
    skipped tick makes every later one a period later): p50, p99, p99.9, max [us]."""

    def describe(self, rejected: int) -> str:
        """One line for the log at the end of a run."""
        trip = self.round_trip_us
        rt = (f", round trip p50 / p99 / max {trip['p50']:.0f} / {trip['p99']:.0f} / "
              f"{trip['max']:.0f} us" if trip else "")
        return (f"finished at step {self.steps} (t = {self.sim_time_s:.3f} s), {rejected} "
                f"rejected, {self.deadline_misses} late{rt}, {self.limit_hits} limited, "
                f"e-stop {self.estop_at_s}")

    def write(self, path: Path) -> None:
        """Write as JSON, atomically (a reader never sees half a file)."""
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(dataclasses.asdict(self), indent=2))
        os.replace(tmp, path)

    @classmethod
    def read(cls, path: Path) -> PlantSummary | None:
        """The summary at ``path``, or None if the plant wrote none (it died first)."""
        try:
            data: dict[str, Any] = json.loads(path.read_text())
        except (OSError, ValueError):
            return None
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


class PlantRun:
    """A plant stepped by its commands: the lockstep gate or the realtime watchdog.

    Parameters
    ----------
    plant
        The sampled plant.
    awaited
        The inputs expected every sample.
    watchdog_samples
        Realtime: silent ticks before an input goes to zero.
    steps
        Samples to run (None: until stopped).
    mode
        ``lockstep`` or ``realtime``.
    """

    def __init__(self, plant: Plant, awaited: tuple[str, ...], watchdog_samples: int,
                 steps: int | None, mode: str, estop_at_s: float = 0.0) -> None:
        self.plant = plant
        self.estop_at_s = estop_at_s
        self.announce_estop: str | None = None
        """The e-stop was engaged at ``estop_at_s``: the caller announces it (and logs
        this)."""
        limits = plant.model.cfg.plant.hub_limits_rad
        rigid = float(plant.model.modes.fe.torque_input @ plant.model.modes.shapes[:, 0])
        self.guard = HubGuard(limits[0], limits[1], 1.0 / rigid**2) if limits else None
        self.estopped = False
        self._zeroed: set[str] = set()
        """Inputs held at zero until a command after the e-stop's release."""
        self.inputs = CommandInputs({"torque": plant.model.torque_limit,
                                     "voltage": plant.model.actuator_limit})
        self.gate = LockstepGate(awaited)
        self.watchdog = Watchdog(watchdog_samples, awaited)
        self.round_trip = RoundTrip(awaited)
        self._ticks: list[float] = []
        self.steps = steps
        self.lockstep = mode == "lockstep"
        self.started = self.finished = False
        self.applied_torque = 0.0
        """The torque held over the last interval [N m] (what sample k reports)."""
        self.summary = PlantSummary(mode=mode, rate_hz=1.0 / plant.model.dt)
        self._walls: list[float] = []
        self._start = self._last = time.monotonic()

    def start(self) -> None:
        """Begin: the caller publishes sample 0."""
        self.started = True
        self._start = self._last = time.monotonic()
        self.summary.started_unix = time.time()

    def command(self, name: str, value: float, sample: int) -> tuple[str | None, bool]:
        """A checked command of ``name`` stamped ``sample``. Returns the warning to log
        if it is the first clipped one, and whether, in lockstep, it completes the
        current step, which the caller then makes with :meth:`step`."""
        first_clip = self.inputs.take(name, value)
        if not self.lockstep:
            self.round_trip.answered(name, sample, time.monotonic())
        if not self.estopped:
            self._zeroed.discard(name)          # a command after the e-stop's release
        ready = (self.lockstep and self.started and not self.finished
                 and self.gate.offer(name, sample, self.plant.k, value))
        clip = (f"{name} command {value:g} beyond the limit +-{self.inputs.limits[name]:g}: "
                "clipped") if first_clip else None
        return clip, ready

    def sent(self) -> None:
        """The current sample went out (realtime: its round trip begins)."""
        if not self.lockstep:
            self.round_trip.sent(self.plant.k, time.monotonic())

    def estop(self, on: bool) -> str | None:
        """Engage (``on``) or release the e-stop; the warning to log if that changed it.
        Engaged, both inputs are zero from the next step; released, each stays zero
        until its next command."""
        if on == self.estopped:
            return None
        self.estopped = on
        if on:
            self._zeroed = set(INPUTS)
            if self.summary.estop_at_s is None:
                self.summary.estop_at_s = self.plant.time
        return (f"e-stop {'engaged: inputs at zero' if on else 'released'} at t = "
                f"{self.plant.time:.3f} s")

    def step(self) -> bool:
        """Hold this step's commands over one period; False once the run is over."""
        tau, v = self.gate.take(self.inputs) if self.lockstep else self.inputs.held()
        if (self.estop_at_s > 0 and self.summary.estop_at_s is None
                and self.plant.time >= self.estop_at_s - 1e-9):
            self.announce_estop = self.estop(True)
        if self.estopped:
            self.summary.estop_samples += 1
        tau = 0.0 if "torque" in self._zeroed else tau
        v = 0.0 if "voltage" in self._zeroed else v
        if self.guard is not None:
            truth = self.plant.truth()
            tau = self.guard.torque(tau, truth.hub_angle, truth.hub_rate)
        self.applied_torque, _ = self.plant.step(tau, v)
        now = time.monotonic()
        self._walls.append(now - self._last)
        self._last = now
        if self.steps is not None and self.plant.k >= self.steps:
            self.finish()
        return not self.finished

    def tick(self) -> list[str]:
        """Realtime: account for this sample's commands; the inputs just zeroed. Also
        when the tick came against its sample, ``now - k dt``: :meth:`finish` takes
        the lateness against the earliest tick's grid (a tick the timer skipped makes
        every later one a period later)."""
        self._ticks.append(time.monotonic() - self.plant.k * self.plant.model.dt)
        return self.watchdog.tick(self.plant.k, self.inputs)

    def timed_out(self, timeout_s: float) -> str | None:
        """Lockstep: why the run must stop, if a step waited longer than ``timeout_s``."""
        if not self.started or self.finished or time.monotonic() - self._last <= timeout_s:
            return None
        return (f"no {' or '.join(self.gate.missing())} command for step {self.plant.k} "
                f"(t = {self.plant.time:.4f} s) within {timeout_s:g} s; are the controller "
                "nodes running?")

    def finish(self, status: int = 0, error: str = "") -> None:
        """End the run and fill in :attr:`summary` (idempotent)."""
        if self.finished:
            return
        self.finished = True
        s = self.summary
        s.exit_status, s.error = status, error
        s.steps, s.sim_time_s = self.plant.k, self.plant.time
        s.clipped = dict(self.inputs.clipped)
        s.deadline_misses = self.watchdog.deadline_misses
        s.first_missed_samples = list(self.watchdog.first_missed)
        s.wall_s = time.monotonic() - self._start if self.started else 0.0
        s.finished_unix = time.time()
        s.step_us = step_statistics(self._walls)
        s.limit_hits = self.guard.limited if self.guard is not None else 0
        s.round_trip_us = self.round_trip.statistics()
        # the earliest tick, once: taken again for every tick (n^2) it held the plant,
        # under SCHED_FIFO, for about 70 s at the end of a 60 s run at 1 kHz
        earliest = min(self._ticks, default=0.0)
        s.tick_late_us = percentiles_us([t - earliest for t in self._ticks])

    def close(self, rejected: dict[str, int], summary_file: str) -> PlantSummary:
        """End the run if it is still going, count the refused commands, and write the
        summary to ``summary_file`` ('': nowhere)."""
        self.finish()
        self.summary.rejected = dict(rejected)
        if summary_file:
            self.summary.write(Path(summary_file))
        return self.summary
