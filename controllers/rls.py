"""RLS estimation of the structural transfer function G21(s) = V_s(s) / tau(s).

Paper section III.C, eqs. 64-77, with the switch-off rule of eq. 80.

The plant's sensor voltage over hub torque is ``G(s) = Z(s) / R(s)`` with
``R(s) = s^n + a_{n-1} s^{n-1} + ... + a_0`` (eq. 65) and ``Z(s)`` of degree
``m = n - 2`` (eq. 66); for two flexible modes n = 4 and the seven parameters are
``Phi = [b2 b1 b0 a3 a2 a1 a0]`` (eq. 69). Filtering eq. 68 by ``1/Lambda(s)``
(eq. 70) gives the linear model ``z = Phi^T phi`` (eq. 71).

Design choices (the paper leaves them out; see the closing notes of the issue):

* **Time scaling.** The estimator works in ``s' = s / omega_r``; with
  ``omega_r = 2 pi 4 rad/s`` the coefficients of R are of order one instead of
  spanning 1 to 5e5. The frequencies are ``omega_r`` times the roots of R'.
* **Lambda(s') = (s' + lambda)^n**, and exact regressor filters
  (:mod:`controllers.rls_filters`): ZOH on the held torque, a causal cubic hold on
  the sensor voltage. A ZOH there biases the estimates, because the terms of the
  regression nearly cancel.
* **The recursion** is the exact minimiser of the cost (75) over the samples:
  RLS with forgetting factor ``exp(-beta dt)`` and sample weights ``dt / m_s^2``.
  As ``dt -> 0`` it becomes eqs. 76-77. Euler integration of eq. 77 instead
  diverges at 1 kHz for the large P0 that an unbiased start needs
  (tests/test_rls.py shows both). While ``||P||_F > R0`` the forgetting is
  suspended, so P stays bounded by R0 (the role of eq. 77's second branch).
* **Convergence (eq. 80).** The normalised error must stay below the threshold
  for ``hold_s``; because that holds trivially while signals are small, the flag
  also requires excitation (``trace P <= excitation_ratio * P0``) and estimates
  that moved by less than ``settle_tolerance`` (relative) over the same window.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from controllers.rls_filters import (
    FilterMatrices,
    FilterState,
    filters_update,
    regressor_filters,
)
from controllers.rls_params import RlsParams
from controllers.rls_roots import denominator_roots
from controllers.validation import Validation, validate
from flexarm_ros.model.kernels import bind, kernel, record

Array = NDArray[np.float64]


class RlsConstants(NamedTuple):
    """The estimator's constants, as its kernel takes them."""

    torque_scale: float
    """Torque signal scale [N m]."""
    voltage_scale: float
    """Sensor signal scale [V]."""
    alpha: float
    """alpha of m_s^2 (eq. 74)."""
    dt: float
    """Sample period [s]."""
    r0: float
    """Bound R0 on ||P||_F (eq. 77)."""
    forget: float
    """Per-sample forgetting factor exp(-beta dt)."""
    threshold: float
    """Eq. 80's threshold on the normalised error."""
    hold: int
    """Samples the conditions must hold."""
    excitation: float
    """trace(P) must fall below this times p0."""
    p0: float
    """P(0) = p0 I."""
    settle: float
    """Largest relative change of the estimates over the window."""
    omega_r: float
    """Time scale omega_r [rad/s]."""


SCALARS = np.dtype([("k", np.int64), ("error", np.float64), ("quiet", np.int64),
                    ("converged", np.bool_), ("converged_at", np.float64),
                    ("window_count", np.int64), ("window_head", np.int64),
                    ("count", np.int64), ("candidate", np.bool_), ("next_try", np.int64),
                    ("recorded", np.int64)])
"""The estimator's scalar state: samples processed, the normalised error epsilon of
eq. 73, samples with |epsilon| below the threshold, the flag and its time [s], the ring
of recent estimates (filled rows, next row), how many modes the roots give, a flag
candidate waiting for its validation, the first sample of the next try, and the samples
recorded for the validation."""


class RlsState(NamedTuple):
    """The estimator's state (kernel state, updated in place)."""

    theta: Array
    """Phi = [b_m ... b_0, a_{n-1} ... a_0] in scaled time (eq. 69)."""
    p: Array
    """The covariance P of eq. 77."""
    pphi: Array
    """Scratch: P phi."""
    scratch: Array
    """Scratch: phi, then the filters' scratch."""
    freqs: Array
    """Natural frequencies of the roots of R [Hz], ascending."""
    zetas: Array
    """Their damping ratios [1]."""
    window: Array
    """Ring of the last ``hold + 1`` frequency estimates."""
    scalars: np.recarray
    """One record of :data:`SCALARS`."""
    record_u: Array
    """The scaled torques since the start, for the validation of a flag candidate."""
    record_y: Array
    """The scaled sensor voltages since the start."""


@kernel
def rls_update(fm: FilterMatrices, fs: FilterState, c: RlsConstants, s: RlsState,
               torque_prev: float, voltage: float) -> bool:
    """One estimator sample (eqs. 71-77, 80); returns True when eq. 80's tests pass and
    the candidate waits for its validation (:meth:`RlsEstimator.validate`)."""
    sc = s.scalars[0]
    sc.k += 1
    if sc.converged:
        return False
    theta, p, pphi = s.theta, s.p, s.pphi
    npar = theta.size
    phi = s.scratch[:npar]
    u, y = torque_prev / c.torque_scale, voltage / c.voltage_scale
    if sc.recorded < s.record_u.size:
        s.record_u[sc.recorded] = u
        s.record_y[sc.recorded] = y
        sc.recorded += 1
    z = filters_update(fm, fs, u, y, phi, s.scratch[npar:])
    phi2 = 0.0
    fit = 0.0
    for i in range(npar):
        phi2 += phi[i] * phi[i]
        fit += theta[i] * phi[i]
    m2 = 1.0 + c.alpha * phi2                                       # eq. 74
    residual = z - fit
    sc.error = residual / m2                                        # eq. 73
    w = c.dt / m2
    frob = 0.0
    for i in range(npar):
        for j in range(npar):
            frob += p[i, j] * p[i, j]
    # eq. 77's bound, on the Frobenius norm (cheap, and >= the spectral norm)
    lam = c.forget if math.sqrt(frob) <= c.r0 else 1.0
    quad = 0.0
    for i in range(npar):
        acc = 0.0
        for j in range(npar):
            acc += p[i, j] * phi[j]
        pphi[i] = acc
        quad += phi[i] * acc
    g = w / (lam + w * quad)
    for i in range(npar):
        theta[i] += pphi[i] * g * residual                          # eq. 76
    for i in range(npar):                                           # eq. 77, symmetric
        for j in range(i, npar):
            upper = (p[i, j] - pphi[i] * g * pphi[j]) / lam
            lower = (p[j, i] - pphi[j] * g * pphi[i]) / lam
            p[i, j] = 0.5 * (upper + lower)
            p[j, i] = p[i, j]
    n = fs.xu.size
    sc.count = denominator_roots(theta[npar - n:], c.omega_r, s.freqs, s.zetas)
    return _check_convergence(c, s)


@kernel
def _check_convergence(c: RlsConstants, s: RlsState) -> bool:
    """Eq. 80 (|eps| below the threshold for ``hold`` samples) and excitation and settled
    estimates over the window; sets the flag and its time."""
    sc = s.scalars[0]
    window, freqs, count = s.window, s.freqs, sc.count
    sc.quiet = sc.quiet + 1 if abs(sc.error) < c.threshold else 0
    rows, modes = window.shape
    head = sc.window_head
    for j in range(modes):
        window[head, j] = freqs[j] if j < count else math.nan
    sc.window_head = (head + 1) % rows
    filled = min(sc.window_count + 1, rows)
    sc.window_count = filled
    if sc.quiet < c.hold or filled <= c.hold:
        return False
    trace = 0.0
    for i in range(s.p.shape[0]):
        trace += s.p[i, i]
    if trace > c.excitation * c.p0:
        return False
    for r in range(filled):                     # row ``head`` holds the current estimates
        for j in range(modes):
            spread = abs(window[r, j] - window[head, j]) / window[head, j]
            if not spread <= c.settle:
                return False
    if sc.k < sc.next_try:
        return False
    sc.candidate = True
    return True


class RlsEstimator:
    """Recursive least squares with forgetting on G21, with the eq. 80 switch-off.

    The state lives in :attr:`state` and the filters' (:class:`RegressorFilters`),
    advanced by the compiled :func:`rls_update`; the attributes below read it.
    """

    def __init__(self, settings: RlsParams, dt: float) -> None:
        n_par = settings.parameters
        self.s = settings
        self.dt = dt
        self.filters = regressor_filters(settings, dt)
        n = self.filters.n
        hold = max(1, round(settings.hold_s / dt))
        self.constants = RlsConstants(
            settings.torque_scale_nm, settings.voltage_scale_v, settings.alpha, dt,
            settings.r0, math.exp(-settings.forgetting * dt), settings.error_threshold, hold,
            settings.excitation_ratio, settings.p0, settings.settle_tolerance,
            2.0 * math.pi * settings.time_scale_hz)
        capacity = max(1, round(settings.record_s / dt))
        self.state = RlsState(np.array(settings.initial, dtype=float),
                              np.eye(n_par) * settings.p0, np.zeros(n_par),
                              np.zeros(n_par + n), np.zeros(n), np.zeros(n),
                              np.zeros((hold + 1, n // 2)), record(SCALARS),
                              np.zeros(capacity), np.zeros(capacity))
        self.check_every = max(1, round(settings.check_s / dt))
        self.validations: list[tuple[float, Validation]] = []
        """Every flag candidate: (time [s], how it stood against its data)."""
        self._scalars = self.state.scalars[0]
        # plain ndarray views of the fields read every sample: a record's attribute
        # costs ~2 us (numpy's __getattribute__), an element of a view ~0.1 us
        self._flag = self.state.scalars["converged"]
        self._count = self.state.scalars["count"]
        self._settling = 0
        self._update = bind(rls_update, self.filters.matrices, self.filters.state,
                            self.constants, self.state, floats=2)
        """:func:`rls_update` on this estimator's state (its arrays are written in place)."""
        self._scalars.count = denominator_roots(self.theta[-n:], self.constants.omega_r,
                                                   self.state.freqs, self.state.zetas)

    @property
    def theta(self) -> Array:
        """Phi = [b_m ... b_0, a_{n-1} ... a_0] in scaled time (eq. 69)."""
        return self.state.theta

    @property
    def p(self) -> Array:
        """The covariance P of eq. 77."""
        return self.state.p

    @property
    def k(self) -> int:
        """Samples processed."""
        return int(self._scalars.k)

    @property
    def time(self) -> float:
        """Time of the last processed sample [s]."""
        return (self.k - 1) * self.dt

    @property
    def error(self) -> float:
        """Normalised error epsilon of eq. 73 at the last sample."""
        return float(self._scalars.error)

    @property
    def converged(self) -> bool:
        """The flag of eq. 80 (with the excitation and settling tests)."""
        return bool(self._flag[0])

    @property
    def converged_at_s(self) -> float | None:
        """Time the flag rose [s], or None."""
        return float(self._scalars.converged_at) if self.converged else None

    @property
    def frequencies_hz(self) -> Array:
        """Estimated natural frequencies [Hz], ascending."""
        return self.state.freqs[:int(self._count[0])].copy()

    @property
    def damping_ratios(self) -> Array:
        """Estimated damping ratios [1], in the order of :attr:`frequencies_hz`."""
        return self.state.zetas[:int(self._count[0])].copy()

    def warm_up(self) -> None:
        """Load the compiled kernels (a first call costs tens of milliseconds) on
        throwaway state, so that the first sample of a run does not pay for it."""
        spare = RlsEstimator(self.s, self.dt)
        spare.update(0.0, 0.0)
        spare.update(0.0, 0.0)

    @property
    def settle_samples(self) -> int:
        """Samples the regressor filters need to forget their start (20 time constants
        of the pole of Lambda, 0.4 s by default): no parameter update meanwhile."""
        pole = self.s.filter_pole * 2.0 * math.pi * self.s.time_scale_hz     # [rad/s]
        return max(1, round(20.0 / pole / self.dt))

    def update(self, torque_prev: float, voltage: float, skipped: int = 0,
               hub_rate: float = math.nan, actuator: float = 0.0) -> bool:
        """Process one sample; return True on the sample where the flag rises.

        Parameters
        ----------
        torque_prev
            Hub torque [N m] held over the interval that ends at this sample.
        voltage
            PZT sensor voltage [V] at this sample.
        skipped
            Samples missing since the previous call (lost messages on a realtime
            link). The filters assume one sample period between calls, so after a gap
            they restart from this sample and Phi, P stay as they are for
            :attr:`settle_samples` samples, until the filters' start has died out.
        hub_rate, actuator
            The hub rate [rad/s] and the actuator command [V]; the paper's estimator does
            not use them (the robust one, :class:`~controllers.srivc.SrivcEstimator`,
            does).
        """
        if skipped > 0 and not self.converged:
            self.filters.restart()
            self._settling = self.settle_samples
            self._fill_gap(skipped)
        if self._settling > 0 and not self.converged:
            self._settling -= 1
            self._scalars.k += 1
            u = float(torque_prev) / self.s.torque_scale_nm
            y = float(voltage) / self.s.voltage_scale_v
            self.filters.update(u, y)
            self._record(u, y)
            return False
        due = self._update(float(torque_prev), float(voltage))
        return self.validate() if due else False

    def _record(self, u: float, y: float) -> None:
        """Append a scaled sample to the validation's record (the kernel does it too)."""
        s, sc = self.state, self._scalars
        if sc.recorded < s.record_u.size:
            s.record_u[sc.recorded] = u
            s.record_y[sc.recorded] = y
            sc.recorded += 1

    def _fill_gap(self, skipped: int) -> None:
        """Keep the record's time base across lost samples: their torque and sensor value
        are unknown (NaN); the validation solves for the torques."""
        s, sc = self.state, self._scalars
        end = min(int(sc.recorded) + skipped, s.record_u.size)
        s.record_u[sc.recorded:end] = math.nan
        s.record_y[sc.recorded:end] = math.nan
        sc.recorded = end

    def validate(self) -> bool:
        """Raise the flag on a candidate only if its model explains the data and the data
        determine its modes (:mod:`controllers.validation`: fit >= ``fit_min``, each mode
        1 % off fits ``determined_ratio`` times worse). A refused candidate is tried again
        ``check_s`` later. True when the flag rises."""
        sc, s, n = self._scalars, self.state, self.filters.n
        sc.candidate = False
        count = int(sc.recorded)
        check = validate(s.record_u[:count], s.record_y[:count], s.theta[:n - 1],
                         s.theta[n - 1:], self.constants.omega_r, self.dt, self.s.modes)
        self.validations.append(((self.k - 1) * self.dt, check))
        if check.fit >= self.s.fit_min and check.determined >= self.s.determined_ratio:
            sc.converged = True
            sc.converged_at = (sc.k - 1) * self.dt
            return True
        sc.next_try = sc.k + self.check_every
        return False
