"""`flexarm replay`: a recorded run fed back into fresh nodes reproduces what they did.

The truths are the bag's own recorded estimates and stamps (written by the run's
rls_node and plant), read with the project's reader, against what a fresh node sends
back when it is fed the replay.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rosutil import executor_for, ros_context, spin_for

from flexarm_ros.bag.reader import read_run
from flexarm_ros.model.paths import default_config
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.cdr import decode_clock
from flexarm_ros.ros.inputs import subscribe_joint_states
from flexarm_ros.runs.orchestrator import RunRequest, child_env, run
from flexarm_ros.runs.scenarios import load_scenario

SECONDS = 2.0       # zv_p50_is_appf: the flag rises at ~1.17 s


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    r = run(RunRequest(load_scenario("zv_p50_is_appf"), default_config(),
                       tmp_path_factory.mktemp("bags"), duration_s=SECONDS, in_process=True))
    assert r.status == 0, r.reason
    return Path(r.bag)


class _Log:
    def reject(self, *_: object) -> None:
        raise AssertionError("a malformed message")


@pytest.fixture
def ros() -> Iterator[tuple[Context, int]]:
    with ros_context() as pair:
        yield pair


def _replay(domain: int, bag: Path, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "flexarm_ros", "replay", str(bag), *args],
                            env=child_env(domain), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("timing", [["--fast"], ["--rate", "1"]], ids=["fast", "timed"])
def test_a_fresh_estimator_reproduces_the_recorded_estimates_and_flag(
        bag: Path, ros: tuple[Context, int], timing: list[str]) -> None:
    """The README's analysis path: rls_node on its own (lockstep:=true: keep every sample),
    fed the hub state and sensor voltage by `flexarm replay`."""
    ctx, domain = ros
    recorded = read_run(bag).series[c.ESTIMATES.name]
    rls = subprocess.Popen([sys.executable, "-m", "flexarm_ros.runs.launch",
                            "controllers.rls_node", "--ros-args", "-p", "lockstep:=true"],
                           env=child_env(domain), stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
    try:
        listener = Node("listener", context=ctx)
        got: dict[int, tuple[float, ...]] = {}
        subscribe_joint_states(listener, c.ESTIMATES.name,
                               lambda m: got.__setitem__(m.ns, m.position),
                               c.qos_profile(c.SENSOR, keep_all=True), _Log(), "est")
        ex = executor_for(ctx, listener)
        assert spin_for(ex, lambda: listener.count_publishers(c.ESTIMATES.name) > 0, 60)
        player = _replay(domain, bag, *timing, "--topics", c.HUB_STATE.name,
                         c.PZT_SENSOR_TOPIC.name)
        n = recorded.t.size
        assert spin_for(ex, lambda: len(got) >= n, 150), f"{len(got)} of {n} estimates"
        out, err = player.communicate(timeout=60)
        assert player.returncode == 0, err
        assert "warning" not in err, err
        assert f"replayed {2 * n} messages" in out
        listener.destroy_node()
    finally:
        rls.terminate()
        rls.wait(timeout=20)
    stamps = sorted(got)
    assert stamps == [round(t * 1e9) for t in recorded.t]
    values = np.array([got[s] for s in stamps])
    np.testing.assert_allclose(values[:, 0], recorded.get("mode_1/position"), atol=1e-12)
    np.testing.assert_allclose(values[:, 1], recorded.get("mode_2/position"), atol=1e-12)
    flag = recorded.get("converged/position")
    assert flag.max() == 1.0
    assert int(np.argmax(values[:, 2] == 1.0)) == int(np.argmax(flag == 1.0))  # the sample
    np.testing.assert_array_equal(values[:, 2], flag)


_HELD_READER = """
import json, sys, time
import rclpy
from rclpy.node import Node
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.cdr import decode_joint_state
from flexarm_ros.ros.spin import make_executor
n, got = int(sys.argv[1]), {}
rclpy.init()
node = Node("held_reader")
node.create_subscription(c.message_class(c.ESTIMATES.type_name), c.ESTIMATES.name,
                         lambda raw: got.setdefault(decode_joint_state(raw).ns, raw.hex()),
                         c.qos_profile(c.SENSOR, keep_all=True), raw=True)
ex = make_executor()
ex.add_node(node)
deadline = time.monotonic() + 60
while node.count_publishers(c.ESTIMATES.name) == 0:
    if time.monotonic() > deadline:
        sys.exit("no estimator matched in 60 s")
    ex.spin_once(timeout_sec=0.02)
time.sleep(0.5)                     # the estimator's writer has matched this reader too
print("ready", flush=True)
deadline = time.monotonic() + 60
while len(got) < n and time.monotonic() < deadline:
    ex.spin_once(timeout_sec=0.02)
print(json.dumps(got))
"""


@pytest.mark.timeout(300)
def test_a_reader_held_during_a_fast_replay_loses_no_estimate(
        bag: Path, ros: tuple[Context, int]) -> None:
    """The estimator's reader is a process of its own, stopped (SIGSTOP) from before the
    replay starts until 0.5 s after it ended: the estimator waits for it
    (:class:`~flexarm_ros.ros.pacing.AckPacer`) and it gets every estimate, the recorded
    bytes' values. Without the wait it got 1507 of the 2000 (twice): the writer's
    keep-last history of 1000 had overwritten the rest."""
    from flexarm_ros.ros.cdr import decode_joint_state

    _, domain = ros
    recorded = read_run(bag).series[c.ESTIMATES.name]
    n = recorded.t.size
    env = child_env(domain)
    rls = subprocess.Popen([sys.executable, "-m", "flexarm_ros.runs.launch",
                            "controllers.rls_node", "--ros-args", "-p", "lockstep:=true"],
                           env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                           text=True)
    reader = subprocess.Popen([sys.executable, "-c", _HELD_READER, str(n)], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert reader.stdout.readline().strip() == "ready", reader.stderr.read()[-2000:]
        reader.send_signal(signal.SIGSTOP)
        try:
            player = _replay(domain, bag, "--fast", "--topics", c.HUB_STATE.name,
                             c.PZT_SENSOR_TOPIC.name)
            out, err = player.communicate(timeout=120)
            time.sleep(0.5)
        finally:
            reader.send_signal(signal.SIGCONT)
        assert player.returncode == 0, err
        assert f"replayed {2 * n} messages" in out
        got, _ = reader.communicate(timeout=120)
    finally:
        for proc in (reader, rls):
            if proc.poll() is None:
                proc.terminate()
                proc.wait(timeout=20)
    estimates = {int(ns): decode_joint_state(bytes.fromhex(raw))
                 for ns, raw in json.loads(got).items()}
    assert len(estimates) == n, f"{len(estimates)} of {n} estimates"
    stamps = sorted(estimates)
    assert stamps == [round(t * 1e9) for t in recorded.t]
    np.testing.assert_allclose([estimates[s].position[0] for s in stamps],
                               recorded.get("mode_1/position"), atol=1e-12)
    np.testing.assert_array_equal([estimates[s].position[2] for s in stamps],
                                  recorded.get("converged/position"))


@pytest.mark.timeout(200)
def test_part_of_the_bag_with_its_clock(bag: Path, ros: tuple[Context, int]) -> None:
    """--start/--end cut the bag on its log times (simulated time t_k = k ms here); /clock
    comes from those times, and a use_sim_time node's clock follows it."""
    ctx, domain = ros
    node = Node("sim_time_reader", context=ctx,
                parameter_overrides=[rclpy.parameter.Parameter("use_sim_time", value=True)])
    hub: list[int] = []
    clock: list[int] = []
    subscribe_joint_states(node, c.HUB_STATE.name, lambda m: hub.append(m.ns),
                           c.qos_profile(c.SENSOR, keep_all=True), _Log(), "hub")
    node.create_subscription(c.message_class(c.CLOCK_TOPIC.type_name), c.CLOCK_TOPIC.name,
                             lambda raw: clock.append(decode_clock(raw)),
                             c.qos_profile(c.CLOCK, keep_all=True), raw=True)
    ex = executor_for(ctx, node)
    player = _replay(domain, bag, "--fast", "--start", "0.5", "--end", "1.0",
                     "--topics", c.HUB_STATE.name, c.PZT_SENSOR_TOPIC.name)
    want = [k * 1_000_000 for k in range(500, 1001)]
    assert spin_for(ex, lambda: len(hub) >= len(want) and len(clock) >= len(want), 120), (
        f"{len(hub)} hub states, {len(clock)} clocks of {len(want)}")
    out, err = player.communicate(timeout=60)
    assert player.returncode == 0, err
    assert hub == want
    assert clock == want
    assert spin_for(ex, lambda: node.get_clock().now().nanoseconds == want[-1], 10)
    assert f"replayed {2 * len(want)} messages, {len(want)} /clock" in out
    node.destroy_node()


@pytest.mark.timeout(200)
def test_missing_and_late_readers_are_warned_about(bag: Path, ros: tuple[Context, int]
                                                    ) -> None:
    ctx, domain = ros
    player = _replay(domain, bag, "--rate", "0.5", "--wait", "0", "--topics",
                     c.HUB_STATE.name, c.PZT_SENSOR_TOPIC.name)      # 4 s of playing
    late = Node("late_reader", context=ctx)
    hub: list[int] = []
    sensor: list[int] = []
    ex = executor_for(ctx, late)
    # the sensor's reader is there from the start; the hub's joins once the sensor's
    # samples show the replay 0.3 s in (a wait on the wall clock raced a loaded machine)
    subscribe_joint_states(late, c.PZT_SENSOR_TOPIC.name, lambda m: sensor.append(m.ns),
                           c.qos_profile(c.SENSOR, durable=False), _Log(), "sensor")
    assert spin_for(ex, lambda: bool(sensor) and sensor[-1] > 300_000_000, 120)
    subscribe_joint_states(late, c.HUB_STATE.name, lambda m: hub.append(m.ns),
                           c.qos_profile(c.SENSOR, durable=False), _Log(), "hub")
    assert spin_for(ex, lambda: player.poll() is not None, 120)
    _, err = player.communicate(timeout=30)
    assert player.returncode == 0, err
    lines = [ln for ln in err.splitlines() if ln.startswith("warning: ")]
    assert f"warning: {c.HUB_STATE.name}: no reader when the replay began" in lines
    # named once for the hub's topic (the sensor's reader, there from the start, may
    # still have matched after the replay began on a loaded machine)
    joined = [ln for ln in lines if "joined" in ln and c.HUB_STATE.name in ln]
    assert len(joined) == 1, lines
    assert "late_reader" in joined[0]
    assert hub and hub[0] > 300_000_000     # it missed the first 0.3 s at least
    late.destroy_node()


@pytest.mark.timeout(60)
@pytest.mark.parametrize("args, message", [
    (["--start", "-1"], "--start -1; allowed: a finite number >= 0 s"),
    (["--start", "1", "--end", "0.5"], "--end 0.5; allowed: a finite number > --start (1 s)"),
    (["--start", "99"], "--start 99 s is past the bag's end (2.000 s)"),
    (["--rate", "inf"], "--rate inf; allowed: a finite number > 0"),
], ids=["negative-start", "end-before-start", "start-past-end", "infinite-rate"])
def test_bad_replay_options_are_one_line_and_exit_2(bag: Path, args: list[str],
                                                    message: str) -> None:
    with ros_context() as (_, domain):
        res = subprocess.run([sys.executable, "-m", "flexarm_ros", "replay", str(bag),
                              "--wait", "0", *args], env=child_env(domain),
                             capture_output=True, text=True, timeout=50)
    assert res.returncode == 2
    assert message in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr


def test_a_late_reader_is_named_once_its_node_name_has_arrived() -> None:
    """rclpy reports a reader before its node's name (that comes on a discovery topic of
    its own), as '_NODE_NAME_UNKNOWN_'. The warning waits for the name, and keeps the
    time the reader was first seen; a name that never comes is said as it is."""
    from types import SimpleNamespace

    from rclpy.qos import DurabilityPolicy

    from flexarm_ros.runs.replay import UNKNOWN_NODE, Playback, _Readers

    names = {"t": []}
    pub = SimpleNamespace(get_subscription_count=lambda: len(names["t"]))
    node = SimpleNamespace(get_subscriptions_info_by_topic=lambda topic: [
        SimpleNamespace(node_name=n, qos_profile=SimpleNamespace(
            durability=DurabilityPolicy.VOLATILE)) for n in names["t"]])
    out = Playback()
    readers = _Readers(node, {"t": pub}, out)
    assert out.warnings == ["t: no reader when the replay began"]
    names["t"] = [UNKNOWN_NODE]                  # matched, name not known yet
    readers.check(1.0)
    readers.check(1.5)
    assert len(out.warnings) == 1
    names["t"] = ["late_reader"]
    readers.check(2.0)
    readers.finish(3.0, lambda: None)
    assert out.warnings[1:] == [
        "t: a reader (late_reader) joined 1.00 s into the replay and missed what went before"]
    names["u"] = []
    pub_u = SimpleNamespace(get_subscription_count=lambda: len(names["u"]))
    out2 = Playback()
    never = _Readers(SimpleNamespace(get_subscriptions_info_by_topic=lambda topic: [
        SimpleNamespace(node_name=UNKNOWN_NODE, qos_profile=SimpleNamespace(
            durability=DurabilityPolicy.VOLATILE))] * len(names[topic])), {"u": pub_u}, out2)
    names["u"] = [UNKNOWN_NODE]
    never.check(0.5)
    never.finish(0.6, lambda: None)
    assert out2.warnings[-1] == (f"u: a reader ({UNKNOWN_NODE}) joined 0.50 s into the "
                                 "replay and missed what went before")
