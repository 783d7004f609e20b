"""Spinning the nodes: rclpy's EventsExecutor, driven as rclpy 7.1.6 needs it."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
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


class Waker:
    """Ends an EventsExecutor's spins every ``period_s`` of the steady clock, also while
    events keep coming.

    rclpy 7.1.6's EventsExecutor returns from ``spin_until_future_complete(f,
    timeout_sec)`` at the timeout only once its queue is empty (``RunUntil`` in its
    events_queue.cpp waits for "stopped or not empty", and a non-empty queue wins
    after the deadline too). A lockstep graph in one process keeps that queue full, so
    a 0.1 s spin lasted the whole run: its progress bar stood still and a Ctrl-C
    waited for the run's end (21 s for 60 s of pd_appf in process). Here a steady-clock
    timer on ``node`` completes the spin's future; its event queues behind those
    already waiting, so a spin lasts about ``period_s`` plus one queue's worth.
    """

    def __init__(self, node: Any, period_s: float, *watch: Any) -> None:
        from rclpy.clock import Clock, ClockType
        from rclpy.task import Future

        self._make = Future
        self._future = Future()
        self._node = node
        self._timer = node.create_timer(period_s, self._wake,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        for future in watch:                # these end the current spin at once
            future.add_done_callback(lambda _f: self._wake())

    def _wake(self) -> None:
        if not self._future.done():
            self._future.set_result(None)

    def spin(self, executor: Any, timeout_s: float) -> None:
        """Run ``executor``'s events until the next wake-up (or ``timeout_s`` with none
        waiting)."""
        self._future = self._make()
        executor.spin_until_future_complete(self._future, timeout_sec=timeout_s)

    def close(self) -> None:
        """Remove the timer (the node stays)."""
        self._node.destroy_timer(self._timer)


@contextmanager
def executor_for(*nodes: Any, context: Any = None) -> Iterator[Any]:
    """An executor (:func:`make_executor`, on ``context``) spinning ``nodes``, shut down
    at the end.

    Its shutdown lets the process's ROS context, and so its Fast DDS participant, go:
    a node process that exited without it left the participant's shared-memory segment
    in /dev/shm (two files, 0.5 MB, per process and run; 2.8 thousand of them, 1.6 GB,
    had piled up on this machine), as ``fastdds shm clean`` would otherwise have to
    remove.
    """
    executor = make_executor(context=context)
    for node in nodes:
        executor.add_node(node)
    try:
        yield executor
    finally:
        executor.shutdown()


def spin_until(executor: Any, done: Callable[[], bool], timeout_s: float | None = None,
               context: Any = None, future: Any = None) -> bool:
    """Spin ``executor`` until ``done()`` or ROS shuts down; return ``done()``.

    Events are handled inside ``spin_until_future_complete`` (in C++ for the
    EventsExecutor), and ``done()`` and ``rclpy.ok`` are checked every CHECK_S, not
    after every event: a ``spin_once`` loop spent about 7 % of a busy process on them
    (py-spy). The gain in the graph is within this machine's noise (0.92-1.25x in
    alternating runs, ``benchmarks/results.md``). A :class:`Waker` on the executor's
    first node keeps to CHECK_S in a busy process too.
    ``future`` (optional) ends the wait at once when it completes, e.g. the plant's
    ``done``. The short period keeps SIGINT and SIGTERM responsive.
    """
    import rclpy

    watch = [future] if future is not None else []
    waker = Waker(next(iter(executor.get_nodes())), CHECK_S, *watch)
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    try:
        while rclpy.ok(context=context) and not done():
            if deadline is not None and time.monotonic() > deadline:
                break
            waker.spin(executor, CHECK_S)
    finally:
        if rclpy.ok(context=context):
            waker.close()
    return done()


def spin_node(node: Any) -> int:
    """Spin a controller node until ROS shuts down (Ctrl-C, SIGTERM); return 0."""
    try:
        with executor_for(node) as executor:
            spin_until(executor, lambda: False)
    finally:
        rejected = getattr(node, "rejections", None)
        if rejected is not None and rejected.total:
            log_at_exit(node, "warning",
                        f"rejected {rejected.total} messages: {rejected.counts}")
    return 0


def spin_run(node: Any) -> int:
    """Spin a node that runs to an end (the plant) until its run is finished, or forever
    with no end; flush its topics, write its summary, log it, and return its exit
    status. ``node`` has ``finished``, ``done`` (a Future), ``topics.flush()``,
    ``write_summary() -> str`` and ``run.summary.exit_status``."""
    try:
        with executor_for(node) as executor:
            spin_until(executor, lambda: node.finished, future=node.done)
            node.topics.flush()
    finally:
        log_at_exit(node, "info", node.write_summary())
    return int(node.run.summary.exit_status)


def log_at_exit(node: Any, level: str, line: str) -> None:
    """Log a node's last ``line`` at ``level`` ("info", "warning"). After a signal has
    shut the context down (Ctrl-C, the orchestrator's SIGINT), the node's rosout
    publisher is gone, and rcl printed "Failed to publish log message to rosout" under
    the line; the node is destroyed first, which takes its logger off rosout, so the
    line goes only to the terminal and the log file. (Destroying it again, as
    :func:`flexarm_ros.ros.params.run_nodes` does, is harmless.)"""
    if not node.context.ok():
        node.destroy_node()
    getattr(node.get_logger(), level)(line)
