"""Lockstep nodes hold their first publication until the run's subscribers have matched.

Fast DDS sometimes drops the first samples on the way to a reader that matches after
they went out (eProsima/Fast-DDS#3822), so a lockstep node must not rely on that path.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from rosutil import executor_for, ros_context, spin_for
from std_msgs.msg import Int32

from flexarm_ros.model.schema import ConfigError
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.gate import MatchGate, parse_expected
from flexarm_ros.runs.graph import compose, expected_subscribers
from plant_node.plant_node import PlantNode

ADAPTIVE = ["plant_node", "shaper_node", "pd_node", "rls_node", "ppf_node", "recorder_node"]


def test_the_expected_counts_are_the_contracts_subscribers() -> None:
    # Counted by hand from the README's contract: the hub state goes to the shaper,
    # the PD, the RLS and the recorder; the sensor voltage to the RLS, the PPF and the
    # recorder; /clock to the recorder; each command to the plant and the recorder.
    assert expected_subscribers("plant_node", ADAPTIVE) == (
        "/flexarm/hub/state=4,/flexarm/pzt/sensor=3,/clock=1")
    assert expected_subscribers("pd_node", ADAPTIVE) == "/flexarm/hub/torque_command=2"
    assert expected_subscribers("rls_node", ADAPTIVE) == "/flexarm/rls/estimates=2"
    pd_only = ["plant_node", "shaper_node", "pd_node", "recorder_node"]
    assert expected_subscribers("plant_node", pd_only) == (
        "/flexarm/hub/state=3,/flexarm/pzt/sensor=1,/clock=1")


def test_only_lockstep_runs_wait_and_the_recorder_never_does(tmp_path: Path) -> None:
    def params(realtime: bool) -> dict[str, object]:
        nodes = compose(tmp_path / "c.yaml", tmp_path, True, 1.0, 1000.0, realtime,
                        tmp_path / "s.json")
        return {n.name: n.params.get("expect_subscribers") for n in nodes}

    lockstep = params(False)
    # its readers: the plant, the estimator (which reads the command it must cancel), the recorder
    assert lockstep["ppf_node"] == "/flexarm/pzt/actuator_command=3"
    assert lockstep["recorder_node"] is None
    assert set(params(True).values()) == {None}


@pytest.mark.parametrize("text, bad", [
    ("/clock", "'/clock'"), ("/clock=x", "'/clock=x'"), ("/other=1", "'/other=1'"),
    ("/clock=-1", "'/clock=-1'")])
def test_a_bad_entry_is_named_with_what_is_allowed(text: str, bad: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_expected(text, ["/clock", "/flexarm/hub/state"])
    msg = str(err.value)
    assert "\n" not in msg
    assert f"parameter expect_subscribers: {bad} is not TOPIC=N" in msg
    assert "/clock, /flexarm/hub/state" in msg


def test_entries_parse_and_blank_means_no_wait() -> None:
    assert parse_expected("/a=2, /b=0,", ["/a", "/b"]) == {"/a": 2, "/b": 0}
    assert parse_expected("", ["/a"]) == {}


def _late_subscriber(domain_id: int, topic: str, msg_type: type, delay_s: float,
                     got: list, stop: threading.Event) -> None:
    """In its own participant, subscribe after ``delay_s`` and collect what arrives."""
    time.sleep(delay_s)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = Node("late_reader", context=ctx)
    node.create_subscription(msg_type, topic, got.append,
                             c.qos_profile(c.SENSOR, durable=True, keep_all=True))
    ex = executor_for(ctx, node)
    while not stop.is_set():
        ex.spin_once(timeout_sec=0.02)
    node.destroy_node()
    ctx.try_shutdown()


@pytest.mark.timeout(60)
def test_the_gate_waits_for_a_subscriber_in_another_participant() -> None:
    got: list = []
    stop = threading.Event()
    with ros_context() as (ctx, domain):
        node = Node("writer", context=ctx)
        pub = node.create_publisher(Int32, "/gate_test", c.qos_profile(c.SENSOR))
        gate = MatchGate(node, "/gate_test=1", [pub], timeout_s=20.0)
        reader = threading.Thread(target=_late_subscriber,
                                  args=(domain, "/gate_test", Int32, 0.5, got, stop))
        reader.start()
        try:
            t0 = time.monotonic()
            gate.wait()
            waited = time.monotonic() - t0
            assert pub.get_subscription_count() == 1
            assert 0.4 < waited < 15.0
            t1 = time.monotonic()
            gate.wait()                       # once open, it stays open
            assert time.monotonic() - t1 < 0.05
            pub.publish(Int32(data=7))
            deadline = time.monotonic() + 10.0
            while not got and time.monotonic() < deadline:
                time.sleep(0.01)
            assert [m.data for m in got] == [7]
        finally:
            stop.set()
            reader.join(timeout=10)
            node.destroy_node()


@pytest.mark.timeout(60)
def test_the_gate_warns_and_goes_on_when_nobody_comes(capfd: pytest.CaptureFixture) -> None:
    with ros_context() as (ctx, _):
        node = Node("lonely_writer", context=ctx)
        pub = node.create_publisher(Int32, "/nobody_listens", c.qos_profile(c.SENSOR))
        gate = MatchGate(node, "/nobody_listens=2", [pub], timeout_s=0.3)
        t0 = time.monotonic()
        gate.wait()
        assert 0.3 <= time.monotonic() - t0 < 5.0
        node.destroy_node()
    err = capfd.readouterr().err
    assert "publishing without all subscribers: /nobody_listens matched 0 of 2" in err


@pytest.mark.timeout(60)
def test_the_lockstep_plant_sends_its_first_sample_only_once_matched() -> None:
    got: list = []
    stop = threading.Event()
    with ros_context() as (ctx, domain):
        plant = PlantNode(context=ctx, parameter_overrides=[
            Parameter("inputs", value=["torque"]), Parameter("autostart", value=False),
            Parameter("expect_subscribers", value="/clock=1")])
        reader = threading.Thread(target=_late_subscriber,
                                  args=(domain, c.CLOCK_TOPIC.name, Clock, 0.5, got, stop))
        reader.start()
        try:
            t0 = time.monotonic()
            plant.start()
            assert time.monotonic() - t0 > 0.4
            ex = executor_for(ctx, plant)
            assert spin_for(ex, lambda: bool(got), 10.0)
            assert got[0].clock.sec == 0 and got[0].clock.nanosec == 0
        finally:
            stop.set()
            reader.join(timeout=10)
            plant.destroy_node()


def _late_publishers(domain_id: int, delay_s: float, stop: threading.Event) -> None:
    """In its own participant, after ``delay_s``, publishers of the plant's outputs (a
    driver that comes up late)."""
    time.sleep(delay_s)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = Node("late_driver", context=ctx)
    for topic in (c.HUB_STATE, c.PZT_SENSOR_TOPIC):
        node.create_publisher(c.message_class(topic.type_name), topic.name,
                              c.qos_profile(topic.qos))
    stop.wait(30)
    node.destroy_node()
    ctx.try_shutdown()


@pytest.mark.timeout(90)
def test_ready_answers_once_the_plants_side_has_matched_and_runs_wait_for_it() -> None:
    from std_srvs.srv import Trigger

    from controllers.rls_node import RlsNode
    from flexarm_ros.runs.graph import node_spec
    from flexarm_ros.runs.support import RunError, call_service, wait_hearing

    stop = threading.Event()
    with ros_context() as (ctx, domain):
        rls = RlsNode(context=ctx)
        asker = Node("asker", context=ctx)
        ex = executor_for(ctx, rls, asker)

        def spin_once() -> None:
            ex.spin_once(timeout_sec=0.02)

        nodes = [node_spec(n, {}) for n in ("rls_node", "recorder_node")]
        driver = threading.Thread(target=_late_publishers, args=(domain, 1.0, stop))
        try:
            answer = call_service(asker, spin_once, "/rls_node/ready")
            assert isinstance(answer, Trigger.Response) and not answer.success
            # the RLS takes both of the plant's outputs; nothing publishes them yet
            assert answer.message == ("no publisher has matched yet on "
                                      "/flexarm/hub/state, /flexarm/pzt/sensor")
            t0 = time.monotonic()
            with pytest.raises(RunError) as err:
                wait_hearing(asker, spin_once, nodes, timeout_s=0.3)
            assert 0.3 <= time.monotonic() - t0 < 5.0
            assert str(err.value) == ("rls_node has not heard the plant's side in 0.3 s: no "
                                      "publisher has matched yet on /flexarm/hub/state, "
                                      "/flexarm/pzt/sensor")
            driver.start()
            t1 = time.monotonic()
            wait_hearing(asker, spin_once, nodes, timeout_s=20.0)
            assert time.monotonic() - t1 >= 0.9          # it waited for the late driver
            assert call_service(asker, spin_once, "/rls_node/ready").success
            assert all(s.get_publisher_count() == 1 for s in rls.subscriptions
                       if s.topic_name in (c.HUB_STATE.name, c.PZT_SENSOR_TOPIC.name))
        finally:
            stop.set()
            if driver.is_alive():
                driver.join(timeout=10)
            ex.shutdown()
            for n in (rls, asker):
                n.destroy_node()


class _LosesFirstReply:
    """A ``~/ready`` client whose first request never gets its answer (the service's
    reply writer had not matched this client yet), as seen against a driver."""

    def __init__(self) -> None:
        self.sent = 0
        self.dropped: list = []

    def service_is_ready(self) -> bool:
        return True

    def call_async(self, _request: object) -> object:
        from rclpy.task import Future
        from std_srvs.srv import Trigger

        self.sent += 1
        future = Future()
        if self.sent > 1:
            future.set_result(Trigger.Response(success=True, message="heard"))
        return future

    def remove_pending_request(self, future: object) -> None:
        self.dropped.append(future)


class _Clients:
    def __init__(self) -> None:
        self.made: dict[str, _LosesFirstReply] = {}

    def create_client(self, _type: object, name: str) -> _LosesFirstReply:
        return self.made.setdefault(name, _LosesFirstReply())

    def destroy_client(self, _client: object) -> None:
        pass


def test_a_ready_query_whose_answer_is_lost_is_asked_again() -> None:
    from flexarm_ros.runs.graph import node_spec
    from flexarm_ros.runs.support import RESEND_S, wait_hearing

    node = _Clients()
    t0 = time.monotonic()
    wait_hearing(node, lambda: time.sleep(0.005), [node_spec("pd_node", {})], timeout_s=5.0)
    waited = time.monotonic() - t0
    client = node.made["/pd_node/ready"]
    assert client.sent == 2 and len(client.dropped) == 1     # asked again, once
    assert RESEND_S <= waited < RESEND_S + 2.0


def test_a_start_whose_answer_is_lost_is_asked_again() -> None:
    """``~/start`` and ``~/finish`` are idempotent (test_recorder_node,
    test_controller_nodes), so call_service asks again, as for a query."""
    from flexarm_ros.runs.support import RESEND_S, call_service

    node = _Clients()
    t0 = time.monotonic()
    answer = call_service(node, lambda: time.sleep(0.005), "/plant_node/start", timeout_s=3.0)
    waited = time.monotonic() - t0
    client = node.made["/plant_node/start"]
    assert answer.success and client.sent == 2 and len(client.dropped) == 1
    assert RESEND_S <= waited < RESEND_S + 2.0


class _Writer:
    """A publisher's acknowledgement wait, recorded; ``acked`` says how it ends."""

    def __init__(self, acked: bool) -> None:
        self.topic_name, self.acked, self.waits = "/t", acked, []

    def wait_for_all_acked(self, timeout: object) -> bool:
        self.waits.append(timeout.nanoseconds)   # type: ignore[attr-defined]
        return self.acked


class _Logger:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def warning(self, line: str) -> None:
        self.lines.append(line)


def test_the_ack_pacer_waits_every_nth_message_in_lockstep_only() -> None:
    """Every 500th message (half of the 1000-sample history) each writer waits up to
    1 s for its readers: a held reader has the writers wait 2 s in all before the
    history would overwrite what it has not acknowledged. A wait that times out is said
    once; in realtime none waits."""
    from types import SimpleNamespace

    from flexarm_ros.ros.pacing import ACK_EVERY, ACK_WAIT_S, AckPacer

    assert ACK_EVERY == c.HISTORY_DEPTH // 2 == 500
    assert c.HISTORY_DEPTH // ACK_EVERY * ACK_WAIT_S == 2.0
    log = _Logger()
    node = SimpleNamespace(get_logger=lambda: log)
    fine, held = _Writer(True), _Writer(False)
    pacer = AckPacer(node, [fine, held], enabled=True)
    for _ in range(3 * ACK_EVERY - 1):
        pacer.sent()
    assert fine.waits == held.waits == [1_000_000_000] * 2
    pacer.sent()
    assert len(held.waits) == 3
    assert len(log.lines) == 1 and "/t" in log.lines[0] and "1 s" in log.lines[0]
    off = _Writer(True)
    realtime = AckPacer(node, [off], enabled=False)
    for _ in range(3 * ACK_EVERY):
        realtime.sent()
    assert off.waits == []


def test_the_graph_wait_destroys_the_start_client_it_made(tmp_path: Path) -> None:
    """``wait_for_graph`` without a start client makes one for the wait: it must not stay
    on the orchestrator's node after the wait (whether it ended or, as here, timed out
    with no plant on the domain); a client handed in is the caller's and stays."""
    from std_srvs.srv import Trigger

    from flexarm_ros.runs.support import RunError, wait_for_graph

    nodes = compose(tmp_path / "c.yaml", tmp_path, False, 1.0, 1000.0, False,
                    tmp_path / "s.json")
    with ros_context() as (ctx, _):
        node = Node("waiter", context=ctx)
        ex = executor_for(ctx, node)
        with pytest.raises(RunError, match="discovery did not complete"):
            wait_for_graph(node, lambda: ex.spin_once(timeout_sec=0.01), nodes, False, 0.3,
                           lambda: None)
        assert list(node.clients) == []
        kept = node.create_client(Trigger, "/plant_node/start")
        with pytest.raises(RunError):
            wait_for_graph(node, lambda: ex.spin_once(timeout_sec=0.01), nodes, False, 0.3,
                           lambda: None, start_client=kept)
        assert list(node.clients) == [kept]
