"""``pd_node``: the hub PD law of eq. 48 as a ROS 2 node.

Subscribes to the hub state and the shaped reference; publishes the hub torque,
stamped with the sample it answers. With ``lockstep`` it waits for the reference
of the same sample; otherwise it uses the latest reference (realtime, hardware).
"""

from __future__ import annotations

from typing import Any

from controllers.node_base import ControllerNode
from controllers.pd import PdParams, bound_law
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.diagnostics import Health
from flexarm_ros.ros.messages import hub_reference, hub_state
from flexarm_ros.ros.params import declare, field_values, run_node
from flexarm_ros.ros.spin import spin_node
from flexarm_ros.ros.tuning import make_tunable

Pair = tuple[float, float]
TUNABLE = ("kp", "kd")
"""What ``ros2 param set /pd_node ...`` may change while it runs (live tuning)."""


class PdNode(ControllerNode):
    """Eq. 48 on every hub-state sample."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("pd_node", **node_kwargs)
        self.gains = declare(self, PdParams, field_values(self.config.pd), tunable=TUNABLE)
        self._law = bound_law(self.gains)
        make_tunable(self, PdParams, TUNABLE, lambda: self.gains, self._retune)
        self._law(0.0, 0.0, 0.0, 0.0)             # load the compiled eq. 48 now
        self._refs: dict[int, Pair] = {}
        self._latest_ref: Pair | None = None
        self._waiting: dict[int, Pair] = {}
        self.command_publisher(c.TORQUE_COMMAND, c.HUB_JOINT)
        self.listen(c.HUB_STATE, "hub state", hub_state, self._on_state)
        self.listen(c.REFERENCE, "reference", hub_reference, self._on_reference)
        self.get_logger().info(f"PD Kp = {self.gains.kp:g}, Kd = {self.gains.kd:g}, "
                               f"limit {self.gains.torque_limit_nm:g} N m")

    def health(self, last: dict[str, int]) -> Health:
        """Adds the gains in use."""
        h = super().health(last)
        h.values.update(kp=self.gains.kp, kd=self.gains.kd)
        return h

    def _retune(self, gains: PdParams) -> None:
        """Live tuning: eq. 48 with the new gains from the next sample on."""
        self.gains, self._law = gains, bound_law(gains)

    def _on_reference(self, ns: int, ref: Pair) -> None:
        self._latest_ref = ref
        if self.sync.lockstep:
            self._refs[ns] = ref
            if ns in self._waiting:
                self._answer(ns, self._waiting.pop(ns), ref)

    def _on_state(self, ns: int, state: Pair) -> None:
        if self.sync.lockstep:
            ref = self._refs.pop(ns, None)
            if ref is None:
                self._waiting[ns] = state
                return
            self._answer(ns, state, ref)
            return
        # Without a reference yet, hold the current angle (tau = -Kd theta').
        ref = self._latest_ref if self._latest_ref is not None else (state[0], 0.0)
        self._answer(ns, state, ref)

    def _answer(self, ns: int, state: Pair, ref: Pair) -> None:
        tau = self._law(ref[0], ref[1], state[0], state[1])
        self.send_command(ns, tau)
        for old in [k for k in self._refs if k < ns]:   # references already used
            del self._refs[old]


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run flexarm_ros pd_node``."""
    run_node("pd_node", PdNode, spin_node, args)


if __name__ == "__main__":
    main()
