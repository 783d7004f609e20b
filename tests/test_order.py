"""The test modules that take longest are collected first (``conftest.LONGEST_FIRST``), so
that pytest-xdist's workers take them first and the short ones fill in at the end."""

from __future__ import annotations

import subprocess
import sys

from conftest import LONGEST_FIRST, REPO


def test_every_module_named_longest_first_is_a_test_module() -> None:
    assert len(set(LONGEST_FIRST)) == len(LONGEST_FIRST)
    missing = [name for name in LONGEST_FIRST if not (REPO / "tests" / name).is_file()]
    assert missing == []


def test_the_long_modules_are_collected_first_and_keep_their_own_order() -> None:
    """Collected after a short module, ``test_estimation.py`` and ``test_sweep.py`` come
    first, the sweep's before the estimation's, each module's tests together and in the
    order that module has alone; ``make test`` keeps it (``--no-loadscope-reorder``)."""
    def collect(*modules: str) -> list[str]:
        res = subprocess.run(
            [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider",
             *(f"tests/{m}" for m in modules)],
            capture_output=True, text=True, timeout=240, cwd=REPO)
        assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
        return [line for line in res.stdout.splitlines() if "::" in line]

    together = collect("test_rls.py", "test_estimation.py", "test_sweep.py")
    modules = [item.split("::")[0].rsplit("/", 1)[-1] for item in together]
    firsts = [m for i, m in enumerate(modules) if i == 0 or modules[i - 1] != m]
    assert firsts == ["test_sweep.py", "test_estimation.py", "test_rls.py"]
    for module in firsts:
        assert [i for i in together if module in i] == collect(module)
    makefile = (REPO / "Makefile").read_text()
    assert "--no-loadscope-reorder" in makefile.split("TESTS_OTHER :=", 1)[1].splitlines()[0]


def test_a_ctrl_c_of_make_test_leaves_no_realtime_log_and_no_realtime_session(
        tmp_path) -> None:
    """``make test`` with the realtime tests beside the others: a Ctrl-C (SIGINT to the
    whole foreground group, as a terminal sends it) ends the realtime session and removes
    its temporary log. The two sessions are stand-ins given on make's command line; the
    realtime one takes Ctrl-C as conftest makes the real one do."""
    import glob
    import os
    import signal
    import time

    marker = tmp_path / "realtime_ended"
    stand_in = tmp_path / "realtime.py"
    stand_in.write_text(
        "import pathlib, signal, sys, time\n"
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "try:\n    time.sleep(60)\n"
        f"except KeyboardInterrupt:\n    pathlib.Path({str(marker)!r}).touch()\n")
    other = f"{sys.executable} -c 'import time; time.sleep(60)'"
    realtime = f"{sys.executable} {stand_in}"
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    make = subprocess.Popen(
        ["make", "-s", "-o", "kernels", "test", "RT_BESIDE=yes", f"TESTS_OTHER={other}",
         f"TESTS_REALTIME={realtime}", f"VENV={REPO / '.venv'}"],
        cwd=REPO, env=env, start_new_session=True, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 120
        while not glob.glob(str(tmp_path / "flexarm-realtime-tests.*")):
            assert make.poll() is None and time.monotonic() < deadline, make.stdout.read()
            time.sleep(0.05)
        time.sleep(1.0)                          # both sessions are up
        os.killpg(make.pid, signal.SIGINT)
        out, _ = make.communicate(timeout=60)
    finally:
        if make.poll() is None:
            os.killpg(make.pid, signal.SIGKILL)
    assert make.returncode != 0, out
    assert marker.exists(), out                  # the realtime session took the Ctrl-C
    assert glob.glob(str(tmp_path / "flexarm-realtime-tests.*")) == [], out
