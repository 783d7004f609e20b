"""The topic contract: names, types, units, QoS and rate of every topic.

This is the interface a hardware driver implements in place of ``plant_node``.
Only standard message types from common_interfaces are used. Stamped scalar and
vector channels use ``sensor_msgs/msg/JointState`` with named entries: a torque
or a voltage goes in ``effort`` (voltage is the effort variable of an electrical
port), an angle or a frequency in ``position``.

Nothing here imports rclpy at import time, so that bag readers and reports can
use the table without a ROS installation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from flexarm_ros.model.config import HUB_SETPOINT_LIMIT_RAD

SENSOR = "sensor"
"""QoS profile: reliable, keep last 1000 (per-sample data and commands)."""
LATCHED = "latched"
"""QoS profile: reliable, keep last 1, transient local (late joiners get the last value)."""
CLOCK = "clock"
"""QoS profile of /clock: reliable, keep last 1000."""

STAMP_CLOCK = ("lockstep: simulated time, t_k = k / rate from 0, also on /clock; realtime: "
               "the ROS clock (the system clock) of whoever publishes the samples, "
               "plant_node or a driver; a command carries the stamp of the sample it "
               "answers, never its node's own clock")
"""Which clock the stamps use (the README's contract section says the same)."""

HISTORY_DEPTH = 1000
"""Writer and reader history of per-sample topics: a reader (the recorder) may fall
this many samples behind (a second at 1 kHz) without losing one."""

HUB_ANGLE_LIMIT_RAD = 100.0
HUB_RATE_LIMIT_RAD_S = 1000.0
REFERENCE_LIMIT_RAD = HUB_SETPOINT_LIMIT_RAD
"""Plausibility bounds of received values: beyond them a message is corrupt and is
rejected (the torque, voltage and frequency bounds come from the configuration)."""

HUB_JOINT = "hub"
TIP_JOINT = "tip"
HUB_TRUE = "hub_true"
PZT_SENSOR_TRUE = "pzt_sensor_true"
"""Entries an emulated rig adds beside the measured ones: the true hub angle and rate,
and the noise-free sensor voltage (a hardware driver cannot know them)."""
PZT_SENSOR = "pzt_sensor"
PZT_ACTUATOR = "pzt_actuator"
CONVERGED_ENTRY = "converged"


@dataclass(frozen=True)
class Topic:
    """One row of the contract."""

    name: str
    type_name: str
    qos: str
    publisher: str
    content: str
    rate: str = "every sample"


CLOCK_TOPIC = Topic("/clock", "rosgraph_msgs/msg/Clock", CLOCK, "plant_node (lockstep)",
                    "simulated time t_k")
HUB_STATE = Topic(
    "/flexarm/hub/state", "sensor_msgs/msg/JointState", SENSOR, "plant_node / driver",
    f"'{HUB_JOINT}': position theta [rad], velocity theta' [rad/s] (as measured), effort "
    f"applied torque [N m]; optional '{TIP_JOINT}': position w(L) [m], velocity w'(L) "
    f"[m/s]; emulated rig: '{HUB_TRUE}': the true theta, theta'")
PZT_SENSOR_TOPIC = Topic(
    "/flexarm/pzt/sensor", "sensor_msgs/msg/JointState", SENSOR, "plant_node / driver",
    f"'{PZT_SENSOR}': effort sensor voltage V_s [V] (after the +-10 V saturation); "
    f"optional '{PZT_ACTUATOR}': effort the actuator voltage the driver applied over the "
    f"interval that ends at this sample [V] (flexarm identify uses it); emulated rig: "
    f"'{PZT_SENSOR_TRUE}': effort the noise-free V_s")
REFERENCE = Topic(
    "/flexarm/hub/reference", "sensor_msgs/msg/JointState", SENSOR, "shaper_node",
    f"'{HUB_JOINT}': position theta_d [rad], velocity theta_d' [rad/s] (shaped)")
SETPOINT = Topic(
    "/flexarm/hub/setpoint", "std_msgs/msg/Float64", SENSOR, "user",
    "commanded hub angle [rad] before shaping", rate="on change")
TORQUE_COMMAND = Topic(
    "/flexarm/hub/torque_command", "sensor_msgs/msg/JointState", SENSOR, "pd_node",
    f"'{HUB_JOINT}': effort hub torque tau [N m] (eq. 48)")
ACTUATOR_COMMAND = Topic(
    "/flexarm/pzt/actuator_command", "sensor_msgs/msg/JointState", SENSOR, "ppf_node",
    f"'{PZT_ACTUATOR}': effort actuator input V_in [V] (eq. 56, saturated at +-10 V)")
ESTIMATES = Topic(
    "/flexarm/rls/estimates", "sensor_msgs/msg/JointState", SENSOR, "rls_node",
    "'mode_1', 'mode_2': position natural frequency [Hz] (0 before a first estimate), "
    f"velocity damping ratio [1]; '{CONVERGED_ENTRY}': position 1 while converged (estimates "
    "frozen), else 0; it can return to 0 (re-adaptation) and to 1 again")
CONVERGED = Topic(
    "/flexarm/rls/converged", "std_msgs/msg/Bool", LATCHED, "rls_node",
    "true while the estimator has converged (eq. 80) and stopped; false again when its "
    "model fails a slew test and it estimates again (rls.readapt)", rate="on change")

ESTOP = Topic(
    "/flexarm/estop", "std_msgs/msg/Bool", LATCHED, "user, or plant_node (estop_at_s)",
    "true: the plant drives both inputs to zero from the next sample and holds them there "
    "until it is false and a new command arrives; the PPF switches off and the estimator "
    "pauses meanwhile", rate="on change")

TUNING = Topic(
    "/flexarm/tuning", "std_msgs/msg/String", SENSOR,
    "pd_node, ppf_node, shaper_node (live tuning)",
    "a parameter change accepted at run time (ros2 param set, or a set_parameters call): "
    "'NODE: NAME OLD -> NEW[; ...]'", rate="on change")

DIAGNOSTICS = Topic(
    "/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", SENSOR, "every node",
    "one status per node, named after it: level OK / WARN / ERROR, a message, and values "
    "rate_hz (samples handled per second), rejected_inputs, estop, and the node's own "
    "(plant: deadline_misses, limit_hits; rls: state, error, mode_i_hz; ppf: "
    "eq52_margin, active; recorder: messages, refused_commands)", rate="1 Hz (node clock)")

TOPICS: tuple[Topic, ...] = (CLOCK_TOPIC, HUB_STATE, PZT_SENSOR_TOPIC, REFERENCE, SETPOINT,
                             TORQUE_COMMAND, ACTUATOR_COMMAND, ESTIMATES, CONVERGED, ESTOP,
                             TUNING, DIAGNOSTICS)
"""Every topic of the contract; the recorder records all of them."""

BY_NAME: dict[str, Topic] = {t.name: t for t in TOPICS}


def qos_profile(kind: str, durable: bool = True, keep_all: bool = False) -> Any:
    """The rclpy QoSProfile of a contract QoS kind (imports rclpy).

    Publishers offer transient-local durability (``durable=True``): it costs nothing
    extra for a reliable writer, and it lets a reader that matches late still get
    the first samples. Subscribers ask for it only in lockstep runs, where every
    node is ours and a sample lost at start-up would stall the graph; in realtime
    they ask for volatile, which also matches a hardware driver that offers only
    volatile. ``latched`` topics are transient local on both sides.

    ``keep_all`` (subscribers in lockstep, the recorder in lockstep, replay): keep every
    sample until it is taken, so a reader that falls behind loses nothing; in realtime
    a reader keeps the last HISTORY_DEPTH, so a slow one drops old samples instead of
    building a backlog.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if kind == LATCHED:
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
    depth = HISTORY_DEPTH
    durability = DurabilityPolicy.TRANSIENT_LOCAL if durable else DurabilityPolicy.VOLATILE
    history = HistoryPolicy.KEEP_ALL if keep_all else HistoryPolicy.KEEP_LAST
    return QoSProfile(history=history, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=durability)


def message_class(type_name: str) -> type:
    """Import the message class of ``pkg/msg/Type``."""
    import importlib

    pkg, _, cls = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), cls)


def markdown_table() -> str:
    """The contract as the Markdown table shown in the README."""
    rows = ["| topic | type | QoS | rate | publisher | content |", "|---|---|---|---|---|---|"]
    for t in TOPICS:
        rows.append(f"| `{t.name}` | `{t.type_name}` | {t.qos} | {t.rate} | {t.publisher} "
                    f"| {t.content} |")
    return "\n".join(rows)
