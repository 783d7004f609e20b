"""What the controller nodes share: the preamble, the reject pattern, ``/diagnostics``.

A controller node reads the rig's configuration (``config_file``), declares how it
synchronises (``lockstep``, ``expect_subscribers``) and, where it names samples, the
plant's rate. It publishes on contract topics behind a
:class:`~flexarm_ros.ros.gate.MatchGate`, and subscribes through a reader that turns
a message into numbers: a message the reader refuses is counted and logged, and never
reaches the core.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

from rclpy.node import Node

from controllers.config import Config, load_config
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.authority import KeyParams, load_key, sign
from flexarm_ros.ros.cdr import JointStateData, cdr_stamp_ns, encode_joint_state
from flexarm_ros.ros.diagnostics import Diagnostics, Health, input_health
from flexarm_ros.ros.gate import MatchGate, unheard_inputs
from flexarm_ros.ros.inputs import RejectionLog, subscribe_joint_states
from flexarm_ros.ros.messages import MessageError
from flexarm_ros.ros.pacing import AckPacer
from flexarm_ros.ros.params import (
    SYNC_DEFAULTS,
    RateParams,
    SyncParams,
    declare,
    declare_config_file,
)
from flexarm_ros.ros.realtime import schedule
from flexarm_ros.ros.services import serve_check, serve_trigger

T = TypeVar("T")


class ControllerNode(Node):
    """A node of the controller chain, on the contract's topics and QoS."""

    def __init__(self, name: str, **node_kwargs: Any) -> None:
        super().__init__(name, **node_kwargs)
        self.config: Config = load_config(declare_config_file(self))
        self.sync = declare(self, SyncParams, SYNC_DEFAULTS)
        self.rejections = RejectionLog(self.get_logger())
        self._advertised: list[Any] = []
        self._gate: MatchGate | None = None
        self._pacer = AckPacer(self, self._advertised, self.sync.lockstep)
        self._armed = not self.sync.wait_start
        self._origin: int | None = None
        self.estopped = False
        """The e-stop holds (:meth:`watch_estop`)."""
        self.diagnostics = Diagnostics(self, self.health, lockstep=self.sync.lockstep)
        """``/diagnostics`` once a second; ``rate_hz`` counts what :meth:`send` sends."""
        schedule(self)
        serve_check(self, "~/ready", self.ready)

    def health(self, last: dict[str, int]) -> Health:
        """This node's report on ``/diagnostics``: rejected inputs and the e-stop; a node
        adds its own values (``last`` keeps counts between reports)."""
        return input_health(self.rejections, self.estopped, last)

    def ready(self) -> tuple[bool, str]:
        """``~/ready`` (std_srvs/Trigger): whether each input this node takes from the
        plant's side (the hub state, the sensor voltage) has matched a publisher; a run
        against a driver waits for it on every node before it starts."""
        unheard = unheard_inputs(self)
        if unheard:
            return False, "no publisher has matched yet on " + ", ".join(unheard)
        return True, "every input from the plant's side has matched a publisher"

    def serve_start(self) -> None:
        """Offer ``~/start`` (std_srvs/Trigger): with ``wait_start`` the time origin is the
        first sample after it (a run against a driver that is already running). A repeated
        call keeps the origin (the orchestrator asks again when an answer is lost)."""
        def arm() -> str:
            if self._armed:
                return "started already"
            self._armed, self._origin = True, None
            return "the next sample is t = 0"
        serve_trigger(self, "~/start", arm)

    def origin(self, ns: int) -> int | None:
        """The stamp of the run's t = 0 [ns] (0 in lockstep, else the first sample once
        started), or None while waiting for ``~/start``."""
        if not self._armed:
            return None
        if self._origin is None:
            self._origin = 0 if self.sync.lockstep else ns
        return self._origin

    def declare_rate(self) -> float:
        """Declare ``rate_hz`` (default: the configuration's) and return it [Hz]."""
        return declare(self, RateParams, {"rate_hz": self.config.plant.rate_hz}).rate_hz

    def watch_estop(self) -> None:
        """Follow /flexarm/estop: :attr:`estopped` holds its state (the e-stop is latched,
        so a node started later sees it too)."""
        from flexarm_ros.ros.cdr import decode_bool

        def on_estop(data: bytes) -> None:
            on = decode_bool(data)
            if on != self.estopped:
                self.estopped = on
                self.get_logger().warning(f"e-stop {'engaged' if on else 'released'}")
        self.create_subscription(c.message_class(c.ESTOP.type_name), c.ESTOP.name,
                                 on_estop, c.qos_profile(c.LATCHED), raw=True)

    def command_publisher(self, topic: c.Topic, joint: str) -> None:
        """Advertise the command ``topic`` (entry ``joint``), signed with the run's key
        when ``command_key_file`` is given (:mod:`flexarm_ros.ros.authority`)."""
        path = declare(self, KeyParams, {"command_key_file": ""}).command_key_file
        self._key = load_key(path) if path else None
        self._command = (self.advertise(topic), topic.name, joint, self.get_name())

    def send_command(self, ns: int, value: float) -> None:
        """Publish the command for the sample stamped ``ns``."""
        pub, topic, joint, name = self._command      # the name, read once (1 % of a run)
        frame = sign(self._key, topic, ns, value, name) if self._key is not None else ""
        self.send(pub, encode_joint_state(ns, (joint,), effort=(value,), frame_id=frame))

    def advertise(self, topic: c.Topic) -> Any:
        """A publisher on ``topic`` with the contract's QoS."""
        pub = self.create_publisher(c.message_class(topic.type_name), topic.name,
                                    c.qos_profile(topic.qos))
        if topic.qos != c.LATCHED:
            self._advertised.append(pub)
        return pub

    def send(self, pub: Any, data: bytes) -> None:
        """Publish serialised bytes; the first publication waits for the subscribers the
        run expects (``expect_subscribers``), and in lockstep the readers' acknowledgements
        pace the node (:class:`~flexarm_ros.ros.pacing.AckPacer`)."""
        if self._gate is None:
            self._gate = MatchGate(self, self.sync.expect_subscribers, self._advertised)
        self._gate.wait()
        pub.publish(data)
        self._pacer.sent()
        self.diagnostics.count(cdr_stamp_ns(data))

    def listen(self, topic: c.Topic, source: str, read: Callable[[JointStateData], T],
               handle: Callable[[int, T], None]) -> Any:
        """Subscribe to ``topic``: ``read`` turns a message into numbers (raising
        :class:`MessageError` to refuse it) and ``handle(stamp_ns, numbers)`` gets them.
        In lockstep the subscription keeps every sample and asks for transient-local
        data; otherwise it is volatile and keeps the contract's depth."""
        def on_message(msg: JointStateData) -> None:
            try:
                value = read(msg)
            except MessageError as exc:
                self.rejections.reject(source, str(exc))
                return
            handle(msg.ns, value)

        qos = c.qos_profile(c.SENSOR, durable=self.sync.lockstep, keep_all=self.sync.lockstep)
        return subscribe_joint_states(self, topic.name, on_message, qos, self.rejections,
                                      source)
