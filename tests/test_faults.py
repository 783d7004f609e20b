"""Faults on a running graph: bad messages, killed nodes, a crashed recorder, limits."""

from __future__ import annotations

import contextlib
import ctypes
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_same_samples, gone, log_tails, proc_table
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from rosutil import executor_for, ros_context, spin_for
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from controllers.pd_node import PdNode
from controllers.ppf_node import PpfNode
from controllers.rls_node import RlsNode
from controllers.shaper_node import ShaperNode
from flexarm_ros.bag.reader import read_run
from flexarm_ros.model.config import load_model_config
from flexarm_ros.model.paths import default_config
from flexarm_ros.model.plant import Plant, build_plant_model
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.cdr import decode_clock, encode_joint_state
from flexarm_ros.runs.closed_loop import run_closed_loop
from flexarm_ros.runs.scenarios import load_scenario
from plant_node.plant_node import PlantNode

LOCKSTEP = [Parameter("lockstep", value=True)]
BAD = [math.nan, math.inf, 1e30, None]     # None: a wrong-length array


class Injector(Node):
    """On each clock tick in a window, publishes corrupt messages stamped with the tick
    on every input of the plant and of each controller."""

    def __init__(self, ctx: object, first: int, last: int) -> None:
        super().__init__("injector", context=ctx)
        qos = c.qos_profile(c.SENSOR)
        self.topics = [c.TORQUE_COMMAND.name, c.ACTUATOR_COMMAND.name, c.HUB_STATE.name,
                       c.REFERENCE.name, c.PZT_SENSOR_TOPIC.name, c.ESTIMATES.name]
        self.pubs = {t: self.create_publisher(JointState, t, qos) for t in self.topics}
        self.setpoint = self.create_publisher(Float64, c.SETPOINT.name,
                                              c.qos_profile(c.SENSOR, durable=False))
        self.sent = dict.fromkeys([*self.topics, c.SETPOINT.name], 0)
        self.window = (first, last)
        self.create_subscription(Clock, c.CLOCK_TOPIC.name, self.on_clock, qos, raw=True)

    def on_clock(self, data: bytes) -> None:
        ns = decode_clock(data)
        k = round(ns * 1e-6)
        if not self.window[0] <= k < self.window[1]:
            return
        bad = BAD[k % len(BAD)]
        names = {c.TORQUE_COMMAND.name: ("hub",), c.ACTUATOR_COMMAND.name: ("pzt_actuator",),
                 c.HUB_STATE.name: ("hub", "tip"), c.REFERENCE.name: ("hub",),
                 c.PZT_SENSOR_TOPIC.name: ("pzt_sensor",),
                 c.ESTIMATES.name: ("mode_1", "mode_2", "converged")}
        for topic, entries in names.items():
            n = len(entries)
            values = (0.1,) * (n + 1) if bad is None else (bad,) * n
            stamp = ns - 1_000_000 if topic == c.ESTIMATES.name else ns   # PPF waits on k-1
            self.pubs[topic].publish(encode_joint_state(stamp, entries, values, values,
                                                        values))
            self.sent[topic] += 1
        self.setpoint.publish(Float64(data=bad if bad is not None else math.nan))
        self.sent[c.SETPOINT.name] += 1


@pytest.mark.timeout(180)
def test_bad_messages_never_reach_the_state() -> None:
    """NaN, Inf, 1e30 and wrong-length messages on every input, mid-run (across the
    estimator's flag): each one is rejected and counted, and the run ends exactly where
    the clean ROS-free loop ends."""
    duration = 2.0
    with ros_context() as (ctx, _):
        plant = PlantNode(context=ctx, parameter_overrides=[
            Parameter("duration_s", value=duration), Parameter("autostart", value=False)])
        nodes = {"shaper": ShaperNode(context=ctx, parameter_overrides=LOCKSTEP),
                 "pd": PdNode(context=ctx, parameter_overrides=LOCKSTEP),
                 "rls": RlsNode(context=ctx, parameter_overrides=LOCKSTEP),
                 "ppf": PpfNode(context=ctx, parameter_overrides=LOCKSTEP)}
        injector = Injector(ctx, 1100, 1220)
        ex = executor_for(ctx, plant, injector, *nodes.values())
        assert spin_for(ex, lambda: all(p.get_subscription_count() > 0
                                        for p in injector.pubs.values()), 20)
        time.sleep(0.3)
        plant.start()
        assert spin_for(ex, lambda: plant.finished, 120)
        spin_for(ex, lambda: False, 0.3)
        counts = {name: dict(n.rejections.counts) for name, n in nodes.items()}
        counts["plant"] = dict(plant.rejections.counts)
        x_graph = plant.plant.x.copy()
        est_graph = nodes["rls"].estimator.frequencies_hz.copy()
        for n in [plant, injector, *nodes.values()]:
            n.destroy_node()
    sent = injector.sent
    hub, pzt = sent[c.HUB_STATE.name], sent[c.PZT_SENSOR_TOPIC.name]
    assert hub == 120
    assert counts["plant"] == {"torque": sent[c.TORQUE_COMMAND.name],
                               "voltage": sent[c.ACTUATOR_COMMAND.name]}
    assert counts["pd"] == {"hub state": hub, "reference": sent[c.REFERENCE.name]}
    assert counts["shaper"] == {"hub state": hub, "setpoint": sent[c.SETPOINT.name]}
    assert counts["rls"] == {"hub state": hub, "sensor": pzt,
                             "actuator": sent[c.ACTUATOR_COMMAND.name]}
    assert counts["ppf"] == {"sensor": pzt, "estimates": sent[c.ESTIMATES.name]}
    cfg = load_scenario("pd_appf").config(default_config())
    ref = run_closed_loop(cfg, duration, adaptive=True)
    clean = Plant(build_plant_model(cfg.model))
    for tau, v in zip(ref.torque, ref.actuator_voltage, strict=True):
        clean.step(tau, v)
    assert np.all(np.isfinite(x_graph))
    np.testing.assert_array_equal(x_graph, clean.x)
    np.testing.assert_array_equal(est_graph, ref.final_estimates_hz)


@pytest.mark.timeout(60)
def test_commands_beyond_the_limits_never_reach_the_plant() -> None:
    """Within 10x the limit a command is clipped to the limit; beyond, rejected (and the
    step waits for a usable command: here each sample gets a corrupt one, then another)."""
    corrupt = [2000.0, -1e6, math.inf]
    plausible = [5.0, 99.0, 150.0, -400.0, -50.0, 120.0]
    commands = plausible * 7
    with ros_context() as (ctx, _):
        plant = PlantNode(context=ctx, parameter_overrides=[
            Parameter("inputs", value=["torque"]), Parameter("autostart", value=False),
            Parameter("duration_s", value=len(commands) / 1000.0)])
        rogue = Node("rogue_controller", context=ctx)
        qos = c.qos_profile(c.SENSOR)
        pub = rogue.create_publisher(JointState, c.TORQUE_COMMAND.name, qos)
        applied: list[float] = []

        def answer(data: bytes) -> None:
            from flexarm_ros.ros.cdr import decode_joint_state

            msg = decode_joint_state(data)
            k = round(msg.ns * 1e-6)
            applied.append(msg.effort[0])
            for value in (corrupt[k % len(corrupt)], commands[k]):
                pub.publish(encode_joint_state(msg.ns, ("hub",), effort=(value,)))

        rogue.create_subscription(JointState, c.HUB_STATE.name, answer, qos, raw=True)
        ex = executor_for(ctx, plant, rogue)
        assert spin_for(ex, lambda: pub.get_subscription_count() > 0, 10)
        plant.start()
        assert spin_for(ex, lambda: plant.finished, 30)
        plant.destroy_node()
        rogue.destroy_node()
    limit = plant.plant.model.torque_limit
    assert plant.run.summary.exit_status == 0
    assert max(abs(a) for a in applied) <= limit
    steps = plant.plant.k
    assert plant.rejections.counts["torque"] == steps       # every corrupt one
    assert plant.run.inputs.clipped["torque"] == sum(abs(v) > limit for v in commands[:steps])
    assert limit in applied and -limit in applied


@pytest.mark.timeout(60)
def test_a_realtime_plant_ticking_into_a_ctrl_c_ends_quietly() -> None:
    # A Ctrl-C (rclpy's handler shuts the context down) between a realtime tick's step
    # and its publish raised "publisher's context is invalid" out of the timer: the
    # executor logged [FATAL] with a traceback, and the node said "interrupted while
    # starting" (seen in a plant's log in make test). The tick after the shutdown must
    # end quietly, as the lockstep plant's callbacks do.
    with ros_context() as (ctx, _):
        plant = PlantNode(context=ctx, parameter_overrides=[
            Parameter("mode", value="realtime"), Parameter("rate_hz", value=200.0),
            Parameter("autostart", value=False)])
        plant.start()
        (tick,) = [t.callback for t in plant.timers if t.timer_period_ns == 5_000_000]
        tick()                                   # a step, its sample published
        ctx.shutdown()
        tick()                                   # the step, then a publish that cannot go
        assert plant.plant.k == 2
        plant.destroy_node()


@pytest.mark.timeout(60)
def test_realtime_watchdog_zeroes_the_inputs_within_two_samples() -> None:
    rate, stop_after = 200.0, 60
    with ros_context() as (ctx, _):
        plant = PlantNode(context=ctx, parameter_overrides=[
            Parameter("mode", value="realtime"), Parameter("rate_hz", value=rate),
            Parameter("duration_s", value=0.6), Parameter("autostart", value=False)])
        driver = Node("stopping_controller", context=ctx)
        qos = c.qos_profile(c.SENSOR)
        pub = driver.create_publisher(JointState, c.TORQUE_COMMAND.name, qos)
        efforts: dict[int, float] = {}
        answered: list[int] = []

        def answer(data: bytes) -> None:
            from flexarm_ros.ros.cdr import decode_joint_state

            msg = decode_joint_state(data)
            k = len(efforts)
            efforts[k] = msg.effort[0]
            if k < stop_after:
                pub.publish(encode_joint_state(msg.ns, ("hub",), effort=(3.0,)))
                answered.append(k)

        driver.create_subscription(JointState, c.HUB_STATE.name, answer,
                                   c.qos_profile(c.SENSOR, durable=False), raw=True)
        ex = executor_for(ctx, plant, driver)
        assert spin_for(ex, lambda: pub.get_subscription_count() > 0, 10)
        plant.start()
        assert spin_for(ex, lambda: plant.finished, 30)
        plant.destroy_node()
        driver.destroy_node()
    m = answered[-1]                 # the last sample that got an answer
    first_zero = next(k for k in sorted(efforts) if k > m and efforts[k] == 0.0)
    assert first_zero <= m + 3       # input zero from t_{m+2}: two samples after t_m
    assert all(efforts[k] == 0.0 for k in efforts if k >= first_zero)


# --- separate processes ---------------------------------------------------------------

def _children(pid: int) -> dict[str, int]:
    """Module name -> pid of the node processes the run ``pid`` started: its children,
    or its zygote's (whose process title is the same command line, with spaces)."""
    table = proc_table()

    def descends(p: int) -> bool:
        for _ in range(8):
            p = table.get(p, (0, 0, []))[0]
            if p == pid:
                return True
        return False

    out = {}
    launch = "flexarm_ros.runs.launch"      # python -m flexarm_ros.runs.launch MODULE
    for p, (_, _, argv) in table.items():
        if launch in argv[:-1] and descends(p):
            out[argv[argv.index(launch) + 1].rsplit(".", 1)[-1]] = p
    return out


def _start_run(tmp: Path, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "flexarm_ros", "run", *args,
                             "--json", "--bag-dir", str(tmp)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_for_progress(proc: subprocess.Popen[str], tmp: Path, nbytes: int,
                       timeout: float = 60) -> Path:
    """Wait until the run's bag holds at least ``nbytes`` (a few chunks)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, [s[-2000:] for s in proc.communicate()]
        files = list(tmp.glob("*/*.mcap"))
        if files and files[0].stat().st_size >= nbytes:
            return files[0].parent
        time.sleep(0.05)
    raise AssertionError("the run made no progress")


def _strict_count(bag: Path) -> dict[str, int]:
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        counts: dict[str, int] = {}
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    return counts


@pytest.mark.timeout(300)
@pytest.mark.parametrize("victim", ["plant_node", "shaper_node", "pd_node", "rls_node",
                                    "ppf_node"])
def test_a_killed_node_ends_the_run_within_a_second(tmp_path: Path, victim: str) -> None:
    proc = _start_run(tmp_path, "pd_appf")
    _wait_for_progress(proc, tmp_path, 600_000)
    pid = _children(proc.pid)[victim]
    killed_at = time.time()
    os.kill(pid, signal.SIGKILL)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err[-2000:]
    result = json.loads(out)
    assert result["status"] == 1
    assert result["reason"].startswith(f"{victim} died (killed by SIGKILL)")
    # what failed, and on a line of its own only the node's last error or warning (a
    # SIGKILL leaves none): never its last INFO line
    _first, *rest = result["reason"].splitlines()
    assert all(ln.strip().startswith(f"last error or warning in {victim}.log") for ln in rest)
    assert "INFO" not in result["reason"]
    assert result["wall_s"] > 0.5            # the time it really ran, start-up included
    detection = result["failure_detected_unix"] - killed_at
    print(f"{victim}: detected in {detection * 1000:.0f} ms")
    assert 0 <= detection < 1.0
    counts = _strict_count(Path(result["bag"]))
    assert 0 < counts[c.HUB_STATE.name] < 30000


def _fast_dds_segments(pid: int) -> int:
    """How many Fast DDS shared-memory segments (``/dev/shm/fastrtps*``) ``pid`` maps."""
    with open(f"/proc/{pid}/maps") as maps:
        return len({line.split()[-1] for line in maps if "/dev/shm/fastrtps" in line})


@pytest.mark.timeout(400)
def test_the_plants_process_maps_shared_memory_as_asked_and_talks_to_every_node(
        tmp_path: Path) -> None:
    """A stopped reader's shared-memory port can block a writer (a realtime plant was
    caught in that wait while the PD was stopped), so on UDP the plant's process keeps
    Fast DDS's shared memory out (flexarm_ros/ros/dds_profile.py); in lockstep, where the
    plant waits for its readers anyway, it keeps it by default. The other nodes keep it
    either way, every topic flows to and from the plant, and the two bags hold the same
    samples value by value: the transport moves time, never a sample."""
    bags = {}
    for asked, said in (([], "shared memory"), (["--plant-transport", "udp"], "UDP")):
        out_dir = tmp_path / said.replace(" ", "-")
        proc = _start_run(out_dir, "pd_appf", "--duration", "4", *asked)
        _wait_for_progress(proc, out_dir, 200_000, timeout=180)
        segments = {name: _fast_dds_segments(pid)
                    for name, pid in _children(proc.pid).items()}
        out, err = proc.communicate(timeout=240)
        result = json.loads(out)
        assert result["status"] == 0, err[-2000:]
        assert result["plant_transport"] == said
        assert len(segments) == 6, segments
        assert (segments["plant_node"] > 0) is (said == "shared memory"), (said, segments)
        assert all(n > 0 for name, n in segments.items() if name != "plant_node"), segments
        counts = _strict_count(Path(result["bag"]))
        samples = round(4 * result["rate_hz"])
        for topic in (c.HUB_STATE.name, c.PZT_SENSOR_TOPIC.name, c.TORQUE_COMMAND.name,
                      c.ACTUATOR_COMMAND.name):
            assert counts[topic] == samples, (said, topic, counts)
        bags[said] = read_run(Path(result["bag"]))
    assert_same_samples(bags["shared memory"], bags["UDP"])


@pytest.mark.timeout(300)
def test_a_lockstep_plant_on_shared_memory_goes_on_after_its_readers_stop(
        tmp_path: Path) -> None:
    """Lockstep, the plant on shared memory (the default): the recorder and the PD,
    stopped 0.05 s at a time 40 times while the run goes, hold the plant at most until
    they go on. The run ends as it would have, with every sample recorded once. (8 s of
    it: long enough for 20 stops on the machine's quickest hour, 2.35x real time.)"""
    duration = 8.0
    proc = _start_run(tmp_path, "pd_appf", "--duration", str(duration))
    _wait_for_progress(proc, tmp_path, 100_000, timeout=180)
    nodes = _children(proc.pid)
    stopped = 0
    try:
        for i in range(40):
            victim = nodes["recorder_node" if i % 2 else "pd_node"]
            if proc.poll() is not None:
                break
            os.kill(victim, signal.SIGSTOP)
            time.sleep(0.05)
            os.kill(victim, signal.SIGCONT)
            stopped += 1
            time.sleep(0.02)
    finally:
        for pid in nodes.values():
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGCONT)
    out, err = proc.communicate(timeout=240)
    result = json.loads(out)
    assert result["status"] == 0, err[-2000:]
    assert result["plant_transport"] == "shared memory"
    assert stopped >= 20, f"the run ended after {stopped} stops"  # the stops met the run
    counts = _strict_count(Path(result["bag"]))
    samples = round(duration * result["rate_hz"])
    for topic in (c.HUB_STATE.name, c.PZT_SENSOR_TOPIC.name, c.TORQUE_COMMAND.name,
                  c.ACTUATOR_COMMAND.name):
        assert counts[topic] == samples, (topic, counts)


@pytest.mark.timeout(300)
@pytest.mark.realtime   # a realtime run: make test runs it alone, after the rest
def test_realtime_plant_zeroes_the_torque_when_the_pd_dies(tmp_path: Path) -> None:
    proc = _start_run(tmp_path, "pd", "--realtime", "--duration", "20")
    _wait_for_progress(proc, tmp_path, 300_000)
    pd = _children(proc.pid)["pd_node"]
    # a pd that hangs, then dies: the run goes on while it hangs (its process is still
    # there), so the bag shows what the plant did without commands however soon the
    # death ends the run
    stopped_at = time.time()    # just before the stop (the failure messages' reference)
    os.kill(pd, signal.SIGSTOP)
    stop_landed = time.time()   # the stop has held: no sample stamped later gets an answer
    time.sleep(0.5)
    os.kill(pd, signal.SIGKILL)
    out, _ = proc.communicate(timeout=120)
    result = json.loads(out)
    assert result["status"] == 1 and "pd_node died" in result["reason"]
    run = read_run(Path(result["bag"]))
    torque_t = run.series[c.TORQUE_COMMAND.name].t
    hub = run.series[c.HUB_STATE.name]
    rate = result["rate_hz"]
    m = round((torque_t[-1] - hub.t[0]) * rate)              # last answered sample
    k = np.round((hub.t - hub.t[0]) * rate).astype(int)
    effort = hub.get("hub/effort")           # at sample j: the torque held over (j-1, j]
    after = effort[k > m + 1]
    # what a failure needs to be told apart: where the plant's samples stopped, and how
    # the nodes' logs ended (a plant that stalled in Fast DDS, as in one fresh make test
    # on 2026-12-21, published its last sample as the PD stopped and wrote no end line)
    assert after.size > 50, (
        f"the plant stopped before the watchdog could act: its last sample "
        f"{hub.t[-1] - stopped_at:+.3f} s from the PD's stop, the PD's last answer "
        f"{torque_t[-1] - stopped_at:+.3f} s; {hub.t.size} samples; the logs end\n"
        f"{log_tails(result['bag'], 3)}")
    # A command is held for at most `watchdog_samples` periods, then the torque is 0. What
    # the plant holds after the last answered command's own period are late commands (a
    # loaded machine delivers some periods late), each used once and in their order: the
    # nonzero efforts, a run of at most `hold` per command, are a subsequence of the
    # recorded commands, and the run ends at 0.
    hold = load_model_config(default_config()).plant.watchdog_samples
    runs = [(v, len(list(g))) for v, g in itertools.groupby(after[after != 0.0])]
    assert all(n <= hold for _, n in runs), runs
    late = [v for v, _ in runs]
    sent = list(run.series[c.TORQUE_COMMAND.name].get("hub/effort"))

    def recorded_in_order(values: list[float]) -> bool:
        rest, pending = list(sent), list(values)
        while pending and rest:
            if rest.pop() == pending[-1]:
                pending.pop()
        return not pending

    # The bag can lack the PD's newest commands: delivered to the plant but not yet to
    # the recorder when the PD was stopped, and never resent once it was killed (in a
    # fresh make test, 2026-12-21: 0.129 N m held for 2 samples, the answer to the
    # sample after the last recorded answer, the next of a falling sequence). So only a
    # tail of `late` may be missing from the bag, and no longer than the answers the PD
    # could still have sent: one per sample stamped after the last recorded answer and
    # before the stop took hold, which is by the time os.kill returned (realtime stamps
    # are the plant's system clock). In a make test on 2026-12-22 the PD answered the
    # sample after its last recorded answer, stamped after `stopped_at`: 0.113 N m held
    # for 2 samples, the next of a falling sequence, with none stamped before it.
    unrecorded = next(j for j in range(len(late) + 1)
                      if recorded_in_order(late[:len(late) - j]))
    in_flight = int(np.count_nonzero((hub.t > torque_t[-1]) & (hub.t < stop_landed)))
    assert unrecorded <= in_flight, (
        f"held torques that no command sent: {late[len(late) - unrecorded:]}, "
        f"{in_flight} answers unrecorded at most")
    assert after[-hold - 1:].tolist() == [0.0] * (hold + 1)


def _on_cpu_ns(pid: int) -> int:
    """Time the main thread of ``pid`` has run on a CPU [ns] (``/proc/PID/schedstat``)."""
    with open(f"/proc/{pid}/schedstat") as stat:
        return int(stat.read().split()[0])


@pytest.mark.timeout(300)
@pytest.mark.realtime   # a realtime run: make test runs it alone, after the rest
def test_a_pd_stopped_and_resumed_a_hundred_times_never_stops_the_plant(tmp_path: Path
                                                                         ) -> None:
    """A reader's process stopped while it holds its Fast DDS shared-memory port's lock
    blocks a writer to that port until it resumes. With the plant on shared memory, 17
    of 400 such 0.1 s stops of the PD (4 runs of 100, 2026-12-22) left the plant's main
    thread with no CPU time at all for the stop; so a realtime plant keeps off shared
    memory (flexarm_ros/ros/dds_profile.py), and in each stop it goes on stepping (10.6 ms of
    CPU or more in the 90 ms measured, in each of 400 stops)."""
    cycles, stop_s, run_s = 100, 0.1, 0.05
    proc = _start_run(tmp_path, "pd", "--realtime", "--duration",
                      str(4 + cycles * (stop_s + run_s) + 2))
    _wait_for_progress(proc, tmp_path, 300_000)
    nodes = _children(proc.pid)
    pd, plant = nodes["pd_node"], nodes["plant_node"]
    assert _fast_dds_segments(plant) == 0       # realtime: the plant is on UDP alone
    ran_ms = []
    try:
        for _ in range(cycles):
            os.kill(pd, signal.SIGSTOP)
            time.sleep(0.01)                        # the stop has landed
            start = _on_cpu_ns(plant)
            time.sleep(stop_s - 0.01)
            ran_ms.append((_on_cpu_ns(plant) - start) / 1e6)
            os.kill(pd, signal.SIGCONT)
            time.sleep(run_s)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pd, signal.SIGCONT)
    out, err = proc.communicate(timeout=120)
    assert json.loads(out)["status"] == 0, err[-2000:]
    assert json.loads(out)["plant_transport"] == "UDP"
    stalled = [i for i, ms in enumerate(ran_ms) if ms < 1.0]
    assert not stalled, (f"the plant's main thread ran < 1 ms in {len(stalled)} of "
                         f"{cycles} stops of the PD: {[ran_ms[i] for i in stalled]} ms")


@pytest.mark.timeout(300)
@pytest.mark.realtime   # a realtime run: make test runs it alone, after the rest
def test_a_recorder_behind_at_a_failure_still_records_the_plant_to_its_end(
        tmp_path: Path) -> None:
    # A loaded machine (CI, 2 cores) lets the recorder fall behind the realtime plant; a
    # failure then ended the run with a SIGINT that threw away what the recorder had
    # received but not yet handled, at least 0.7 s of the plant's samples (so the watchdog test
    # above failed there). Here the recorder's Python thread is stopped from just before
    # the PD dies until the orchestrator has stopped the plant, while its Fast DDS threads
    # take in the samples: every sample the plant published must be in the bag.
    proc = _start_run(tmp_path, "pd", "--realtime", "--duration", "20")
    _wait_for_progress(proc, tmp_path, 300_000)
    nodes = _children(proc.pid)
    plant = nodes["plant_node"]
    with _stopped_main_thread(nodes["recorder_node"]):
        time.sleep(0.05)
        os.kill(nodes["pd_node"], signal.SIGKILL)
        assert not gone([plant], 30), "the orchestrator did not stop the plant"
        time.sleep(0.5)     # the orchestrator has turned to the recorder by now
    out, _ = proc.communicate(timeout=120)
    result = json.loads(out)
    assert result["status"] == 1 and "pd_node died" in result["reason"]
    hub = read_run(Path(result["bag"])).series[c.HUB_STATE.name]
    # the plant's own count (its summary): samples 0 to `steps`, each in the bag once,
    # but for the last when the orchestrator's SIGINT came between its step and its
    # publish (2706 of 2707 in one make test; the code before this lost 145 of 2710)
    assert result["steps"] <= hub.t.size <= result["steps"] + 1, (hub.t.size,
                                                                  result["steps"])
    gaps = np.diff(hub.t)
    assert gaps.max() < 1.5 / result["rate_hz"], f"samples lost: a gap of {gaps.max():.4f} s"


@contextlib.contextmanager
def _stopped_main_thread(pid: int) -> Iterator[None]:
    """Process ``pid``'s main thread, where rclpy runs its callbacks, stopped while the
    block runs, and its other threads (Fast DDS's receivers) running: the main thread
    alone is seized and interrupted with ptrace (it goes on when this process detaches,
    or ends)."""
    libc = ctypes.CDLL(None, use_errno=True)
    libc.ptrace.argtypes = [ctypes.c_long, ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p]
    seize, interrupt, detach = 0x4206, 0x4207, 17
    if libc.ptrace(seize, pid, None, None) != 0:
        raise OSError(ctypes.get_errno(), f"ptrace(PTRACE_SEIZE, {pid})")
    try:
        libc.ptrace(interrupt, pid, None, None)
        os.waitpid(pid, 0x40000000)             # __WALL: until the thread has stopped
        yield
    finally:
        libc.ptrace(detach, pid, None, None)


@pytest.mark.timeout(300)
def test_a_crashed_recorder_leaves_a_recoverable_bag(tmp_path: Path) -> None:
    proc = _start_run(tmp_path, "pd_appf")
    bag = _wait_for_progress(proc, tmp_path, 700_000)
    os.kill(_children(proc.pid)["recorder_node"], signal.SIGKILL)
    out, _ = proc.communicate(timeout=120)
    result = json.loads(out)
    assert result["status"] == 1 and result["reason"].startswith("recorder_node died")
    check = subprocess.run([sys.executable, "-m", "flexarm_ros", "bag", "check",
                            str(bag)], capture_output=True, text=True, timeout=120)
    assert check.returncode == 1, check.stderr
    assert "damaged" in check.stdout
    readable = int(check.stdout.split("readable: ")[1].split()[0])
    assert readable > 10_000
    fixed = subprocess.run([sys.executable, "-m", "flexarm_ros", "bag", "recover",
                            str(bag)], capture_output=True, text=True, timeout=120)
    assert fixed.returncode == 0, fixed.stderr
    counts = _strict_count(bag)
    assert sum(counts.values()) == readable
    per_sample = [counts[t] for t in (c.HUB_STATE.name, c.PZT_SENSOR_TOPIC.name,
                                      c.TORQUE_COMMAND.name)]
    assert max(per_sample) - min(per_sample) <= 2000   # within one chunk of each other
    assert (bag / f"{bag.name}_0.mcap.damaged").is_file()


@pytest.mark.timeout(300)
@pytest.mark.realtime   # a realtime run: make test runs it under SCHED_FIFO, beside the rest
def test_a_realtime_run_over_its_miss_budget_exits_1_and_says_so(tmp_path: Path) -> None:
    """``--max-missed-percent``: the PD held for 0.3 s mid-run (SIGSTOP, then SIGCONT)
    misses some 150 of 3000 deadlines at 500 Hz. With a budget of 1 % the run exits 1
    and says why, in the JSON's status and reason; the bag still holds the whole run."""
    proc = _start_run(tmp_path, "pd", "--realtime", "--duration", "6",
                      "--max-missed-percent", "1")
    _wait_for_progress(proc, tmp_path, 100_000)
    pd = _children(proc.pid)["pd_node"]
    os.kill(pd, signal.SIGSTOP)
    time.sleep(0.3)
    os.kill(pd, signal.SIGCONT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err[-2000:]
    result = json.loads(out)
    misses, steps = result["deadline_misses"], result["steps"]
    assert steps == round(6 * result["rate_hz"]) and misses >= 0.25 * result["rate_hz"]
    assert result["status"] == 1 and result["reason"] == (
        f"{misses} of {steps} deadlines missed ({100 * misses / steps:.3f} %), more than "
        "--max-missed-percent 1")
    counts = _strict_count(Path(result["bag"]))
    assert counts[c.HUB_STATE.name] == steps
    saved = json.loads((Path(result["bag"]) / "run.json").read_text())
    assert (saved["status"], saved["reason"]) == (1, result["reason"])   # the bag agrees


def test_the_miss_budget_passes_a_run_within_it_and_fails_uncounted_misses() -> None:
    """:func:`over_budget` on run results: within the budget, lockstep, or a failed run:
    no say; misses a driver's run could not count: the budget cannot be met."""
    from flexarm_ros.runs.orchestrator import over_budget
    from flexarm_ros.runs.request import RunResult

    def result(**kw: object) -> RunResult:
        fields = {"scenario": "pd", "status": 0, "reason": "", "bag": "", "config": "",
                  "layout": "six processes", "mode": "realtime", "rate_hz": 1000.0,
                  "steps": 1000, "deadline_misses": 10}
        return RunResult(**{**fields, **kw})

    assert over_budget(result(), 1.0) is None                       # exactly 1 %
    assert over_budget(result(deadline_misses=11), 1.0) == (
        "11 of 1000 deadlines missed (1.100 %), more than --max-missed-percent 1")
    assert over_budget(result(deadline_misses=11), None) is None     # no budget given
    assert over_budget(result(mode="lockstep", deadline_misses=11), 1.0) is None
    assert over_budget(result(status=1, deadline_misses=999), 1.0) is None  # its own reason
    assert "cannot be checked" in over_budget(result(deadline_misses="unknown"), 1.0)
