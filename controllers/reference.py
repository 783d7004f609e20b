"""The shaped hub reference: set-point steps convolved with an input shaper.

Every change of set-point at time ``t0`` adds a step of the difference, shaped by
the same impulse sequence (a linear filter), so any sequence of set-points works.
A staircase has zero rate between its steps, so the reference rate is 0.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from controllers.reference_params import (
    RAMP_STEP_S,
    SETPOINT_LIMIT_RAD,
    ReferenceParams,
    SetpointStep,
)
from controllers.shaper_families import Shaper
from flexarm_ros.model.kernels import bind, kernel, record

__all__ = ["RAMP_STEP_S", "SETPOINT_LIMIT_RAD", "ReferenceParams", "SetpointStep",
           "ShapedReference", "ShaperTable", "StepQueue", "reached_sum", "reference_at",
           "shaped_step"]

Array = NDArray[np.float64]

class ShaperTable(NamedTuple):
    """The impulse sequence a reference is shaped by (kernel constants)."""

    times: Array
    """Impulse times [s], ascending from 0."""
    amplitudes: Array
    """Impulse amplitudes [1], summing to 1."""
    duration: float
    """Time of the last impulse [s]."""
    shaped: bool
    """False: steps apply at once (no shaper)."""


STEPS_HEAD = np.dtype([("folded", np.float64), ("pending", np.int64)])
"""The scalars of a reference: ``folded`` [rad], the sum of the steps already folded in,
and ``pending``, how many steps are still being shaped."""


class StepQueue(NamedTuple):
    """The steps still being shaped (kernel state)."""

    t0: Array
    """Start times [s] of the pending steps (the first ``head.pending`` entries)."""
    amp: Array
    """Their amplitudes [rad]."""
    head: np.recarray
    """One record of :data:`STEPS_HEAD`."""


@kernel
def reached_sum(times: Array, amplitudes: Array, elapsed: float) -> float:
    """Sum of the impulses applied by ``elapsed`` [s] after the step (1e-12 s slack)."""
    total = 0.0
    for j in range(times.size):
        if times[j] <= elapsed + 1e-12:
            total += amplitudes[j]
    return total


@kernel
def reference_at(table: ShaperTable, steps: StepQueue, t: float) -> float:
    """Reference angle [rad] at ``t`` [s]; advances ``steps``.

    Once every pending step is past the shaper's last impulse, the steps are folded
    into ``folded``. Unshaped steps (``table.shaped`` False) apply at once.
    """
    head = steps.head[0]
    base = head.folded
    pending = head.pending
    acc = 0.0
    done = 0
    for i in range(pending):
        elapsed = t - steps.t0[i]
        if table.shaped:
            acc += steps.amp[i] * reached_sum(table.times, table.amplitudes, elapsed)
            if elapsed > table.duration + 1e-9:
                done += 1
        elif t >= steps.t0[i]:
            acc += steps.amp[i]
    value = base + acc
    if table.shaped and pending > 0 and done == pending:
        folded = 0.0
        for i in range(pending):
            folded += steps.amp[i]
        head.folded = base + folded
        head.pending = 0
    return value


def shaped_step(shaper: Shaper | None, amplitude: float, start_s: float, t: float) -> float:
    """The step of ``amplitude`` [rad] at ``start_s`` [s] convolved with ``shaper``, at t."""
    if shaper is None:
        return amplitude if t >= start_s else 0.0
    return amplitude * reached_sum(shaper.times, shaper.amplitudes, t - start_s)


class ShapedReference:
    """theta_d(t) for a sequence of set-points, shaped by ``shaper`` (None: unshaped)."""

    def __init__(self, shaper: Shaper | None, initial_rad: float = 0.0) -> None:
        self.shaper = shaper
        self.target = initial_rad
        if shaper is None:
            self.table = ShaperTable(np.zeros(1), np.ones(1), 0.0, False)
        else:
            self.table = ShaperTable(np.ascontiguousarray(shaper.times, dtype=float),
                                     np.ascontiguousarray(shaper.amplitudes, dtype=float),
                                     float(shaper.duration), True)
        head = record(STEPS_HEAD)
        head[0].folded = initial_rad
        self._queue(StepQueue(np.zeros(4), np.zeros(4), head))

    def _queue(self, steps: StepQueue) -> None:
        """Use ``steps`` (a new queue when the old one is full) from now on."""
        self.steps = steps
        self._at = bind(reference_at, self.table, steps, floats=1)

    def command(self, params: ReferenceParams) -> None:
        """Queue every step of ``params`` (each starts shaping at its time)."""
        for t, target in params.schedule():
            self.set_target(t, target)

    def set_target(self, t: float, target_rad: float) -> None:
        """Command a new hub angle [rad] from time ``t`` [s] on."""
        if target_rad == self.target:
            return
        n = int(self.steps.head[0].pending)
        if n == self.steps.t0.size:
            self._queue(StepQueue(np.concatenate([self.steps.t0, np.zeros(n)]),
                                  np.concatenate([self.steps.amp, np.zeros(n)]),
                                  self.steps.head))
        self.steps.t0[n] = t
        self.steps.amp[n] = target_rad - self.target
        self.steps.head[0].pending = n + 1
        self.target = target_rad

    def reshaped(self, shaper: Shaper | None, t: float) -> ShapedReference | None:
        """This reference continued from ``t`` [s] with ``shaper`` (live tuning), or None
        while a step is being shaped at ``t``: a move under way ends with the shaper it
        began with. Steps queued for later are shaped by the new one."""
        pending = int(self.steps.head[0].pending)
        t0, amp = self.steps.t0[:pending], self.steps.amp[:pending]
        started = t0 <= t
        if self.table.shaped and np.any(started & (t - t0 <= self.table.duration + 1e-9)):
            return None
        new = ShapedReference(shaper, float(self.steps.head[0].folded + amp[started].sum()))
        level = new.target
        for start, step in zip(t0[~started], amp[~started], strict=True):
            level += float(step)
            new.set_target(float(start), level)
        return new

    def warm_up(self) -> None:
        """Load the compiled kernels (a first call costs tens of milliseconds) on
        throwaway state, so that the first sample of a run does not pay for it."""
        spare = StepQueue(self.steps.t0.copy(), self.steps.amp.copy(), self.steps.head.copy())
        reference_at(self.table, spare, 0.0)

    def at(self, t: float) -> tuple[float, float]:
        """Reference angle [rad] and rate [rad/s] at time ``t`` [s]."""
        return self._at(float(t)), 0.0
