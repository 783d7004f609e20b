"""``exit_now``: the quick exit of our executables keeps what a clean exit must do.

Checked in child processes, from outside: the exit status, output still in Python's
buffers (a pipe is block-buffered), the atexit handlers, and a thread that is not a
daemon, which the normal exit waits for.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

CHILD = """
import atexit, sys, threading, time
from flexarm_ros.runs.launch import exit_now
atexit.register(lambda: open(sys.argv[1], "w").write("atexit ran"))
sys.stdout.write("x" * 5000)            # no newline: still in the buffer
sys.stderr.write("to stderr")
if sys.argv[2] == "thread":
    threading.Thread(target=lambda: (time.sleep(0.5), open(sys.argv[1] + ".t", "w")
                                     .write("thread ended"))).start()
exit_now(3)
"""


@pytest.mark.parametrize("thread", ["none", "thread"])
def test_the_quick_exit_keeps_the_status_the_output_and_the_atexit_handlers(
        tmp_path: Path, thread: str) -> None:
    mark = tmp_path / "atexit.txt"
    res = subprocess.run([sys.executable, "-c", CHILD, str(mark), thread],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 3
    assert res.stdout == "x" * 5000 and res.stderr == "to stderr"
    assert mark.read_text() == "atexit ran"
    if thread == "thread":      # the normal exit: it waited for the thread
        assert Path(f"{mark}.t").read_text() == "thread ended"


def test_under_a_profiler_the_normal_exit_lets_it_report(tmp_path: Path) -> None:
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    res = subprocess.run([sys.executable, "-m", "cProfile", str(script),
                          str(tmp_path / "a.txt"), "none"], capture_output=True, text=True,
                         timeout=60)
    assert "function calls" in res.stdout      # cProfile's report, printed at exit
    assert (tmp_path / "a.txt").read_text() == "atexit ran"
