"""``flexarm run ... --live [PORT]``: the run's topics on a Foxglove WebSocket.

A ROS node in a thread of its own (its own ``Context``, on the run's domain) takes every
contract topic as raw CDR and logs it, unchanged, to a ``foxglove-sdk`` WebSocket server:
one channel per topic, named as the topic, with message encoding ``cdr`` and a
``ros2msg`` schema (the message definition and its dependencies, as in the bag). So
Foxglove's "Open connection" (``ws://HOST:PORT``) shows a running rig as it shows a
ROS 2 bag. A message's log time is its header stamp (simulated time in lockstep) when it
has one, else the wall clock.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from flexarm_ros.bag.recording import STAMPED
from flexarm_ros.bag.schema import schema_text
from flexarm_ros.model.schema import ConfigError
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.cdr import cdr_stamp_ns
from flexarm_ros.ros.dds_profile import use_profile
from flexarm_ros.ros.threads import SETTLE_S, senders_round_robin


class LiveView:
    """Serve the contract's topics on ``ws://host:port`` while the ``with`` block runs.

    Raises
    ------
    ConfigError
        When the server cannot listen there (the port is taken, or not a port).
    """

    def __init__(self, domain_id: int, port: int, host: str = "127.0.0.1") -> None:
        if not 0 <= port <= 65535:
            raise ConfigError(f"--live {port}: not a port; allowed: 0 (any free one) to 65535")
        self.domain_id, self.host, self.requested_port = domain_id, host, port
        self.port = port
        self._stop = threading.Event()

    def __enter__(self) -> LiveView:
        import foxglove
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node

        from flexarm_ros.ros.spin import make_executor

        self._fox = foxglove.Context()
        try:
            self.server = foxglove.start_server(name="flexarm_ros", host=self.host,
                                                port=self.requested_port, context=self._fox)
        except Exception as exc:   # the SDK raises its own errors for a failed bind
            raise ConfigError(f"--live {self.requested_port}: cannot serve on {self.host}: "
                              f"{exc}; allowed: a free port") from None
        self.port = self.server.port
        self._ctx = Context()
        use_profile()
        rclpy.init(context=self._ctx, domain_id=self.domain_id)
        self._node = Node("flexarm_live", context=self._ctx)
        senders_round_robin(SETTLE_S)   # under an inherited SCHED_FIFO (ros/threads.py)
        for topic in c.TOPICS:
            channel = foxglove.Channel(
                topic.name, message_encoding="cdr", context=self._fox,
                schema=foxglove.Schema(name=topic.type_name, encoding="ros2msg",
                                       data=schema_text(topic.type_name).encode()))
            self._node.create_subscription(
                c.message_class(topic.type_name), topic.name, self._forward(topic, channel),
                c.qos_profile(topic.qos, durable=topic.qos == c.LATCHED), raw=True)
        self._executor = make_executor(context=self._ctx)
        self._executor.add_node(self._node)
        self._thread = threading.Thread(target=self._spin, name="flexarm-live", daemon=True)
        self._thread.start()
        return self

    @property
    def url(self) -> str:
        """Where Foxglove connects."""
        return f"ws://{self.host}:{self.port}"

    def _forward(self, topic: c.Topic, channel: Any) -> Any:
        stamped = topic.type_name in STAMPED

        def forward(data: bytes) -> None:
            channel.log(data, log_time=cdr_stamp_ns(data) if stamped else time.time_ns())
        return forward

    def _spin(self) -> None:
        while not self._stop.is_set() and self._ctx.ok():
            self._executor.spin_once(timeout_sec=0.05)

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self._executor.shutdown()      # else the context and its readers outlive the run
        self._node.destroy_node()
        self._ctx.try_shutdown()
        self.server.stop()


@contextmanager
def serving(port: int | None, domain_id: int) -> Iterator[LiveView | None]:
    """A :class:`LiveView` on ``port`` that says where it is on stderr once it listens, or
    nothing (``port`` None)."""
    if port is None:
        yield None
        return
    with LiveView(domain_id, port) as view:
        print(f"live view: {view.url} (Foxglove: Open connection)", file=sys.stderr,
              flush=True)
        yield view
