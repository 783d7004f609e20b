"""Helpers for tests that start ROS nodes: a private context on a private domain."""

from __future__ import annotations

import contextlib
import functools
import os
import time
import weakref
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.node import Node

from flexarm_ros.ros.spin import make_executor
from flexarm_ros.runs.domains import allocate_domain

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


_MADE: weakref.WeakSet[Node] = weakref.WeakSet()
"""Every node made in this process since this module was imported (every test module
that makes nodes imports it), so that what a test left can be destroyed."""


def _tracked(init: Callable[..., None]) -> Callable[..., None]:
    @functools.wraps(init)
    def tracked_init(self: Node, *args: Any, **kwargs: Any) -> None:
        init(self, *args, **kwargs)
        _MADE.add(self)
    return tracked_init


Node.__init__ = _tracked(Node.__init__)     # type: ignore[method-assign]


def destroy_nodes(ctx: Context | None = None) -> int:
    """Destroy the nodes still alive on ``ctx`` (None: on any context shut down); return
    how many.

    A context that is shut down keeps its nodes' endpoints on the domain as long as the
    nodes live (rclpy 7.1.6): a transient-local writer of a test that never destroyed it
    still offered its samples 35 s later to a run that had since leased that domain, whose
    PD answered them, and the plant waited in vain for step 0's torque (one ``make test``
    with three workers, 2026-12-24)."""
    left = [n for n in list(_MADE)
            if (n.context is ctx if ctx is not None else not n.context.ok())]
    for node in left:
        with contextlib.suppress(Exception):    # already destroyed, or its handle gone
            node.destroy_node()
        _MADE.discard(node)
    return len(left)


@contextmanager
def ros_context() -> Iterator[tuple[Context, int]]:
    """An initialised rclpy Context on a domain no other run is using; at the end, its
    nodes are destroyed before the domain is handed back (:func:`destroy_nodes`)."""
    lease = allocate_domain()
    ctx = Context()
    rclpy.init(context=ctx, domain_id=lease.domain_id)
    try:
        yield ctx, lease.domain_id
    finally:
        destroy_nodes(ctx)
        ctx.try_shutdown()
        lease.release()


def spin_for(executor: Any, done: Callable[[], bool], timeout_s: float) -> bool:
    """Spin until ``done()`` or the timeout; return ``done()``."""
    deadline = time.monotonic() + timeout_s
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    return done()


def executor_for(ctx: Context, *nodes: Any) -> Any:
    """An EventsExecutor on ``ctx`` holding ``nodes``."""
    ex = make_executor(context=ctx)
    for n in nodes:
        ex.add_node(n)
    return ex
