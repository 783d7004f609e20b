"""The CPU wake-up latency a run holds (``/dev/cpu_dma_latency``), read back from the
kernel and from ``/proc``: held while the nodes run, by the command only (never by a
process it forks), let go at the end, refused with a reason where it may not be held."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import REPO, descendants, flexarm_while, proc_table

from flexarm_ros.model.paths import default_config
from flexarm_ros.model.schema import ConfigError
from flexarm_ros.ros.cpu_latency import DEVICE, MAX_US, CpuLatency, current_us
from flexarm_ros.runs.orchestrator import RunRequest, check
from flexarm_ros.runs.scenarios import load_scenario

ROOT = pytest.mark.skipif(not os.access(DEVICE, os.W_OK),
                          reason=f"needs write access to {DEVICE} (root: CI and this machine)")


def _holders(pids: list[int]) -> list[int]:
    """Those of ``pids`` with ``DEVICE`` open (their file descriptors, as /proc lists)."""
    out = []
    for pid in pids:
        try:
            fds = list(Path(f"/proc/{pid}/fd").iterdir())
        except OSError:                          # ended meanwhile
            continue
        links = []
        for fd in fds:
            try:
                links.append(os.readlink(fd))
            except OSError:
                continue
        if DEVICE in links:
            out.append(pid)
    return out


@ROOT
@pytest.mark.parametrize("us", [0, 37])
def test_the_kernel_keeps_to_the_latency_asked_while_it_is_held(us: int) -> None:
    with CpuLatency(us) as held:
        assert held.held and held.said == f"{us} us, held"
        # the kernel keeps to the least of every request: ours, or one still lower
        assert current_us() <= us
        assert _holders([os.getpid()]) == [os.getpid()]
    assert not held.held and _holders([os.getpid()]) == []


@ROOT
def test_a_forked_child_does_not_hold_its_parents_request() -> None:
    with CpuLatency(0):
        pid = os.fork()
        if pid == 0:                                # the child: wait to be looked at
            time.sleep(30)
            os._exit(0)
        try:
            deadline = time.monotonic() + 10
            while "S" not in Path(f"/proc/{pid}/stat").read_text().split()[2] and (
                    time.monotonic() < deadline):
                time.sleep(0.01)                    # asleep: past the fork handlers
            assert _holders([os.getpid(), pid]) == [os.getpid()]
        finally:
            os.kill(pid, 9)
            os.waitpid(pid, 0)


def test_a_device_that_cannot_be_opened_is_said_not_held(tmp_path: Path) -> None:
    with CpuLatency(0, device=str(tmp_path / "no_such_device")) as held:
        assert not held.held
        assert held.said == f"not held ({tmp_path / 'no_such_device'}: No such file or directory)"
    with CpuLatency(None) as held:
        assert not held.held and held.said == "not asked"
    with pytest.raises(ValueError, match=f"allowed: 0 to {MAX_US} us"):
        CpuLatency(-1)


@pytest.mark.parametrize("asked", [-5, MAX_US + 1, "fast", 2.5])
def test_a_request_with_a_latency_out_of_range_is_refused_in_one_line(asked: object) -> None:
    request = RunRequest(load_scenario("pd"), default_config(), Path("/nonexistent"),
                         cpu_latency_us=asked)  # type: ignore[arg-type]
    with pytest.raises(ConfigError) as err:
        check(request)
    assert str(err.value) == (f"--cpu-latency {asked!r}; allowed: 0 to {MAX_US} us, off "
                              "or auto")


_SCHEDULED = """
import os, sys
from flexarm_ros.ros.realtime import SchedulingParams, apply_scheduling
if sys.argv[1] == "nobody":
    os.setgid(65534); os.setuid(65534)
print("; ".join(apply_scheduling(SchedulingParams(cpu_latency_us=0))))
fds = [os.path.join("/proc/self/fd", f) for f in os.listdir("/proc/self/fd")]
print(sum(os.path.exists(f) and os.readlink(f) == "/dev/cpu_dma_latency" for f in fds))
"""


@ROOT
def test_a_node_parameter_holds_it_for_the_process_or_says_why_not() -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    root = subprocess.run([sys.executable, "-c", _SCHEDULED, "root"], capture_output=True,
                          text=True, timeout=60, env=env)
    assert root.stdout.splitlines() == ["CPU wake-up latency 0 us, held", "1"], root.stderr
    nobody = subprocess.run([sys.executable, "-c", _SCHEDULED, "nobody"],
                            capture_output=True, text=True, timeout=60, env=env)
    assert nobody.stdout.splitlines() == [
        f"CPU wake-up latency not held ({DEVICE}: Permission denied)", "0"], nobody.stderr


def _watch_holders(proc: subprocess.Popen[str]) -> tuple[int, list[int], list[int]]:
    """Once the run's nodes run (its plant process, or in process its bag writer's), every
    50 ms until the run ends: the command's pid, every process of the run, and those
    holding ``DEVICE``."""
    seen: set[int] = set()
    holding: set[int] = set()
    deadline = time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < deadline:
        table = proc_table()
        tree = [proc.pid, *descendants(proc.pid, table)]
        argv = " ".join(" ".join(table.get(p, (0, 0, []))[2]) for p in tree)
        if "plant_node" in argv or "flexarm_ros.bag.writer_process" in argv:
            seen.update(tree)
            holding.update(_holders(tree))
        time.sleep(0.05)
    return proc.pid, sorted(seen), sorted(holding)


@ROOT
@pytest.mark.parametrize("layout, asked, said", [
    ("--grouped", [], "0 us, held"),
    ("--grouped", ["--cpu-latency", "off"], "not asked"),
    ("--grouped", ["--cpu-latency", "250"], "250 us, held"),
    ("--in-process", [], "not asked"),
    ("--in-process", ["--cpu-latency", "0"], "0 us, held")])
def test_a_run_holds_it_in_the_command_only_while_its_nodes_run(
        tmp_path: Path, layout: str, asked: list[str], said: str) -> None:
    (command, seen, holding), status, out, err = flexarm_while(
        ["run", "pd", "--duration", "6", layout, "--json", "--bag-dir", str(tmp_path),
         *asked], _watch_holders)
    assert status == 0, err
    assert json.loads(out)["cpu_latency"] == said
    assert len(seen) >= 2, seen             # the command and its nodes' processes
    assert holding == ([command] if said.endswith("held") else []), (seen, holding)
    assert _holders([command]) == []        # let go at the end (the command has exited)
