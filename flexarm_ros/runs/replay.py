"""Republish a bag's topics, with their recorded timing or as fast as readers keep up.

Messages go out as the recorded bytes, in log-time order, on reliable, transient-local,
keep-all publishers. With ``rate`` the gaps between log times are divided by the
rate; with ``fast`` there is no pacing, and every ``batch`` messages the player
waits until each reader has acknowledged what it was sent. A reader that must see
every sample (an estimator fed a recorded run) runs with ``lockstep:=true``, which
makes its subscriptions keep-all: it then falls behind without losing anything.

With ``clock`` (the default) the player publishes ``/clock`` itself, one
``rosgraph_msgs/Clock`` per distinct log time, before the messages logged at it (a
lockstep bag is logged in simulated time), and leaves out the bag's own ``/clock``:
a node with ``use_sim_time:=true`` follows the bag's time, also with ``--start``,
``--topics`` or a bag that has no ``/clock``.

Before the first message the player waits (``wait_s``) for a reader on every topic.
What it cannot help is reported, never silent (:attr:`Playback.warnings`): a topic that
had no reader when playing began, and a volatile reader that matched later (it missed
what went out before it; a transient-local one gets the history from the publisher).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flexarm_ros.bag.reader import BagError, iter_raw
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.cdr import encode_clock


@dataclass(frozen=True)
class ReplayOptions:
    """How to play a bag."""

    rate: float = 1.0
    """Speed-up of the recorded timing (2.0 = twice as fast)."""
    fast: bool = False
    """Ignore the timing; publish as fast as readers acknowledge."""
    topics: Sequence[str] | None = None
    """Only these topics (None: all of the bag's)."""
    wait_s: float = 5.0
    """How long to wait for at least one reader per topic before playing."""
    clock: bool = True
    """Publish ``/clock`` from the log times (and not the bag's own ``/clock``)."""
    start_s: float = 0.0
    """Play from this many seconds after the bag's first log time."""
    end_s: float | None = None
    """... up to this many seconds after it (None: to the end)."""
    batch: int = 400
    """Messages sent between two waits for acknowledgements (well under the readers'
    history of HISTORY_DEPTH per topic, so nothing is overwritten unread)."""


@dataclass
class Playback:
    """What a replay did."""

    sent: int = 0
    """Messages published from the bag (not counting generated ``/clock``)."""
    clock_ticks: int = 0
    """``/clock`` messages generated."""
    wall_s: float = 0.0
    """Wall time from the first message to the last acknowledgement [s]."""
    bag_s: float = 0.0
    """Log time spanned by the messages played [s]."""
    warnings: list[str] = field(default_factory=list)
    """Readers that were missing at the start or joined late."""


def load_messages(bag: Path, options: ReplayOptions) -> list[tuple[int, str, str, bytes]]:
    """``(log_ns, topic, type, bytes)`` sorted by log time (stable within a time), cut to
    ``[start_s, end_s]`` after the bag's first log time."""
    wanted = set(options.topics) if options.topics else None
    items = [(log, topic, type_name, data)
             for topic, type_name, log, data in iter_raw(bag, wanted)]
    if wanted:
        missing = wanted - {t for _, t, _, _ in items}
        if missing:
            raise BagError(f"{bag}: no messages on {', '.join(sorted(missing))}")
    if not items:
        raise BagError(f"{bag}: no messages to replay")
    items.sort(key=lambda m: m[0])
    first, last = items[0][0], items[-1][0]
    lo = first + round(options.start_s * 1e9)
    hi = last if options.end_s is None else first + round(options.end_s * 1e9)
    if lo > last:
        raise BagError(f"--start {options.start_s:g} s is past the bag's end "
                       f"({(last - first) * 1e-9:.3f} s); allowed: 0 to that")
    if options.clock:
        items = [m for m in items if m[1] != c.CLOCK_TOPIC.name]
    return [m for m in items if lo <= m[0] <= hi]


class _Readers:
    """The readers of each topic as playing began, and who joined after."""

    def __init__(self, node: Any, publishers: dict[str, Any], out: Playback) -> None:
        self.node, self.publishers, self.out = node, publishers, out
        self.counts = {t: p.get_subscription_count() for t, p in publishers.items()}
        self.late: set[str] = set()
        for topic, n in sorted(self.counts.items()):
            if n == 0 and topic != c.CLOCK_TOPIC.name:
                out.warnings.append(f"{topic}: no reader when the replay began")

    def check(self, elapsed_s: float) -> None:
        """Warn once per topic about a volatile reader that matched after the start."""
        from rclpy.qos import DurabilityPolicy

        for topic, pub in self.publishers.items():
            n = pub.get_subscription_count()
            if n <= self.counts[topic] or topic in self.late:
                continue
            self.counts[topic] = n
            volatile = [i.node_name for i in self.node.get_subscriptions_info_by_topic(topic)
                        if i.qos_profile.durability == DurabilityPolicy.VOLATILE]
            if volatile:
                self.late.add(topic)
                self.out.warnings.append(
                    f"{topic}: a reader ({', '.join(sorted(set(volatile)))}) joined "
                    f"{elapsed_s:.2f} s into the replay and missed what went before")


def play(node: Any, spin_once: Callable[[], None], bag: Path, options: ReplayOptions,
         progress: Callable[[int, int], None] | None = None) -> Playback:
    """Publish the bag's messages from ``node``; return what was done."""
    from rclpy.duration import Duration

    messages = load_messages(bag, options)
    out = Playback()
    publishers: dict[str, Any] = {}
    for _, topic, type_name, _ in messages:
        if topic not in publishers:
            kind = c.BY_NAME[topic].qos if topic in c.BY_NAME else c.SENSOR
            publishers[topic] = node.create_publisher(c.message_class(type_name), topic,
                                                      c.qos_profile(kind, keep_all=True))
    clock = (node.create_publisher(c.message_class(c.CLOCK_TOPIC.type_name),
                                   c.CLOCK_TOPIC.name, c.qos_profile(c.CLOCK, keep_all=True))
             if options.clock else None)
    writers = [*publishers.values(), *([clock] if clock is not None else [])]
    deadline = time.monotonic() + options.wait_s
    while time.monotonic() < deadline and any(
            p.get_subscription_count() == 0 for p in publishers.values()):
        spin_once()
    readers = _Readers(node, publishers, out)
    start_wall = time.monotonic()
    first_log = messages[0][0] if messages else 0
    last_tick: int | None = None
    for i, (log, topic, _, data) in enumerate(messages):
        if not options.fast:
            due = start_wall + (log - first_log) * 1e-9 / options.rate
            while time.monotonic() < due:
                spin_once()
        if clock is not None and log != last_tick:
            clock.publish(encode_clock(log))
            out.clock_ticks += 1
            last_tick = log
        publishers[topic].publish(data)
        if options.fast and (i + 1) % options.batch == 0:
            for pub in writers:
                pub.wait_for_all_acked(Duration(seconds=10))
            spin_once()
        if (i + 1) % 1000 == 0:
            readers.check(time.monotonic() - start_wall)
            if progress is not None:
                progress(i + 1, len(messages))
    for pub in writers:
        pub.wait_for_all_acked(Duration(seconds=10))
    readers.check(time.monotonic() - start_wall)
    out.sent = len(messages)
    out.wall_s = time.monotonic() - start_wall
    out.bag_s = (messages[-1][0] - first_log) * 1e-9 if messages else 0.0
    return out
