"""The plant's side of the contract: its publishers and its command subscriptions.

Used by ``plant_node``, and by anything else that stands in for the rig (a hardware
driver): the hub state and the sensor voltage of each sample, stamped, with the
contract's QoS, and in lockstep ``/clock`` after them; the two command inputs.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from flexarm_ros.model.config import PlantParams
from flexarm_ros.model.plant import Sample, Truth
from flexarm_ros.model.plant_io import PlantRunParams, run_defaults
from flexarm_ros.model.schema import same_field, same_spec
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.authority import (
    AUTHORITY_DEFAULTS,
    AuthorityParams,
    check_commanders,
    load_key,
    refusal,
)
from flexarm_ros.ros.cdr import (
    JointStateData,
    decode_bool,
    encode_bool,
    encode_clock,
    encode_joint_state,
)
from flexarm_ros.ros.gate import MatchGate
from flexarm_ros.ros.inputs import RejectionLog, subscribe_joint_states
from flexarm_ros.ros.messages import MessageError, entry
from flexarm_ros.ros.pacing import AckPacer
from flexarm_ros.ros.params import SyncParams

COMMANDS = {"torque": (c.TORQUE_COMMAND, c.HUB_JOINT),
            "voltage": (c.ACTUATOR_COMMAND, c.PZT_ACTUATOR)}
"""Input -> (its topic, its entry name)."""


@dataclasses.dataclass(frozen=True)
class PlantNodeParams(PlantRunParams):
    """The plant node's parameters; the model's values come from ``config_file``."""

    expect_subscribers: str = same_spec(SyncParams, "expect_subscribers", "")
    command_key_file: str = same_field(AuthorityParams, "command_key_file")
    allowed_commanders: tuple[str, ...] = same_field(AuthorityParams, "allowed_commanders")


def node_defaults(plant: PlantParams) -> dict[str, Any]:
    """The defaults of :class:`PlantNodeParams`: the configuration's plant section and
    :func:`~flexarm_ros.model.plant_io.run_defaults`; nobody awaited, no key."""
    return {**run_defaults(plant), "expect_subscribers": "", **AUTHORITY_DEFAULTS}


def subscribe_estop(node: Any, handle: Callable[[bool], None]) -> Any:
    """``handle(on)`` on every /flexarm/estop message (from any publisher: stopping is
    always allowed)."""
    return node.create_subscription(c.message_class(c.ESTOP.type_name), c.ESTOP.name,
                                    lambda data: handle(decode_bool(data)),
                                    c.qos_profile(c.LATCHED), raw=True)


def publisher_names(node: Any, topic: str) -> list[str]:
    """The nodes publishing ``topic`` (namespace/name), as the graph shows them."""
    return sorted({f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                   for i in node.get_publishers_info_by_topic(topic)})


class PlantTopics:
    """Publish a plant's samples, the sensor voltage before the hub state; in lockstep
    also ``/clock``, after the sample's data (the controllers answer the data; only the
    recorder and ``use_sim_time`` nodes read the clock)."""

    def __init__(self, node: Any, lockstep: bool, expect_subscribers: str = "") -> None:
        qos = c.qos_profile(c.SENSOR)
        self.publishers = [node.create_publisher(c.message_class(t.type_name), t.name, qos)
                           for t in (c.HUB_STATE, c.PZT_SENSOR_TOPIC)]
        if lockstep:
            self.publishers.append(node.create_publisher(
                c.message_class(c.CLOCK_TOPIC.type_name), c.CLOCK_TOPIC.name,
                c.qos_profile(c.CLOCK)))
        self.gate = MatchGate(node, expect_subscribers if lockstep else "", self.publishers)
        self._pacer = AckPacer(node, self.publishers, lockstep)   # a sample counts once
        self._lockstep = lockstep
        self._estop = node.create_publisher(c.message_class(c.ESTOP.type_name), c.ESTOP.name,
                                            c.qos_profile(c.LATCHED))

        self._node = node

    def listen(self, rejections: RejectionLog, check: Callable[[str, float], str | None],
               on_command: Callable[[str, float, int], None], key_file: str,
               allowed: tuple[str, ...], on_estop: Callable[[bool], None]) -> None:
        """Subscribe to the commands (:func:`subscribe_commands`, signed with the key in
        ``key_file`` by a node of ``allowed`` unless the file is '') and to the e-stop
        (:func:`subscribe_estop`)."""
        subscribe_commands(self._node, self._lockstep, rejections, check, on_command,
                           load_key(key_file) if key_file else None,
                           check_commanders(allowed))
        subscribe_estop(self._node, on_estop)

    def publish_estop(self, on: bool) -> None:
        """Announce the e-stop (latched: a late joiner, the recorder, sees it)."""
        self._estop.publish(encode_bool(on))

    def publish(self, ns: int, s: Sample, applied_torque: float, truth: Truth | None = None
                ) -> None:
        """Sample ``s`` stamped ``ns``; the hub's effort is the torque held over the
        interval that ends at the sample [N m]. An emulated rig adds ``truth``.

        The sensor voltage goes out before the hub state. A process hosting several
        controllers handles the two in the order they arrive, each to all its readers in
        turn: hub first, the PPF's answer waited behind the estimator's, the shaper's and
        the recorder's handling of the hub state (245 us after it arrived, against 40 us
        for the PD's, traced in a grouped realtime run). Sensor first, both answers are
        out before the estimator's update: the command round trip's median fell from
        407 to 370 us at 1 kHz (grouped, SCHED_FIFO, 5 runs each, taking turns).
        """
        if truth is None:
            self.publishers[1].publish(encode_joint_state(ns, (c.PZT_SENSOR,),
                                                          effort=(s.sensor_voltage,)))
            self.publishers[0].publish(encode_joint_state(
                ns, (c.HUB_JOINT, c.TIP_JOINT), (s.hub_angle, s.tip_deflection),
                (s.hub_rate, s.tip_rate), (applied_torque, 0.0)))
        else:
            self.publishers[1].publish(encode_joint_state(
                ns, (c.PZT_SENSOR, c.PZT_SENSOR_TRUE),
                effort=(s.sensor_voltage, truth.sensor_voltage)))
            self.publishers[0].publish(encode_joint_state(
                ns, (c.HUB_JOINT, c.TIP_JOINT, c.HUB_TRUE),
                (s.hub_angle, s.tip_deflection, truth.hub_angle),
                (s.hub_rate, s.tip_rate, truth.hub_rate), (applied_torque, 0.0, 0.0)))
        if self._lockstep:
            self.publishers[2].publish(encode_clock(ns))
        self._pacer.sent()              # waits in lockstep only

    def flush(self, timeout_s: float = 10.0) -> None:
        """Wait until every subscriber has acknowledged what was published (a reliable
        writer that exits early takes its last samples with it)."""
        from rclpy.duration import Duration

        for pub in self.publishers:
            pub.wait_for_all_acked(Duration(seconds=timeout_s))


def subscribe_commands(node: Any, lockstep: bool, rejections: RejectionLog,
                       check: Callable[[str, float], str | None],
                       handle: Callable[[str, float, int], None],
                       key: bytes | None = None, allowed: tuple[str, ...] | None = None
                       ) -> None:
    """Subscribe to both command inputs: ``check(name, value)`` says why a value is not a
    command (it is refused and counted), ``handle(name, value, stamp_ns)`` takes the rest.
    With ``key`` a command without a valid signature by a node of ``allowed`` (None: any)
    is refused too, counted as '<input> (not authorized)' and logged with why and the
    publishers of its topic (:mod:`flexarm_ros.ros.authority`). In lockstep the
    subscriptions keep every sample
    and ask for transient-local data."""
    qos = c.qos_profile(c.SENSOR, durable=lockstep, keep_all=lockstep)
    for name, (topic, joint) in COMMANDS.items():
        def on_command(msg: JointStateData, name: str = name, joint: str = joint,
                       topic: str = topic.name) -> None:
            try:
                value = entry(msg, joint, "effort")
                if (reason := check(name, value)) is not None:
                    raise MessageError(reason)
            except MessageError as exc:
                rejections.reject(name, str(exc))
                return
            if key is not None and (why := refusal(key, topic, msg.ns, value, msg.frame_id,
                                                   allowed)) is not None:
                rejections.reject(f"{name} (not authorized)", lambda t=topic, w=why: (
                    f"{w}; publishers of {t}: " + ", ".join(publisher_names(node, t))))
                return
            handle(name, value, msg.ns)

        subscribe_joint_states(node, topic.name, on_command, qos, rejections, name)
