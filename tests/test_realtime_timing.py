"""The realtime pieces without ROS: the round-trip account, the ticks' lateness, the CPU
list, and the scheduling, applied or refused (in child processes, so that this one
keeps its scheduler)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from flexarm_ros.model.latency import KEPT_SAMPLES, RoundTrip, percentiles_us
from flexarm_ros.model.schema import ConfigError
from flexarm_ros.ros.realtime import check_cpus


def test_the_round_trip_is_the_last_awaited_answer_of_each_sample() -> None:
    rt = RoundTrip(("torque", "voltage"))
    rt.sent(0, 10.0)
    rt.answered("torque", 0, 10.0002)
    rt.answered("torque", 0, 10.0003)              # a duplicate: still waiting for voltage
    assert rt.trips_s == []
    rt.answered("voltage", 0, 10.0007)
    assert rt.trips_s == pytest.approx([0.0007])
    rt.answered("voltage", 0, 10.0009)              # sample 0 is closed: ignored
    rt.answered("torque", 5, 10.001)                # a stamp of no sample sent: ignored
    rt.sent(1, 10.001)                              # never answered
    for k in range(2, 2 + KEPT_SAMPLES):
        rt.sent(k, 10.0 + k * 1e-3)
    stats = rt.statistics()
    assert stats["answered"] == 1
    assert stats["unanswered"] == 1 + KEPT_SAMPLES  # 1 dropped as too old, the rest open
    assert stats["p50"] == pytest.approx(700.0)


def test_percentiles_are_numpys() -> None:
    x = list(np.random.default_rng(3).exponential(1e-3, 10_001))
    got = percentiles_us(x)
    want = np.percentile(np.array(x) * 1e6, [50, 99, 99.9])
    assert [got["p50"], got["p99"], got["p99.9"]] == pytest.approx(list(want), rel=1e-12)
    assert got["max"] == pytest.approx(max(x) * 1e6)
    assert percentiles_us([]) == {}


@pytest.mark.parametrize("cpus, want", [("", {0, 1}), ("0", {0}), ("1", {1}), ("0-1", {0, 1}),
                                        ("0, 1", {0, 1})])
def test_cpu_lists(cpus: str, want: set[int]) -> None:
    assert check_cpus(cpus, available={0, 1}) == want


@pytest.mark.parametrize("cpus, says", [("2", "'2' names CPUs this process cannot use"),
                                        ("one", "'one'; allowed: CPU numbers"),
                                        ("0-", "'0-'; allowed: CPU numbers"),
                                        ("1-0", "'1-0' names CPUs this process cannot use")])
def test_bad_cpu_lists_are_one_line(cpus: str, says: str) -> None:
    with pytest.raises(ConfigError) as err:
        check_cpus(cpus, available={0, 1})
    assert str(err.value).startswith(f"parameter cpus: {says}")
    assert "\n" not in str(err.value) and "allowed" in str(err.value)


_APPLY = """
import os, sys, threading
from flexarm_ros.ros.realtime import SchedulingParams, apply_scheduling
if sys.argv[1] == "nobody":
    os.setgid(65534); os.setuid(65534)
threading.Thread(target=threading.Event().wait, args=(2,), daemon=True).start()
print("; ".join(apply_scheduling(SchedulingParams(rt_priority=7, cpus="0",
                                                  lock_memory=sys.argv[1] == "root"))))
tids = [int(t) for t in os.listdir("/proc/self/task")]
print(len(tids), sorted({os.sched_getscheduler(t) for t in tids}),
      sorted({tuple(os.sched_getaffinity(t)) for t in tids}))
"""


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root (CI and this machine are)")
def test_scheduling_applies_to_every_thread_or_says_why_not() -> None:
    env = {**os.environ, "PYTHONPATH": os.getcwd()}
    root = subprocess.run([sys.executable, "-c", _APPLY, "root"], capture_output=True,
                          text=True, timeout=60, env=env)
    said, threads = root.stdout.splitlines()
    assert said == "on CPUs [0]; memory locked; SCHED_FIFO priority 7", root.stderr
    count, policies, cpus = threads.split(" ", 1)[0], *threads.split(" ", 1)[1].split("] ")
    assert int(count) >= 2 and policies == f"[{os.SCHED_FIFO}" and cpus == "[(0,)]"
    nobody = subprocess.run([sys.executable, "-c", _APPLY, "nobody"], capture_output=True,
                            text=True, timeout=60, env=env)
    said = nobody.stdout.splitlines()[0]
    assert said.startswith("on CPUs [0]; SCHED_FIFO refused (Operation not permitted"), (
        nobody.stderr)
    assert said.endswith("the normal scheduler")
    assert f"[{os.SCHED_OTHER}]" in nobody.stdout.splitlines()[1]


_WITH_NODE = """
import json, os, sys
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from flexarm_ros.ros.realtime import SchedulingParams, apply_scheduling
from flexarm_ros.runs.domains import allocate_domain
lease = allocate_domain()
ctx = Context()
rclpy.init(context=ctx, domain_id=lease.domain_id)
node = Node("scheduled", context=ctx)
said = apply_scheduling(SchedulingParams(rt_priority=int(sys.argv[1])))
threads = {}
for t in os.listdir("/proc/self/task"):
    with open(f"/proc/self/task/{t}/comm") as f:
        threads[f"{f.read().strip()}/{t}"] = (os.sched_getscheduler(int(t)),
                                              os.sched_getparam(int(t)).sched_priority)
print(json.dumps({"said": said, "threads": threads}))
node.destroy_node()
ctx.try_shutdown()
lease.release()
"""


def _senders_and_others(result: dict) -> tuple[dict, dict, str]:
    """The (policy, priority) of the Fast DDS senders and of the other threads that
    :data:`_WITH_NODE` printed, and the senders' names as the scheduling line gives them."""
    threads = {n: tuple(p) for n, p in result["threads"].items()}
    senders = {n: p for n, p in threads.items() if n.startswith("dds.asyn.")}
    others = {n: p for n, p in threads.items() if n not in senders}
    return senders, others, ", ".join(sorted(n.split("/")[0] for n in senders))


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root (CI and this machine are)")
def test_fast_dds_sender_thread_goes_round_robin_at_the_same_priority() -> None:
    """Every thread of a node's process goes under SCHED_FIFO at ``rt_priority``, but
    Fast DDS's sender (``dds.asyn.*``), whose busy wait would hold a CPU from the node's
    own threads, goes under SCHED_RR at that priority; and the node says so."""
    env = {**os.environ, "PYTHONPATH": os.getcwd(),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    out = subprocess.run([sys.executable, "-c", _WITH_NODE, "7"], capture_output=True,
                         text=True, timeout=60, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout.splitlines()[-1])
    senders, others, names = _senders_and_others(result)
    assert senders and set(senders.values()) == {(os.SCHED_RR, 7)}, result
    assert len(others) >= 5 and set(others.values()) == {(os.SCHED_FIFO, 7)}, result
    assert result["said"] == [f"SCHED_FIFO priority 7 ({names}, Fast DDS's sender, "
                              "SCHED_RR)"], result


@pytest.mark.skipif(subprocess.run(["chrt", "-f", "1", "true"], capture_output=True
                                    ).returncode != 0, reason="SCHED_FIFO not allowed here")
def test_an_inherited_sched_fifo_puts_the_sender_round_robin_too() -> None:
    """A node started under ``chrt -f 5`` with ``rt_priority`` 0 keeps the FIFO it
    inherited, but its Fast DDS sender goes under SCHED_RR at 5, as with its own
    ``rt_priority``, and it says so; under the normal scheduler nothing changes."""
    env = {**os.environ, "PYTHONPATH": os.getcwd(),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    results = []
    for chrt in (["chrt", "-f", "5"], ["chrt", "-o", "0"]):
        out = subprocess.run([*chrt, sys.executable, "-c", _WITH_NODE, "0"],
                             capture_output=True, text=True, timeout=60, env=env)
        assert out.returncode == 0, out.stderr[-2000:]
        results.append(json.loads(out.stdout.splitlines()[-1]))
    inherited, normal = results
    senders, others, names = _senders_and_others(inherited)
    assert senders and set(senders.values()) == {(os.SCHED_RR, 5)}, inherited
    assert len(others) >= 5 and set(others.values()) == {(os.SCHED_FIFO, 5)}, inherited
    assert inherited["said"] == [f"SCHED_FIFO priority 5, inherited ({names}, Fast DDS's "
                                 "sender, SCHED_RR)"], inherited
    assert normal["said"] == [], normal
    assert {tuple(p) for p in normal["threads"].values()} == {(os.SCHED_OTHER, 0)}, normal


def test_a_ticks_lateness_is_on_the_grid_of_the_earliest_tick(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The tick stepping from sample k is due at t0 + k dt, t0 from the earliest tick.
    A fake clock gives ticks late by 0, 0.3, 0.5 and (a tick lost) 1.2 periods, and a
    first tick that is itself late (the grid comes from the second)."""
    from flexarm_ros.model import plant_io
    from flexarm_ros.model.config import load_model_config
    from flexarm_ros.model.paths import default_config
    from flexarm_ros.model.plant import Plant, build_plant_model

    plant = Plant(build_plant_model(load_model_config(default_config())))
    dt = plant.model.dt
    now = [100.0]
    monkeypatch.setattr(plant_io.time, "monotonic", lambda: now[0])
    run = plant_io.PlantRun(plant, ("torque",), 1000, None, "realtime")
    run.start()
    for at in (1.0, 1.7, 3.0, 4.2, 5.9):   # the last comes after the time of a sixth
        now[0] = 100.0 + at * dt
        run.tick()
        run.step()
    run.finish()
    late = run.summary.tick_late_us
    assert late["max"] == pytest.approx(1.2 * dt * 1e6)
    assert late["p50"] == pytest.approx(0.3 * dt * 1e6)      # of 0.3, 0, 0.3, 0.5, 1.2


class _CountedTicks(list):
    """A list of ticks that counts the passes over it."""

    def __init__(self, ticks: list[float]) -> None:
        super().__init__(ticks)
        self.passes = 0

    def __iter__(self):  # type: ignore[no-untyped-def]
        self.passes += 1
        return super().__iter__()


def test_the_summary_passes_over_the_ticks_a_fixed_number_of_times() -> None:
    """The summary's work is linear in the ticks. It once took the earliest tick again for
    each tick: 60000 ticks (60 s at 1 kHz) held the plant, under SCHED_FIFO, for about
    70 s after its last sample, and realtime runs were stopped as fallen behind."""
    from flexarm_ros.model import plant_io
    from flexarm_ros.model.config import load_model_config
    from flexarm_ros.model.paths import default_config
    from flexarm_ros.model.plant import Plant, build_plant_model

    plant = Plant(build_plant_model(load_model_config(default_config())))
    run = plant_io.PlantRun(plant, ("torque",), 1000, None, "realtime")
    run.start()
    for _ in range(200):
        run.tick()
        run.step()
    run._ticks = ticks = _CountedTicks(run._ticks)
    run.finish()
    assert len(ticks) == 200 and run.summary.tick_late_us["max"] >= 0.0
    assert ticks.passes <= 3, f"{ticks.passes} passes over 200 ticks"


@pytest.mark.realtime
@pytest.mark.timeout(60)
def test_a_participant_made_in_a_sched_fifo_test_session_has_a_round_robin_sender() -> None:
    """``make test`` runs this session under ``chrt -f 1``: a participant a test makes
    here gets its Fast DDS sender under SCHED_RR within a fraction of a second
    (``conftest._watch_senders``). Skipped in a session under the normal scheduler."""
    import time

    from conftest import SENDER_WATCH_S
    from rclpy.node import Node
    from rosutil import ros_context

    from flexarm_ros.ros.threads import SENDER_THREAD, each_thread, thread_name

    if os.sched_getscheduler(0) != os.SCHED_FIFO:
        pytest.skip("this session is not under SCHED_FIFO")

    def senders() -> dict[int, int]:
        found: dict[int, int] = {}
        each_thread(lambda tid: found.update({tid: os.sched_getscheduler(tid)})
                    if thread_name(tid).startswith(SENDER_THREAD) else None)
        return found

    before = set(senders())
    with ros_context() as (ctx, _):
        node = Node("watched", context=ctx)
        deadline = time.monotonic() + 50 * SENDER_WATCH_S
        while (not (new := {t: p for t, p in senders().items() if t not in before})
               or set(new.values()) != {os.SCHED_RR}) and time.monotonic() < deadline:
            time.sleep(SENDER_WATCH_S)
        node.destroy_node()
    assert new and set(new.values()) == {os.SCHED_RR}, new
