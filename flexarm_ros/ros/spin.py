"""Spinning the nodes: rclpy's EventsExecutor, driven as rclpy 7.1.6 needs it."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

CHECK_S = 0.05
"""How often :func:`spin_until` checks its condition and ``rclpy.ok`` [s]."""

def make_executor(context: Any = None) -> Any:
    """The executor every node uses: rclpy's EventsExecutor.

    It delivers messages several times faster than the SingleThreadedExecutor here
    (benchmarks/results.md). In rclpy 7.1.6 it must be driven from the main thread by
    ``spin_once`` or ``spin_until_future_complete``, which :func:`spin_until` does.
    """
    from rclpy.experimental import EventsExecutor

    return EventsExecutor(context=context)


def spin_until(executor: Any, done: Callable[[], bool], timeout_s: float | None = None,
               context: Any = None, future: Any = None) -> bool:
    """Spin ``executor`` until ``done()`` or ROS shuts down; return ``done()``.

    Events are handled inside ``spin_until_future_complete`` (in C++ for the
    EventsExecutor), and ``done()`` and ``rclpy.ok`` are checked every CHECK_S, not
    after every event: a ``spin_once`` loop spent about 7 % of a busy process on them
    (py-spy). The gain in the graph is within this machine's noise (0.92-1.25x in
    alternating runs, ``benchmarks/results.md``).
    ``future`` (optional) ends the wait at once when it completes, e.g. the plant's
    ``done``. The short period keeps SIGINT and SIGTERM responsive.
    """
    import rclpy
    from rclpy.task import Future

    wake = future if future is not None else Future()
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    while rclpy.ok(context=context) and not done():
        if deadline is not None and time.monotonic() > deadline:
            break
        executor.spin_until_future_complete(wake, timeout_sec=CHECK_S)
    return done()


def spin_node(node: Any) -> int:
    """Spin a controller node until ROS shuts down (Ctrl-C, SIGTERM); return 0."""
    executor = make_executor()
    executor.add_node(node)
    try:
        spin_until(executor, lambda: False)
    finally:
        rejected = getattr(node, "rejections", None)
        if rejected is not None and rejected.total:
            node.get_logger().warning(f"rejected {rejected.total} messages: {rejected.counts}")
    return 0


def spin_run(node: Any) -> int:
    """Spin a node that runs to an end (the plant) until its run is finished, or forever
    with no end; flush its topics, write its summary, log it, and return its exit
    status. ``node`` has ``finished``, ``done`` (a Future), ``topics.flush()``,
    ``write_summary() -> str`` and ``run.summary.exit_status``."""
    (executor := make_executor()).add_node(node)
    try:
        spin_until(executor, lambda: node.finished, future=node.done)
        node.topics.flush()
    finally:
        node.get_logger().info(node.write_summary())
    return int(node.run.summary.exit_status)
