"""The commanded slew's parameters: the set-point steps a shaped reference follows
(:mod:`controllers.reference`, which steps it with a compiled kernel). Apart from the
kernel so that reading a configuration (:mod:`controllers.config`) loads no numba."""

from __future__ import annotations

import math
from dataclasses import dataclass

from flexarm_ros.model.config import HUB_SETPOINT_LIMIT_RAD as SETPOINT_LIMIT_RAD
from flexarm_ros.model.schema import ConfigError, spec, spec_default

RAMP_STEP_S = 0.01
"""A move spread over ``over_s`` is a staircase of steps this far apart [s]."""


@dataclass(frozen=True)
class SetpointStep:
    """A later change of the commanded hub angle."""

    at_s: float = spec("s", "time of the step", low=0.0)
    setpoint_rad: float = spec("rad", "commanded hub angle from then on",
                               low=-SETPOINT_LIMIT_RAD, high=SETPOINT_LIMIT_RAD)
    over_s: float = spec_default(0.0, "s", "spread the move linearly over this long, in "
                                 "steps of 10 ms (0: one step)", low=0.0, high=3600.0)


@dataclass(frozen=True)
class ReferenceParams:
    """The commanded slew (section IV: 0.5 rad at t = 0), and any later steps."""

    setpoint_rad: float = spec("rad", "commanded hub angle", low=-SETPOINT_LIMIT_RAD,
                               high=SETPOINT_LIMIT_RAD)
    start_s: float = spec("s", "time of the set-point step", low=0.0)
    steps: tuple[SetpointStep, ...] = spec_default(
        (), "1", "later set-point steps, in time order: [{at_s, setpoint_rad}]")

    def validate(self, where: str) -> None:
        """The steps come after the first one, in time order, and a ramp ends before the
        next step."""
        times = [self.start_s, *(s.at_s for s in self.steps)]
        if times != sorted(times):
            raise ConfigError(f"reference.steps at_s = {times[1:]}; allowed: in increasing "
                              f"order, from reference.start_s = {self.start_s:g} s on")
        for a, b in zip(self.steps, self.steps[1:], strict=False):
            if a.at_s + a.over_s > b.at_s:
                raise ConfigError(f"reference.steps: the move at {a.at_s:g} s over "
                                  f"{a.over_s:g} s runs into the step at {b.at_s:g} s; "
                                  "allowed: a move ends before the next begins")

    def schedule(self) -> list[tuple[float, float]]:
        """Every commanded step: ``(time [s], hub angle [rad])``, in time order (a move
        with ``over_s`` as its staircase of :data:`RAMP_STEP_S` steps)."""
        out = [(self.start_s, self.setpoint_rad)]
        for s in self.steps:
            n = math.ceil(s.over_s / RAMP_STEP_S - 1e-9)
            if n <= 1:
                out.append((s.at_s, s.setpoint_rad))
                continue
            start = out[-1][1]
            out += [(s.at_s + i * s.over_s / n, start + (s.setpoint_rad - start) * i / n)
                    for i in range(1, n + 1)]
        return out
