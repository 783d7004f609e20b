"""``recorder_node``: record every topic of the contract to a rosbag2-compatible MCAP.

Raw subscriptions (exact bytes) into :class:`~flexarm_ros.bag.recording.Recording`, which
says how each message is logged (and what ``writer_process``, ``wait_start``, ``window_s``
and the command key change), and reports its health on ``/diagnostics``. It stops on
SIGINT, SIGTERM or ``~/finish`` (which drains first); an unwritable bag: one line, exit 1."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rclpy.node import Node

from flexarm_ros.bag.recording import DRAIN_POLL_S, POLL_S, Recording
from flexarm_ros.bag.writer import DEFAULT_CHUNK_BYTES
from flexarm_ros.bag.writer_process import BagWriteError
from flexarm_ros.model.paths import default_bag_root
from flexarm_ros.model.schema import ConfigError, same_field, spec
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.authority import AUTHORITY_DEFAULTS, AuthorityParams
from flexarm_ros.ros.diagnostics import Diagnostics
from flexarm_ros.ros.gate import wait_for_driver
from flexarm_ros.ros.params import declare, run_node
from flexarm_ros.ros.realtime import schedule
from flexarm_ros.ros.services import serve_trigger
from flexarm_ros.ros.spin import executor_for, spin_until


@dataclass(frozen=True)
class RecorderParams:
    """Parameters of the recorder node."""

    bag_dir: str = spec("1", "bag directory to create ('' : bags/<date-time>)")
    chunk_bytes: int = spec("B", "MCAP chunk size; a crash loses at most one chunk",
                            low=1024, high=64 * 1024 * 1024)
    depth: int = spec("1", "subscription queue depth per topic", low=1, high=100000)
    drain_s: float = spec("s", "quiet time that ends a ~/finish drain", low=0.0, high=60.0)
    lockstep: bool = spec("1", "a simulated-time run: ask for transient-local data and log "
                          "unstamped messages at the latest sample time (0 before it); "
                          "false: volatile, wall time")
    writer_process: bool = spec("1", "write the MCAP in a helper process (callbacks only "
                                "queue the bytes); false: write in the callback")
    wait_start: bool = spec("1", "record only from the ~/start service on")
    window_s: float = spec("s", "with wait_start: keep this long from ~/start (0: all)", low=0.0)
    command_key_file: str = same_field(AuthorityParams, "command_key_file")
    allowed_commanders: tuple[str, ...] = same_field(AuthorityParams, "allowed_commanders")


class RecorderNode(Node):
    """Writes each received message of the contract's topics to the bag."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("recorder_node", **node_kwargs)
        schedule(self)                  # SCHED_BATCH in lockstep (RunRequest.readers_batched)
        self.params = p = declare(self, RecorderParams, {
            "bag_dir": "", "chunk_bytes": DEFAULT_CHUNK_BYTES, "depth": c.HISTORY_DEPTH,
            "drain_s": 0.3, "lockstep": False, "writer_process": False, "wait_start": False,
            "window_s": 0.0, **AUTHORITY_DEFAULTS})
        directory = Path(p.bag_dir or default_bag_root() / time.strftime("run-%Y%m%d-%H%M%S"))
        try:
            self.recording = Recording(directory, p.chunk_bytes, p.lockstep, p.writer_process,
                                       p.command_key_file, p.allowed_commanders)
        except (BagWriteError, OSError) as exc:
            why = exc if isinstance(exc, BagWriteError) else (
                f"cannot write a bag in {directory}: {exc.strerror or exc}")
            raise ConfigError(f"parameter bag_dir: {why}") from None
        self.writer = self.recording.writer
        self._subscribed, self._subscribe_timer = False, self.create_timer(0.001, self._subscribe)
        serve_trigger(self, "~/finish", lambda: self.request_finish() or "draining")
        if p.wait_start:
            self.recording.started = False                      # nothing until ~/start
            serve_trigger(self, "~/start", self._start)
        self.create_timer(POLL_S, self._poll)
        self._drain_timer: Any = None
        self.diagnostics = Diagnostics(self, self.recording.health, self.recording.written,
                                       stamp=lambda: self.recording.sample_ns)
        self.get_logger().info(f"recording {len(c.TOPICS)} topics to {self.writer.path}")

    finished = property(lambda self: self.recording.closed,
                        doc="The bag is closed (finished, or it could not be written).")
    error = property(lambda self: self.recording.error,
                     doc="Why recording stopped early, or None.")

    def _subscribe(self) -> None:
        self._subscribe_timer.cancel()  # subscribed once spun (the EventsExecutor misses earlier)
        if self._subscribed:            # a tick already queued when the timer was cancelled
            return
        self._subscribed = True
        for topic in c.TOPICS:
            qos = c.qos_profile(topic.qos, durable=self.params.lockstep,
                                keep_all=self.params.lockstep)
            qos.depth = 1 if topic.qos == c.LATCHED else self.params.depth
            self.create_subscription(c.message_class(topic.type_name), topic.name,
                                     self.recording.recorder(topic), qos, raw=True)

    def request_finish(self) -> None:
        """Close once quiet for ``drain_s`` (a driver's: keep what is stamped before now);
        asked again, nothing changes (:meth:`Recording.finish`); looked at every
        ``DRAIN_POLL_S`` from now on."""
        self.recording.finish(window=self.params.wait_start)
        if self._drain_timer is None:
            self._drain_timer = self.create_timer(DRAIN_POLL_S, self._poll)

    def _start(self) -> str:
        if not self.recording.started:   # asked again: the window stays where it opened
            wait_for_driver(self)        # its samples can come in: the window opens
            self.recording.open_window(self.params.window_s)  # from now, by their stamps
        return "recording"

    def _poll(self) -> None:
        was_closed, had_error = self.recording.closed, self.recording.error
        self.recording.poll(self.params.drain_s)
        if self.recording.error and not had_error:
            self.get_logger().error(self.recording.error)
        if self.recording.closed and not was_closed:
            self.get_logger().info(self.recording.summary())

    def close(self) -> None:
        """Close the bag (idempotent)."""
        if not self.recording.closed:
            self.recording.close()
            self.get_logger().info(self.recording.summary())

    def destroy_node(self) -> None:
        """Close the bag before the node goes (SIGINT, SIGTERM, end of run). After a
        signal the node goes first: its rosout publisher is gone, and rcl printed an
        error under the closing line (:func:`flexarm_ros.ros.spin.log_at_exit`)."""
        if self.context.ok():
            self.close()
        super().destroy_node()
        self.close()


def spin(node: RecorderNode) -> int:
    """Record until ``~/finish`` has drained or ROS shuts down; 1 if the bag failed."""
    with executor_for(node) as executor:
        spin_until(executor, lambda: node.finished)
    return 1 if node.error else 0


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run flexarm_ros recorder_node``."""
    run_node("recorder_node", RecorderNode, spin, args)


if __name__ == "__main__":
    main()
