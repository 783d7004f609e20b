"""The command round trip of a realtime plant: from a sample going out to the last of
its commands coming back (each command carries the stamp of the sample it answers).

At the rig's rate the deadline is one period: a round trip longer than that is a
deadline miss at the next tick. The distribution (p50, p99, p99.9, max) says how near
the graph runs to it; a miss count alone does not.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

KEPT_SAMPLES = 256
"""Samples whose answers are still awaited; older ones count as unanswered."""


class RoundTrip:
    """Round trips per sample [s], on the monotonic clock of the plant's process."""

    def __init__(self, awaited: tuple[str, ...]) -> None:
        self.awaited = frozenset(awaited)
        self.trips_s: list[float] = []
        self.unanswered = 0
        self._open: OrderedDict[int, tuple[float, set[str]]] = OrderedDict()

    def sent(self, k: int, t_s: float) -> None:
        """Sample ``k`` went out at ``t_s``."""
        if not self.awaited:
            return
        self._open[k] = (t_s, set())
        while len(self._open) > KEPT_SAMPLES:
            self._open.popitem(last=False)
            self.unanswered += 1

    def answered(self, name: str, k: int, t_s: float) -> None:
        """A command of input ``name`` stamped with sample ``k`` came at ``t_s``; a
        stamp of no open sample (a duplicate, a stray) is ignored."""
        entry = self._open.get(k)
        if entry is None or name not in self.awaited:
            return
        entry[1].add(name)
        if entry[1] >= self.awaited:
            self.trips_s.append(t_s - entry[0])
            del self._open[k]

    def statistics(self) -> dict[str, float]:
        """:func:`percentiles_us` of the round trips, the samples answered, and those
        not (still open at the end, or dropped); {} before any answer."""
        if not self.trips_s:
            return {}
        return {**percentiles_us(self.trips_s), "answered": float(len(self.trips_s)),
                "unanswered": float(self.unanswered + len(self._open))}


def percentiles_us(times_s: list[float]) -> dict[str, float]:
    """p50, p99, p99.9 and max of ``times_s`` [s] -> [us]; {} if there are none."""
    if not times_s:
        return {}
    us = np.asarray(times_s) * 1e6
    p50, p99, p999 = np.percentile(us, (50.0, 99.0, 99.9))
    return {"p50": float(p50), "p99": float(p99), "p99.9": float(p999), "max": float(us.max())}
