"""Keep a lockstep node's writers within reach of their slowest reader.

A reliable keep-last writer (depth :data:`~flexarm_ros.ros.contract.HISTORY_DEPTH`)
drops the oldest sample of a full history, acknowledged or not: a reader that cannot
acknowledge while a thousand samples go out loses the oldest of them. In lockstep a
node is driven as fast as its inputs come (a fast ``flexarm replay``, the graph in
simulated time), so a reader whose process is held for a fraction of a second, on a
loaded machine, lost estimates: 1507 of 2000 arrived at a reader stopped for 1 s during
a fast replay of a 2 s bag (``SIGSTOP``), and 1774 of 2000 once in ``make test``.

:class:`AckPacer` makes the writers wait, every :data:`ACK_EVERY` messages, until their
readers have acknowledged what was sent: a lockstep node then falls behind a held
reader instead of overwriting what it has not read. Each wait ends after
:data:`ACK_WAIT_S`, so a reader that has died (it stays matched until its lease ends)
slows a writer down and never stops it; that is logged once.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from flexarm_ros.ros.contract import HISTORY_DEPTH

ACK_EVERY = HISTORY_DEPTH // 2
"""Messages a node sends between two waits for the readers' acknowledgements (half of the
history: one more wait before a held reader's oldest sample would be overwritten).

A wait lasts as long as the readers take to acknowledge the last message, about 5 ms
here even when nothing is behind (Fast DDS readers answer a heartbeat after 5 ms, and the
last message's heartbeat may be the next periodic one), and every node of a lockstep run
waits at the same sample, so the whole loop stands meanwhile. Every 250 messages (a
quarter of the history, until 2026-12-24) the waits cost a grouped run 14 % of its
stepping: 10 s of ``pd_appf --grouped``, 8 rounds taking turns, median 3.90 s stepping
every 250, 3.56 s every 500, 3.35 s with no wait at all; six processes, 20 s, 4 rounds,
16.18 s against 14.93 s. Answering heartbeats at once instead (``heartbeatResponseDelay``
0 or 1 ms) cut the waits to a fifth but slowed the run by 10-16 % (an acknowledgement
for every heartbeat piggybacked on the data)."""
ACK_WAIT_S = 1.0
"""The longest one wait lasts [s]: two of them (2 s, as four of 0.5 s were every 250
messages) before a writer that goes on overwrites what a held reader has not
acknowledged."""


class AckPacer:
    """Counts the messages a node sends; with ``enabled`` (lockstep) every ``every`` of
    them it waits up to ``wait_s`` per publisher for ``publishers``' readers to acknowledge."""

    def __init__(self, node: Any, publishers: Sequence[Any], enabled: bool,
                 every: int = ACK_EVERY, wait_s: float = ACK_WAIT_S) -> None:
        from rclpy.duration import Duration

        self._node = node
        self._publishers = publishers
        self._enabled = enabled
        self._left = self._every = every
        self._wait = Duration(nanoseconds=round(wait_s * 1e9))
        self._wait_s = wait_s
        self._warned = False

    def sent(self) -> None:
        """One message went out; after every ``every`` of them, wait for the
        acknowledgements (2.2 us when all is acknowledged; about 5 ms while the last
        message is not yet, see :data:`ACK_EVERY`)."""
        if not self._enabled:
            return
        self._left -= 1
        if self._left:
            return
        self._left = self._every
        for pub in self._publishers:
            if not pub.wait_for_all_acked(self._wait) and not self._warned:
                self._warned = True
                self._node.get_logger().warning(
                    f"a reader of {pub.topic_name} has not acknowledged the last "
                    f"{self._every} messages within {self._wait_s:g} s: going on (a reader "
                    "that stays behind loses the oldest samples)")
