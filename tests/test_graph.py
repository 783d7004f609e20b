"""The node graph: orchestrator, recorder, equivalence with the ROS-free loop (replay:
test_replay.py)."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from flexarm_ros.bag.reader import read_run
from flexarm_ros.model.paths import default_config
from flexarm_ros.ros import contract as c
from flexarm_ros.runs.closed_loop import run_closed_loop
from flexarm_ros.runs.domains import allocate_domain
from flexarm_ros.runs.forked import SWITCH
from flexarm_ros.runs.graph import LOCAL_DRAIN_S, LOOP_NODES, compose
from flexarm_ros.runs.orchestrator import RunRequest, RunResult, child_env, run
from flexarm_ros.runs.scenarios import load_scenario

SHORT_S = 2.0
PER_SAMPLE = [c.CLOCK_TOPIC.name, c.HUB_STATE.name, c.PZT_SENSOR_TOPIC.name,
              c.TORQUE_COMMAND.name, c.ACTUATOR_COMMAND.name, c.ESTIMATES.name]


def _run(tmp: Path, scenario: str, *, in_process: bool, duration: float = SHORT_S,
         run_id: str | None = None, **kw: object) -> RunResult:
    result = run(RunRequest(load_scenario(scenario), default_config(), tmp,
                            duration_s=duration, in_process=in_process, run_id=run_id, **kw))
    assert result.status == 0, result.reason
    return result


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> dict[str, RunResult]:
    """zv_p50_is_appf for 2 s (the flag rises at ~1.17 s) in the three layouts (the nodes
    of the two with processes forked from the zygote), with processes started by exec,
    and twice in process for the determinism check."""
    tmp = tmp_path_factory.mktemp("bags")
    with pytest.MonkeyPatch.context() as mp:        # every node started with exec
        mp.setenv(SWITCH, "0")
        exec_run = _run(tmp, "zv_p50_is_appf", in_process=False, run_id="exec")
    return {
        "exec": exec_run,
        "processes": _run(tmp, "zv_p50_is_appf", in_process=False, run_id="processes"),
        "grouped": _run(tmp, "zv_p50_is_appf", in_process=False, grouped=True,
                        run_id="grouped"),
        "in_process": _run(tmp, "zv_p50_is_appf", in_process=True, run_id="in_process"),
        "again": _run(tmp, "zv_p50_is_appf", in_process=True, run_id="again"),
    }


def _strict_read(bag: Path) -> dict[str, list]:
    """Every message through rosbags' AnyReader (metadata.yaml and MCAP both checked)."""
    out: dict[str, list] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _, raw in reader.messages():
            out.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return out


@pytest.mark.timeout(300)
@pytest.mark.parametrize("layout", ["processes", "grouped", "in_process"])
def test_every_message_reads_back_with_an_independent_reader(
        recorded: dict[str, RunResult], layout: str) -> None:
    r = recorded[layout]
    steps = round(SHORT_S * 1000)
    assert r.steps == steps
    msgs = _strict_read(Path(r.bag))
    for topic in PER_SAMPLE:
        assert len(msgs[topic]) == steps, topic
        stamps = [m.header.stamp if topic != c.CLOCK_TOPIC.name else m.clock
                  for m in msgs[topic]]
        ns = [s.sec * 1_000_000_000 + s.nanosec for s in stamps]
        assert ns == [k * 1_000_000 for k in range(steps)], topic
    assert len(msgs[c.REFERENCE.name]) == steps + 1     # the shaper runs one sample ahead
    assert [m.data for m in msgs[c.CONVERGED.name]] == [False, True]
    meta = (Path(r.bag) / "metadata.yaml").read_text()
    assert "storage_identifier: mcap" in meta


@pytest.mark.timeout(120)
@pytest.mark.parametrize("layout", ["processes", "grouped", "in_process"])
def test_the_unstamped_flag_is_logged_no_earlier_than_the_sample_that_raised_it(
        recorded: dict[str, RunResult], layout: str) -> None:
    """/flexarm/rls/converged (a Bool, no stamp) is logged at the sample time the
    recorder had reached when it arrived: no earlier than the estimates sample whose
    'converged' entry first reads 1, although the plant sends /clock after the
    sample's data, and within a few samples of it (the recorder is not part of the
    lockstep loop; 0-1 ms here). The latched 'false' comes first."""
    times: dict[str, list[int]] = {}
    first_converged = None
    with AnyReader([Path(recorded[layout].bag)],
                   default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, log_ns, raw in reader.messages():
            times.setdefault(conn.topic, []).append(log_ns)
            if conn.topic == c.ESTIMATES.name and first_converged is None:
                m = reader.deserialize(raw, conn.msgtype)
                if m.position[m.name.index(c.CONVERGED_ENTRY)] == 1.0:
                    s = m.header.stamp
                    first_converged = s.sec * 1_000_000_000 + s.nanosec
    assert first_converged is not None and first_converged > 1_000_000_000
    flags = times[c.CONVERGED.name]
    assert len(flags) == 2 and flags[0] < first_converged <= flags[1]
    assert flags[1] - first_converged <= 10_000_000

@pytest.mark.timeout(60)
def test_grouped_layout_runs_two_processes(recorded: dict[str, RunResult]) -> None:
    r = recorded["grouped"]
    assert r.layout == "grouped"
    logs = sorted(p.name for p in (Path(r.bag) / "logs").iterdir())
    assert logs == ["controllers.log", "plant_node.log"]
    params = (Path(r.bag) / "container_params.yaml").read_text()
    for node in ("shaper_node", "pd_node", "rls_node", "ppf_node", "recorder_node"):
        assert f"{node}:\n  ros__parameters:" in params
    # every node but the plant shares the recorder's process: its drain is the short one
    recorder = yaml.safe_load(params)["recorder_node"]["ros__parameters"]
    assert recorder["drain_s"] == LOCAL_DRAIN_S


@pytest.mark.parametrize("in_process, grouped, realtime, short", [
    (True, False, False, True), (True, False, True, True), (False, True, False, True),
    (False, True, True, False), (False, False, False, False), (False, False, True, False)])
def test_the_recorder_drains_briefly_only_where_nothing_comes_from_another_process(
        tmp_path: Path, in_process: bool, grouped: bool, realtime: bool, short: bool) -> None:
    """A grouped realtime run may put the recorder apart from the controllers, and six
    processes have the estimator apart: their recorder keeps its 0.3 s quiet time."""
    nodes = compose(tmp_path / "c.yaml", tmp_path, True, 1.0, 1000.0, realtime,
                    tmp_path / "s.json", in_process=in_process, grouped=grouped)
    params = next(n.params for n in nodes if n.name == "recorder_node")
    assert ("drain_s" in params) == short
    assert params.get("drain_s", LOCAL_DRAIN_S) == LOCAL_DRAIN_S


@pytest.mark.timeout(60)
@pytest.mark.parametrize("args, message", [
    (["plant_node"], "container: error: unknown node 'plant_node'; allowed: shaper_node, "),
    ([], "container: error: no nodes named; allowed: shaper_node, "),
], ids=["plant", "none"])
def test_container_rejects_bad_node_lists_in_one_line(args: list[str], message: str) -> None:
    with allocate_domain() as lease:
        out = subprocess.run([sys.executable, "-m", "flexarm_ros.runs.container", *args],
                             env=child_env(lease.domain_id), capture_output=True, text=True,
                             timeout=50)
    assert out.returncode == 2
    assert out.stderr.strip().startswith(message) and "\n" not in out.stderr.strip()


@pytest.mark.timeout(300)
def test_lockstep_is_deterministic(recorded: dict[str, RunResult]) -> None:
    a, b = read_run(Path(recorded["in_process"].bag)), read_run(Path(recorded["again"].bag))
    for topic, series in a.series.items():
        other = b.series[topic]
        np.testing.assert_array_equal(series.t, other.t)
        for key, values in series.values.items():
            np.testing.assert_array_equal(values, other.values[key], err_msg=f"{topic} {key}")


@pytest.mark.timeout(300)
@pytest.mark.parametrize("layout", ["processes", "grouped", "in_process", "exec"])
def test_graph_equals_the_ros_free_loop_step_for_step(recorded: dict[str, RunResult],
                                                      layout: str) -> None:
    cfg = load_scenario("zv_p50_is_appf").config(default_config())
    ref = run_closed_loop(cfg, SHORT_S, adaptive=True)
    data = read_run(Path(recorded[layout].bag))
    hub = data.series[c.HUB_STATE.name]
    pzt = data.series[c.PZT_SENSOR_TOPIC.name]
    est = data.series[c.ESTIMATES.name]
    np.testing.assert_allclose(hub.get("hub/position"), ref.hub_angle, rtol=0, atol=1e-9)
    np.testing.assert_allclose(pzt.get("pzt_sensor/effort"), ref.sensor_voltage, rtol=0,
                               atol=1e-9)
    graph_est = np.column_stack([est.get("mode_1/position"), est.get("mode_2/position")])
    np.testing.assert_allclose(graph_est, ref.estimates_hz, rtol=0, atol=1e-9)
    act = data.series[c.ACTUATOR_COMMAND.name].get("pzt_actuator/effort")
    np.testing.assert_allclose(act, ref.actuator_voltage, rtol=0, atol=1e-9)
    assert recorded[layout].flag_time_s == pytest.approx(ref.flag_time_s)


def _flexarm(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "flexarm_ros", *args],
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.timeout(300)
def test_cli_run_json_names_the_bag_and_the_estimates(tmp_path: Path) -> None:
    res = _flexarm("run", "pd_appf", "--duration", "1.5", "--in-process", "--json",
                   "--bag-dir", str(tmp_path))
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert Path(summary["bag"]).parent == tmp_path
    assert (Path(summary["bag"]) / "metadata.yaml").is_file()
    assert summary["flag_time_s"] == pytest.approx(1.157)
    np.testing.assert_allclose(summary["estimates_hz"], [1.71408, 10.43389], rtol=1e-5)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("args, message", [
    (["run", "no_such"], "unknown scenario 'no_such'; allowed: identify, pd, pd_appf"),
    (["run", "pd", "--duration", "-1"], "--duration -1; allowed: > 0 s"),
    (["run", "pd", "--rate", "20"], "plant.rate_hz = 20 is too low"),
    (["suite", "nope"], "unknown suite 'nope'; allowed: paper"),
    (["run", "pd", "--grouped", "--in-process"],
     "--grouped is a layout of separate processes; allowed: --grouped or --in-process"),
    (["run", "pd", "--live", "70000"],
     "--live 70000: not a port; allowed: 0 (any free one) to 65535"),
], ids=["unknown-scenario", "negative-duration", "rate-too-low", "unknown-suite",
        "two-layouts", "live-not-a-port"])
def test_cli_bad_usage_is_exit_2_in_one_line_with_no_bag(tmp_path: Path, args: list[str],
                                                         message: str) -> None:
    res = _flexarm(*args, "--bag-dir", str(tmp_path))
    assert res.returncode == 2
    assert message in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


@pytest.mark.realtime   # it keeps to the wall clock: make test runs it alone, after the rest
@pytest.mark.timeout(300)
def test_realtime_run_reports_deadline_misses(tmp_path: Path) -> None:
    """A realtime run counts its misses; how many is the machine's (a 2-core CI box under
    load can miss every 2 ms sample), so the figure itself is the benchmark's, and the
    counting is checked against a known pattern in the Watchdog test below. Its wall time
    is the run's 1 s only with the machine to itself: beside the other tests it took 1.75
    and 2.02 s on a loaded machine."""
    r = run(RunRequest(load_scenario("pd"), default_config(), tmp_path, duration_s=1.0,
                       realtime=True, scheduling={n: {"rt_priority": 10, "lock_memory": True}
                                                  for n in ("plant_node", "pd_node")}))
    assert r.status == 0, r.reason
    assert r.mode == "realtime" and r.rate_hz == 500.0
    assert r.steps == 500
    assert isinstance(r.deadline_misses, int) and 0 <= r.deadline_misses <= r.steps
    assert r.wall_s == pytest.approx(1.0, abs=0.5)
    trip = r.round_trip_us            # every sample sent is answered or counted as not
    assert trip["answered"] + trip["unanswered"] == r.steps
    assert trip["answered"] > 0 and 0 < trip["p50"] <= trip["p99"] <= trip["p99.9"] <= trip[
        "max"]
    late = r.tick_late_us                    # against the earliest tick's grid: >= 0
    assert 0.0 <= late["p50"] <= late["p99"] <= late["max"]
    logs = Path(r.bag) / "logs"
    for node in ("plant_node", "pd_node"):   # as root here: both under SCHED_FIFO
        assert "scheduling: memory locked; SCHED_FIFO priority 10" in (
            logs / f"{node}.log").read_text()
    shaper = (logs / "shaper_node.log").read_text()
    if os.sched_getscheduler(0) == os.SCHED_FIFO:    # make test: this session's, inherited
        assert (f"scheduling: SCHED_FIFO priority {os.sched_getparam(0).sched_priority}, "
                "inherited (dds.asyn.") in shaper, shaper
    else:
        assert "scheduling" not in shaper, shaper


@pytest.mark.timeout(300)
@pytest.mark.realtime   # SCHED_FIFO on both CPUs: make test runs it alone, after the rest
def test_grouped_realtime_with_the_controllers_on_one_cpu_under_sched_fifo(
        tmp_path: Path) -> None:
    """The plant on CPU 0 and the controllers' process on CPU 1, both SCHED_FIFO. With
    the linear algebra's default thread pool, an idle OpenBLAS thread spinning at the
    same priority on that one CPU starved the controllers' start-up: discovery never
    completed (seen at 1 kHz, by exec and forked alike)."""
    sched = {n: {"rt_priority": 10, "cpus": "0" if n == "plant_node" else "1"}
             for n in LOOP_NODES}
    r = run(RunRequest(load_scenario("zvd_p50_is_appf"), default_config(), tmp_path,
                       duration_s=2.0, realtime=True, rate_hz=1000.0, grouped=True,
                       scheduling=sched, discovery_timeout_s=30.0))
    assert r.status == 0, r.reason
    assert r.steps == 2000
    log = (Path(r.bag) / "logs" / "controllers.log").read_text()   # one scheduling: 2 processes
    assert "[rls_node]: scheduling: on CPUs [1]; SCHED_FIFO priority 10" in log, log[-800:]


def test_realtime_scheduling_puts_a_grouped_estimator_below_the_controllers() -> None:
    """The mapping, and that ``flexarm run --rt-priority/--lock-memory`` asks for it."""
    from argparse import Namespace

    from flexarm_ros.commands.run import scheduling_from
    from flexarm_ros.runs.graph import SOFT_PRIORITY_BELOW, realtime_scheduling, soft_apart

    fifo = {"rt_priority": 80, "lock_memory": True}
    six = realtime_scheduling(fifo, grouped=False)
    assert six == {n: fifo for n in LOOP_NODES}
    grouped = realtime_scheduling(fifo, grouped=True)
    assert set(grouped) == set(LOOP_NODES)
    assert grouped["rls_node"] == {"rt_priority": 80 - SOFT_PRIORITY_BELOW,
                                   "lock_memory": True}
    assert all(grouped[n] == fifo for n in LOOP_NODES if n != "rls_node")
    assert realtime_scheduling({"rt_priority": 5}, True)["rls_node"] == {"rt_priority": 1}
    assert realtime_scheduling({"lock_memory": True}, True)["rls_node"] == {
        "lock_memory": True}
    assert realtime_scheduling({}, True) == {} and fifo["rt_priority"] == 80
    # a third process only where the estimator is scheduled otherwise (soft_apart)
    assert soft_apart(grouped, realtime=True) and not soft_apart(grouped, realtime=False)
    assert not soft_apart(six, realtime=True) and not soft_apart({}, realtime=True)
    asked = Namespace(rt_priority=80, lock_memory=True, grouped=True)
    assert scheduling_from(asked) == grouped
    assert scheduling_from(Namespace(rt_priority=80, lock_memory=True, grouped=False)) == six


@pytest.mark.timeout(180)
@pytest.mark.realtime   # a realtime run: make test runs it alone, after the rest
def test_grouped_realtime_runs_the_estimator_and_recorder_apart_below_the_controllers(
        tmp_path: Path, paper_modes: Any) -> None:
    """What ``flexarm run --grouped --realtime --rt-priority 20`` asks: the plant and the
    controllers that answer each tick under SCHED_FIFO 20, the estimator and the recorder
    in a third process at 10 (flexarm_ros/runs/graph.py, ``realtime_scheduling``); the
    estimates and the flag still come, and the bag holds every sample."""
    from flexarm_ros.runs.graph import realtime_scheduling

    r = run(RunRequest(load_scenario("zvd_p50_is_appf"), default_config(), tmp_path,
                       duration_s=5.0, realtime=True, rate_hz=1000.0, grouped=True,
                       scheduling=realtime_scheduling({"rt_priority": 20}, True),
                       discovery_timeout_s=30.0))
    assert r.status == 0, r.reason
    logs = Path(r.bag) / "logs"
    assert sorted(p.name for p in logs.iterdir()) == [
        "controllers.log", "estimator.log", "plant_node.log"]
    hard, soft = ((logs / f"{name}.log").read_text() for name in ("controllers", "estimator"))
    for node in ("shaper_node", "pd_node", "ppf_node"):
        assert f"[{node}]: scheduling: SCHED_FIFO priority 20" in hard, hard[-800:]
    assert "[rls_node]: scheduling: SCHED_FIFO priority 10" in soft, soft[-800:]
    assert "[recorder_node]" in soft and "[rls_node]" not in hard, soft[-800:]
    assert "SCHED_FIFO priority 20" in (logs / "plant_node.log").read_text()
    assert r.flag_time_s is not None            # the FE model's first two modes
    np.testing.assert_allclose(r.estimates_hz, paper_modes.frequencies_hz[:2], rtol=5e-3)
    assert r.message_counts[c.HUB_STATE.name] == r.steps


@pytest.mark.timeout(120)
@pytest.mark.parametrize("in_process", [False, True])
def test_a_realtime_run_that_falls_behind_the_wall_clock_is_stopped(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, in_process: bool) -> None:
    """The limit is 2 x the duration + 10 s of wall time; made 0 x + 0.5 s here, a 5 s
    run is stopped after 0.5 s with one reason, and the bag keeps what it recorded."""
    from flexarm_ros.runs import support

    monkeypatch.setattr(support, "BEHIND_FACTOR", 0.0)
    monkeypatch.setattr(support, "BEHIND_EXTRA_S", 0.5)
    r = run(RunRequest(load_scenario("pd"), default_config(), tmp_path, duration_s=5.0,
                       realtime=True, in_process=in_process))
    assert r.status == 1
    assert r.reason.startswith("plant_node fell behind the wall clock:"), r.reason
    assert "for a 5 s realtime run (limit 0.5 s); stopped" in r.reason.splitlines()[0]
    assert read_run(Path(r.bag)).series[c.HUB_STATE.name].t.size > 0


def test_the_watchdog_counts_each_tick_without_a_fresh_awaited_command() -> None:
    from flexarm_ros.model.plant_io import CommandInputs, Watchdog

    inputs = CommandInputs({"torque": 1.0, "voltage": 10.0})
    dog = Watchdog(samples=3, awaited=("torque",))
    late = {2, 3, 7, 8, 9, 10, 15}                  # ticks whose torque did not come
    zeroed = []
    for k in range(20):
        if k not in late:
            inputs.take("torque", 0.5)
        inputs.take("voltage", 1.0)                 # not awaited: never a miss
        zeroed += [(k, n) for n in dog.tick(k, inputs)]
    assert dog.deadline_misses == len(late)
    assert dog.first_missed == sorted(late)
    assert zeroed == [(9, "torque")]                # the third silent tick in a row
    assert inputs.latest["torque"] == 0.5


@pytest.mark.timeout(300)
def test_suite_writes_every_run_under_one_folder(tmp_path: Path) -> None:
    res = _flexarm("suite", "paper", "--duration", "0.3", "--in-process", "--json",
                   "--bag-dir", str(tmp_path), timeout=600)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    folder = Path(summary["folder"])
    assert folder.parent == tmp_path
    names = sorted(p.name for p in folder.iterdir() if p.is_dir())
    assert len(names) == 14 and "zvd_p50_is_appf" in names
    assert all(r["status"] == 0 for r in summary["runs"])


def test_scenario_files_are_the_papers_fourteen() -> None:
    from flexarm_ros.runs.scenarios import list_scenarios, load_suite

    names = [s.name for s in load_suite("paper").scenarios]
    beyond_the_paper = {"pick_place_zvd_appf", "identify"}
    assert set(list_scenarios()) - set(names) == beyond_the_paper
    assert len(names) == 14
    sc = load_scenario("zvd_p50_is_appf")
    cfg = sc.config(default_config())
    assert sc.adaptive_ppf and cfg.shaper.name == "zvd" and cfg.shaper.design_error == 0.5
    assert dataclasses.replace(cfg.plant).modes == 2


@pytest.mark.timeout(120)
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("writer_process", ["false", "true"])
def test_recorder_closes_a_complete_bag_on_a_signal(tmp_path: Path, sig: str,
                                                    writer_process: str) -> None:
    import signal

    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rosutil import executor_for, spin_for

    from flexarm_ros.bag.repair import check
    from flexarm_ros.ros.cdr import encode_joint_state

    bag = tmp_path / "bag"
    with allocate_domain() as lease:
        rec = subprocess.Popen([sys.executable, "-m", "flexarm_ros.bag.recorder_node",
                                "--ros-args", "-p", f"bag_dir:={bag}",
                                "-p", f"writer_process:={writer_process}"],
                               env=child_env(lease.domain_id), stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
        ctx = Context()
        rclpy.init(context=ctx, domain_id=lease.domain_id)
        try:
            node = Node("talker", context=ctx)
            pub = node.create_publisher(c.message_class(c.HUB_STATE.type_name),
                                        c.HUB_STATE.name, c.qos_profile(c.SENSOR))
            ex = executor_for(ctx, node)
            assert spin_for(ex, lambda: pub.get_subscription_count() > 0, 30)
            for k in range(500):
                pub.publish(encode_joint_state(k * 1_000_000, ("hub",), (0.1,), (0.0,),
                                               (0.0,)))
            spin_for(ex, lambda: False, 1.0)
            rec.send_signal(getattr(signal, sig))
            _, err = rec.communicate(timeout=60)
            node.destroy_node()
        finally:
            ctx.try_shutdown()
    assert rec.returncode == 0, err
    health = check(bag)
    assert health.complete
    assert health.messages[c.HUB_STATE.name] == 500
    assert (bag / "metadata.yaml").is_file()
