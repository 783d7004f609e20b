"""The linear algebra runs on one thread wherever nodes run: in a process of their own
(the environment :func:`flexarm_ros.runs.launch.one_math_thread` sets before numpy
loads), in the orchestrator's process (threadpoolctl, numpy loaded already), and in
every ``flexarm`` command (the same environment, set by its entry point).

The thread counts are read back from the BLAS libraries themselves, through
threadpoolctl's ``threadpool_info`` (each library's own ``get_num_threads``)."""

from __future__ import annotations

import os
import subprocess
import sys

from threadpoolctl import threadpool_info, threadpool_limits

from flexarm_ros.runs import in_process, launch


def _blas_threads() -> list[int]:
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


def test_an_in_process_run_gives_blas_one_thread_and_gives_the_rest_back(monkeypatch
                                                                         ) -> None:
    seen: list[list[int]] = []
    monkeypatch.setattr(in_process, "_run", lambda *args: seen.append(_blas_threads()))
    with threadpool_limits(limits=2, user_api="blas"):     # as on a machine of 2 CPUs
        assert set(before := _blas_threads()) == {2}, before
        in_process.run_in_process(None, None, 0, None)      # type: ignore[arg-type]
        after = _blas_threads()
    assert seen and seen[0] and set(seen[0]) == {1}, seen    # numpy's and scipy's OpenBLAS
    assert after == before


BLAS_THREADS = ("sorted({l['num_threads'] for l in __import__('threadpoolctl')"
                ".threadpool_info() if l['user_api'] == 'blas'})")
"""Python text of the thread counts the loaded BLAS libraries report."""


def _threads_in(code: str, **env: str) -> str:
    """What ``code`` prints in a fresh interpreter with no thread setting of the user's
    but ``env``."""
    clean = {k: v for k, v in os.environ.items() if k not in launch.ONE_THREAD}
    return subprocess.run([sys.executable, "-c", code], env=clean | env, capture_output=True,
                          text=True, timeout=120, check=True).stdout.strip()


def test_a_node_process_starts_with_one_blas_thread_unless_the_user_chose() -> None:
    code = ("from flexarm_ros.runs import launch; launch.one_math_thread(); "
            f"import numpy, scipy.linalg; print({BLAS_THREADS})")
    assert _threads_in(code) == "[1]"
    assert _threads_in(code, OPENBLAS_NUM_THREADS="2") == "[2]"


def test_the_flexarm_command_runs_with_one_blas_thread() -> None:
    """What any sub-command's numpy and scipy see, read inside ``entry()``."""
    code = ("import flexarm_ros.commands.cli as cli\n"
            "def main():\n"
            "    import numpy, scipy.linalg\n"
            f"    print({BLAS_THREADS})\n"
            "    return 0\n"
            "cli.main = main\n"
            "cli.entry()\n")
    assert _threads_in(code) == "[1]"
