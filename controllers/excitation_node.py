"""``excitation_node``: the identification chirp on the PZT actuator, as a ROS 2 node.

Answers every hub-state sample with the actuator command of :mod:`controllers.excitation`
at that sample's time (from the first sample it sees), stamped with it, in place of the
PPF. ``flexarm run identify`` starts it; ``flexarm identify BAG`` fits the modes.
"""

from __future__ import annotations

import flexarm_ros.model.scipy_start  # noqa: F401  before scipy: see it

# isort: split
from typing import Any

import scipy.signal  # noqa: F401  the chirp's: loaded here, not inside the first sample's callback

from controllers.excitation import ExcitationParams, chirp_v
from controllers.node_base import ControllerNode
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.messages import hub_state
from flexarm_ros.ros.params import declare, field_values, run_node
from flexarm_ros.ros.spin import spin_node


class ExcitationNode(ControllerNode):
    """A chirp sample per hub-state sample."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("excitation_node", **node_kwargs)
        self.params = declare(self, ExcitationParams, field_values(self.config.excitation))
        self._limit = self.config.plant.actuator_limit_v
        self.command_publisher(c.ACTUATOR_COMMAND, c.PZT_ACTUATOR)
        self.serve_start()
        self.listen(c.HUB_STATE, "hub state", hub_state, self._on_state)
        p = self.params
        self.get_logger().info(f"chirp {p.f0_hz:g}-{p.f1_hz:g} Hz, {p.amplitude_v:g} V, "
                               f"from {p.start_s:g} s for {p.duration_s:g} s")

    def _on_state(self, ns: int, _state: tuple[float, float]) -> None:
        t0 = self.origin(ns)
        v = 0.0 if t0 is None else chirp_v(self.params, (ns - t0) * 1e-9)
        v = min(max(v, -self._limit), self._limit)
        self.send_command(ns, v)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run flexarm_ros excitation_node``."""
    run_node("excitation_node", ExcitationNode, spin_node, args)


if __name__ == "__main__":
    main()
