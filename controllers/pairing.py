"""Pair two sample streams by stamp and hand the pairs on in stamp order (ROS-free).

The RLS estimator (eqs. 64-80) runs its regressor filters one sample per update, so
it must see every sample once, in order: one sample missed before convergence moved
the second estimate from 12.000 Hz to 10.80 Hz when a recorded run was replayed
through the estimator without it. Over DDS the two topics arrive independently, and a
retransmitted message can come after newer samples of the other topic. A complete
pair therefore waits while an older sample is still incomplete, for up to ``window``
newer complete pairs; only then is the older sample given up, and counted. A sample of
which neither message has come yet is unknown here: when it comes after newer pairs
went on, it is counted as late and ignored.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

REORDER_WINDOW = 20
"""Complete pairs that may wait for an older, incomplete sample (20 ms at 1 kHz)."""
MAX_PENDING = 1000
"""Samples kept of one side while the other is silent (then the oldest is given up)."""


@dataclass
class InOrderPairs:
    """Two streams (``side`` 0 and 1) keyed by stamp [ns] -> pairs in stamp order."""

    window: int = REORDER_WINDOW
    lost: int = 0
    """Samples given up because one side never came within the window."""
    late: int = 0
    """Messages older than a pair already handed on (ignored)."""
    _pending: tuple[dict[int, Any], dict[int, Any]] = field(
        default_factory=lambda: ({}, {}))
    _last: int | None = None

    def add(self, side: int, ns: int, value: Any) -> list[tuple[int, Any, Any]]:
        """Add one message; return the pairs ``(ns, value_0, value_1)`` now due."""
        if self._last is not None and ns <= self._last:
            self.late += 1
            return []
        self._pending[side][ns] = value
        return self._release()

    def _release(self) -> list[tuple[int, Any, Any]]:
        a, b = self._pending
        out: list[tuple[int, Any, Any]] = []
        while a or b:
            head = min(min(a, default=_NEVER), min(b, default=_NEVER))
            if head in a and head in b:
                out.append((head, a.pop(head), b.pop(head)))
                self._last = head
                continue
            newer_complete = sum(1 for ns in a if ns in b)
            started = self._last is not None
            if started and newer_complete < self.window and max(len(a), len(b)) <= MAX_PENDING:
                break
            if not started and newer_complete == 0 and max(len(a), len(b)) <= MAX_PENDING:
                break
            a.pop(head, None)        # one side of this sample never came
            b.pop(head, None)
            if started:              # before the first pair nothing is missed: the
                self.lost += 1       # other topic had not matched yet
                self._last = head
        return out


_NEVER = 1 << 126


GRID_NS = 1000
"""Largest distance [ns] of a stamp interval from whole periods that is still a stamp
grid (``t0 + round(k / rate)``: 1 ns of rounding) and not a clock read at each tick."""


@dataclass
class SampleGaps:
    """How many samples went missing between two consecutive stamps [ns].

    The stamp of sample k is t0 + k / rate. A difference of n periods (n >= 2) within
    ``tolerance`` of a period means n - 1 samples were lost. A difference off the grid is
    jitter (a driver that stamps with the wall clock when its timer fires late), not a
    loss: its samples are still one period apart in the driver's own stepping.
    :attr:`on_grid` tells the two kinds of source apart.
    """

    rate_hz: float
    tolerance: float = 0.1
    """Largest distance from a whole number of periods that still counts as on the grid."""
    on_grid: bool = True
    """Every interval so far was a whole number of periods to :data:`GRID_NS`: the stamps
    are a sample grid (the emulated plant, a DAQ's sample counter), not a clock. On a
    grid a jump of whole periods is a loss; on a clock it can be a late tick (the driver
    stepped once), so :meth:`gap` counts it and the caller decides."""
    _last: int | None = None

    def gap(self, ns: int) -> int:
        """Samples missing before the one stamped ``ns`` (0 for the first)."""
        last, self._last = self._last, ns
        if last is None:
            return 0
        periods = (ns - last) * self.rate_hz * 1e-9
        n = round(periods)
        if abs(periods - n) * 1e9 > GRID_NS * self.rate_hz:
            self.on_grid = False
        return n - 1 if n >= 2 and abs(periods - n) <= self.tolerance else 0


class HeldCommands:
    """The commands a controller sent, by stamp, to find the one the plant held over an
    interval (the last ``keep`` of them)."""

    def __init__(self, rate_hz: float, keep: int = 1000) -> None:
        self.period_ns = round(1e9 / rate_hz)
        self.keep = keep
        self.by_stamp: dict[int, float] = {}
        self.latest = 0.0

    def add(self, ns: int, value: float) -> None:
        """The command stamped ``ns`` (the sample it answers) [its unit]."""
        self.by_stamp[ns] = value
        self.latest = value
        if len(self.by_stamp) > self.keep:
            del self.by_stamp[next(iter(self.by_stamp))]    # the oldest

    def held_over(self, ns: int) -> float:
        """The command held over the interval that ends at sample ``ns``: the one stamped
        with the sample before, else the latest (a driver's stamps are not on a grid)."""
        return self.by_stamp.get(ns - self.period_ns, self.latest)
