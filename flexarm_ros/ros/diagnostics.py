"""``/diagnostics``: each node's health, once a second of its own clock.

Every node publishes a ``diagnostic_msgs/DiagnosticArray`` holding one
``DiagnosticStatus`` named after the node, as ``diagnostic_updater`` does: level OK,
WARN or ERROR, a message (what is wrong, or "ok"), and key/value pairs. The pairs
every node has are ``rate_hz`` (samples it handled per second of its clock, since the
last report) and what its :class:`Health` adds: rejected inputs, deadline misses, the
estimator's state and error, the PPF's margin to eq. 52, what the recorder wrote.

"Its own clock" is the node's ROS clock (a node with ``use_sim_time`` reports once a
simulated second), except in lockstep, where a node's time is its samples' stamps: it
reports when a stamp it handles reaches the next whole second of simulated time, so a
lockstep bag holds one report per node and simulated second, however fast the run.
``rate_hz`` is always per second of the node's ROS clock (in lockstep: how fast the
loop runs). The publisher is not behind the run's match gate: diagnostics are not part
of the lockstep loop, and the recorder's drain does not wait for them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from flexarm_ros.ros import contract as c

OK, WARN, ERROR = 0, 1, 2
"""DiagnosticStatus levels."""


@dataclass
class Health:
    """What a node says of itself in one report."""

    values: dict[str, Any] = field(default_factory=dict)
    """Key/value pairs (numbers, flags and text; written as text)."""
    warnings: list[str] = field(default_factory=list)
    """Why the level is WARN (each goes into the message)."""
    errors: list[str] = field(default_factory=list)
    """Why the level is ERROR."""

    @property
    def level(self) -> int:
        """ERROR with any error, WARN with any warning, else OK."""
        return ERROR if self.errors else WARN if self.warnings else OK

    @property
    def message(self) -> str:
        """The errors, then the warnings, or 'ok'."""
        return "; ".join(self.errors + self.warnings) or "ok"


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


class Diagnostics:
    """Publishes ``node``'s :class:`Health` on ``/diagnostics`` every ``period_s`` of the
    node's clock. Call :meth:`count` once per sample handled (for ``rate_hz``).
    ``health(last)`` makes each report; ``last`` is a dict it may keep counts in from one
    report to the next (to warn while they grow). ``samples``, if given, is read for
    ``rate_hz`` instead of what :meth:`count` counted; ``stamp``, if given and not None,
    stamps a timer's report (the recorder's latest sample time in lockstep)."""

    def __init__(self, node: Any, health: Callable[[dict[str, int]], Health],
                 samples: Callable[[], int] | None = None, period_s: float = 1.0,
                 lockstep: bool = False, stamp: Callable[[], int | None] | None = None,
                 hardware_id: str = "flexarm") -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        self.node, self.health, self.hardware_id = node, health, hardware_id
        self.samples = 0
        self._read, self._stamp = samples, stamp
        self.last: dict[str, int] = {}
        self._since = (0, node.get_clock().now().nanoseconds)
        self._array = DiagnosticArray
        self.pub = node.create_publisher(DiagnosticArray, c.DIAGNOSTICS.name,
                                         c.qos_profile(c.DIAGNOSTICS.qos))
        self.period_ns = round(period_s * 1e9)
        self._next_ns = self.period_ns
        self.timer = None if lockstep else node.create_timer(period_s, self.publish)

    def count(self, stamp_ns: int | None = None) -> None:
        """One more sample handled (stamped ``stamp_ns``: in lockstep, a report goes out
        when the stamps reach the next whole period)."""
        self.samples += 1
        if self.timer is None and stamp_ns is not None and stamp_ns >= self._next_ns:
            self._next_ns += self.period_ns * max(1, (stamp_ns - self._next_ns)
                                                  // self.period_ns + 1)
            self.publish(stamp_ns)

    def rate_hz(self, now_ns: int) -> float:
        """Samples per second of the node's clock since the last report."""
        now = self._read() if self._read is not None else self.samples
        samples, then = self._since
        self._since = (now, now_ns)
        return (now - samples) / ((now_ns - then) * 1e-9) if now_ns > then else 0.0

    def status(self, now_ns: int) -> Any:
        """The DiagnosticStatus of this moment."""
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        h = self.health(self.last)
        values = {"rate_hz": self.rate_hz(now_ns), **h.values}
        return DiagnosticStatus(level=bytes([h.level]), name=self.node.get_name(),
                                message=h.message, hardware_id=self.hardware_id,
                                values=[KeyValue(key=k, value=_text(v))
                                        for k, v in values.items()])

    def publish(self, stamp_ns: int | None = None) -> None:
        """Send one report, stamped ``stamp_ns`` (default: now on the node's clock); the
        rate is always over the node's clock."""
        from builtin_interfaces.msg import Time

        now = self.node.get_clock().now().nanoseconds
        msg = self._array(status=[self.status(now)])
        if stamp_ns is None and self._stamp is not None:
            stamp_ns = self._stamp()
        ns = now if stamp_ns is None else stamp_ns
        msg.header.stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        if self.node.context.ok():
            self.pub.publish(msg)


def input_health(rejections: Any, estopped: bool, last: dict[str, int]) -> Health:
    """The part every node has: rejected inputs (a WARN while more arrive; ``last`` holds
    the previous report's total, updated here) and the e-stop."""
    total = rejections.total
    h = Health({"rejected_inputs": total,
                **{f"rejected_{k.replace(' ', '_')}": n for k, n in rejections.counts.items()},
                "estop": estopped})
    if total > last.get("total", 0):
        h.warnings.append(f"{total - last.get('total', 0)} inputs rejected since the last "
                          "report")
    last["total"] = total
    if estopped:
        h.warnings.append("e-stop engaged")
    return h


def plant_health(run: Any, rejections: Any, last: dict[str, int]) -> Health:
    """The plant's (or a driver's) report from its :class:`~flexarm_ros.model.plant_io.
    PlantRun`: samples, deadline misses (a WARN while more are missed), travel-limit hits,
    and the run's error once it failed."""
    s, misses = run.summary, run.watchdog.deadline_misses
    h = input_health(rejections, run.estopped, last)
    h.values.update(steps=run.plant.k, sim_time_s=run.plant.time, deadline_misses=misses,
                    limit_hits=run.guard.limited if run.guard is not None else 0,
                    state="finished" if run.finished else "running" if run.started
                    else "waiting to start")
    if misses > last.get("misses", 0):
        h.warnings.append(f"{misses - last.get('misses', 0)} deadlines missed since the last "
                          "report")
    last["misses"] = misses
    if s.exit_status and s.error:
        h.errors.append(s.error)
    return h
