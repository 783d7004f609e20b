"""Nodes of one process hand each other messages past Fast DDS (flexarm_ros.ros.handoff).

What Fast DDS would deliver, and only that, reaches the readers in this process, in
order and once; a reader in another participant gets every message through Fast DDS.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy
from rosutil import executor_for, ros_context, spin_for
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from flexarm_ros.ros import contract as c
from flexarm_ros.ros.cdr import encode_bool, encode_joint_state
from flexarm_ros.ros.handoff import Handoff
from flexarm_ros.runs.domains import allocate_domain

TOPIC = c.HUB_STATE.name
LOCKSTEP_READER = c.qos_profile(c.SENSOR, durable=True, keep_all=True)


def _samples(first: int, n: int) -> list[bytes]:
    return [encode_joint_state(k, (c.HUB_JOINT,), (k * 1e-3,), (0.0,), (0.0,))
            for k in range(first, first + n)]


def _pair(ctx: Context) -> tuple[Node, Node, object, list[bytes]]:
    writer, reader = Node("writer", context=ctx), Node("reader", context=ctx)
    pub = writer.create_publisher(JointState, TOPIC, c.qos_profile(c.SENSOR))
    got: list[bytes] = []
    reader.create_subscription(JointState, TOPIC, got.append, LOCKSTEP_READER, raw=True)
    return writer, reader, pub, got


@pytest.mark.timeout(60)
def test_a_reader_in_this_process_gets_the_published_bytes_themselves_in_order(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from rclpy.duration import Duration
    from rclpy.publisher import Publisher

    asked: list[object] = []
    dds_wait = Publisher.wait_for_all_acked
    monkeypatch.setattr(Publisher, "wait_for_all_acked",
                        lambda self, *a: asked.append(a) or dds_wait(self, *a))
    with ros_context() as (ctx, _):
        writer, reader, pub, got = _pair(ctx)
        ex = executor_for(ctx, writer, reader)
        assert spin_for(ex, lambda: pub.get_subscription_count() == 1, 10)
        handoff = Handoff(ex)
        assert handoff.take_over([writer, reader]) == [TOPIC]
        sent = _samples(0, 300)
        for data in sent:
            pub.publish(data)
        assert spin_for(ex, lambda: len(got) == len(sent), 10)
        assert got == sent
        # the very objects published: Fast DDS would have delivered copies
        assert all(g is s for g, s in zip(got, sent, strict=True))
        assert handoff.published == 0
        # the lockstep pacer's wait: nothing went to Fast DDS, so it does not ask it
        assert pub.wait_for_all_acked(Duration(seconds=1)) and asked == []
        ex.shutdown()


@pytest.mark.timeout(90)
def test_a_reader_elsewhere_gets_every_message_and_the_local_reader_none_twice() -> None:
    from rclpy.duration import Duration

    with ros_context() as (ctx, domain_id):
        writer, reader, pub, got = _pair(ctx)
        ex = executor_for(ctx, writer, reader)
        assert spin_for(ex, lambda: pub.get_subscription_count() == 1, 10)
        handoff = Handoff(ex)
        handoff.take_over([writer, reader])
        sent = _samples(0, 50)
        for data in sent:
            pub.publish(data)
        assert spin_for(ex, lambda: len(got) == 50, 10)

        other = Context()                      # another participant: another process
        rclpy.init(context=other, domain_id=domain_id)
        try:
            outside = Node("outside", context=other)
            seen: list[bytes] = []
            outside.create_subscription(JointState, TOPIC, seen.append,
                                        c.qos_profile(c.SENSOR, durable=False), raw=True)
            ex2 = executor_for(other, outside)
            assert spin_for(ex, lambda: pub.get_subscription_count() == 2, 20)
            middle = _samples(50, 50)
            for data in middle:
                pub.publish(data)
            assert spin_for(ex, lambda: len(got) == 100, 10)
            assert spin_for(ex2, lambda: len(seen) == 50, 10)
            assert seen == middle
            assert handoff.published == 50
            assert pub.wait_for_all_acked(Duration(seconds=5))   # asks Fast DDS: acked
            ex2.shutdown()
            outside.destroy_node()
        finally:
            other.try_shutdown()
        assert spin_for(ex, lambda: pub.get_subscription_count() == 1, 20)
        last = _samples(100, 50)
        for data in last:
            pub.publish(data)
        assert spin_for(ex, lambda: len(got) == 150, 10)
        spin_for(ex, lambda: False, 0.3)       # anything sent twice would come now
        assert got == sent + middle + last
        assert all(g is s for g, s in zip(got[100:], last, strict=True))
        assert handoff.published == 50
        ex.shutdown()


@pytest.mark.timeout(90)
def test_a_chain_counts_its_readers_once_a_drain_and_misses_none_that_joins() -> None:
    """A reader that publishes what it is handed (a lockstep sample's chain): its
    publisher counts its readers once a drain, not once a message, and a reader elsewhere
    that matches between two drains gets every message of the later one, none twice."""
    with ros_context() as (ctx, domain_id):
        writer, reader, pub, got = _pair(ctx)
        relay = Node("relay", context=ctx)
        second = relay.create_publisher(JointState, c.PZT_SENSOR_TOPIC.name,
                                        c.qos_profile(c.SENSOR))
        relay.create_subscription(JointState, TOPIC, lambda d: second.publish(d),
                                  LOCKSTEP_READER, raw=True)   # the publish taken over
        chain: list[bytes] = []
        reader.create_subscription(JointState, c.PZT_SENSOR_TOPIC.name, chain.append,
                                   LOCKSTEP_READER, raw=True)
        ex = executor_for(ctx, writer, reader, relay)
        assert spin_for(ex, lambda: pub.get_subscription_count() == 2
                        and second.get_subscription_count() == 1, 10)
        counted = [0]
        count = second.get_subscription_count

        def counting() -> int:
            counted[0] += 1
            return count()
        second.get_subscription_count = counting
        handoff = Handoff(ex)
        assert handoff.take_over([writer, reader, relay]) == sorted(
            [TOPIC, c.PZT_SENSOR_TOPIC.name])
        sent = _samples(0, 50)
        for data in sent:
            pub.publish(data)
        assert spin_for(ex, lambda: len(chain) == 50, 10)
        assert chain == sent and handoff.published == 0
        assert 1 <= counted[0] < len(sent)       # 50 messages, handed on in a drain or few

        other = Context()
        rclpy.init(context=other, domain_id=domain_id)
        try:
            outside = Node("outside", context=other)
            seen: list[bytes] = []
            outside.create_subscription(JointState, c.PZT_SENSOR_TOPIC.name, seen.append,
                                        c.qos_profile(c.SENSOR, durable=False), raw=True)
            ex2 = executor_for(other, outside)
            assert spin_for(ex, lambda: count() == 2, 20)
            later = _samples(50, 50)
            for data in later:
                pub.publish(data)
            assert spin_for(ex, lambda: len(chain) == 100, 10)
            assert spin_for(ex2, lambda: len(seen) == 50, 10)
            spin_for(ex, lambda: False, 0.3)   # anything sent twice would come now
            assert seen == later and chain == sent + later and got == sent + later
            assert handoff.published == 50
            ex2.shutdown()
            outside.destroy_node()
        finally:
            other.try_shutdown()
        ex.shutdown()


@pytest.mark.timeout(60)
def test_what_fast_dds_would_deliver_otherwise_is_left_to_it() -> None:
    with ros_context() as (ctx, _):
        writer, reader = Node("writer", context=ctx), Node("reader", context=ctx)
        latched = writer.create_publisher(Bool, c.ESTOP.name, c.qos_profile(c.LATCHED))
        reader.create_subscription(Bool, c.ESTOP.name, lambda _d: None,
                                   c.qos_profile(c.LATCHED), raw=True)
        typed = writer.create_publisher(JointState, TOPIC, c.qos_profile(c.SENSOR))
        reader.create_subscription(JointState, TOPIC, lambda _m: None, LOCKSTEP_READER)
        volatile = c.qos_profile(c.SENSOR, durable=False)
        never: list[bytes] = []
        offered = writer.create_publisher(JointState, c.PZT_SENSOR_TOPIC.name, volatile)
        reader.create_subscription(JointState, c.PZT_SENSOR_TOPIC.name, never.append,
                                   LOCKSTEP_READER, raw=True)   # asks more than is offered
        assert offered.qos_profile.durability == DurabilityPolicy.VOLATILE
        ex = executor_for(ctx, writer, reader)
        spin_for(ex, lambda: False, 0.5)
        handoff = Handoff(ex)
        assert handoff.take_over([writer, reader]) == []
        latched.publish(encode_bool(True))
        typed.publish(_samples(0, 1)[0])
        offered.publish(_samples(0, 1)[0])
        spin_for(ex, lambda: False, 0.5)
        assert never == []                      # incompatible QoS: Fast DDS delivers nothing
        ex.shutdown()


@pytest.mark.timeout(60)
def test_a_reader_that_raises_is_raised_by_check_and_the_process_goes_on() -> None:
    with ros_context() as (ctx, _):
        writer, reader = Node("writer", context=ctx), Node("reader", context=ctx)
        pub = writer.create_publisher(JointState, TOPIC, c.qos_profile(c.SENSOR))

        def broken(data: bytes) -> None:
            raise ValueError(f"cannot take {len(data)} bytes")
        reader.create_subscription(JointState, TOPIC, broken, LOCKSTEP_READER, raw=True)
        ex = executor_for(ctx, writer, reader)
        assert spin_for(ex, lambda: pub.get_subscription_count() == 1, 10)
        handoff = Handoff(ex)
        handoff.take_over([writer, reader])
        handoff.check()                          # nothing raised yet
        pub.publish(_samples(0, 1)[0])
        assert spin_for(ex, lambda: handoff.error is not None, 10)
        with pytest.raises(ValueError, match="cannot take"):
            handoff.check()
        ex.shutdown()


@pytest.mark.timeout(120)
def test_an_in_process_run_leaves_no_reader_on_its_domain(tmp_path: Path) -> None:
    """Its executor held the run's context, so the nodes' readers outlived the run in a
    process that goes on (`flexarm suite`, a user's orchestrator): matched, never taking.
    A later run on that domain found them, its samples went to Fast DDS, and their
    writers' waits for acknowledgements ran out (a 30 s scenario of `flexarm suite
    paper --in-process` took 528 s)."""
    from flexarm_ros.model.paths import default_config
    from flexarm_ros.runs.orchestrator import RunRequest, run
    from flexarm_ros.runs.scenarios import load_scenario

    with allocate_domain() as lease:
        result = run(RunRequest(load_scenario("pd_appf"), default_config(), tmp_path,
                                duration_s=0.5, in_process=True,
                                domain_id=lease.domain_id))
        assert result.status == 0, result.reason
        ctx = Context()
        rclpy.init(context=ctx, domain_id=lease.domain_id)
        try:
            probe = Node("probe", context=ctx)
            ex = executor_for(ctx, probe)
            spin_for(ex, lambda: False, 2.0)        # discovery: 250 ms announcements
            left = {t: probe.get_subscriptions_info_by_topic(t)
                    for t in (TOPIC, c.PZT_SENSOR_TOPIC.name, c.REFERENCE.name)}
            ex.shutdown()
        finally:
            ctx.try_shutdown()
    assert all(not infos for infos in left.values()), {
        t: [i.node_name for i in infos] for t, infos in left.items()}
