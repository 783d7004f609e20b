"""A hardware-style driver for flexarm_ros: what replaces ``plant_node`` on a real rig.

It honours the topic contract (README, "The topic contract") with plain rclpy and
``sensor_msgs/JointState``: every sample it publishes the hub state and the PZT sensor
voltage, stamped with the sample's time; it applies the latest torque and actuator
commands and goes to zero when they stop. Where a real driver reads its encoder and ADC
and writes its DACs, this one steps a simulated rigid hub with two flexible modes of its
own (``two_mode_beam.py``, not the project's FE beam) and adds sensor noise. Given the
run's command key it applies only commands signed by ``allowed_commanders``
(:mod:`flexarm_ros.ros.authority`), as ``plant_node`` does; ``/flexarm/estop`` holds both
inputs at zero until it is released and a new command arrives.

    python examples/two_mode_driver.py --ros-args -p rate_hz:=500.0 \
        -p command_key_file:=/path/run.key
    flexarm run pd_appf --realtime --rate 500 --external-plant --duration 30 \
        --command-key /path/run.key
"""

from __future__ import annotations

import math
import sys

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from two_mode_beam import TwoModePlant

from flexarm_ros.model.schema import ConfigError
from flexarm_ros.ros.authority import DEFAULT_COMMANDERS, load_key, refusal

# The contract's "sensor" QoS: reliable, keep-last 1000; the publisher offers transient-local.
PUB_QOS = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
SUB_QOS = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,   # the contract's latched
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


class TwoModeDriver(Node):
    """The driver node: a timer at ``rate_hz``; commands held, zero after ``timeout_s``."""

    def __init__(self) -> None:
        super().__init__("two_mode_driver")
        rate = self.declare_parameter("rate_hz", 500.0).value
        freqs = list(self.declare_parameter("frequencies_hz", [2.3, 13.5]).value)
        zetas = list(self.declare_parameter("damping", [0.006, 0.015]).value)
        noise = self.declare_parameter("sensor_noise_v", 0.005).value
        self.timeout_s = self.declare_parameter("command_timeout_s", 0.1).value
        key_file = self.declare_parameter("command_key_file", "").value
        self.key = load_key(key_file) if key_file else None      # '': accept every command
        self.allowed = tuple(self.declare_parameter("allowed_commanders",
                                                    list(DEFAULT_COMMANDERS)).value)
        self.refused = 0
        self.plant = TwoModePlant(1.0 / rate, freqs, zetas, 1, noise)
        self.hub_pub = self.create_publisher(JointState, "/flexarm/hub/state", PUB_QOS)
        self.pzt_pub = self.create_publisher(JointState, "/flexarm/pzt/sensor", PUB_QOS)
        for topic, joint, key in (("/flexarm/hub/torque_command", "hub", "torque"),
                                  ("/flexarm/pzt/actuator_command", "pzt_actuator", "volts")):
            self.create_subscription(JointState, topic, lambda m, j=joint, k=key, t=topic:
                                     self._hold(m, j, k, t), SUB_QOS)
        self.cmd = {"torque": (0.0, -math.inf), "volts": (0.0, -math.inf)}
        self.estop = False            # /flexarm/estop: inputs at zero until a new command
        self.create_subscription(Bool, "/flexarm/estop", self._on_estop, LATCHED_QOS)
        self.applied = self.applied_v = 0.0   # the inputs held over the interval ending
        self.create_timer(1.0 / rate, self._tick)

    def _on_estop(self, msg: Bool) -> None:
        if msg.data != self.estop:
            self.estop = msg.data
            self.cmd = {k: (0.0, -math.inf) for k in self.cmd}   # forget what was held
            self.get_logger().warning(f"e-stop {'engaged' if msg.data else 'released'}")

    def _hold(self, msg: JointState, joint: str, key: str, topic: str) -> None:
        if not self.estop and joint in msg.name and len(msg.effort) == len(msg.name):
            value = msg.effort[msg.name.index(joint)]
            if not math.isfinite(value):
                return
            ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if self.key is not None and (why := refusal(self.key, topic, ns, value,
                                                        msg.header.frame_id, self.allowed)):
                self.refused += 1                  # the graph signs: refuse the rest
                if self.refused in (1, 10, 100) or self.refused % 1000 == 0:
                    self.get_logger().warning(f"refused {key} command #{self.refused}: {why}")
                return
            self.cmd[key] = (value, self.get_clock().now().nanoseconds * 1e-9)

    def _command(self, key: str, now: float) -> float:
        value, at = self.cmd[key]
        return value if now - at <= self.timeout_s else 0.0     # stopped: go to zero

    def _tick(self) -> None:
        stamp = self.get_clock().now()
        angle, rate, volts = self.plant.read()
        hub = JointState(name=["hub"], position=[angle], velocity=[rate],
                         effort=[self.applied])
        pzt = JointState(name=["pzt_sensor", "pzt_actuator"], effort=[volts, self.applied_v])
        hub.header.stamp = pzt.header.stamp = stamp.to_msg()
        self.pzt_pub.publish(pzt)       # the sensor first, as plant_node: the PPF answers
        self.hub_pub.publish(hub)       # it without waiting behind the hub state's readers
        now = stamp.nanoseconds * 1e-9
        torque = float(np.clip(self._command("torque", now), -100.0, 100.0))
        volts = float(np.clip(self._command("volts", now), -10.0, 10.0))
        self.plant.write(torque, volts)
        self.applied, self.applied_v = torque, volts


def main() -> None:
    """``python examples/two_mode_driver.py [--ros-args -p name:=value ...]``."""
    rclpy.init()
    try:
        node = TwoModeDriver()
    except ConfigError as exc:                       # a bad command_key_file
        print(f"two_mode_driver: error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        sys.exit(2)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):   # Ctrl-C, SIGTERM
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
