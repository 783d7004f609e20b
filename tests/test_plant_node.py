"""The plant node in process, ``ros2 run``'s lookup, and a colcon build of the tree."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosutil import executor_for, ros_context, spin_for
from sensor_msgs.msg import JointState

from flexarm_ros.model.config import ModelConfig
from flexarm_ros.model.plant import Plant, build_plant_model
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.cdr import cdr_stamp_ns
from flexarm_ros.ros.messages import joint_state, msg_ns
from plant_node.plant_node import PlantNode

REPO = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)


class ConstantTorqueDriver(Node):
    """Answers every published sample with a constant torque, stamped to match."""

    def __init__(self, torque: float, **kwargs: object) -> None:
        super().__init__("constant_torque_driver", **kwargs)
        self.torque = torque
        self.angles: list[float] = []
        self.stamps: list[int] = []
        qos = c.qos_profile(c.SENSOR)
        self.pub = self.create_publisher(JointState, c.TORQUE_COMMAND.name, qos)
        self.create_subscription(JointState, c.HUB_STATE.name, self.on_state, qos)

    def on_state(self, msg: JointState) -> None:
        ns = msg_ns(msg.header.stamp)
        self.stamps.append(ns)
        self.angles.append(msg.position[list(msg.name).index(c.HUB_JOINT)])
        self.pub.publish(joint_state(ns, (c.HUB_JOINT,), effort=(self.torque,)))


@pytest.mark.timeout(60)
def test_lockstep_constant_torque_matches_model(paper_model_config: ModelConfig) -> None:
    steps, torque = 400, 2.0
    with ros_context() as (ctx, _):
        plant = PlantNode(context=ctx, parameter_overrides=[
            Parameter("inputs", value=["torque"]),
            Parameter("duration_s", value=steps / 1000.0)])
        driver = ConstantTorqueDriver(torque, context=ctx)
        ex = executor_for(ctx, plant, driver)
        assert spin_for(ex, lambda: plant.finished, 30.0), "lockstep run did not finish"
        plant.destroy_node()
        driver.destroy_node()
    assert plant.run.summary.exit_status == 0
    assert len(driver.angles) == steps
    np.testing.assert_array_equal(np.diff(driver.stamps), 1_000_000)
    ref = Plant(build_plant_model(paper_model_config))
    expected = []
    for _ in range(steps):
        expected.append(ref.sample().hub_angle)
        ref.step(torque, 0.0)
    np.testing.assert_allclose(driver.angles, expected, rtol=1e-12, atol=1e-15)
    # and against the rigid body: theta = tau t^2 / (2 J) up to the small flexible part
    t = np.arange(steps) / 1000.0
    j = ref.model.modes.fe.mass[0, 0]
    np.testing.assert_allclose(driver.angles, torque * t**2 / (2 * j), atol=2e-4)


@pytest.mark.timeout(60)
def test_lockstep_timeout_is_an_error_not_a_hang() -> None:
    with ros_context() as (ctx, _):
        plant = PlantNode(context=ctx, parameter_overrides=[
            Parameter("inputs", value=["torque"]),
            Parameter("command_timeout_s", value=0.5),
            Parameter("autostart", value=False)])
        plant.start()   # nobody answers
        ex = executor_for(ctx, plant)
        assert spin_for(ex, lambda: plant.finished, 10.0)
        plant.destroy_node()
    assert plant.run.summary.exit_status == 1


@pytest.mark.timeout(60)
def test_each_sample_sends_the_sensor_voltage_before_the_hub_state() -> None:
    """A process of several controllers answers the two in the order they arrive, so
    the PPF's answer (to the sensor) no longer waits behind the hub state's readers
    (PlantTopics.publish). One reader of both topics sees every sample in that order."""
    steps = 50
    order: list[tuple[str, int]] = []
    with ros_context() as (ctx, _):
        plant = PlantNode(context=ctx, parameter_overrides=[
            Parameter("inputs", value=["torque"]),
            Parameter("duration_s", value=steps / 1000.0)])
        driver = ConstantTorqueDriver(0.5, context=ctx)
        listener = Node("order_listener", context=ctx)
        for topic in (c.HUB_STATE, c.PZT_SENSOR_TOPIC):
            listener.create_subscription(
                JointState, topic.name,
                lambda data, name=topic.name: order.append((name, cdr_stamp_ns(data))),
                c.qos_profile(c.SENSOR), raw=True)
        ex = executor_for(ctx, plant, driver, listener)
        assert spin_for(ex, lambda: plant.finished and len(order) == 2 * steps, 30.0), \
            f"{len(order)} of {2 * steps} messages heard"
        for node in (plant, driver, listener):
            node.destroy_node()
    stamps = [ns for _, ns in order[::2]]
    np.testing.assert_array_equal(np.diff(stamps), 1_000_000)
    expected = [(t.name, ns) for ns in stamps for t in (c.PZT_SENSOR_TOPIC, c.HUB_STATE)]
    assert order == expected


def _ros_env() -> dict[str, str]:
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = str(VENV)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


def _ros2_run(package: str, executable: str, *ros_args: str,
              timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    """What ``ros2 run PKG EXE --ros-args ...`` does: ament index lookup, then exec."""
    from flexarm_ros.runs.domains import allocate_domain

    env = _ros_env()
    code = ("import sys; from ament_index_python.packages import get_package_prefix; "
            "print(get_package_prefix(sys.argv[1]))")
    prefix = subprocess.run([sys.executable, "-c", code, package], env=env, check=True,
                            capture_output=True, text=True).stdout.strip()
    exe = Path(prefix) / "lib" / package / executable
    assert os.access(exe, os.X_OK), f"{exe} is not an executable"
    with allocate_domain() as lease:
        env["ROS_DOMAIN_ID"] = str(lease.domain_id)
        return subprocess.run([str(exe), "--ros-args", *ros_args], env=env, timeout=timeout,
                              capture_output=True, text=True)


@pytest.mark.timeout(120)
def test_ros2_run_finds_and_starts_plant_node() -> None:
    result = _ros2_run("flexarm_ros", "plant_node", "-p", "mode:=realtime",
                       "-p", "duration_s:=0.2", "-p", "modes:=2", "-p", "cpus:=0",
                       "-p", "rt_priority:=5")       # 2 and 0 read as integers, taken
    assert result.returncode == 0, result.stderr
    out = result.stderr + result.stdout
    assert "finished at step 200" in out and "2 flexible modes" in out
    assert "scheduling: on CPUs [0]; SCHED_FIFO priority 5" in out
    assert "round trip" not in out               # nobody answered: no round trip to give


@pytest.mark.timeout(120)
@pytest.mark.parametrize("arg, message", [
    ("rate_hz:=-5.0", "parameter rate_hz = -5.0 is out of range; allowed: > 0"),
    ("mode:=turbo", "parameter mode = 'turbo' is not allowed; allowed: one of 'lockstep'"),
    ("rate_hz:=fast", "parameter rate_hz"),
    ("rate_hz:=50.0", "too low for the second flexible mode"),
    ("expect_subscribers:=/clock", "parameter expect_subscribers: '/clock' is not TOPIC=N; "
     "allowed: N >= 0 subscribers of /flexarm/hub/state, /flexarm/pzt/sensor, /clock"),
    ("cpus:=7", "parameter cpus: '7' names CPUs this process cannot use; allowed: some of"),
    ("rt_priority:=99", "parameter rt_priority is out of range; allowed: >= 0 and <= 98"),
], ids=["negative-rate", "bad-mode", "wrong-type", "rate-too-low", "bad-expected", "bad-cpus",
        "bad-priority"])
def test_bad_parameter_is_one_line_and_exit_2(arg: str, message: str) -> None:
    result = _ros2_run("flexarm_ros", "plant_node", "-p", arg)
    assert result.returncode == 2
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert message in lines[0]
    assert "Traceback" not in result.stderr


@pytest.mark.timeout(300)
def test_colcon_build_installs_marker_and_executable(tmp_path: Path) -> None:
    src = tmp_path / "ws" / "src" / "flexarm_ros"
    src.mkdir(parents=True)
    keep = ["pyproject.toml", "setup.py", "setup.cfg", "package.xml", "README.md",
            "resource", "flexarm_ros", "plant_node", "controllers", "config"]
    for name in keep:
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(path, src / name)
    colcon = Path(sys.executable).parent / "colcon"
    result = subprocess.run([str(colcon), "build"], cwd=tmp_path / "ws", env=_ros_env(),
                            capture_output=True, text=True, timeout=280)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    install = tmp_path / "ws" / "install" / "flexarm_ros"
    assert (install / "share" / "ament_index" / "resource_index" / "packages"
            / "flexarm_ros").is_file()
    exe = install / "lib" / "flexarm_ros" / "plant_node"
    assert os.access(exe, os.X_OK)
    assert (install / "share" / "flexarm_ros" / "config" / "paper.yaml").is_file()
