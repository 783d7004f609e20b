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
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from itertools import islice
from pathlib import Path
from typing import Any

from flexarm_ros.bag.reader import BagError, first_message, indexed_topics, iter_raw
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


Item = tuple[int, str, str, bytes]
"""``(log_ns, topic, type, bytes)`` of one message."""


@dataclass
class Playlist:
    """The messages to play, in log-time order, cut to ``[start_s, end_s]`` after the
    first log time of the topics chosen."""

    items: Iterable[Item]
    """Read from the bag as they are played, when it has an index (its MCAP summary)."""
    types: dict[str, str]
    """Topic -> message type, of every topic played."""
    total: int | None
    """How many there are, where the index tells without reading (for the progress)."""


def _cut(items: Iterable[Item], lo: int, hi: int, drop_clock: bool) -> Iterator[Item]:
    for item in items:
        if item[0] > hi:
            return
        if item[0] >= lo and not (drop_clock and item[1] == c.CLOCK_TOPIC.name):
            yield item


def _ordered(bag: Path, wanted: set[str] | None) -> Iterator[Item]:
    for topic, type_name, log, data in iter_raw(bag, wanted, ordered=True):
        yield log, topic, type_name, data


def playlist(bag: Path, options: ReplayOptions) -> Playlist:
    """What :func:`play` sends. A bag with an index is streamed in log-time order, so
    reading it overlaps the readers' work; one without (a crashed recorder's) is read
    whole, as far as it is readable, and sorted."""
    wanted = set(options.topics) if options.topics else None
    index = indexed_topics(bag)
    if index is None:
        items: Iterable[Item] = sorted(_ordered(bag, wanted), key=lambda m: m[0])
        types = {m[1]: m[2] for m in items}
        first = min((m[0] for m in items), default=None)
        last = max((m[0] for m in items), default=None)
        total: int | None = None
    else:
        types = {t: kind for t, (kind, _) in index.items() if wanted is None or t in wanted}
        starts = [first_message(bag, t) for t in types]
        ends = [first_message(bag, t, reverse=True) for t in types]
        first = min((m[0] for m in starts if m is not None), default=None)
        last = max((m[0] for m in ends if m is not None), default=None)
        items = _ordered(bag, wanted)
        total = sum(index[t][1] for t in types
                    if not (options.clock and t == c.CLOCK_TOPIC.name))
    if wanted and (missing := wanted - set(types)):
        raise BagError(f"{bag}: no messages on {', '.join(sorted(missing))}")
    if first is None or last is None:
        raise BagError(f"{bag}: no messages to replay")
    lo = first + round(options.start_s * 1e9)
    hi = last if options.end_s is None else first + round(options.end_s * 1e9)
    if lo > last:
        raise BagError(f"--start {options.start_s:g} s is past the bag's end "
                       f"({(last - first) * 1e-9:.3f} s); allowed: 0 to that")
    if options.start_s > 0 or options.end_s is not None:
        total = None
    if options.clock:
        types.pop(c.CLOCK_TOPIC.name, None)
    return Playlist(_cut(items, lo, hi, options.clock), types, total)


UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"
"""What rclpy names a reader whose node it has not learnt yet (a node's name arrives on
its own discovery topic, after its endpoints)."""
NAME_WAIT_S = 2.0
"""How long the last check waits for a late reader's node name."""


class _Readers:
    """The readers of each topic as playing began, and who joined after."""

    def __init__(self, node: Any, publishers: dict[str, Any], out: Playback) -> None:
        self.node, self.publishers, self.out = node, publishers, out
        self.counts = {t: p.get_subscription_count() for t, p in publishers.items()}
        self.late: set[str] = set()
        self.joined_s: dict[str, float] = {}
        """When a late reader was first seen, per topic, while its name is unknown."""
        for topic, n in sorted(self.counts.items()):
            if n == 0 and topic != c.CLOCK_TOPIC.name:
                out.warnings.append(f"{topic}: no reader when the replay began")

    def check(self, elapsed_s: float, final: bool = False) -> None:
        """Warn once per topic about a volatile reader that matched after the start,
        named by its node; a name not known yet is asked for again at the next check
        (``final``: this one)."""
        from rclpy.qos import DurabilityPolicy

        for topic, pub in self.publishers.items():
            n = pub.get_subscription_count()
            if (n <= self.counts[topic] and topic not in self.joined_s) or topic in self.late:
                continue
            volatile = [i.node_name for i in self.node.get_subscriptions_info_by_topic(topic)
                        if i.qos_profile.durability == DurabilityPolicy.VOLATILE]
            if not volatile:
                self.counts[topic] = n
                continue
            joined = self.joined_s.setdefault(topic, elapsed_s)
            if UNKNOWN_NODE in volatile and not final:
                continue                            # its name has not arrived yet
            self.counts[topic] = n
            self.late.add(topic)
            self.out.warnings.append(
                f"{topic}: a reader ({', '.join(sorted(set(volatile)))}) joined "
                f"{joined:.2f} s into the replay and missed what went before")

    def finish(self, elapsed_s: float, spin_once: Callable[[], None]) -> None:
        """The last check, once a late reader's name has arrived (or NAME_WAIT_S)."""
        deadline = time.monotonic() + NAME_WAIT_S
        while self._unnamed() and time.monotonic() < deadline:
            spin_once()
        self.check(elapsed_s, final=True)

    def _unnamed(self) -> bool:
        return any(UNKNOWN_NODE in (i.node_name for i in
                                    self.node.get_subscriptions_info_by_topic(topic))
                   for topic in self.joined_s if topic not in self.late)


def play(node: Any, spin_once: Callable[[], None], bag: Path, options: ReplayOptions,
         progress: Callable[[int, int | None], None] | None = None) -> Playback:
    """Publish the bag's messages from ``node``; return what was done."""
    from rclpy.duration import Duration

    plan = playlist(bag, options)
    out = Playback()
    publishers: dict[str, Any] = {}
    for topic, type_name in plan.types.items():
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
    first_log: int | None = None
    last_log: int | None = None
    stream = iter(plan.items)
    size = options.batch if options.fast else 1
    batch = list(islice(stream, size))
    while batch:
        for log, topic, _, data in batch:
            if first_log is None:
                first_log = log
            if not options.fast:
                due = start_wall + (log - first_log) * 1e-9 / options.rate
                while time.monotonic() < due:
                    spin_once()
            if clock is not None and log != last_log:
                clock.publish(encode_clock(log))
                out.clock_ticks += 1
            last_log = log
            publishers[topic].publish(data)
        before, out.sent = out.sent, out.sent + len(batch)
        batch = list(islice(stream, size))      # read while the readers take the last
        if options.fast:
            for pub in writers:
                pub.wait_for_all_acked(Duration(seconds=10))
            spin_once()
        if out.sent // 1000 > before // 1000:
            readers.check(time.monotonic() - start_wall)
            if progress is not None:
                progress(out.sent, plan.total)
    for pub in writers:
        pub.wait_for_all_acked(Duration(seconds=10))
    readers.finish(time.monotonic() - start_wall, spin_once)
    out.wall_s = time.monotonic() - start_wall
    out.bag_s = ((last_log - first_log) * 1e-9
                 if first_log is not None and last_log is not None else 0.0)
    return out
