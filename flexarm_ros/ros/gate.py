"""Hold a lockstep node's first publication until its subscribers have matched."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

from flexarm_ros.model.schema import ConfigError

MATCH_TIMEOUT_S = 5.0
"""How long :class:`MatchGate` waits for the expected subscribers [s]."""


def parse_expected(text: str, topics: Sequence[str]) -> dict[str, int]:
    """``'TOPIC=N,...'`` -> {topic: N}; each topic must be one of ``topics``."""
    out: dict[str, int] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        topic, sep, count = item.partition("=")
        if not sep or topic not in topics or not count.isdigit():
            raise ConfigError(
                f"parameter expect_subscribers: {item!r} is not TOPIC=N; allowed: N >= 0 "
                f"subscribers of {', '.join(topics)}")
        out[topic] = int(count)
    return out


class MatchGate:
    """Hold a node's first publication until its publishers have matched the
    subscribers the run expects (``expect_subscribers``).

    A reliable, transient-local writer should hand its history to a reader that
    matches after the first samples went out, but Fast DDS 2.14 sometimes loses the
    first samples on that path (eProsima/Fast-DDS#3822): separate-process runs
    recorded bags that lacked the first 7-55 ms of some topics in about one run in
    six. Discovery is per pair of processes, so the orchestrator seeing every
    endpoint does not mean that this node's writers have matched them. The wait
    happens once, before the node's first publication.
    """

    def __init__(self, node: Any, expected: str, publishers: Sequence[Any],
                 timeout_s: float = MATCH_TIMEOUT_S) -> None:
        by_topic = {pub.topic_name: pub for pub in publishers}
        self._node = node
        self._timeout_s = timeout_s
        self._pending = [(by_topic[t], n)
                         for t, n in parse_expected(expected, list(by_topic)).items()]

    def _missing(self) -> list[tuple[Any, int]]:
        return [(pub, n) for pub, n in self._pending if pub.get_subscription_count() < n]

    def wait(self) -> None:
        """Return once every listed publisher has matched its subscribers (at once
        after the first call). After ``timeout_s`` it warns and goes on."""
        if not self._pending:
            return
        wait_until(lambda: not self._missing(), self._timeout_s)
        missing = self._missing()
        self._pending = []
        if missing:
            self._node.get_logger().warning(
                "publishing without all subscribers: " + "; ".join(
                    f"{pub.topic_name} matched {pub.get_subscription_count()} of {n}"
                    for pub, n in missing) + f" after {self._timeout_s:g} s")


def unheard_inputs(node: Any) -> list[str]:
    """The topics of the plant's side (the hub state, the sensor voltage) that ``node``
    subscribes to and that no publisher has matched yet, in name order."""
    from flexarm_ros.ros.contract import HUB_STATE, PZT_SENSOR_TOPIC

    wanted = (HUB_STATE.name, PZT_SENSOR_TOPIC.name)
    return sorted({s.topic_name for s in node.subscriptions
                   if s.topic_name in wanted and s.get_publisher_count() == 0})


def wait_for_driver(node: Any, timeout_s: float = MATCH_TIMEOUT_S) -> bool:
    """Wait until ``node``'s subscriptions to the hub state and the sensor voltage have
    matched a publisher (a driver's): the orchestrator seeing every endpoint does not
    mean that this process's readers have matched them, and a recorder that opened its
    window before lost the first 0.7-1.4 s of a driver that keeps Fast DDS's 3 s
    announcements. Return whether they did within ``timeout_s``."""
    return wait_until(lambda: not unheard_inputs(node), timeout_s)


def wait_until(done: Callable[[], bool], timeout_s: float) -> bool:
    """Poll ``done`` every millisecond (matching happens in the middleware's threads)
    until it holds or ``timeout_s`` has passed; return whether it holds."""
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.001)
    return True
