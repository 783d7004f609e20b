"""Shared fixtures: the paper's configuration and its model."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import pytest

from flexarm_ros.runs.launch import one_math_thread

# The tests' own linear algebra gets one thread, as the nodes' and the flexarm command's
# have, unless the user chose (before numpy loads, below). Under pytest-xdist each worker
# has a CPU, and OpenBLAS's second thread spun on the other worker's: tests/test_identify.py
# alone took 67.5 s (73.6 s of CPU) with the default threads, 55.7 s (58.8 s) with one.
one_math_thread()

from flexarm_ros.model.config import ModelConfig, load_model_config  # noqa: E402
from flexarm_ros.model.modal import Modes, build_modes  # noqa: E402
from flexarm_ros.runs.forked import close_shared, shared_pids  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PAPER_YAML = REPO / "config" / "paper.yaml"


@pytest.fixture(scope="session")
def paper_model_config() -> ModelConfig:
    """The model sections of ``config/paper.yaml``."""
    return load_model_config(PAPER_YAML)


@pytest.fixture(scope="session")
def paper_modes(paper_model_config: ModelConfig) -> Modes:
    """Modes of the paper's 20-element model."""
    return build_modes(paper_model_config)


MARK = "FLEXARM_TEST_SESSION"
"""Set in this pytest process's environment: every process a test starts inherits it
(node processes get a copy of the environment), so what outlives the session is found."""


def pytest_configure(config: pytest.Config) -> None:
    """Mark this process (each pytest-xdist worker has its own mark), give the
    processes the tests start the Ctrl-C of a terminal (:func:`_take_ctrl_c`), and
    under SCHED_FIFO watch the senders of the participants made here
    (:func:`_watch_senders`)."""
    os.environ[MARK] = f"{os.getpid()}-{uuid.uuid4().hex}"
    _take_ctrl_c()
    _watch_senders()


SENDER_WATCH_S = 0.02
"""How often :func:`_watch_senders` looks for new Fast DDS sender threads [s]."""


def _watch_senders() -> None:
    """In a session under SCHED_FIFO (``make test`` runs the realtime tests under
    ``chrt -f 1``), put the Fast DDS sender thread of every participant the tests make in
    this process under SCHED_RR, every :data:`SENDER_WATCH_S`, from a thread one priority
    above the tests'. The nodes' processes do it themselves
    (:mod:`flexarm_ros.ros.threads`); the tests' own contexts (``ros_context``, the
    intruders, the orchestrator of a run made here) have no such hook. Without it two
    senders of this process once spun for 5 minutes on both CPUs, and the machine waited."""
    import threading

    from flexarm_ros.ros.threads import senders_round_robin

    if os.sched_getscheduler(0) != os.SCHED_FIFO:
        return
    above = os.sched_param(min(os.sched_getparam(0).sched_priority + 1,
                               os.sched_get_priority_max(os.SCHED_FIFO)))

    def watch() -> None:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(threading.get_native_id(), os.SCHED_FIFO, above)
        while True:
            senders_round_robin()
            time.sleep(SENDER_WATCH_S)

    threading.Thread(target=watch, name="senders-rr", daemon=True).start()


def _take_ctrl_c() -> None:
    """Undo an inherited "ignore SIGINT" in this process, and so in its children.

    A command started in the background by a shell script (``make test &``, ``nohup``
    in some shells) starts with SIGINT ignored, and every process below inherits it:
    Python then installs no ``KeyboardInterrupt`` handler, and a ``flexarm sweep`` a
    test interrupts with SIGINT runs on to its end (seen in every full run started
    that way). The tests stand for a user at a terminal, so their processes start with
    the default handler; a handler set here is reset to the default by ``exec``."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def alive(pid: int) -> bool:
    """Whether process ``pid`` is there and not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def gone(pids: list[int], timeout_s: float) -> list[int]:
    """Wait up to ``timeout_s`` for the processes ``pids`` to end; those still alive."""
    deadline = time.monotonic() + timeout_s
    while (left := [p for p in pids if alive(p)]) and time.monotonic() < deadline:
        time.sleep(0.05)
    return left


def log_tails(bag: str | Path, lines: int = 12) -> str:
    """The last lines of each node's log of a run (its bag's logs/ folder), for a failing
    assertion's message."""
    out = []
    for log in sorted((Path(bag) / "logs").glob("*.log")):
        tail = log.read_text(errors="replace").splitlines()[-lines:]
        out.append(f"--- {log.name}\n" + "\n".join(tail))
    return "\n".join(out)


def proc_table() -> dict[int, tuple[int, int, list[str]]]:
    """Every process: pid -> (parent pid, session id, command line split on NUL and
    spaces; a forked node's title is its command line with spaces)."""
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            argv = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode().split()
        except OSError:                      # ended meanwhile
            continue
        out[int(entry.name)] = (int(fields[1]), int(fields[3]), argv)
    return out


T = TypeVar("T")


def flexarm_while(args: list[str], act: Callable[[subprocess.Popen[str]], T],
                  timeout_s: float = 240.0) -> tuple[T, int, str, str]:
    """Start ``python -m flexarm_ros ARGS`` in a session of its own (as a terminal starts a
    job), call ``act(proc)`` while it runs (to wait for a moment and then signal it), and
    wait up to ``timeout_s`` for the end: what ``act`` returned, the exit status, stdout,
    and stderr without the progress bar's redraws. The session is killed if it is still
    there, whatever failed."""
    proc = subprocess.Popen([sys.executable, "-m", "flexarm_ros", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=REPO, start_new_session=True)
    try:
        acted = act(proc)
        out, err = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return acted, proc.returncode, out, re.sub(r"[^\n]*\r", "", err)


def assert_same_samples(a: Any, b: Any) -> None:
    """Two bags (:func:`flexarm_ros.bag.reader.read_run`) of the same lockstep run hold
    the same samples: every value of every topic, and as many messages of each;
    ``/diagnostics`` is left out (once a second of each node's clock, its count varies)."""
    import numpy as np

    assert set(a.series) == set(b.series)
    for topic, s in a.series.items():
        if topic == "/diagnostics":
            continue
        other = b.series[topic]
        np.testing.assert_array_equal(s.t, other.t, err_msg=topic)
        assert set(s.values) == set(other.values), topic
        for name, v in s.values.items():
            np.testing.assert_array_equal(v, other.values[name], err_msg=f"{topic} {name}")
    assert {k: v for k, v in a.counts.items() if k != "/diagnostics"} == {
        k: v for k, v in b.counts.items() if k != "/diagnostics"}


def descendants(parent: int, table: dict[int, tuple[int, int, list[str]]] | None = None
                ) -> list[int]:
    """The pids of every process below ``parent``, from ``table`` (default: read now)."""
    table = proc_table() if table is None else table
    found, todo = [], [parent]
    while todo:
        below = todo.pop()
        kids = [pid for pid, (ppid, _, _) in table.items() if ppid == below]
        found += kids
        todo += kids
    return found


def dask_workers(parent: int) -> list[int]:
    """The pids of the Dask worker processes below ``parent`` (a suite with ``--jobs``)."""
    table = proc_table()
    return [pid for pid in descendants(parent, table) if table[pid][2][:2] == ["dask", "worker"]]


def _left_behind(mark: str) -> list[tuple[int, str]]:
    """(pid, command line) of the live processes, other than this one, with ``mark``."""
    found = []
    needle = f"{MARK}={mark}".encode()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if needle not in (entry / "environ").read_bytes().split(b"\0"):
                continue
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode().strip()
        except (OSError, IndexError):        # ended meanwhile, or not ours to read
            continue
        if state != "Z":
            found.append((int(entry.name), cmd))
    return found


def _end_leftovers(when: str, keep: set[int] = frozenset()) -> None:
    """Wait up to 5 s for the processes this session started to end (one may still be
    shutting down), then kill what is left, but ``keep``, and fail naming them."""
    mark = os.environ[MARK]
    deadline = time.monotonic() + 5.0
    while ((left := [(p, c) for p, c in _left_behind(mark) if p not in keep])
           and time.monotonic() < deadline):
        time.sleep(0.2)
    for pid, _ in left:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    if left:
        pytest.fail(f"processes {when} (killed): " +
                    "; ".join(f"pid {pid}: {cmd[:200]}" for pid, cmd in left))


@pytest.fixture(autouse=True)
def no_process_left_by_the_test() -> Iterator[None]:
    """What a test started has ended with it (the next test, a realtime one above all,
    must not share the machine with it); the zygote of this process's runs serves on.
    Nodes the test left alive on a context it shut down are destroyed: they would keep
    their endpoints on a domain that a later run leases (``rosutil.destroy_nodes``)."""
    yield
    if (rosutil := sys.modules.get("rosutil")) is not None:
        rosutil.destroy_nodes()
    _end_leftovers("the test left running", keep=shared_pids())


@pytest.fixture(scope="session", autouse=True)
def no_process_left_behind() -> Iterator[None]:
    """Every process a test started has ended by the session's end: what is left is
    killed, and it is an error, named with its command line (under pytest-xdist, at
    the teardown of the worker's last test)."""
    yield
    close_shared()      # the zygote of the runs made in this process serves until exit
    _end_leftovers("a test started outlived the session")


LONGEST_FIRST = ("test_paper_claims.py", "test_sweep.py", "test_estimation.py",
                 "test_faults.py", "test_identify.py", "test_graph.py", "test_replay.py")
"""The modules that take longest, longest first (their seconds in a ``make test``,
2026-12-24: 155, 105, 110, 50, 48, 44, 30; the next takes 19).

pytest-xdist (``--dist loadfile``) gives a worker the next module when it has two tests
left, so the order of the modules is the order the workers take them. Its own order (most
tests first, which ``make test`` turns off with ``--no-loadscope-reorder``) put
``test_paper_claims.py``, 8 tests behind a 155 s fixture, 234-275 s into the run (three
runs), and the other worker ran out of work 18-26 s before it ended. The long ones
first, the short ones fill in at the end."""


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Put the modules of :data:`LONGEST_FIRST` first, in its order; the others follow in
    their own order, and every module's tests keep theirs."""
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


def pytest_sessionfinish(session: pytest.Session) -> None:
    """Remove the Fast DDS shared-memory segments that dead processes left in /dev/shm.

    The tests kill nodes on purpose (SIGKILL leaves its participant's segment behind:
    some 250 files a make test, on this machine's RAM). ``fastdds shm clean`` (Fast DDS's
    own tool, in the venv) removes only the segments no live process holds, so it also
    takes those of other programs that died earlier; none of them could be used again.
    Run once, by the controlling process (not by each pytest-xdist worker)."""
    tool = Path(sys.executable).parent / "fastdds"
    if hasattr(session.config, "workerinput") or not tool.is_file():
        return
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        subprocess.run([str(tool), "shm", "clean"], capture_output=True, timeout=60)
