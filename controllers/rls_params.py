"""The estimator's parameters (paper section III.C, and the robust method's).

``rls.method`` chooses the estimator: ``paper`` is the paper's RLS
(:mod:`controllers.rls`), ``srivc`` the refined instrumental variable method
(:mod:`controllers.srivc`). The regressor filters, the time scale and the flag's hold
are shared.
"""

from __future__ import annotations

from dataclasses import dataclass

from flexarm_ros.model.schema import ConfigError, spec, spec_default

METHODS = ("paper", "srivc")
"""The estimators ``rls.method`` chooses between."""


@dataclass(frozen=True)
class RlsParams:
    """RLS estimator of G21, eqs. 64-80 (constants the paper leaves out)."""

    modes: int = spec("1", "flexible modes estimated", low=1, high=4)
    time_scale_hz: float = spec("Hz", "time scaling omega_r / 2 pi", low=0.0, low_open=True)
    filter_pole: float = spec("1", "pole of Lambda(s') = (s' + lambda)^n, scaled units",
                              low=0.0, low_open=True)
    initial: tuple[float, ...] = spec("1", "initial estimate Phi_0 (Table 1: ones)",
                                      low=-1e12, high=1e12)
    p0: float = spec("1", "P(0) = p0 I", low=0.0, low_open=True)
    r0: float = spec("1", "bound R0 on ||P|| (eq. 77)", low=0.0, low_open=True)
    forgetting: float = spec("1/s", "forgetting factor beta (eq. 75)", low=0.0)
    alpha: float = spec("1", "normalisation alpha of m_s^2 (eq. 74)", low=0.0, low_open=True)
    error_threshold: float = spec("1", "eq. 80 threshold on the normalised error",
                                  low=0.0, low_open=True)
    hold_s: float = spec("s", "time the conditions must hold (eq. 80: 1 s)",
                         low=0.0, low_open=True)
    settle_tolerance: float = spec("1", "largest relative change of the estimates over "
                                   "hold_s", low=0.0, low_open=True)
    excitation_ratio: float = spec("1", "trace(P) must fall below this times p0",
                                   low=0.0, low_open=True, high=1.0)
    sensor_hold_order: int = spec("1", "polynomial hold of the sensor path (0 ZOH .. 3)",
                                  low=0, high=3)
    torque_scale_nm: float = spec("N m", "torque signal scale", low=0.0, low_open=True)
    voltage_scale_v: float = spec("V", "sensor signal scale", low=0.0, low_open=True)
    method: str = spec_default("paper", "1", "estimator: 'paper' (the paper's RLS, eqs. 64-80) "
                               "or 'srivc' (refined instrumental variables, unbiased under "
                               "sensor noise)", choices=METHODS)
    check_s: float = spec_default(0.25, "s", "srivc: how often the record is solved",
                                  low=0.0, low_open=True, high=10.0)
    iterations: int = spec_default(2, "1", "srivc: refinement iterations per solve",
                                   low=1, high=20)
    uncertainty: float = spec_default(1.5e-3, "1", "srivc: the flag needs each frequency's "
                                      "standard deviation, times uncertainty_factor, below "
                                      "this share of it", low=0.0, low_open=True, high=1.0)
    uncertainty_factor: float = spec_default(1.0, "1", "srivc: how many standard deviations "
                                             "the uncertainty test counts", low=1.0,
                                             high=100.0)
    fit_min: float = spec_default(0.99, "1", "the flag needs the model's simulated output to "
                                  "explain this share of the sensor's variance since the "
                                  "estimator started (both methods)", low=0.0, high=1.0)
    determined_ratio: float = spec_default(2.0, "1", "the flag needs each mode's frequency "
                                           "1 % off to fit the data this many times worse "
                                           "(the data determine it; controllers/"
                                           "validation.py)", low=1.0)
    record_s: float = spec_default(60.0, "s", "srivc: the longest record kept", low=1.0,
                                   high=3600.0)
    rest_s: float = spec_default(0.5, "s", "srivc: a record with no estimate starts again "
                                 "after the plant has been quiet this long", low=0.0,
                                 low_open=True, high=60.0)
    rest_level: float = spec_default(0.25, "1", "srivc: quiet means |torque| and |sensor| "
                                     "below this, in their scaled units", low=0.0,
                                     low_open=True)
    max_damping: float = spec_default(0.5, "1", "srivc: the flag needs every mode's damping "
                                      "ratio below this (a vibration mode)", low=0.0,
                                      low_open=True, high=1.0)
    max_frequency_ratio: float = spec_default(0.1, "1", "srivc: the flag needs every mode "
                                              "below this share of the sample rate (10 "
                                              "samples per period)", low=0.0, low_open=True,
                                              high=0.5)
    readapt: bool = spec_default(False, "1", "srivc: after the flag, test the frozen model on "
                                 "the start of every slew, and estimate again when it fails "
                                 "(controllers/monitor.py)")
    monitor_s: float = spec_default(0.5, "s", "srivc: the slew test's window", low=0.05,
                                    high=10.0)
    monitor_threshold: float = spec_default(0.05, "1", "srivc: the slew test fails above "
                                            "this share of unexplained signal", low=0.0,
                                            low_open=True)
    slew_level: float = spec_default(2.0, "1", "srivc: a slew test needs the torque to reach "
                                     "this (scaled) in its window", low=0.0, low_open=True)
    friction: bool = spec_default(True, "1", "srivc: model the hub's Coulomb friction as an "
                                  "input -sign(hub rate), and stop the record once the hub "
                                  "sticks")
    stick_rate_rad_s: float = spec_default(2e-3, "rad/s", "srivc: below this hub rate the "
                                           "hub is at rest", low=0.0, low_open=True)
    stick_s: float = spec_default(0.05, "s", "srivc: the hub sticks once at rest this long "
                                  "after moving", low=0.0, low_open=True, high=10.0)

    @property
    def parameters(self) -> int:
        """Length of Phi: b_m..b_0 and a_(n-1)..a_0, ``4 modes - 1``."""
        return 4 * self.modes - 1

    def validate(self, where: str) -> None:
        """Phi_0 must have 4 modes - 1 entries, and R0 >= P0."""
        if len(self.initial) != self.parameters:
            raise ConfigError(f"rls.initial has {len(self.initial)} values; allowed: "
                              f"{self.parameters} (b_m..b_0 a_(n-1)..a_0 for {self.modes} "
                              "modes)")
        if self.r0 < self.p0:
            raise ConfigError(f"rls.r0 = {self.r0:g} is below rls.p0 = {self.p0:g}; "
                              "allowed: r0 >= p0")


@dataclass(frozen=True)
class StartParams:
    """When the estimator joins the stream (the ROS-free loop's ``estimator_start_s``)."""

    start_after_s: float = spec_default(0.0, "s", "ignore the samples stamped less than this "
                                        "after the first one seen (0: every sample)", low=0.0,
                                        high=86400.0)
