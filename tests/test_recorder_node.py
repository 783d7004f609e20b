"""The recorder node on its own: which time a message is logged at."""

from __future__ import annotations

from pathlib import Path

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from rosutil import executor_for, ros_context, spin_for
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from flexarm_ros.bag.recorder_node import RecorderNode
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.cdr import encode_bool, encode_clock, encode_joint_state

MS = 1_000_000


@pytest.mark.timeout(60)
def test_lockstep_logs_an_unstamped_message_at_the_latest_sample_time(
        tmp_path: Path) -> None:
    """In lockstep the plant sends /clock after the sample's data, so an unstamped Bool
    that answers hub state t_k is logged at t_k even before /clock t_k arrives; the
    shaper's reference, stamped a sample ahead, does not move that time, and neither
    does an older /clock."""
    bag = tmp_path / "bag"
    with ros_context() as (ctx, _):
        rec = RecorderNode(context=ctx, parameter_overrides=[
            Parameter("bag_dir", value=str(bag)), Parameter("lockstep", value=True),
            Parameter("drain_s", value=0.0)])
        src = Node("source", context=ctx)
        pubs = {t.name: src.create_publisher(m, t.name, c.qos_profile(t.qos))
                for t, m in ((c.HUB_STATE, JointState), (c.REFERENCE, JointState),
                             (c.CLOCK_TOPIC, Clock), (c.CONVERGED, Bool))}
        ex = executor_for(ctx, rec, src)
        assert spin_for(ex, lambda: all(p.get_subscription_count() > 0
                                        for p in pubs.values()), 20)
        sends = [(c.CLOCK_TOPIC.name, encode_clock(4 * MS)),
                 (c.HUB_STATE.name, encode_joint_state(5 * MS, ("hub",), (0.1,))),
                 (c.REFERENCE.name, encode_joint_state(6 * MS, ("hub",), (0.2,))),
                 (c.CONVERGED.name, encode_bool(True)),
                 (c.CLOCK_TOPIC.name, encode_clock(4 * MS)),
                 (c.CONVERGED.name, encode_bool(False))]
        for topic, data in sends:     # one at a time: the order of arrival is the test
            before = rec.writer.message_count
            pubs[topic].publish(data)
            assert spin_for(ex, lambda n=before: rec.writer.message_count > n, 10), topic
        rec.close()
        src.destroy_node()
        rec.destroy_node()
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        logged: dict[str, list[int]] = {}
        for conn, t, _ in reader.messages():
            logged.setdefault(conn.topic, []).append(t)
    assert logged == {c.CLOCK_TOPIC.name: [4 * MS, 4 * MS], c.HUB_STATE.name: [5 * MS],
                      c.REFERENCE.name: [6 * MS], c.CONVERGED.name: [5 * MS, 5 * MS]}


def test_a_driver_run_keeps_the_samples_stamped_between_start_and_finish(tmp_path) -> None:
    """A driver's clock 1000 s behind ours, a recorder running 1.5 s behind: what the
    recorder processes after ~/start but stamped before it is dropped, and what it
    processes after ~/finish but stamped before it is kept (the bag spans start..finish
    on the driver's clock, whatever the recorder's lag)."""
    import time

    from flexarm_ros.bag.reader import read_run
    from flexarm_ros.bag.recording import Recording
    from flexarm_ros.ros import contract as c
    from flexarm_ros.ros.cdr import encode_joint_state

    rec = Recording(tmp_path / "bag", 1 << 20, False, False)
    rec.started = False
    hub = rec.recorder(c.HUB_STATE)
    offset = 1000 * 10**9                           # the driver's clock is behind ours

    def sample(age_s: float) -> bytes:
        """A hub sample the driver stamped ``age_s`` ago (on its clock)."""
        ns = time.time_ns() - offset - round(age_s * 1e9)
        return encode_joint_state(ns, ("hub",), (0.0,), (0.0,), (0.0,))

    hub(sample(0.001))                              # fresh: the least delay seen, 1 ms
    rec.open_window()
    for k in range(15):                             # the backlog: 1.5-0.1 s before start
        hub(sample(1.5 - 0.1 * k))
    time.sleep(0.4)
    for _ in range(5):
        hub(sample(0.0))                            # after the start: kept
    rec.close_window()
    for _ in range(3):
        hub(sample(0.2))                            # stamped after the start and before
                                                    # the finish, processed late: kept
    time.sleep(0.01)
    for _ in range(4):
        hub(sample(-0.5))                           # stamped after it: dropped
    rec.close()
    assert read_run(tmp_path / "bag").counts[c.HUB_STATE.name] == 5 + 3


def test_a_window_of_set_length_keeps_nothing_stamped_after_it(tmp_path) -> None:
    """``window_s``: a driver's run of a set duration keeps what is stamped within that
    long of ~/start, however late ~/finish comes; a ~/finish before the window's end
    still ends it there."""
    import time

    from flexarm_ros.bag.reader import read_run
    from flexarm_ros.bag.recording import Recording
    from flexarm_ros.ros import contract as c
    from flexarm_ros.ros.cdr import encode_joint_state

    def sample(ahead_s: float) -> bytes:
        ns = time.time_ns() + round(ahead_s * 1e9)
        return encode_joint_state(ns, ("hub",), (0.0,), (0.0,), (0.0,))

    def run(length_s: float, finish_after_s: float | None) -> int:
        bag = tmp_path / f"bag{length_s}-{finish_after_s}"
        rec = Recording(bag, 1 << 20, False, False)
        rec.started = False
        hub = rec.recorder(c.HUB_STATE)
        hub(sample(0.0))                        # the least delay seen: about none
        rec.open_window(length_s)
        for k in range(10):                     # stamped 0.0-0.9 s after the start
            hub(sample(0.1 * k + 0.001))
        if finish_after_s is not None:
            time.sleep(finish_after_s)
            rec.close_window()
        for _ in range(3):
            hub(sample(0.02))                   # stamped just after the finish (if any)
        rec.close()
        return read_run(bag).counts.get(c.HUB_STATE.name, 0)

    assert run(0.45, None) == 5 + 3             # 0.0-0.4 s, and the three at 0.02 s
    assert run(0.0, None) == 10 + 3             # no length: everything after the start
    assert run(5.0, 0.2) == 10                  # an early finish ends it 0.2 s in: the
                                                # three stamped after it are dropped


def test_a_driver_runs_duration_counts_from_the_recorders_answer(monkeypatch) -> None:
    """The recorder's window opens before its ~/start answers; the run's duration must
    count from that answer, however long it took (1.55 s once: the run then ended
    before the window was full, 28.45 s of 30 recorded), and the other nodes' starts
    must not move it."""
    from types import SimpleNamespace

    from flexarm_ros.runs import support

    clock = [100.0]
    delays = {"/recorder_node/start": 1.55, "/shaper_node/start": 0.7,
              "/excitation_node/start": 0.4}
    asked: list[str] = []

    def call_service(node: object, spin_once: object, name: str) -> str:
        asked.append(name)
        clock[0] += delays[name]
        return "ok"

    monkeypatch.setattr(support, "wait_hearing", lambda *a: None)
    monkeypatch.setattr(support, "call_service", call_service)
    monkeypatch.setattr(support.time, "monotonic", lambda: clock[0])
    nodes = [SimpleNamespace(name=n) for n in ("shaper_node", "excitation_node",
                                                "recorder_node", "pd_node")]
    begun = support.start_external(None, lambda: None, nodes)    # type: ignore[arg-type]
    assert asked[0] == "/recorder_node/start"
    assert begun == pytest.approx(101.55)


@pytest.mark.timeout(60)
def test_start_and_finish_asked_twice_change_nothing(tmp_path: Path) -> None:
    """The orchestrator asks ``~/start`` and ``~/finish`` again when an answer is lost: a
    second request leaves the recording window where the first opened and closed it, and
    the drain's quiet time running from the first."""
    import time

    with ros_context() as (ctx, _):
        rec = RecorderNode(context=ctx, parameter_overrides=[
            Parameter("bag_dir", value=str(tmp_path / "bag")),
            Parameter("lockstep", value=False), Parameter("wait_start", value=True),
            Parameter("drain_s", value=60.0)])
        src = Node("driver", context=ctx)
        pubs = [src.create_publisher(JointState, t.name, c.qos_profile(t.qos))
                for t in (c.HUB_STATE, c.PZT_SENSOR_TOPIC)]
        ex = executor_for(ctx, rec, src)
        assert spin_for(ex, lambda: all(p.get_subscription_count() > 0 for p in pubs), 20)
        rec._start()
        opened = rec.recording._window
        time.sleep(0.05)
        assert rec._start() == "recording" and rec.recording._window == opened
        rec.request_finish()
        closed, quiet_from = rec.recording._window, rec.recording.last_message
        assert closed is not None and opened is not None
        assert closed[0] == opened[0] and closed[1] < 2**63 - 1
        time.sleep(0.05)
        rec.request_finish()
        assert rec.recording._window == closed and rec.recording.last_message == quiet_from
        rec.close()
        src.destroy_node()


def _lockstep_sample(rec, k: int, skip: tuple[str, ...] = ()) -> None:
    """Sample ``k`` (1 ms apart) as a lockstep graph sends it to the recorder: the plant's
    three topics, the reference one sample ahead, both commands and the estimates,
    less the topics in ``skip``."""
    ns = k * MS
    sends = [(c.HUB_STATE, encode_joint_state(ns, ("hub",), (0.0,), (0.0,), (0.0,))),
             (c.PZT_SENSOR_TOPIC, encode_joint_state(ns, ("pzt",), effort=(0.1,))),
             (c.CLOCK_TOPIC, encode_clock(ns)),
             (c.REFERENCE, encode_joint_state(ns + MS, ("hub",), (0.2,), (0.0,))),
             (c.TORQUE_COMMAND, encode_joint_state(ns, ("hub",), effort=(1.0,))),
             (c.ACTUATOR_COMMAND, encode_joint_state(ns, ("pzt",), effort=(2.0,))),
             (c.ESTIMATES, encode_joint_state(ns, ("mode_1", "converged"), (1.7, 0.0)))]
    for topic, data in sends:
        if topic.name not in skip:
            rec.recorder(topic)(data)


def _drained_within(rec, drain_s: float, wait_s: float) -> bool:
    """Poll ``rec``'s drain for ``wait_s`` (every 10 ms): whether it closed."""
    import time

    end = time.monotonic() + wait_s
    while time.monotonic() < end and not rec.closed:
        rec.poll(drain_s)
        time.sleep(0.01)
    return rec.closed


@pytest.mark.timeout(60)
def test_a_lockstep_drain_ends_once_the_last_samples_messages_are_all_in(
        tmp_path: Path) -> None:
    """A complete lockstep bag (every stamped topic up to the last sample, the reference
    a sample beyond it) closes after COMPLETE_QUIET_S of quiet, not after drain_s; one
    that still waits for the estimator's last estimate, or for the shaper's reference
    ahead of the last sample, keeps its drain_s; and an estimate that comes late, within
    the drain, is in the bag."""
    from flexarm_ros.bag.reader import read_run
    from flexarm_ros.bag.recording import COMPLETE_QUIET_S, Recording

    assert COMPLETE_QUIET_S < 0.3
    rec = Recording(tmp_path / "late", 1 << 20, True, False)
    for k in range(5):
        _lockstep_sample(rec, k, skip=(c.ESTIMATES.name,) if k == 4 else ())
    assert not rec.complete()
    rec.finish(window=False)
    assert not _drained_within(rec, 60.0, 0.5)  # 10 times the quiet: it waits on
    rec.recorder(c.ESTIMATES)(encode_joint_state(4 * MS, ("mode_1", "converged"), (1.7, 0.0)))
    assert rec.complete()
    assert _drained_within(rec, 60.0, 5.0)
    assert read_run(tmp_path / "late").counts[c.ESTIMATES.name] == 5

    ahead = Recording(tmp_path / "ahead", 1 << 20, True, False)
    for k in range(5):
        _lockstep_sample(ahead, k, skip=(c.REFERENCE.name,) if k == 4 else ())
    assert not ahead.complete()             # the reference stamped 4 ms is not ahead of 4 ms
    ahead.finish(window=False)
    assert not _drained_within(ahead, 60.0, 0.5)
    ahead.close()

    done = Recording(tmp_path / "done", 1 << 20, True, False)
    for k in range(5):
        _lockstep_sample(done, k)
    assert done.complete()
    done.finish(window=False)
    assert _drained_within(done, 60.0, 5.0)
    assert set(read_run(tmp_path / "done").counts.values()) == {5}


@pytest.mark.timeout(60)
def test_outside_lockstep_a_drain_keeps_its_quiet_time(tmp_path: Path) -> None:
    """A driver's recording (wall time) has no last sample: its drain ends only after
    drain_s of quiet, however complete its topics look."""
    from flexarm_ros.bag.recording import Recording

    rec = Recording(tmp_path / "wall", 1 << 20, False, False)
    for k in range(1, 5):
        _lockstep_sample(rec, k)
    assert not rec.complete()
    rec.finish(window=False)
    assert not _drained_within(rec, 60.0, 0.5)
    assert _drained_within(rec, 0.2, 5.0)
