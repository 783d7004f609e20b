"""Callback tracer for ``benchmarks/sample_trace.py`` (put this folder on PYTHONPATH).

In every Python process of a run (the command, the zygote and what it forks), it wraps
rclpy's ``Node.create_subscription`` callbacks and ``Publisher.publish`` once rclpy is
imported, and records each call as ``KIND NODE TOPIC START_NS END_NS`` (``S`` a
subscription callback, ``P`` a publish; monotonic clock, shared by the processes). At
exit each process writes its records to ``$FLEXARM_TRACE_DIR/trace-PID.txt``. Each
record costs about 1-2 us, so what it measures is a little slower than a run without it
(the benchmark says how much).
"""

from __future__ import annotations

import atexit
import builtins
import os
import sys
import time
from typing import Any

_RECORDS: list[tuple[str, str, str, int, int]] = []
_NS = time.monotonic_ns
_DIR = os.environ.get("FLEXARM_TRACE_DIR", "")
_ORIGINAL_IMPORT = builtins.__import__
_REAL_EXIT = os._exit


def _dump() -> None:
    if _DIR and _RECORDS:
        with open(os.path.join(_DIR, f"trace-{os.getpid()}.txt"), "w") as out:
            out.writelines(" ".join(map(str, r)) + "\n" for r in _RECORDS)
        _RECORDS.clear()


def _exit(status: int) -> None:     # the nodes end with os._exit (flexarm_ros.runs.launch)
    _dump()
    _REAL_EXIT(status)


def _patch() -> None:
    node_mod, pub_mod = sys.modules["rclpy.node"], sys.modules["rclpy.publisher"]
    create = node_mod.Node.create_subscription
    publish = pub_mod.Publisher.publish

    def create_subscription(self: Any, msg_type: Any, topic: str, callback: Any,
                            *args: Any, **kwargs: Any) -> Any:
        name = self.get_name()

        def traced(*cb_args: Any) -> Any:
            t0 = _NS()
            try:
                return callback(*cb_args)
            finally:
                _RECORDS.append(("S", name, topic, t0, _NS()))
        return create(self, msg_type, topic, traced, *args, **kwargs)

    def traced_publish(self: Any, msg: Any) -> None:
        t0 = _NS()
        try:
            publish(self, msg)
        finally:
            _RECORDS.append(("P", "-", self.topic_name, t0, _NS()))

    node_mod.Node.create_subscription = create_subscription
    pub_mod.Publisher.publish = traced_publish


def _import(name: str, *args: Any, **kwargs: Any) -> Any:
    module = _ORIGINAL_IMPORT(name, *args, **kwargs)
    node_mod, pub_mod = sys.modules.get("rclpy.node"), sys.modules.get("rclpy.publisher")
    if hasattr(node_mod, "Node") and hasattr(pub_mod, "Publisher"):
        builtins.__import__ = _ORIGINAL_IMPORT
        _patch()
    return module


if _DIR:
    atexit.register(_dump)
    os._exit = _exit
    os.register_at_fork(after_in_child=_RECORDS.clear)
    builtins.__import__ = _import
