"""What every node does with its inputs: decode, check, and count what it refuses."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from flexarm_ros.ros.cdr import decode_received
from flexarm_ros.ros.contract import HUB_STATE, message_class
from flexarm_ros.ros.messages import MessageError


class RejectionLog:
    """Counts rejected messages per input and logs them without flooding the log."""

    def __init__(self, logger: Any, every: int = 100) -> None:
        self.logger = logger
        self.every = every
        self.counts: dict[str, int] = {}

    def reject(self, source: str, reason: str | Callable[[], str]) -> None:
        """Count one rejection of ``source`` and log the 1st, then every ``every``-th
        (``reason`` may be a function, called only to log)."""
        n = self.counts.get(source, 0) + 1
        self.counts[source] = n
        if n == 1 or n % self.every == 0:
            text = reason() if callable(reason) else reason
            self.logger.warning(f"rejected {source} message #{n}: {text}")

    @property
    def total(self) -> int:
        """All rejections so far."""
        return sum(self.counts.values())


def quiet_at_shutdown(node: Any, fn: Callable[..., None]) -> Callable[..., None]:
    """``fn`` as a callback that ends quietly on Ctrl-C: the KeyboardInterrupt Python
    raises inside it (which the executor would log as FATAL) shuts the context down, so
    that the spin ends as on any shutdown; a publish into a context a signal has already
    shut down is dropped."""
    from rclpy._rclpy_pybind11 import RCLError

    def guarded(*args: Any) -> None:
        try:
            fn(*args)
        except KeyboardInterrupt:
            try:
                node.context.try_shutdown()
            except RCLError:        # rclpy's own signal handler was first
                pass
        except RCLError as exc:
            # rcl invalidates the context before rclpy's context.ok() says so
            if node.context.ok() and "context is invalid" not in str(exc):
                raise

    return guarded


def subscribe_joint_states(node: Any, topic: str, callback: Callable[[Any], None], qos: Any,
                           rejections: RejectionLog, source: str) -> Any:
    """A raw subscription whose callback gets a decoded :class:`JointStateData`.

    Bytes that do not parse as a JointState are rejected and counted.
    """
    def on_bytes(data: bytes) -> None:
        try:
            msg = decode_received(data)
        except MessageError as exc:
            rejections.reject(source, str(exc))
            return
        callback(msg)

    return node.create_subscription(message_class(HUB_STATE.type_name), topic,
                                    quiet_at_shutdown(node, on_bytes), qos, raw=True)
