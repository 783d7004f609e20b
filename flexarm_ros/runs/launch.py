"""Start one node process so that Ctrl-C at any moment of its start-up ends it quietly.

The executables (``ros2 run flexarm_ros pd_node``) and the orchestrator's processes
(``python -m flexarm_ros.runs.launch controllers.pd_node --ros-args ...``) begin here:
the SIGINT handler of :mod:`flexarm_ros.ros.interrupt` is set before the node's
module is imported, so an interrupt during the imports ends the process with status 0
and one line instead of a ``KeyboardInterrupt`` traceback.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable
from typing import NoReturn

from flexarm_ros.ros import interrupt

MODULES = {
    "plant_node": "plant_node.plant_node",
    "shaper_node": "controllers.shaper_node",
    "pd_node": "controllers.pd_node",
    "rls_node": "controllers.rls_node",
    "ppf_node": "controllers.ppf_node",
    "excitation_node": "controllers.excitation_node",
    "recorder_node": "flexarm_ros.bag.recorder_node",
}
"""Executable name -> the module whose ``main()`` it runs."""


ONE_THREAD = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
"""The thread pools of the linear algebra libraries, given one thread in a node process
(and a sweep's workers), unless the user set them."""


def one_math_thread() -> None:
    """Give numpy's and scipy's linear algebra one thread in this process, unless the
    user chose otherwise; call it before numpy loads. A node's matrices are small, and
    an idle OpenBLAS thread spins: under SCHED_FIFO on one CPU its spinning starved the
    node's own thread (a grouped run with the controllers on one CPU never came up)."""
    for name in ONE_THREAD:
        os.environ.setdefault(name, "1")


def start(module: str, args: list[str]) -> int:
    """Import ``module`` with SIGINT recorded, then run its ``main(args)``."""
    interrupt.install()
    one_math_thread()
    main = importlib.import_module(module).main
    if interrupt.requested():
        interrupt.say_stopped(module.rsplit(".", 1)[-1])
        return 0
    return int(main(args) or 0)


def exit_now(status: int) -> NoReturn:
    """End the process with ``status``, skipping the interpreter's finalisation.

    What a clean exit needs still runs: the output is flushed and the ``atexit``
    handlers run (logging's, multiprocessing's...). What is skipped is the teardown of
    every module and of the C++ libraries (Fast DDS, LLVM): 0.17 s of a node process's
    exit after Ctrl-C, and 0.3-0.4 s of ``flexarm run``'s, measured here, for nothing a
    process of ours has left to do by then: its ROS context is shut down and its files
    are closed. A thread that is not a daemon (someone else's, in a process that embeds
    us) gets the normal exit, which waits for it, and so does a process under a profiler
    or a debugger (``python -m cProfile``, pyinstrument), which reports at that exit."""
    import atexit
    import threading

    if sys.getprofile() is not None or sys.gettrace() is not None or any(
            t is not threading.main_thread() and not t.daemon and t.is_alive()
            for t in threading.enumerate()):
        sys.exit(status)        # a profiler or debugger reports at the normal exit
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):   # closed, or its reader went away
            pass
    atexit._run_exitfuncs()
    os._exit(status)


def run_module(module: str, argv: list[str]) -> NoReturn:
    """:func:`start` ``module`` with ``argv``, then :func:`exit_now` with its status (a
    node process's whole life: exec'd, ``ros2 run``, or forked by the zygote)."""
    exit_now(_status(lambda: start(module, argv)))


def _entry(name: str) -> Callable[[], NoReturn]:
    def entry() -> NoReturn:
        run_module(MODULES[name], list(sys.argv))
    entry.__doc__ = f"Entry point of ``ros2 run flexarm_ros {name}``."
    return entry


def _status(run: Callable[[], int]) -> int:
    """``run()``'s exit status, also where it ends by ``sys.exit``."""
    try:
        return int(run() or 0)
    except SystemExit as exc:
        if exc.code is None or isinstance(exc.code, int):
            return int(exc.code or 0)
        print(exc.code, file=sys.stderr)
        return 1


plant_node = _entry("plant_node")
shaper_node = _entry("shaper_node")
pd_node = _entry("pd_node")
rls_node = _entry("rls_node")
ppf_node = _entry("ppf_node")
excitation_node = _entry("excitation_node")
recorder_node = _entry("recorder_node")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        print("usage: python -m flexarm_ros.runs.launch MODULE [ARGS...]", file=sys.stderr)
        sys.exit(2)
    run_module(sys.argv[1], sys.argv[1:])
