"""``shaper_node``: the shaped hub reference (paper section III.A) as a ROS 2 node.

The commanded hub angle (default: the paper's 0.5 rad step at ``start_s``; any
new value on the set-point topic) is convolved with the input shaper and
published once per plant sample. On each hub-state sample ``t_k`` it publishes
the reference for ``t_{k+1}`` (and, on the first, for ``t_k`` too), so the PD
node has its reference before the sample it answers.
"""

from __future__ import annotations

import math
from typing import Any

from controllers.node_base import ControllerNode
from controllers.reference import SETPOINT_LIMIT_RAD, ReferenceParams, ShapedReference
from controllers.shaper_families import Shaper
from controllers.shapers import ShaperParams, build_shaper
from flexarm_ros.model.modal import modes_of
from flexarm_ros.model.schema import ConfigError
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.cdr import decode_float64, encode_joint_state
from flexarm_ros.ros.diagnostics import Health
from flexarm_ros.ros.messages import MessageError, hub_state, index_of, stamp_ns
from flexarm_ros.ros.params import declare, field_values, run_node
from flexarm_ros.ros.spin import spin_node
from flexarm_ros.ros.tuning import make_tunable

TUNABLE = ("name", "design_error")
"""What ``ros2 param set /shaper_node ...`` may change while it runs (live tuning)."""


class ShaperNode(ControllerNode):
    """Publishes theta_d for the next sample on every hub-state sample."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("shaper_node", **node_kwargs)
        self.shaper_params = declare(self, ShaperParams, field_values(self.config.shaper),
                                     tunable=TUNABLE)
        self.ref_params = declare(self, ReferenceParams, field_values(self.config.reference))
        self.rate = self.declare_rate()
        shaper = self._build(self.shaper_params)
        self.reference = ShapedReference(shaper)
        self.reference.warm_up()
        self.reference.command(self.ref_params)
        self._next: tuple[ShaperParams, Shaper | None] | None = None
        """A shaper set at run time, waiting for the move under way to end."""
        make_tunable(self, ShaperParams, TUNABLE, lambda: self.shaper_params,
                     lambda p: setattr(self, "_next", (p, self._build(p))),
                     lambda p: r if isinstance(r := self._build(p, quiet=True), str) else None)
        self._last_t = 0.0
        self.serve_start()
        self._pub = self.advertise(c.REFERENCE)
        # only the stamp is used, but a corrupt sample is not answered
        self.listen(c.HUB_STATE, "hub state", hub_state, self._on_state)
        self.create_subscription(c.message_class(c.SETPOINT.type_name), c.SETPOINT.name,
                                 self._on_setpoint, c.qos_profile(c.SENSOR, durable=False),
                                 raw=True)
        text = "unshaped" if shaper is None else (
            f"{self.shaper_params.name}: amplitudes {[round(a, 4) for a in shaper.amplitudes]}"
            f" at {[round(t, 4) for t in shaper.times]} s")
        self.get_logger().info(f"reference {self.ref_params.setpoint_rad:g} rad, {text}")

    def health(self, last: dict[str, int]) -> Health:
        """Adds the shaper and the set-point [rad]."""
        h = super().health(last)
        h.values.update(shaper=self.shaper_params.name, setpoint_rad=self.reference.target)
        return h

    def _build(self, p: ShaperParams, quiet: bool = False) -> Any:
        """The shaper of ``p``; why the registry refuses it (a ConfigError, or the reason
        itself with ``quiet``)."""
        try:
            return build_shaper(p, modes_of(self.config.model))
        except ValueError as exc:
            if quiet:
                return str(exc)
            raise ConfigError(str(exc)) from None

    def _time(self, ns: int) -> float:
        return (ns - (self._origin or 0)) * 1e-9

    def _publish(self, ns: int) -> None:
        if self._next is not None and (ref := self.reference.reshaped(
                self._next[1], self._time(ns))) is not None:
            self.shaper_params, self.reference, self._next = self._next[0], ref, None
            self.get_logger().info(f"shaper {self.shaper_params.name} (design error "
                                   f"{self.shaper_params.design_error:g}) from t = "
                                   f"{self._time(ns):.3f} s")
        theta_d, rate = self.reference.at(self._time(ns))
        self.send(self._pub, encode_joint_state(ns, (c.HUB_JOINT,), (theta_d,), (rate,)))

    def _on_state(self, ns: int, _state: tuple[float, float]) -> None:
        first = self._origin is None
        if self.origin(ns) is None:
            return                       # waiting for ~/start: the PD holds the hub
        if first:
            self._publish(ns)
        nxt = (stamp_ns(index_of(ns, self.rate) + 1, self.rate) if self.sync.lockstep
               else ns + round(1e9 / self.rate))
        self._last_t = self._time(nxt)
        self._publish(nxt)

    def _on_setpoint(self, data: bytes) -> None:
        try:
            value = decode_float64(data)
            if not math.isfinite(value) or abs(value) > SETPOINT_LIMIT_RAD:
                raise MessageError(f"{value!r} rad; allowed: finite, "
                                   f"|x| <= {SETPOINT_LIMIT_RAD:g}")
        except MessageError as exc:
            self.rejections.reject("setpoint", str(exc))
            return
        self.reference.set_target(self._last_t, value)
        self.get_logger().info(f"new set-point {value:g} rad from t = {self._last_t:.3f} s")


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run flexarm_ros shaper_node``."""
    run_node("shaper_node", ShaperNode, spin_node, args)


if __name__ == "__main__":
    main()
