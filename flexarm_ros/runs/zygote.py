"""The zygote: one process that imports what the nodes need once, then forks each node.

A node process started with ``exec`` spends most of its start-up importing numpy, scipy,
numba and rclpy and loading its compiled kernels: the six node modules took 2.2 s to
import in six processes at once on two cores here, 0.6 s in one process that then
forked six. ``python -m flexarm_ros.runs.zygote``
imports what the nodes import (:data:`BASE`), loads every kernel, freezes its heap, and
then serves the orchestrator (:mod:`flexarm_ros.runs.forked`) on its standard input
and output, one JSON object per line:

- ``{"preload": [MODULE, ...]}`` imports a run's other node modules, answered with
  ``{"ready": PID}`` (or ``{"error": "..."}``);
- a request ``{"module", "argv", "env", "log", "cwd", "title"}`` forks a child that
  becomes the node exactly as ``python -m flexarm_ros.runs.launch MODULE ARGV...``
  would: in a session of its own, with ``env`` as its environment, its output in
  ``log``, its process title ``title``. The answer is ``{"pid": N}``, or
  ``{"error": "..."}``;
- when a child ends, ``{"exit": PID, "status": S}`` (``S`` as ``Popen.returncode``:
  negative for a signal).

When its standard input closes (the orchestrator ended, even if killed), it sends
SIGTERM to the children still running and exits.

Fork safety: the zygote makes no ROS context, no participant and no thread of its own.
The only threads it has are LTTng-UST's (the tracer linked into the ROS libraries),
and the fork is wrapped in LTTng-UST's own fork hooks (:func:`_lttng_fork_hooks`), as
its ``liblttng-ust-fork`` would do.
"""

from __future__ import annotations

import ctypes
import gc
import importlib
import json
import os
import selectors
import signal
import sys
from typing import Any

from setproctitle import setproctitle

LOG_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_TRUNC


def _lttng_fork_hooks() -> None:
    """Register LTTng-UST's ``ust_before_fork``/``ust_after_fork_*`` around ``os.fork``
    when the library is loaded (its listener threads hold its locks at times; forking
    then would leave a child that deadlocks at its first tracepoint registration)."""
    with open("/proc/self/maps") as maps:
        paths = {ln.split()[-1] for ln in maps if "liblttng-ust-" in ln
                 and "tracepoint" not in ln and "/" in ln}
    if not paths:
        return
    lib = ctypes.CDLL(min(paths), mode=os.RTLD_NOLOAD)
    saved = ctypes.create_string_buffer(128)                # a sigset_t
    os.register_at_fork(before=lambda: lib.ust_before_fork(saved),
                        after_in_parent=lambda: lib.ust_after_fork_parent(saved),
                        after_in_child=lambda: lib.ust_after_fork_child(saved))


BASE = ("rclpy.node", "rclpy.executors", "plant_node.plant_node", "controllers.shaper_node",
        "controllers.pd_node", "controllers.rls_node", "controllers.ppf_node",
        "flexarm_ros.bag.recorder_node", "flexarm_ros.runs.container")
"""What every run's nodes import; a run's other modules come with its first request."""


def preload(modules: list[str] | tuple[str, ...]) -> None:
    """Import those of ``modules`` not imported yet and freeze the heap (so that the
    children's collections leave the shared pages alone); nothing new, nothing to do."""
    new = [name for name in modules if name not in sys.modules]
    if not new:
        return
    for name in new:
        importlib.import_module(name)
    _freeze()


def _freeze() -> None:
    """Freeze the heap without collecting it first: the collector stays off in the
    zygote (:func:`main`) and comes back on in each child (:func:`_child`), Python's
    own recipe for a parent that forks without exec (``gc.freeze``). Its start-up then
    took 0.447 s against 0.521 s with the collector on and a collection before the
    freeze (imports, kernels and freeze, 2026-12-24), and left 1146 unreachable objects
    frozen, out of 130277."""
    gc.freeze()


def _start_up() -> None:
    """:data:`BASE`, the kernels (loaded by a moment of the ROS-free loop),
    :mod:`inspect`'s map of module files, the fork hooks; then the heap frozen, kernels
    included."""
    for name in BASE:
        importlib.import_module(name)
    from flexarm_ros.runs.warm import warm

    warm()
    _fill_inspect_cache()
    _lttng_fork_hooks()
    _freeze()


def _fill_inspect_cache() -> None:
    """Map every loaded module's file, as :mod:`inspect` does at its first look-up of a
    frame's module, so that the children inherit the map. rclpy's logger looks up each
    message's caller that way (``inspect.getframeinfo``): the first time in a process it
    resolved the path of each of the 985 module files loaded, 57 ms of the controllers'
    0.21 s to build their five nodes (cProfile), ahead of every node built after it."""
    import inspect

    inspect.getframeinfo(sys._getframe())


def _child(req: dict[str, Any]) -> None:
    """In the forked child: become the node, never return."""
    status = 1
    try:
        gc.enable()                 # off in the zygote (:func:`_freeze`)
        os.setsid()
        setproctitle(req["title"])
        signal.set_wakeup_fd(-1)
        for sig in (signal.SIGCHLD, signal.SIGTERM):
            signal.signal(sig, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        os.chdir(req["cwd"])
        log = os.open(req["log"], LOG_FLAGS, 0o644)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(log, 1)
        os.dup2(log, 2)
        os.close(log)
        os.close(null)
        os.environ.clear()
        os.environ.update(req["env"])
        sys.argv = list(req["argv"])
        from flexarm_ros.runs.launch import run_module

        run_module(req["module"], list(req["argv"]))
    except BaseException as exc:     # the child must never return into the server loop
        print(f"zygote: cannot start {req.get('module')}: {exc}", file=sys.stderr,
              flush=True)
    finally:
        os._exit(status)


_ANSWERS = 1
"""The descriptor the answers go out on: standard output as it was at the start (what
the zygote itself prints goes to standard error instead, see :func:`main`)."""


def _send(msg: dict[str, Any]) -> None:
    os.write(_ANSWERS, (json.dumps(msg) + "\n").encode())


def _reap(children: set[int]) -> None:
    while children:
        try:
            pid, wait_status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        children.discard(pid)
        _send({"exit": pid, "status": os.waitstatus_to_exitcode(wait_status)})


def serve() -> None:
    """Answer requests until standard input closes."""
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    signal.signal(signal.SIGCHLD, lambda *_: None)
    signal.set_wakeup_fd(wake_w)
    sel = selectors.DefaultSelector()
    sel.register(0, selectors.EVENT_READ)
    sel.register(wake_r, selectors.EVENT_READ)
    children: set[int] = set()
    pending = b""
    while True:
        for key, _ in sel.select():
            if key.fd == wake_r:
                os.read(wake_r, 4096)
                _reap(children)
                continue
            data = os.read(0, 65536)
            if not data:                        # the orchestrator is gone
                for pid in children:
                    os.kill(pid, signal.SIGTERM)
                return
            pending += data
            while b"\n" in pending:
                line, pending = pending.split(b"\n", 1)
                req = json.loads(line)
                if "preload" in req:
                    try:
                        preload(req["preload"])
                        _send({"ready": os.getpid()})
                    except Exception as exc:    # a module that fails: the node will say
                        _send({"error": f"cannot import: {exc}"})
                    continue
                try:
                    pid = os.fork()
                except OSError as exc:
                    _send({"error": f"fork failed: {exc}"})
                    continue
                if pid == 0:
                    sel.close()
                    for fd in (wake_r, wake_w, _ANSWERS):
                        os.close(fd)
                    _child(req)
                children.add(pid)
                _send({"pid": pid})


def main() -> None:
    """``python -m flexarm_ros.runs.zygote``: import :data:`BASE`, say ready, serve."""
    global _ANSWERS
    gc.disable()                # until each child's start (:func:`_freeze`)
    from flexarm_ros.runs.launch import one_math_thread

    _ANSWERS = os.dup(1)        # a print of a module it imports cannot break the answers
    os.dup2(2, 1)
    one_math_thread()           # as in an exec'd node: before numpy loads
    _start_up()
    _send({"ready": os.getpid()})
    serve()
    os._exit(0)         # as launch.exit_now: no teardown of what it preloaded (LLVM, ROS)


if __name__ == "__main__":
    main()
