"""Live tuning: the PD's and the PPF's gains set while the nodes run, through the
parameter service (what ``ros2 param set`` calls), validated as at start-up, the PPF's
against eq. 52, each change logged and recorded in the bag."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import pytest
from conftest import PAPER_YAML
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rosutil import executor_for, ros_context, spin_for
from test_controller_nodes import Probe

from controllers.pd_node import PdNode
from controllers.ppf_node import PpfNode
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.messages import joint_state


def _set(ex: Any, client: AsyncParameterClient, **values: Any) -> list[Any]:
    """Set parameters through the node's service; the results, one per parameter."""
    assert spin_for(ex, client.services_are_ready, 20.0)
    future = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
    assert spin_for(ex, future.done, 20.0)
    return list(future.result().results)


@pytest.mark.timeout(120)
def test_pd_gains_change_at_run_time_and_bad_ones_are_refused() -> None:
    with ros_context() as (ctx, _):
        pd = PdNode(context=ctx)
        probe = Probe(ctx, c.TORQUE_COMMAND.name)
        user = Node("user", context=ctx)
        client = AsyncParameterClient(user, "/pd_node")
        ex = executor_for(ctx, pd, probe, user)

        def torque_for(k: int) -> float:
            """Eq. 48 at theta_d = 0.4 rad, theta = 0, rates 0: Kp x 0.4 [N m]."""
            ns = (k + 1) * 1_000_000
            probe.got.clear()
            probe.pubs[c.REFERENCE.name].publish(joint_state(ns, ("hub",), (0.4,), (0.0,)))
            probe.pubs[c.HUB_STATE.name].publish(joint_state(ns, ("hub",), (0.0,), (0.0,),
                                                             (0.0,)))
            assert spin_for(ex, lambda: len(probe.got) > 0, 20.0)
            return probe.got[-1].effort[0]

        assert spin_for(ex, lambda: pd.count_subscribers(c.TORQUE_COMMAND.name) > 0, 20.0)
        torque_for(0)                                 # the reference is latest-wins
        assert torque_for(1) == pytest.approx(55.0 * 0.4)
        (ok,) = _set(ex, client, kp=60.0)
        assert ok.successful, ok.reason
        assert torque_for(2) == pytest.approx(60.0 * 0.4)
        refused = {"kp": -1.0, "kd": "fast", "torque_limit_nm": 10.0}
        reasons = {}
        for name, value in refused.items():
            (res,) = _set(ex, client, **{name: value})
            assert not res.successful
            reasons[name] = res.reason
        assert reasons["kp"] == "parameter kp = -1.0 is out of range; allowed: >= 0 [N m/rad]"
        assert "parameter kd" in reasons["kd"] and "allowed" in reasons["kd"]
        assert "read-only" in reasons["torque_limit_nm"]
        assert pd.gains.kp == 60.0 and torque_for(3) == pytest.approx(60.0 * 0.4)
        for n in (pd, probe, user):
            n.destroy_node()


@pytest.mark.timeout(120)
def test_ppf_gains_that_break_eq_52_are_refused_at_run_time() -> None:
    with ros_context() as (ctx, _):
        ppf = PpfNode(context=ctx)
        user = Node("user", context=ctx)
        client = AsyncParameterClient(user, "/ppf_node")
        ex = executor_for(ctx, ppf, user)
        start = ppf.params.gains
        (bad,) = _set(ex, client, gains=[0.5, 0.5])
        assert not bad.successful and "eq. 52" in bad.reason, bad.reason
        (unpaired,) = _set(ex, client, gains=[0.001, 0.001, 0.001])
        assert not unpaired.successful
        assert unpaired.reason == "ppf.damping has 2 values for 3 gains; allowed: one per mode"
        future = client.set_parameters_atomically([Parameter("gains", value=[0.001] * 3),
                                                   Parameter("damping", value=[0.2] * 3)])
        assert spin_for(ex, future.done, 20.0)
        three = future.result().result
        assert not three.successful and three.reason.startswith(
            "parameter gains has 3 values; allowed: 2, one per controlled mode"), three
        assert ppf.params.gains == start
        (ok,) = _set(ex, client, gains=[0.001, 0.002])
        assert ok.successful, ok.reason
        assert ppf.params.gains == (0.001, 0.002)
        assert list(ppf.controller.design.gains) != list(start)
        for n in (ppf, user):
            n.destroy_node()


@pytest.mark.timeout(300)
def test_a_change_during_a_run_is_recorded_in_the_bag(tmp_path: Path) -> None:
    """A lockstep pd run in separate processes; a user sets Kp once the PD is up. The
    bag carries the change on /flexarm/tuning, and the PD's log says so."""
    import rclpy
    from rclpy.context import Context

    from flexarm_ros.bag.reader import read_run
    from flexarm_ros.runs.domains import allocate_domain
    from flexarm_ros.runs.orchestrator import run
    from flexarm_ros.runs.request import RunRequest
    from flexarm_ros.runs.scenarios import load_scenario

    lease = allocate_domain()
    ctx = Context()
    rclpy.init(context=ctx, domain_id=lease.domain_id)
    user = Node("user", context=ctx)
    client = AsyncParameterClient(user, "/pd_node")
    ex = executor_for(ctx, user)
    results: list[Any] = []
    done = threading.Event()

    def tune() -> None:
        if spin_for(ex, client.services_are_ready, 120.0):
            future = client.set_parameters([Parameter("kp", value=70.0)])
            if spin_for(ex, future.done, 30.0):
                results.extend(future.result().results)
        done.set()

    tuner = threading.Thread(target=tune, daemon=True)
    tuner.start()
    try:
        result = run(RunRequest(load_scenario("pd"), PAPER_YAML, tmp_path, duration_s=20.0,
                                domain_id=lease.domain_id))
    finally:
        done.wait(timeout=150)
        tuner.join(timeout=10)
        user.destroy_node()
        ctx.try_shutdown()
        lease.release()
    assert result.status == 0, result.reason
    assert len(results) == 1 and results[0].successful, results
    changes = read_run(Path(result.bag)).tuning
    assert [text for _, text in changes] == ["pd_node: kp 55 -> 70"], changes
    log = (Path(result.bag) / "logs" / "pd_node.log").read_text()
    assert "tuned: kp 55 -> 70" in log


@pytest.mark.timeout(120)
def test_a_new_shaper_shapes_the_next_move_and_the_move_under_way_ends_with_the_old() -> None:
    """ZV, then ZVD set while the first 0.5 rad move is being shaped. Closed form: the
    first impulse of ZV is 1 / (1 + K), of ZVD 1 / (1 + K)^2, K = exp(-zeta pi /
    sqrt(1 - zeta^2)) (Singer and Seering); the second comes half a period later."""
    import math

    from std_msgs.msg import Float64

    from controllers.shaper_node import ShaperNode

    with ros_context() as (ctx, _):
        shaper = ShaperNode(context=ctx, parameter_overrides=[
            Parameter("lockstep", value=True), Parameter("name", value="zv")])
        probe = Probe(ctx, c.REFERENCE.name)
        user = Node("user", context=ctx)
        setpoint = user.create_publisher(Float64, c.SETPOINT.name, c.qos_profile(c.SENSOR))
        client = AsyncParameterClient(user, "/shaper_node")
        ex = executor_for(ctx, shaper, probe, user)
        zeta = shaper.shaper_params.design_zeta
        k_ = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
        half_period = shaper.reference.shaper.times[1]

        def reference_after(k: int) -> float:
            """Send hub state k; the reference for sample k + 1 [rad]."""
            probe.got.clear()
            probe.pubs[c.HUB_STATE.name].publish(joint_state(k * 1_000_000, ("hub",), (0.0,),
                                                             (0.0,), (0.0,)))
            assert spin_for(ex, lambda: any(m.header.stamp.nanosec == (k + 1) * 1_000_000
                                            or m.header.stamp.sec for m in probe.got), 20)
            return probe.got[-1].position[0]

        assert spin_for(ex, lambda: shaper.count_subscribers(c.REFERENCE.name) > 0, 20)
        assert spin_for(ex, lambda: probe.pubs[c.HUB_STATE.name].get_subscription_count(), 20)
        assert reference_after(0) == pytest.approx(0.5 / (1 + k_), abs=1e-12)
        (ok,) = _set(ex, client, name="zvd")
        assert ok.successful, ok.reason
        (res,) = _set(ex, client, name="zz")
        assert not res.successful and res.reason.startswith(
            "parameter name = 'zz' is not allowed; allowed: one of 'none', 'zv'"), res.reason
        (res,) = _set(ex, client, design_error=20.0)     # rclpy's range check, first
        assert not res.successful and "design_error out of range" in res.reason
        assert "Max: 10.0" in res.reason
        assert reference_after(100) == pytest.approx(0.5 / (1 + k_), abs=1e-12)  # still ZV
        rest = round(half_period * 1000) + 20
        assert reference_after(rest) == pytest.approx(0.5, abs=1e-12)
        assert shaper.shaper_params.name == "zvd"
        setpoint.publish(Float64(data=0.0))
        assert spin_for(ex, lambda: shaper.reference.target == 0.0, 20)
        first = reference_after(rest + 50)
        assert first == pytest.approx(0.5 - 0.5 / (1 + k_) ** 2, abs=1e-12)
        for n in (shaper, probe, user):
            n.destroy_node()
