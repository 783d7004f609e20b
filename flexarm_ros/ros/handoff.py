"""Hand serialised messages from node to node inside one process, past Fast DDS.

rclcpp has intra-process communication; rclpy has none, so in one process every
message went through Fast DDS's writer, its shared history and the executor's take,
even between two nodes that share a context: 191 us of a lockstep sample's 504 us in
process (``benchmarks/results.md``, "The messaging's floor").

:class:`Handoff` takes over the publishers of nodes spun together once the graph has
matched (the in-process layout, :mod:`flexarm_ros.runs.in_process`). A message whose
readers all live in this process goes straight to their callbacks, through a queue
that a task of the executor drains on its thread (rclpy's EventsExecutor takes no
guard condition; a callback that publishes never calls the next one from inside
itself). A message with any reader elsewhere (a driver, ``--live``, another process)
is published to Fast DDS as before, to everybody, so no reader gets it twice and none
misses it. A publisher counts its readers (``get_subscription_count``, 2.5 us) on each
message published outside a drain, and once a drain for those published inside one (a
chain): a reader elsewhere that matches during a drain gets the messages from the next
drain on, as if it had matched at most :data:`BUDGET_S` later. Only what Fast DDS
would deliver the same way is handed over: ``bytes`` to raw one-argument subscriptions
of a compatible QoS, never a latched topic (a late joiner needs its history). A sample
handed over is not in its writer's transient-local history, so a reader that matches
mid-run gets the samples from then on.

In process it halves a lockstep run: `flexarm run pd_appf --duration 30 --in-process`
took 7.93 s against 16.01 s through Fast DDS (``FLEXARM_HANDOFF=dds``), median of 5
taking turns (``benchmarks/results.md``, "Whole commands"), and the two bags held the
same bytes on every data topic. The grouped layout's container does not use it: there
the commands go to the plant's process anyway, lockstep runs gained nothing measurable,
and realtime runs at 1 kHz missed more deadlines with it (20 s, SCHED_FIFO 80, taking
turns: 1.70 / 2.08 / 0.37 % against 0.71 / 0.98 / 0.28 %; the round trip's p50 555 /
571 / 480 us against 475 / 492 / 419 us).
"""

from __future__ import annotations

import os
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

BUDGET_S = 0.002
"""The longest one drain runs before it lets the executor's other events in [s].

In lockstep a drain never runs dry (each reader's answer is the next message), so this
sets how long what still comes through Fast DDS waits: the latched ``converged`` flag,
which the recorder logs at the latest sample time it has seen when the flag arrives,
and the executor's timers. At 10 ms a 5 s ``pd_appf`` run made 257 drain tasks (26-34 us
each) against 1391, but in one ``make test`` the flag was logged 12 samples after the
estimate that raised it (``tests/test_graph.py`` allows 10), so the budget stays at 2 ms.
A realtime sample's chain ends within it."""


def wanted() -> bool:
    """Whether runs hand messages over: yes unless ``FLEXARM_HANDOFF=dds`` (every message
    through Fast DDS, as before; ``benchmarks/commands.py`` times both)."""
    return os.environ.get("FLEXARM_HANDOFF", "local") != "dds"


class Handoff:
    """The in-process hand-off of ``nodes``' messages, drained by tasks of ``executor``
    (the one spinning them)."""

    def __init__(self, executor: Any, budget_s: float = BUDGET_S) -> None:
        self._queue: deque[tuple[Callable[[bytes], None], bytes]] = deque()
        self._budget = budget_s
        self._task = lambda: executor.create_task(self._drain)
        self._waiting = False
        self._drains = 0                # drains begun: a reader count holds for one
        self._draining = False
        self.error: BaseException | None = None
        """What a reader raised (:meth:`check`)."""
        self.published = 0
        """Messages of taken-over publishers that went to Fast DDS (a reader elsewhere, or
        a message object)."""

    def take_over(self, nodes: Iterable[Any]) -> list[str]:
        """Hand over what ``nodes`` publish to ``nodes``' readers; return the topics taken."""
        from rclpy.qos import DurabilityPolicy, QoSCompatibility, qos_check_compatible
        from rclpy.subscription import Subscription

        nodes = list(nodes)
        readers: dict[str, list[Any]] = {}
        for node in nodes:
            for sub in node.subscriptions:
                readers.setdefault(sub.topic_name, []).append(sub)
        taken = []
        for node in nodes:
            for pub in node.publishers:
                subs = readers.get(pub.topic_name, [])
                qos = pub.qos_profile
                latched = qos.depth == 1 and qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
                if not subs or latched:
                    continue
                if not all(s.raw and s._callback_type == Subscription.CallbackType.MessageOnly
                           for s in subs):
                    continue
                local = [s.callback for s in subs if qos_check_compatible(
                    pub.qos_profile, s.qos_profile)[0] != QoSCompatibility.ERROR]
                if local:
                    self._publisher(pub, local)
                    taken.append(pub.topic_name)
        return sorted(set(taken))

    def _publisher(self, pub: Any, readers: list[Callable[[bytes], None]]) -> None:
        """Take ``pub`` over: its ``publish`` hands bytes to ``readers`` while they are all
        its readers, and its ``wait_for_all_acked`` (what
        :class:`~flexarm_ros.ros.pacing.AckPacer` calls) asks Fast DDS only if something
        went there since the last wait: a reader here takes what it is handed in order,
        on this thread, so nothing of that waits for an acknowledgement."""
        cls = type(pub)
        dds_publish, dds_wait = cls.publish.__get__(pub), cls.wait_for_all_acked.__get__(pub)
        count, local, queue = pub.get_subscription_count, len(readers), self._queue
        unpaced = [0]                   # sent to Fast DDS since the last wait
        asked = [-1, True]              # the drain that last counted readers, and: elsewhere

        def elsewhere() -> bool:
            """A reader elsewhere: counted once a drain (a drain's chain publishes many
            times within :data:`BUDGET_S`), and on every publish outside one."""
            if not self._draining:
                return bool(count() != local)
            if asked[0] != self._drains:
                asked[0], asked[1] = self._drains, count() != local
            return bool(asked[1])

        def publish(msg: Any) -> None:
            if type(msg) is not bytes or elsewhere():
                self.published += 1
                unpaced[0] += 1
                dds_publish(msg)
                return
            for reader in readers:
                queue.append((reader, msg))
            if not self._waiting:
                self._waiting = True
                self._task()

        def wait_for_all_acked(*args: Any, **kwargs: Any) -> bool:
            if not unpaced[0]:
                return True
            unpaced[0] = 0
            return bool(dds_wait(*args, **kwargs))

        pub.publish, pub.wait_for_all_acked = publish, wait_for_all_acked

    def check(self) -> None:
        """Raise what a reader raised while handed a message (the run stops on it)."""
        if self.error is not None:
            raise self.error

    def _drain(self) -> None:
        queue, end = self._queue, time.monotonic() + self._budget
        self._drains += 1
        self._draining = True
        try:
            while queue:
                reader, msg = queue.popleft()
                reader(msg)
                if time.monotonic() > end:
                    break
        except BaseException as exc:    # a task that raises crashes rclpy 7.1.6's
            self.error = exc            # EventsExecutor (a segfault): kept for check()
            return
        finally:
            self._draining = False
        if queue:
            self._task()                # the rest after the events now waiting
        else:
            self._waiting = False
