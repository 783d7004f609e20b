"""``rls_node``: the RLS estimator of G21 (eqs. 64-80) as a ROS 2 node.

Pairs the hub state (its effort: the torque applied over the interval ending at the
sample) with the PZT sensor voltage of the same stamp, updates the estimator in stamp
order (:mod:`controllers.pairing`) and publishes the estimates every sample. A lost
sample restarts the regressor filters (:class:`~controllers.pairing.SampleGaps`). When
the flag's tests pass, the estimates freeze and the latched ``converged`` flag turns
true; with ``readapt`` it can turn false again (then the actuator command is read too).
"""

from __future__ import annotations

from typing import Any

from controllers.estimator import flag_change, make_estimator
from controllers.node_base import ControllerNode
from controllers.pairing import HeldCommands, InOrderPairs, SampleGaps
from controllers.ppf import collocated_residues
from controllers.rls_params import RlsParams, StartParams
from flexarm_ros.model.modal import modes_of
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.cdr import JointStateData, encode_bool, encode_joint_state
from flexarm_ros.ros.diagnostics import Health
from flexarm_ros.ros.messages import entry
from flexarm_ros.ros.params import declare, field_values, run_node
from flexarm_ros.ros.spin import spin_node


def estimate_names(modes: int) -> tuple[str, ...]:
    """Entry names of the estimates message: mode_1 .. mode_n, then 'converged'."""
    return (*(f"mode_{i + 1}" for i in range(modes)), c.CONVERGED_ENTRY)


class RlsNode(ControllerNode):
    """One estimator update per paired sample."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("rls_node", **node_kwargs)
        self.params = declare(self, RlsParams, field_values(self.config.rls))
        self.rate = self.declare_rate()
        self._start_ns = round(declare(self, StartParams, {"start_after_s": 0.0}
                                       ).start_after_s * 1e9)
        self._first_ns: int | None = None
        self.estimator = make_estimator(
            self.params, 1.0 / self.rate,
            collocated_residues(None if self.config.modal.given else modes_of(self.config.model),
                                self.params.modes, self.config.modal))
        self.estimator.warm_up()
        self.names = estimate_names(self.params.modes)
        self._torque_limit = self.config.plant.torque_limit_nm
        self._sensor_limit = self.config.plant.sensor_limit_v
        self._actuator_limit = self.config.plant.actuator_limit_v
        self._pairs = InOrderPairs()
        self._gaps = SampleGaps(self.rate)
        self._lost_seen = self._missed = self._missed_logged = 0
        self._actuator = HeldCommands(self.rate)
        self._pub = self.advertise(c.ESTIMATES)
        self._flag = self.advertise(c.CONVERGED)
        self._flag.publish(encode_bool(False))
        self.listen(c.HUB_STATE, "hub state", self._read_hub,
                    lambda ns, hub: self._feed(self._pairs.add(0, ns, hub)))
        self.listen(c.PZT_SENSOR_TOPIC, "sensor", self._read_voltage,
                    lambda ns, v: self._feed(self._pairs.add(1, ns, v)))
        self.listen(c.ACTUATOR_COMMAND, "actuator", self._read_actuator, self._actuator.add)
        self.watch_estop()
        self._paused = 0
        self.get_logger().info(
            f"{self.params.method} estimator of G21 with {self.params.modes} modes, time scale "
            f"{self.params.time_scale_hz:g} Hz, P0 = {self.params.p0:g}")

    def health(self, last: dict[str, int]) -> Health:
        """Adds the estimator's state, its error (eq. 73) and the estimates [Hz]."""
        h, est = super().health(last), self.estimator
        freqs = est.frequencies_hz[:self.params.modes]
        h.values.update({"state": "converged" if est.converged else "estimating",
                         "error": float(getattr(est, "error", float("nan")))})
        h.values.update({f"mode_{i + 1}_hz": float(f) for i, f in enumerate(freqs)})
        return h

    def _read_hub(self, msg: JointStateData) -> tuple[float, float]:
        return (entry(msg, c.HUB_JOINT, "effort", self._torque_limit),
                entry(msg, c.HUB_JOINT, "velocity", c.HUB_RATE_LIMIT_RAD_S))

    def _read_voltage(self, msg: JointStateData) -> float:
        return entry(msg, c.PZT_SENSOR, "effort", self._sensor_limit)

    def _read_actuator(self, msg: JointStateData) -> float:
        return entry(msg, c.PZT_ACTUATOR, "effort", self._actuator_limit)

    def _skipped(self, ns: int) -> int:
        """Samples lost before this one. In lockstep the stamps are the sample grid, and
        a gap in them is a loss. In realtime a jump of whole periods is one too while the
        stamps are on a grid (the emulated plant): a sample of which neither message came,
        e.g. dropped from a full history while this node was stalled. A driver's stamps
        come from its clock, and a late tick is no loss: there only a sample the pairing
        gave up counts (:class:`~controllers.pairing.SampleGaps`)."""
        gap = self._gaps.gap(ns)
        lost, self._lost_seen = self._pairs.lost - self._lost_seen, self._pairs.lost
        skipped = (gap if self.sync.lockstep else max(gap, lost) if self._gaps.on_grid
                   else lost)
        self._missed += skipped
        if skipped and self._missed >= self._missed_logged + 100 * bool(self._missed_logged):
            self.get_logger().warning(
                f"{self._missed} samples missed ({self._pairs.lost} without both the hub "
                "state and the sensor voltage): the regressor filters restart after each gap")
            self._missed_logged = self._missed
        return skipped

    def _feed(self, pairs: list[tuple[int, float, float]]) -> None:
        for ns, (torque, rate), voltage in pairs:
            self._update(ns, torque, rate, voltage)

    def _update(self, ns: int, torque: float, rate: float, voltage: float) -> None:
        self._first_ns = ns if self._first_ns is None else self._first_ns
        n = self.params.modes
        if ns - self._first_ns < self._start_ns:    # not started yet: no estimate
            self.send(self._pub, encode_joint_state(ns, self.names, (0.0,) * (n + 1),
                                                    (0.0,) * (n + 1)))
            return
        skipped = self._skipped(ns)
        if self.estopped:                   # the e-stop holds: pause, no estimate moves
            self._paused += 1
            return self._publish(ns, False)
        skipped, self._paused = skipped + self._paused, 0     # a pause is a gap
        self._publish(ns, self.estimator.update(torque, voltage, skipped, hub_rate=rate,
                                                actuator=self._actuator.held_over(ns)))

    def _publish(self, ns: int, changed: bool) -> None:
        est, n = self.estimator, self.params.modes
        flag = 1.0 if est.converged else 0.0
        # 0: no estimate yet (NaN); plain floats, as np.nan_to_num cost ~20 us a call
        freqs = [f if f == f else 0.0 for f in est.frequencies_hz[:n].tolist()]
        zetas = [z if z == z else 0.0 for z in est.damping_ratios[:n].tolist()]
        self.send(self._pub, encode_joint_state(ns, self.names, (*freqs, flag), (*zetas, 0.0)))
        if changed:
            self._flag.publish(encode_bool(est.converged))
            warn, line = flag_change(est, n)
            (self.get_logger().warning if warn else self.get_logger().info)(line)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run flexarm_ros rls_node``."""
    run_node("rls_node", RlsNode, spin_node, args)


if __name__ == "__main__":
    main()
