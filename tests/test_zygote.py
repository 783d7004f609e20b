"""Node processes forked from the zygote (:mod:`flexarm_ros.runs.zygote`): what a user
sees of them (one process per node, its own session, a title that names it), that they
end with the orchestrator even when it is killed, that the fork is safe with the ROS
libraries' tracer, and the fall-back to ``exec``. That a forked graph equals the ROS-free
loop step for step is in test_graph (the processes and grouped layouts fork; "exec"
is the same run with FLEXARM_ZYGOTE=0)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import REPO, gone, proc_table

from flexarm_ros.runs import forked

NODES = {"plant_node", "shaper_node", "pd_node", "rls_node", "ppf_node", "recorder_node"}


def _nodes_under(parent: int, table: dict[int, tuple[int, int, list[str]]]
                 ) -> dict[str, int]:
    launch = "flexarm_ros.runs.launch"
    return {argv[argv.index(launch) + 1].rsplit(".", 1)[-1]: pid
            for pid, (ppid, _, argv) in table.items()
            if ppid == parent and launch in argv[:-1]}


def _wait_for_nodes(proc: subprocess.Popen[str], parent_of_nodes: Callable[[dict], int | None],
                    timeout_s: float = 60) -> tuple[dict[str, int], dict]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        table = proc_table()
        parent = parent_of_nodes(table)
        nodes = _nodes_under(parent, table) if parent else {}
        if set(nodes) == NODES:
            return nodes, table
        time.sleep(0.1)
    raise AssertionError(f"not all six nodes appeared: {nodes}")


def _zygote_of(orchestrator: int) -> Callable[[dict], int | None]:
    def find(table: dict[int, tuple[int, int, list[str]]]) -> int | None:
        return next((pid for pid, (ppid, _, argv) in table.items()
                     if ppid == orchestrator and "flexarm_ros.runs.zygote" in argv), None)
    return find


def _start(tmp: Path, env: dict[str, str]) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "flexarm_ros", "run", "pd_appf",
                             "--duration", "30", "--json", "--bag-dir", str(tmp)],
                            env=env, cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


@pytest.mark.timeout(300)
def test_forked_nodes_have_sessions_and_titles_and_end_with_a_killed_orchestrator(
        tmp_path: Path) -> None:
    proc = _start(tmp_path, dict(os.environ))
    try:
        nodes, table = _wait_for_nodes(proc, _zygote_of(proc.pid))
        for name, pid in nodes.items():
            _, session, argv = table[pid]
            assert session == pid, f"{name} is not in a session of its own"
            assert argv[:3] == [sys.executable, "-m", "flexarm_ros.runs.launch"], argv
            assert "--ros-args" in argv
        zygote = table[nodes["pd_node"]][0]
        proc.send_signal(signal.SIGKILL)            # no clean-up by the orchestrator
        proc.wait(timeout=30)
        left = gone([*nodes.values(), zygote], 15.0)
        assert not left, [(p, table[p][2][:5]) for p in left]
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=30)


@pytest.mark.timeout(300)
def test_flexarm_zygote_0_starts_every_node_with_exec(tmp_path: Path) -> None:
    proc = _start(tmp_path, {**os.environ, forked.SWITCH: "0"})
    try:
        nodes, table = _wait_for_nodes(proc, lambda _: proc.pid)
        assert all(table[pid][1] == pid for pid in nodes.values())
        assert _zygote_of(proc.pid)(table) is None
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)


def test_a_zygote_that_cannot_start_says_so_once_and_falls_back_to_exec(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    forked.close_shared()
    monkeypatch.setattr(forked.Zygote, "COMMAND", (
        sys.executable, "-c", "import sys; print('no zygote here', file=sys.stderr); "
        "sys.exit(3)"))
    launcher = forked.Launcher(["controllers.pd_node"], dict(os.environ), tmp_path)
    try:
        procs = [launcher.start(f"n{i}", [sys.executable, "-c", f"print('exec {i}')", "x"])
                 for i in range(2)]
        assert [p.wait(timeout=60) for p in procs] == [0, 0]
        assert all(isinstance(p, subprocess.Popen) for p in procs)
    finally:
        launcher.close()
        forked.close_shared()
    assert [(tmp_path / f"n{i}.log").read_text() for i in range(2)] == ["exec 0\n",
                                                                          "exec 1\n"]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "did not start" in err[0] and "no zygote here" in err[0], err


FORK_CHILDREN = """
import os, sys
from flexarm_ros.runs import zygote
zygote.preload(["rclpy.node"])
if sys.argv[1] == "hooks":
    zygote._lttng_fork_hooks()
pids = []
for _ in range(4):
    pid = os.fork()
    if pid == 0:
        threads = len(os.listdir("/proc/self/task"))
        import rclpy
        from rclpy.context import Context
        ctx = Context()
        rclpy.init(context=ctx, domain_id=int(sys.argv[2]))
        rclpy.node.Node("forked", context=ctx).destroy_node()
        ctx.try_shutdown()
        os._exit(threads)
    pids.append(pid)
print(*[os.waitstatus_to_exitcode(os.waitpid(p, 0)[1]) for p in pids])
"""


@pytest.mark.timeout(120)
def test_a_forked_child_has_the_tracers_threads_again_and_starts_rclpy() -> None:
    """LTTng-UST (linked into the ROS libraries) runs two listener threads. A child forked
    through its fork hooks gets them back, as an exec'd process has them; without the
    hooks it has one thread (the hooks are what makes the fork safe: they take the
    tracer's locks around it). Each child then starts rclpy and a node."""
    from flexarm_ros.runs.domains import allocate_domain

    lease = allocate_domain()
    try:
        counts = {}
        for mode in ("hooks", "none"):
            res = subprocess.run([sys.executable, "-c", FORK_CHILDREN, mode,
                                  str(lease.domain_id)], capture_output=True, text=True,
                                 timeout=90, cwd=REPO,
                                 env={**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE":
                                      "LOCALHOST"})
            assert res.returncode == 0, res.stderr[-2000:]
            counts[mode] = [int(x) for x in res.stdout.split()]
    finally:
        lease.release()
    assert counts == {"hooks": [3] * 4, "none": [1] * 4}


NOISY = '''
import os, sys
print("a module that prints on import")       # to the zygote's stdout: must not break it

def main(args):
    print("child", os.environ["NOISY_MARK"], os.getsid(0) == os.getpid(), args)
    return int(args[-1])
'''


@pytest.mark.timeout(120)
def test_the_zygote_forks_a_module_of_its_own_and_reports_its_exit(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The protocol alone, with a module of this test's: a preload of a module that
    prints on import (the answers go out on their own descriptor), then two children
    with their own environment, session, log and exit status."""
    (tmp_path / "noisy_mod.py").write_text(NOISY)
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    forked.close_shared()
    zygote = forked.Zygote()
    try:
        zygote.preload(["noisy_mod"])
        procs = [zygote.start([sys.executable, "-m", "flexarm_ros.runs.launch", "noisy_mod",
                               str(code)], {**os.environ, "NOISY_MARK": f"run{code}"},
                              tmp_path / f"child{code}.log") for code in (0, 3)]
        assert [p.wait(timeout=60) for p in procs] == [0, 3]
    finally:
        zygote.close()
    for code in (0, 3):
        assert (tmp_path / f"child{code}.log").read_text() == (
            f"child run{code} True ['noisy_mod', '{code}']\n")


PROBE = '''import gc


def main(args):
    with open(args[1], "w") as out:
        out.write(f"{gc.isenabled()} {gc.get_freeze_count()}")
'''


@pytest.mark.timeout(120)
def test_a_forked_child_collects_and_inherits_the_frozen_heap(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The zygote keeps the collector off and freezes its heap; each child turns it on."""
    (tmp_path / "gc_probe.py").write_text(PROBE)
    monkeypatch.chdir(tmp_path)             # the zygote imports the probe from its cwd
    zygote = forked.Zygote()
    try:
        out = tmp_path / "out.txt"
        child = zygote.start([sys.executable, "-m", "flexarm_ros.runs.launch", "gc_probe",
                              str(out)], dict(os.environ), tmp_path / "probe.log")
        assert child.wait(timeout=60) == 0, (tmp_path / "probe.log").read_text()
        enabled, frozen = out.read_text().split()
        assert enabled == "True"
        assert int(frozen) > 50_000        # numpy, scipy, numba and rclpy's objects
    finally:
        zygote.close()


HEAP = '''import gc, weakref
from flexarm_ros.ros.params import collect_later, freeze_heap


class Cycle:
    pass


def garbage():
    a, b = Cycle(), Cycle()
    a.b, b.a = b, a
    return weakref.ref(a)


on = garbage()
freeze_heap()                       # the collector on: a collection first
assert on() is None and gc.isenabled()
collect_later()
assert not gc.isenabled()
off = garbage()
freeze_heap()                       # off: frozen as it is, and the collector on again
assert off() is not None and gc.isenabled() and gc.get_freeze_count() > 0
gc.disable()                        # turned off by someone else: it stays off
freeze_heap()
assert not gc.isenabled()
print("ok")
'''


def test_freeze_heap_collects_when_on_and_turns_on_only_what_it_deferred() -> None:
    """On only after collect_later: a collector the program turned off stays off."""
    res = subprocess.run([sys.executable, "-c", HEAP], capture_output=True, text=True,
                         cwd=REPO, timeout=60)
    assert res.stdout.strip() == "ok", res.stderr
