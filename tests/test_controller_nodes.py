"""The controller nodes: in process on a private domain, and as `ros2 run` executables."""

from __future__ import annotations

import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosutil import executor_for, ros_context, spin_for
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from test_plant_node import _ros2_run, _ros_env

from controllers.pd_node import PdNode
from controllers.ppf_node import PpfNode
from controllers.rls_node import RlsNode
from controllers.shaper_node import ShaperNode
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.messages import joint_state, msg_ns, stamp_ns
from plant_node.plant_node import PlantNode

LOCKSTEP = [Parameter("lockstep", value=True)]


class Probe(Node):
    """Publishes on given topics and records what comes back."""

    def __init__(self, ctx: object, listen: str) -> None:
        super().__init__("probe", context=ctx)
        qos = c.qos_profile(c.SENSOR)
        self.got: list[JointState] = []
        self.create_subscription(JointState, listen, self.got.append, qos)
        self.pubs = {t: self.create_publisher(JointState, t, qos)
                     for t in (c.HUB_STATE.name, c.REFERENCE.name, c.PZT_SENSOR_TOPIC.name,
                               c.ESTIMATES.name)}


def _wait_matched(ex: object, probe: Probe, topics: list[str]) -> None:
    assert spin_for(ex, lambda: all(probe.pubs[t].get_subscription_count() > 0
                                    for t in topics), 10.0)


@pytest.mark.timeout(60)
def test_pd_node_answers_with_eq_48_and_waits_for_the_reference_in_lockstep() -> None:
    with ros_context() as (ctx, _):
        pd = PdNode(context=ctx, parameter_overrides=LOCKSTEP)
        probe = Probe(ctx, c.TORQUE_COMMAND.name)
        ex = executor_for(ctx, pd, probe)
        _wait_matched(ex, probe, [c.HUB_STATE.name, c.REFERENCE.name])
        ns = stamp_ns(7, 1000.0)
        probe.pubs[c.HUB_STATE.name].publish(joint_state(
            ns, (c.HUB_JOINT,), (0.1,), (0.2,), (0.0,)))
        spin_for(ex, lambda: False, 0.3)
        assert probe.got == []                       # no reference for sample 7 yet
        probe.pubs[c.REFERENCE.name].publish(joint_state(ns, (c.HUB_JOINT,), (0.5,), (0.0,)))
        assert spin_for(ex, lambda: len(probe.got) == 1, 5.0)
        pd.destroy_node()
        probe.destroy_node()
    msg = probe.got[0]
    assert msg_ns(msg.header.stamp) == ns
    assert msg.effort[0] == pytest.approx(55 * (0.5 - 0.1) + 45 * (0.0 - 0.2))


@pytest.mark.timeout(60)
def test_start_asked_twice_keeps_the_time_origin() -> None:
    """Against a driver the shaper's t = 0 is the first sample after ``~/start``; the
    orchestrator asks again when an answer is lost, and the second call keeps t = 0."""
    from std_srvs.srv import Trigger

    with ros_context() as (ctx, _):
        shaper = ShaperNode(context=ctx, parameter_overrides=[
            Parameter("wait_start", value=True)])
        asker = Node("asker", context=ctx)
        client = asker.create_client(Trigger, "/shaper_node/start")
        ex = executor_for(ctx, shaper, asker)
        assert spin_for(ex, client.service_is_ready, 10.0)
        answers = []
        for ns in (5_000_000, 9_000_000):
            future = client.call_async(Trigger.Request())
            assert spin_for(ex, future.done, 10.0)
            answers.append(future.result().message)
            assert shaper.origin(ns) == 5_000_000          # the first sample after it
        shaper.destroy_node()
        asker.destroy_node()
    assert answers == ["the next sample is t = 0", "started already"]


@pytest.mark.timeout(60)
def test_nodes_reject_bad_messages_and_count_them() -> None:
    with ros_context() as (ctx, _):
        pd = PdNode(context=ctx)
        probe = Probe(ctx, c.TORQUE_COMMAND.name)
        ex = executor_for(ctx, pd, probe)
        _wait_matched(ex, probe, [c.HUB_STATE.name])
        bad = [joint_state(0, (c.HUB_JOINT,), (float("nan"),), (0.0,)),
               joint_state(0, (c.HUB_JOINT,), (float("inf"),), (0.0,)),
               joint_state(0, ("elbow",), (0.1,), (0.0,)),
               joint_state(0, (c.HUB_JOINT,), (0.1, 0.2), (0.0,))]
        for m in bad:
            probe.pubs[c.HUB_STATE.name].publish(m)
        assert spin_for(ex, lambda: pd.rejections.total == len(bad), 5.0)
        pd.destroy_node()
        probe.destroy_node()
    assert probe.got == []


@pytest.mark.timeout(120)
def test_graph_in_process_raises_a_durable_flag_a_late_joiner_sees() -> None:
    """Plant, shaper, PD, RLS and PPF in one executor, lockstep, 2 s: the estimator
    converges (about 1.16 s), and a subscriber created afterwards still gets the flag."""
    with ros_context() as (ctx, _):
        plant = PlantNode(context=ctx, parameter_overrides=[
            Parameter("duration_s", value=2.0), Parameter("autostart", value=False)])
        nodes = [plant, ShaperNode(context=ctx, parameter_overrides=LOCKSTEP),
                 PdNode(context=ctx, parameter_overrides=LOCKSTEP), RlsNode(context=ctx),
                 PpfNode(context=ctx, parameter_overrides=LOCKSTEP)]
        ex = executor_for(ctx, *nodes)
        topics = [c.HUB_STATE.name, c.PZT_SENSOR_TOPIC.name, c.REFERENCE.name,
                  c.TORQUE_COMMAND.name, c.ACTUATOR_COMMAND.name, c.ESTIMATES.name]
        counts = {c.HUB_STATE.name: 3, c.PZT_SENSOR_TOPIC.name: 2, c.REFERENCE.name: 1,
                  c.TORQUE_COMMAND.name: 1, c.ACTUATOR_COMMAND.name: 1, c.ESTIMATES.name: 1}
        assert spin_for(ex, lambda: all(plant.count_subscribers(t) >= counts[t]
                                        for t in topics[:2]) and all(
            nodes[0].count_publishers(t) >= 1 for t in topics[2:]), 20.0)
        time.sleep(0.2)
        plant.start()
        assert spin_for(ex, lambda: plant.finished, 90.0)
        assert plant.run.summary.exit_status == 0
        late = Node("late_joiner", context=ctx)
        flags: list[bool] = []
        late.create_subscription(Bool, c.CONVERGED.name, lambda m: flags.append(m.data),
                                 c.qos_profile(c.LATCHED))
        ex.add_node(late)
        assert spin_for(ex, lambda: len(flags) > 0, 10.0)
        rls: RlsNode = nodes[3]
        for n in [*nodes, late]:
            n.destroy_node()
    assert flags == [True]
    assert rls.estimator.converged_at_s == pytest.approx(1.157, abs=0.05)


def _wait_mapped(pid: int, library: str, timeout_s: float) -> bool:
    """Wait until process ``pid`` has mapped a file whose name contains ``library`` (an
    import under way: past the interpreter's own start-up)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with open(f"/proc/{pid}/maps") as f:
                if library in f.read():
                    return True
        except OSError:
            return False
        time.sleep(0.002)
    return False


SEGMENT = re.compile(r"/dev/shm/fastrtps_[0-9a-f]{16}\b")
"""A Fast DDS participant's shared-memory segment (not a domain's shared port file)."""


def _interrupt(exe: str, when: str | float, settle_s: float = 0.0,
               segments: set[str] | None = None) -> tuple[int, str]:
    """Start ``ros2 run flexarm_ros EXE``, send SIGINT after ``when`` seconds, once it
    has logged ``when``, or once it has mapped a library (``mapped:NAME``), and return
    its exit status and all it printed. The Fast DDS segments it had mapped just before
    the SIGINT go into ``segments`` (alone on its domain, it maps only its own)."""
    import threading
    from pathlib import Path

    from test_plant_node import VENV

    from flexarm_ros.runs.domains import allocate_domain

    env = _ros_env()
    with allocate_domain() as lease:
        env["ROS_DOMAIN_ID"] = str(lease.domain_id)
        proc = subprocess.Popen([str(Path(VENV) / "lib" / "flexarm_ros" / exe)], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        lines: list[str] = []
        seen = threading.Event()

        def read() -> None:
            assert proc.stderr is not None
            for line in proc.stderr:
                lines.append(line)
                if isinstance(when, str) and when in line:
                    seen.set()

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        try:
            if isinstance(when, str) and when.startswith("mapped:"):
                assert _wait_mapped(proc.pid, when[len("mapped:"):], 90.0), "".join(lines)
            elif isinstance(when, str):
                assert seen.wait(90.0), f"{exe} never logged {when!r}: {''.join(lines)}"
                time.sleep(settle_s)
            else:
                time.sleep(when)
            if segments is not None:
                segments.update(SEGMENT.findall(Path(f"/proc/{proc.pid}/maps").read_text()))
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        reader.join(timeout=5)
    return proc.returncode, "".join(lines)


@pytest.mark.timeout(180)
@pytest.mark.parametrize("exe", ["shaper_node", "pd_node", "rls_node", "ppf_node"])
def test_ros2_run_starts_each_controller_and_stops_cleanly_on_sigint(exe: str) -> None:
    # its first log line comes from its constructor; a second later it spins (a SIGINT in
    # the milliseconds between the two can abort the process: noted, not fixed yet)
    segments: set[str] = set()
    code, err = _interrupt(exe, f"[{exe}]: ", settle_s=1.0, segments=segments)
    assert code == 0, err
    assert "Traceback" not in err and "[FATAL]" not in err, err
    assert "interrupted while starting" not in err, err
    # its DDS participant went with it: no shared memory left behind in /dev/shm
    assert segments, "the node mapped no Fast DDS segment (is SHM off?)"
    left = sorted(p for p in segments if Path(p).exists())
    assert not left, f"{exe} left {left}"


@pytest.mark.timeout(180)
@pytest.mark.parametrize("exe", ["pd_node", "rls_node"])
def test_ctrl_c_while_a_node_starts_ends_it_quietly(exe: str) -> None:
    """SIGINT while the node imports numpy (seconds before it is up), and once rclpy's
    library is loaded: status 0, one line, no KeyboardInterrupt traceback (Python's
    default handler would print one). The interpreter's own start-up (site, before any
    code of ours) is not covered: nothing of ours runs there."""
    code, err = _interrupt(exe, "mapped:_multiarray_umath")
    assert code == 0, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert f"[INFO] [{exe}]: interrupted while starting; stopped" in err, err
    code, err = _interrupt(exe, "mapped:_rclpy_pybind11")
    assert code == 0 and "Traceback" not in err and f"[{exe}]" in err, err


@pytest.mark.timeout(60)
def test_ppf_node_refuses_gains_that_break_eq_52() -> None:
    result = _ros2_run("flexarm_ros", "ppf_node", "-p", "gains:=[0.5, 0.5]",
                       "-p", "damping:=[0.2, 0.2]")
    assert result.returncode == 2
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "violate eq. 52" in lines[0], result.stderr


@pytest.mark.timeout(60)
@pytest.mark.parametrize("exe, arg, message", [
    ("pd_node", "kp:=-1.0", "parameter kp = -1.0 is out of range; allowed: >= 0"),
    ("shaper_node", "name:=zz", "parameter name = 'zz' is not allowed"),
    ("rls_node", "initial:=[1.0, 1.0]", "rls.initial has 2 values; allowed: 7"),
    ("ppf_node", "gains:=[0.05]", "ppf.damping"),
], ids=["pd-negative-kp", "shaper-unknown", "rls-initial-length", "ppf-lengths"])
def test_controller_bad_parameters_are_one_line(exe: str, arg: str, message: str) -> None:
    result = _ros2_run("flexarm_ros", exe, "-p", arg)
    assert result.returncode == 2
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert message in lines[0]


@pytest.mark.timeout(120)
@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "realtime"])
def test_rls_node_restarts_its_filters_across_lost_samples(lockstep: bool) -> None:
    """Samples lost on the way (both messages of samples 300-339 never come) reach the
    estimator as a gap: the node passes it on (``skipped``), and its estimates are those
    of the core told of the gap, not those of the core fed across it. In realtime too:
    there a node that stalls loses the oldest samples from its full history, and the
    pairing never sees them (a test make run had the SRIVC fit such a stream to 6.7 and
    18.7 Hz, against 1.71 and 10.43)."""
    import numpy as np
    from test_rls import DT, excitation, simulate, two_mode_plant

    from controllers.config import load_config
    from flexarm_ros.model.paths import default_config

    plant = two_mode_plant((2.3, 13.1), (0.01, 0.02), (-40.0, 300.0))
    torque = excitation(2.0)
    voltage = simulate(torque, plant)
    lost = set(range(300, 340))
    params = load_config(default_config()).rls
    cores = {}
    for told in (False, True):
        from controllers.rls import RlsEstimator

        est, skipped = RlsEstimator(params, DT), 0
        for k in range(torque.size):
            if k in lost:
                skipped += 1
                continue
            est.update(torque[k - 1] if k else 0.0, voltage[k], skipped if told else 0)
            skipped = 0
        cores[told] = est.frequencies_hz
    with ros_context() as (ctx, _):
        rls = RlsNode(context=ctx, parameter_overrides=LOCKSTEP if lockstep else [])
        probe = Probe(ctx, c.ESTIMATES.name)
        ex = executor_for(ctx, rls, probe)
        _wait_matched(ex, probe, [c.HUB_STATE.name, c.PZT_SENSOR_TOPIC.name])
        sent = 0
        for k in range(torque.size):
            if k in lost:
                continue
            ns = stamp_ns(k, 1000.0)
            tau = torque[k - 1] if k else 0.0
            probe.pubs[c.HUB_STATE.name].publish(joint_state(
                ns, (c.HUB_JOINT,), (0.0,), (0.0,), (float(tau),)))
            probe.pubs[c.PZT_SENSOR_TOPIC.name].publish(joint_state(
                ns, (c.PZT_SENSOR,), effort=(float(voltage[k]),)))
            sent += 1
            if sent % 200 == 0:
                assert spin_for(ex, lambda n=sent: len(probe.got) >= n, 20.0)
        assert spin_for(ex, lambda: len(probe.got) == sent, 20.0)
        last = probe.got[-1]
        node_hz = np.array(last.position[:2])
        rls.destroy_node()
    np.testing.assert_allclose(node_hz, cores[True], rtol=1e-12)
    assert np.abs(node_hz / cores[False] - 1).max() > 1e-4
