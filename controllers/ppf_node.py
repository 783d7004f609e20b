"""``ppf_node``: multimode PPF (eqs. 55-63) as a ROS 2 node.

Takes the participation factors E (eq. 57) from the model in the configuration,
checks the gains against eq. 52 at start-up (and refuses unstable ones), and
tunes its filters to the estimator's frequencies. It outputs zero until the
estimator has converged, then the saturated eq. 56.

With ``lockstep``, the answer to sample ``t_k`` uses the estimator's output for
``t_{k-1}`` (as the ROS-free closed loop does); otherwise the latest one.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.node_base import ControllerNode
from controllers.ppf import PpfController, PpfParams, PpfStabilityError, build_ppf
from flexarm_ros.model.modal import modes_of
from flexarm_ros.model.schema import ConfigError
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.cdr import JointStateData
from flexarm_ros.ros.diagnostics import Health
from flexarm_ros.ros.messages import MessageError, entry, index_of, stamp_ns
from flexarm_ros.ros.params import declare, field_values, run_node
from flexarm_ros.ros.spin import spin_node
from flexarm_ros.ros.tuning import make_tunable

TUNABLE = ("gains", "damping")
"""What ``ros2 param set /ppf_node ...`` may change while it runs (live tuning)."""

Estimates = tuple[tuple[float, ...], bool]
"""Frequencies [Hz] of the controlled modes, and the converged flag."""


class PpfNode(ControllerNode):
    """PPF filters on the sensor voltage, gated by the estimator's flag."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("ppf_node", **node_kwargs)
        self.params = declare(self, PpfParams, field_values(self.config.ppf), tunable=TUNABLE)
        self.rate = self.declare_rate()
        self._modal = None if self.config.modal.given else modes_of(self.config.model)
        design = self._design(self.params)
        if isinstance(design, str):
            raise ConfigError(design)
        self.controller = PpfController(design, 1.0 / self.rate)
        self.controller.warm_up()
        make_tunable(self, PpfParams, TUNABLE, lambda: self.params, self._retune,
                     lambda p: d if isinstance(d := self._design(p), str) else None)
        self.modes = len(self.params.gains)
        self._mode_names = tuple(f"mode_{i + 1}" for i in range(self.modes))
        self._sensor_limit = self.config.plant.sensor_limit_v
        self._estimates: dict[int, Estimates] = {}
        self._latest: Estimates | None = None
        self._pending: dict[int, float] = {}
        self.command_publisher(c.ACTUATOR_COMMAND, c.PZT_ACTUATOR)
        self.listen(c.PZT_SENSOR_TOPIC, "sensor", self._read_sensor, self._on_sensor)
        self.listen(c.ESTIMATES, "estimates", self._read_estimates, self._on_estimates)
        self.watch_estop()
        self.get_logger().info(f"PPF on {self.modes} modes, gains G = {design.gains}, "
                               f"eq. 52 margin {design.margin:.3g}")

    def health(self, last: dict[str, int]) -> Health:
        """Adds whether the filters act, and the design's margin to eq. 52 [1]."""
        h = super().health(last)
        h.values.update(active=self.controller.active, eq52_margin=self.controller.design.margin)
        return h

    def _design(self, p: PpfParams) -> Any:
        """The PPF of ``p`` (eqs. 57-63), or why eq. 52 refuses it."""
        if hasattr(self, "modes") and len(p.gains) != self.modes:
            return (f"parameter gains has {len(p.gains)} values; allowed: {self.modes}, one "
                    "per controlled mode (fixed while the node runs)")
        try:
            return build_ppf(p, self._modal, self.config.modal)
        except PpfStabilityError as exc:
            return str(exc)

    def _retune(self, p: PpfParams) -> None:
        """Live tuning: the filters start afresh with the new design (at the next
        converged estimate, as after an e-stop)."""
        self.params = p
        self.controller = PpfController(self._design(p), 1.0 / self.rate)

    def _read_sensor(self, msg: JointStateData) -> float:
        return entry(msg, c.PZT_SENSOR, "effort", self._sensor_limit)

    def _read_estimates(self, msg: JointStateData) -> Estimates:
        # once a sample: plain floats (numpy would cost more than the rest)
        freqs = tuple(entry(msg, name, "position", self.rate / 2) for name in self._mode_names)
        flag_value = entry(msg, c.CONVERGED_ENTRY, "position")
        if flag_value not in (0.0, 1.0):
            raise MessageError(f"'converged' = {flag_value}; allowed: 0 or 1")
        flag = flag_value == 1.0
        if flag and min(freqs) <= 0:
            raise MessageError(f"frequencies {list(freqs)} Hz; allowed: > 0 and <= "
                               f"{self.rate / 2:g} (Nyquist)")
        return freqs, flag

    def _on_estimates(self, ns: int, estimates: Estimates) -> None:
        self._latest = estimates
        if self.sync.lockstep:
            self._estimates[ns] = estimates
            waiting = stamp_ns(index_of(ns, self.rate) + 1, self.rate)
            if waiting in self._pending:
                self._answer(waiting, self._pending.pop(waiting), estimates)

    def _on_sensor(self, ns: int, y: float) -> None:
        if not self.sync.lockstep:
            self._answer(ns, y, self._latest)
            return
        k = index_of(ns, self.rate)
        if k == 0:
            self._answer(ns, y, None)
            return
        previous = self._estimates.pop(stamp_ns(k - 1, self.rate), None)
        if previous is None:
            self._pending[ns] = y
            return
        self._answer(ns, y, previous)

    def _answer(self, ns: int, y: float, estimates: Estimates | None) -> None:
        if self.estopped:                 # the plant holds the inputs at zero: so do we,
            if self.controller.active:    # and the filters start again afterwards
                self.controller.deactivate()
            estimates = None
        elif estimates is not None and estimates[1] and not self.controller.active:
            self.controller.activate(np.array(estimates[0]), y)
            self.get_logger().info(f"PPF on, filters at {list(estimates[0])} Hz")
        elif estimates is not None and not estimates[1] and self.controller.active:
            self.controller.deactivate()         # the estimator doubts its model: PD only
            self.get_logger().warning("PPF off: the estimator is estimating again")
        v_in = self.controller.step(y)
        self.send_command(ns, v_in)
        for old in [k for k in self._estimates if k < ns]:
            del self._estimates[old]


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run flexarm_ros ppf_node``."""
    run_node("ppf_node", PpfNode, spin_node, args)


if __name__ == "__main__":
    main()
