"""The plant's readers under SCHED_BATCH in a lockstep run with node processes
(``RunRequest.reader_scheduling``, the ``batch`` scheduling parameter).

What each process runs under is read from the kernel (``/proc/PID/task/TID/stat``, the
policy field), not from the nodes' logs; the bags are compared value by value with a run
at the normal scheduler: the policy moves time, never a sample."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import REPO, assert_same_samples, descendants, flexarm_while, proc_table

from flexarm_ros.bag.reader import read_run
from flexarm_ros.runs.request import RunRequest

NAMES = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_BATCH: "SCHED_BATCH",
         os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR", os.SCHED_IDLE: "SCHED_IDLE"}


def _policies(pid: int) -> set[str]:
    """The scheduling policy of every thread of ``pid`` (field 41 of its stat)."""
    out = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:                          # the thread ended meanwhile
            continue
        out.add(NAMES.get(int(fields[38]), fields[38]))  # policy: field 41, 39th after ')'
    return out


def _node(argv: list[str]) -> str | None:
    """The node module a run's process runs, the word after ``flexarm_ros.runs.launch``
    (a forked node's title is that command line): ``plant_node``, ``container``..."""
    if "flexarm_ros.runs.launch" not in argv[:-1]:
        return None
    return argv[argv.index("flexarm_ros.runs.launch") + 1].rsplit(".", 1)[-1]


def _watch(proc: subprocess.Popen[str]) -> dict[str, set[str]]:
    """Every 50 ms until the run ends: node process -> the policies of its threads at
    the last look (by then the node has long applied its scheduling, and its threads
    made since inherit it)."""
    last: dict[str, set[str]] = {}
    deadline = time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < deadline:
        table = proc_table()
        for pid in descendants(proc.pid, table):
            node = _node(table[pid][2])
            if node is not None:
                try:
                    last[node] = _policies(pid)
                except OSError:                  # the process ended meanwhile
                    pass
        time.sleep(0.05)
    return last


@pytest.mark.timeout(300)
@pytest.mark.parametrize("layout, asked, readers", [
    ([], [], "SCHED_BATCH"),
    (["--grouped"], [], "SCHED_BATCH"),
    ([], ["--reader-scheduling", "normal"], "SCHED_OTHER")],
    ids=["six-processes", "grouped", "normal"])
def test_a_lockstep_runs_readers_run_under_sched_batch_and_its_plant_does_not(
        tmp_path: Path, layout: list[str], asked: list[str], readers: str) -> None:
    last, status, out, err = flexarm_while(
        ["run", "pd", "--duration", "6", *layout, "--json", "--bag-dir", str(tmp_path),
         *asked], _watch)
    assert status == 0, err
    assert json.loads(out)["reader_scheduling"] == readers.replace("SCHED_OTHER", "normal")
    expected = {"plant_node"} | ({"container"} if layout else
                                 {"shaper_node", "pd_node", "recorder_node"})
    assert set(last) == expected, last
    assert last.pop("plant_node") == {"SCHED_OTHER"}, last
    assert all(policies == {readers} for policies in last.values()), last
    logged = _logged(tmp_path)
    assert logged.pop("plant_node", None) is None, logged   # the plant asks nothing
    assert logged == ({n: "SCHED_BATCH" for n in ("shaper_node", "pd_node", "recorder_node")}
                      if readers == "SCHED_BATCH" else {}), logged


def _logged(tmp_path: Path) -> dict[str, str]:
    """Node -> the scheduling it logged (:func:`flexarm_ros.ros.realtime.schedule`)."""
    out = {}
    for log in next(tmp_path.glob("*/logs")).glob("*.log"):
        for line in log.read_text().splitlines():
            if "]: scheduling: " in line:
                node = line.split("] [", 2)[-1].split("]", 1)[0]
                out[node] = line.rsplit("scheduling: ", 1)[1]
    return out


@pytest.mark.timeout(300)
def test_the_policy_moves_no_sample(tmp_path: Path) -> None:
    """The same lockstep run at both policies (six processes): every value of every
    topic of the loop the same, and the same number of messages."""
    bags = {}
    for policy in ("batch", "normal"):
        res = subprocess.run([sys.executable, "-m", "flexarm_ros", "run", "pd_appf",
                              "--duration", "3", "--json", "--reader-scheduling", policy,
                              "--bag-dir", str(tmp_path / policy)], capture_output=True,
                             text=True, cwd=REPO, timeout=240)
        assert res.returncode == 0, res.stderr
        bags[policy] = read_run(Path(json.loads(res.stdout)["bag"]))
    assert_same_samples(bags["batch"], bags["normal"])


@pytest.mark.parametrize("request_, readers", [
    (dict(in_process=True), False), (dict(realtime=True), False),
    (dict(grouped=True), True), ({}, True),
    (dict(reader_scheduling="normal"), False)])
def test_only_lockstep_runs_with_node_processes_batch_their_readers(
        request_: dict, readers: bool) -> None:
    from flexarm_ros.runs.scenarios import load_scenario

    r = RunRequest(load_scenario("pd"), REPO / "config" / "paper.yaml", Path("/tmp"),
                   **request_)
    assert r.readers_batched is readers


_SCHEDULED = """
import os, sys
from flexarm_ros.model.schema import ConfigError
from flexarm_ros.ros.realtime import SchedulingParams, apply_scheduling
print("; ".join(apply_scheduling(SchedulingParams(batch=True))))
tids = [int(t) for t in os.listdir("/proc/self/task")]
print(sorted({os.sched_getscheduler(t) == os.SCHED_BATCH for t in tids}))
try:
    SchedulingParams(batch=True, rt_priority=10).validate("parameter")
except ConfigError as exc:
    print(exc)
"""


def test_the_node_parameter_puts_every_thread_under_sched_batch_or_refuses_two_policies(
        ) -> None:
    res = subprocess.run([sys.executable, "-c", _SCHEDULED], capture_output=True, text=True,
                         timeout=60, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert res.stdout.splitlines() == [
        "SCHED_BATCH", "[True]",
        "parameter batch with rt_priority 10; allowed: one policy (batch for SCHED_BATCH, "
        "rt_priority for SCHED_FIFO)"], res.stderr


def test_a_request_with_another_policy_is_refused_in_one_line() -> None:
    from flexarm_ros.model.schema import ConfigError
    from flexarm_ros.runs.orchestrator import check
    from flexarm_ros.runs.scenarios import load_scenario

    request = RunRequest(load_scenario("pd"), REPO / "config" / "paper.yaml", Path("/tmp"),
                         reader_scheduling="fast")  # type: ignore[arg-type]
    with pytest.raises(ConfigError) as err:
        check(request)
    assert str(err.value) == "--reader-scheduling 'fast'; allowed: batch or normal"


_INHERITED = """
import os
os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))   # as chrt -f 1 would
from flexarm_ros.ros.realtime import SchedulingParams, apply_scheduling
print("; ".join(apply_scheduling(SchedulingParams(batch=True))))
print(os.sched_getscheduler(0) == os.SCHED_FIFO)
"""


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root or CAP_SYS_NICE")
def test_a_process_that_inherited_sched_fifo_keeps_it() -> None:
    res = subprocess.run([sys.executable, "-c", _INHERITED], capture_output=True, text=True,
                         timeout=60, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert res.stdout.splitlines() == [
        "SCHED_FIFO priority 1, inherited; batch not applied over it", "True"], res.stderr
