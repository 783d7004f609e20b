"""The robust estimator of G21: refined instrumental variables (``rls.method: srivc``).

Young's simplified refined instrumental variable method for continuous-time models
(SRIVC; Young and Jakeman 1980, the CONTSID toolbox's ``srivc``), on a growing record
of the samples:

1. **Bootstrap.** The paper's regression (eq. 71, filters ``1/Lambda``) by least
   squares over the record; unstable roots of R are reflected into the left half plane.
2. **Refinement**, twice per check: prefilter everything by ``1/A_hat(s')`` (the current
   denominator), simulate the auxiliary model ``x_hat = B_hat/A_hat tau``, and solve the
   IV normal equations ``sum zeta phi^T theta = sum zeta z``, whose instruments ``zeta``
   come from ``x_hat`` instead of the noisy sensor. Output noise is uncorrelated with
   the instruments, so the estimates are unbiased where least squares is biased (the
   paper's RLS drifts +19 % on the second mode at 5 mV RMS of noise, +64 % at 20 mV).
   With the prefilter ``1/A_hat`` the equation error is close to the white output noise,
   which makes the estimates efficient and their covariance
   ``sigma^2 (sum zeta zeta^T)^-1`` honest.
3. **The flag** rises only when, at every check over the last ``hold_s``, each
   frequency's standard deviation (the covariance through the roots' Jacobian) times
   ``uncertainty_factor`` is below ``uncertainty`` of the frequency, the model's simulated
   output explains the record (fit >= ``fit_min``), every mode is a plausible vibration
   mode (damping ratio in (0, ``max_damping``), frequency below ``max_frequency_ratio``
   of the sample rate), and the estimates have moved by less than ``settle_tolerance``.
   Where the data cannot tell, it waits.

Every ``check_s`` the record is solved again (the node and the ROS-free loop at the same
samples); between checks the estimates hold. The record starts at the estimator's first
sample, taken to be at rest. Only a record that began at rest may flag: one whose first
sample is quiet, or one started again after ``rest_s`` of quiet. A record that starts
with the plant moving (a late start, or a lost sample, which restarts the filters) is
started again once the plant has been quiet for ``rest_s``: filtered from rest, it can
give a stable model that fits well and is wrong (1-13 % off, started 4-18 samples into
a slew on config/rig.yaml).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from controllers.monitor import (
    IDLE,
    Window,
    frozen_model,
    is_slew,
    slew_statistic,
    watch_slews,
)
from controllers.rls_filters import (
    RegressorFilters,
    filters_update,
    regressor_filters,
    zoh_and_polynomial_hold,
)
from controllers.rls_params import RlsParams
from controllers.rls_roots import frequencies_from_denominator, is_stable, reflect
from controllers.srivc_kernels import (
    Sums,
    auxiliary_output,
    hold_states,
    normal_sums,
    regressors,
    zoh_states,
)
from flexarm_ros.model.kernels import kernel, record

Array = NDArray[np.float64]


class Record(NamedTuple):
    """The samples since the record started (kernel state)."""

    u: Array
    """Scaled torque held over the interval that ends at each sample."""
    friction: Array
    """-sign(hub rate) over that interval (the shape of the Coulomb friction), or 0."""
    actuator: Array
    """Scaled actuator command held over that interval (0 while the PPF is off)."""
    y: Array
    """Scaled sensor voltage at each sample."""
    phi: Array
    """The paper's regressor (filters 1/Lambda), for the bootstrap, shape (N, p)."""
    z: Array
    """The paper's z, for the bootstrap."""
    count: Array
    """One element: how many samples the record holds."""


class SampleConstants(NamedTuple):
    """What the per-sample kernel needs (kernel constants)."""

    torque_scale: float
    """[N m]."""
    voltage_scale: float
    """[V]."""
    friction: bool
    """Record the friction's shape and freeze the record when the hub sticks."""
    stick_rate: float
    """Below this hub rate the hub is at rest [rad/s]."""
    stick_samples: int
    """At rest this many samples after moving: stuck."""
    rest_samples: int
    """Quiet this many samples: the plant is at rest."""
    rest_level: float
    """Quiet: |u| and |y| below this (scaled units)."""
    check_every: int
    """Samples between solves."""


SCALARS = np.dtype([("k", np.int64), ("start", np.int64), ("quiet", np.int64),
                    ("moving", np.int64), ("stuck", np.int64), ("frozen", np.bool_),
                    ("rate", np.float64), ("has_estimate", np.bool_),
                    ("converged", np.bool_), ("due", np.bool_), ("test_due", np.bool_),
                    ("phase", np.int64), ("window_count", np.int64), ("held", np.int64),
                    ("rested", np.bool_)])
"""The estimator's per-sample state: samples seen, the sample the record started at,
quiet samples in a row, samples moving, samples stuck, whether the record is frozen, the
last hub rate [rad/s], whether a stable estimate exists, the flag, a solve due, a slew
test due, the monitor's phase and samples in it (:mod:`controllers.monitor`), samples
in a row with a small torque, and whether the record began with the plant at rest
(:func:`srivc_sample`)."""


@kernel
def srivc_sample(fm: object, fs: object, rec: Record, c: SampleConstants,
                 scalars: np.recarray, scratch: Array, window: Window, torque_prev: float,
                 voltage: float, hub_rate: float, actuator: float, monitor: bool) -> bool:
    """One sample: the friction's shape, the stick and rest watch, the record (before the
    flag) or, with ``monitor``, the slew monitor (after it). Returns True when Python has
    work: a solve (every ``check_every`` samples before the flag) or a slew test."""
    sc = scalars[0]
    sc.k += 1
    u = torque_prev / c.torque_scale
    y = voltage / c.voltage_scale
    v = actuator / c.voltage_scale
    shape = 0.0
    if c.friction and abs(sc.rate) > c.stick_rate:
        shape = -1.0 if sc.rate > 0 else 1.0
    sc.rate = hub_rate
    moving = abs(hub_rate) > c.stick_rate
    if not math.isnan(hub_rate):
        if moving:
            sc.moving += 1
            sc.stuck = 0
        else:
            sc.stuck += 1
            if (c.friction and sc.moving >= c.rest_samples and sc.stuck >= c.stick_samples
                    and not sc.converged):
                sc.frozen = True
    if sc.converged:
        held = abs(u) <= c.rest_level
        sc.held = sc.held + 1 if held else 0
        if not monitor:
            return False
        sc.test_due = watch_slews(window, sc, held, sc.held >= c.rest_samples, u, shape, v,
                                  y)
        return sc.test_due
    if not sc.frozen:
        append_sample(fm, fs, rec, scratch, u, shape, v, y)
    quiet = abs(y) <= c.rest_level and abs(u) <= c.rest_level
    sc.quiet = sc.quiet + 1 if quiet else 0
    if sc.k == 1:               # the first record began at rest if its first sample is
        sc.rested = quiet       # quiet (module docstring)
    if ((not sc.has_estimate or not sc.rested) and sc.quiet >= c.rest_samples
            and sc.k - sc.start > 2 * c.rest_samples):
        restart(fs, rec, sc, True)
    sc.due = sc.k % c.check_every == 0
    return sc.due


@kernel
def append_sample(fm: object, fs: object, rec: Record, scratch: Array, u: float,
                  friction: float, actuator: float, y: float) -> None:
    """Add one sample to the record (and run the bootstrap's filters on it)."""
    k = rec.count[0]
    if k < rec.u.size:
        rec.z[k] = filters_update(fm, fs, u, y, rec.phi[k], scratch)
        rec.u[k] = u
        rec.friction[k] = friction
        rec.actuator[k] = actuator
        rec.y[k] = y
        rec.count[0] = k + 1


@kernel
def restart(fs: object, rec: Record, sc: object, rested: bool) -> None:
    """Empty the record and start its filters again, from the next sample: at rest after
    ``rest_s`` of quiet (``rested``; only such a record may flag), or after a gap."""
    rec.count[0] = 0
    fs.xu[:] = 0.0
    fs.xy[:] = 0.0
    fs.started[0] = False
    sc.start = sc.k
    sc.quiet = 0
    sc.moving = 0
    sc.stuck = 0
    sc.frozen = False
    sc.has_estimate = False
    sc.phase = 0
    sc.rested = rested


class Check(NamedTuple):
    """One solve of the record."""

    k: int
    """The sample it was made at."""
    frequencies_hz: Array
    damping_ratios: Array
    relative_sigma: Array
    """Standard deviation of each frequency over the frequency [1]."""
    fit: float
    """1 - sum (y - x_hat)^2 / sum (y - mean y)^2."""


WARM_START_FIT = 0.5
"""A check starts its refinement from the last estimate only if that explained at least
this share of the record (fit, 1 - :attr:`SrivcEstimator.error`); else from the
bootstrap regression. Not the paper's (its RLS has no refinement): a fit under a half
is a model of something else, most often of the noise before any excitation."""


class SrivcEstimator:
    """SRIVC on G21 with the flag of the module docstring; the paper's estimator's
    interface (:class:`~controllers.rls.RlsEstimator`)."""

    def __init__(self, settings: RlsParams, dt: float, residues: Array | None = None) -> None:
        self.s = settings
        self.dt = dt
        self.n = 2 * settings.modes
        self.m = self.n - 2
        self.npar = 2 * self.n - 1
        self.base_inputs = 2 if settings.friction else 1
        """Inputs of the model: the torque, and with ``friction`` the friction's shape (a
        record restarted by the slew monitor also has the actuator)."""
        self.inputs = self.base_inputs
        self.residues = None if residues is None else np.asarray(residues, dtype=float)
        """The actuator-to-sensor residues of the estimated modes [V/V] (the slew
        monitor's ``G_22``); None: no monitor, the flag stays up."""
        self.monitoring = settings.readapt and self.residues is not None
        window = max(1, round(settings.monitor_s / dt))
        self.window = Window(np.zeros(window), np.zeros(window), np.zeros(window),
                             np.zeros(window))
        self.readaptations: list[tuple[float, float]] = []
        """Every slew test that lowered the flag: (time [s], statistic J)."""
        self.tests: list[tuple[float, float]] = []
        """Every slew test: (time [s], statistic J)."""
        self.omega_r = 2.0 * math.pi * settings.time_scale_hz
        self.check_every = max(1, round(settings.check_s / dt))
        self.hold_checks = max(1, math.ceil(settings.hold_s / settings.check_s))
        capacity = max(1, round(settings.record_s / dt))
        self.filters: RegressorFilters = regressor_filters(settings, dt)
        self.record = Record(np.zeros(capacity), np.zeros(capacity), np.zeros(capacity),
                             np.zeros(capacity), np.zeros((capacity, self.npar)),
                             np.zeros(capacity), np.zeros(1, dtype=np.int64))
        self.constants = SampleConstants(
            settings.torque_scale_nm, settings.voltage_scale_v, settings.friction,
            settings.stick_rate_rad_s, max(1, round(settings.stick_s / dt)),
            max(1, round(settings.rest_s / dt)), settings.rest_level, self.check_every)
        self.scalars = record(SCALARS)
        self._sc = self.scalars[0]
        self.estimates = np.full(settings.modes, math.nan)
        """The current frequency estimates [Hz] (NaN before the first), which the compiled
        loop copies into its histories each sample."""
        self._scratch = np.zeros(self.n)
        self.theta: Array | None = None
        """The last stable estimate [B_1, (B_2,) a_{n-1} .. a_0] (scaled time)."""
        self.checks: list[Check] = []
        self._start_seen = 0
        self._solved_count = -1
        self._converged_at: float | None = None
        self._freqs = np.full(settings.modes, math.nan)
        self._zetas = np.full(settings.modes, math.nan)
        self._error = math.nan
        self._states = (np.zeros((3, capacity, self.n)),
                        np.zeros((capacity, self.n)), np.zeros((capacity, self.n)),
                        np.zeros(capacity))
        width = 3 * (self.m + 1) + self.n
        self._rows = (np.zeros((capacity, width)), np.zeros((capacity, width)),
                      np.zeros(capacity))

    # -- the estimator's interface ---------------------------------------------------------
    @property
    def k(self) -> int:
        """Samples processed."""
        return int(self._sc.k)

    @property
    def converged(self) -> bool:
        """The flag of the module docstring."""
        return bool(self._sc.converged)

    @property
    def converged_at_s(self) -> float | None:
        """Time the flag rose [s], or None."""
        return self._converged_at

    @property
    def frozen(self) -> bool:
        """The hub moved and then stuck: the record stopped (a stuck hub clamps the beam,
        which the free-hub model does not describe)."""
        return bool(self._sc.frozen)

    @property
    def frequencies_hz(self) -> Array:
        """Estimated natural frequencies [Hz], ascending (NaN before the first estimate)."""
        return self._freqs.copy()

    @property
    def damping_ratios(self) -> Array:
        """Estimated damping ratios [1], in the order of :attr:`frequencies_hz`."""
        return self._zetas.copy()

    @property
    def error(self) -> float:
        """1 - fit of the last check: the share of the record the model leaves unexplained."""
        return self._error

    @property
    def time(self) -> float:
        """Time of the last processed sample [s]."""
        return (self.k - 1) * self.dt

    def warm_up(self) -> None:
        """Compile (or load) the kernels on throwaway state: once on a record without the
        actuator and once on one where it acted (the PPF's), whose regressor rows are
        wider and so another compiled version. Otherwise that version was compiled in
        the middle of a run, at the first refinement after the PPF began to act."""
        for actuator in (0.0, 0.05):
            spare = SrivcEstimator(self.s, self.dt)
            for k in range(self.check_every):
                spare.update(math.sin(0.01 * k), 0.1 * math.sin(0.02 * k), hub_rate=0.0,
                             actuator=actuator * math.sin(0.03 * k))
            spare.solve()

    def update(self, torque_prev: float, voltage: float, skipped: int = 0,
               hub_rate: float = math.nan, actuator: float = 0.0) -> bool:
        """Process one sample; return True on the sample where the flag rises or falls.

        ``skipped`` samples lost before this one break the record's filters: before the
        flag the record starts again (at the next quiet stretch, see the module
        docstring). ``hub_rate`` [rad/s] (the hub state's velocity, NaN if unknown) gives
        the shape of the hub's Coulomb friction, and tells when the hub sticks.
        ``actuator`` is the actuator command [V] held over the interval that ends at this
        sample (the slew monitor's input).
        """
        if skipped > 0 and not self.converged:
            restart(self.filters.state, self.record, self._sc, False)
        due = srivc_sample(self.filters.matrices, self.filters.state, self.record,
                           self.constants, self.scalars, self._scratch, self.window,
                           float(torque_prev), float(voltage), float(hub_rate),
                           float(actuator), self.monitoring)
        return self.work() if due else False

    def work(self) -> bool:
        """What a sample left due: a slew test or a solve; True if the flag changed."""
        if self._sc.test_due:
            return self.test()
        return self.solve()

    def test(self) -> bool:
        """The slew test of :mod:`controllers.monitor`; True when it lowers the flag."""
        sc = self._sc
        sc.test_due = False
        sc.phase = IDLE
        assert self.theta is not None and self.residues is not None
        mb = self.m + 1
        theta = np.concatenate([self.theta[:self.base_inputs * mb],
                                self.theta[self.inputs * mb:]])
        ad, bd, c = frozen_model(theta, self.base_inputs, self.n, self.omega_r, self.dt,
                                 self.residues, self._freqs, self._zetas)
        if not is_slew(self.window, self.s.slew_level):
            return False
        j = slew_statistic(ad, bd, c, self.window, self.base_inputs)
        when = (self.k - 1) * self.dt
        self.tests.append((when, j))
        if j <= self.s.monitor_threshold:
            return False
        self.readaptations.append((when, j))
        restart(self.filters.state, self.record, sc, True)
        sc.converged = False
        self._converged_at = None
        w = self.window
        for i in range(w.u.size):                  # the new record starts at the slew
            append_sample(self.filters.matrices, self.filters.state, self.record,
                          self._scratch, w.u[i], w.friction[i], w.actuator[i], w.y[i])
        sc.moving = w.u.size
        return True

    # -- solving ---------------------------------------------------------------------------
    def solve(self) -> bool:
        """Solve the record (a check); True when the flag rises at it."""
        self._sc.due = False
        if int(self._sc.start) != self._start_seen:          # the record started again
            self._start_seen = int(self._sc.start)
            self.theta, self._solved_count = None, -1
            self.checks.clear()
        count = int(self.record.count[0])
        if count < self.npar * 10:
            return False
        if count == self._solved_count and self.checks:   # a frozen record: same answer
            self.checks.append(self.checks[-1]._replace(k=self.k))
            return self._flag()
        rec = self.record
        series = [rec.u, rec.friction][:self.base_inputs]
        if np.any(rec.actuator[:count] != 0.0):   # a record the PPF acted in
            series.append(rec.actuator)
        if len(series) != self.inputs:
            self.inputs, self.theta = len(series), None
        # From the last estimate, unless it explained less than WARM_START_FIT of the
        # record: then from the regression again. A record that begins with the plant at
        # rest and noise alone gives a stable model of the noise (6.76 / 18.74 Hz, fit
        # 0.011, against 1.71 / 10.43 Hz on config/rig.yaml); once the slew came, every
        # refinement from it was unstable, and the estimator kept it and never flagged.
        warm = self.theta is not None and 1.0 - self._error >= WARM_START_FIT
        refined = self._refine(self.theta, series, count) if warm else None
        if refined is None:
            # From the regression: cold, or after an unstable warm start. A model of the
            # record's quiet start and the slew's first samples can explain them (fit
            # 0.993 at 14.4 / 66.3 Hz, 10 samples into a slew) and yet be no start for
            # the whole record: every refinement from it was unstable, and the estimator
            # kept it and never flagged.
            start = self._bootstrap(count)
            refined = None if start is None else self._refine(start, series, count)
        if refined is None:
            return False                 # keep the last stable estimate, and no flag
        theta, sums = refined
        self.theta = theta
        self._sc.has_estimate = True
        self._solved_count = count
        self._publish(theta, sums, count)
        return self._flag()

    def _refine(self, theta: Array, series: list[Array], count: int
                ) -> tuple[Array, Sums] | None:
        """``iterations`` SRIVC refinements of ``theta`` on the record's ``count``
        samples (step 2 of the module docstring): the estimate and its normal sums, or
        None if a step is singular or leaves an unstable denominator."""
        rec, mb = self.record, self.m + 1
        top = self.inputs * mb
        in_st, y_st, x_st, xhat = self._states
        sums = None
        for _ in range(self.s.iterations):
            a, b = theta[top:], theta[:top].reshape(self.inputs, mb)
            ad_u, bd_u, ad_y, g_y = self._prefilter(a)
            for w, values in enumerate(series):
                zoh_states(ad_u, bd_u, values, count, in_st[w])
            hold_states(ad_y, g_y, rec.y, count, y_st)
            auxiliary_output(in_st[:self.inputs], b, count, xhat)
            hold_states(ad_y, g_y, xhat, count, x_st)
            width = top + self.n
            phi, zeta, z = (r[:, :width] if r.ndim == 2 else r for r in self._rows)
            regressors(in_st[:self.inputs], y_st, x_st, rec.y, a, b, count, phi, zeta, z)
            sums = normal_sums(phi[:count], zeta[:count], z[:count], rec.y[:count],
                               xhat[:count])
            try:
                new = np.linalg.solve(sums.zeta_phi, sums.zeta_z)
            except np.linalg.LinAlgError:
                return None
            if not is_stable(new[top:]):
                return None
            theta = new
        assert sums is not None
        return theta, sums

    def _prefilter(self, a: Array) -> tuple[Array, Array, Array, Array]:
        """``1/A_hat``: ZOH matrices (torque) and polynomial-hold matrices (sensor), from
        one matrix exponential (:func:`~controllers.rls_filters.zoh_and_polynomial_hold`;
        the torque and sensor paths share ``Ad``)."""
        n = self.n
        a_c = np.zeros((n, n))
        a_c[:-1, 1:] = np.eye(n - 1)
        a_c[-1, :] = -a[::-1]
        b_c = np.zeros((n, 1))
        b_c[-1, 0] = 1.0
        w = self.omega_r
        ad, bd_u, g_y = zoh_and_polynomial_hold(w * a_c, w * b_c, self.dt,
                                                self.s.sensor_hold_order)
        ad = np.ascontiguousarray(ad)
        return (ad, np.ascontiguousarray(bd_u[:, 0]), ad,
                np.ascontiguousarray(np.array([g[:, 0] for g in g_y])))

    def _bootstrap(self, count: int) -> Array | None:
        """The paper's regression by least squares (the friction's terms start at 0)."""
        phi, z = self.record.phi[:count], self.record.z[:count]
        theta = np.linalg.lstsq(phi.T @ phi, phi.T @ z, rcond=None)[0]
        if not np.all(np.isfinite(theta)):
            return None
        mb = self.m + 1
        return np.concatenate([theta[:mb], np.zeros((self.inputs - 1) * mb),
                               reflect(theta[mb:])])

    def _publish(self, theta: Array, s: Sums, count: int) -> None:
        """The check's frequencies, their standard deviations, and the fit."""
        resid = (s.zz - 2.0 * theta @ s.phi_z + theta @ s.phi_phi @ theta) / count
        try:
            cov = max(resid, 0.0) * np.linalg.inv(s.zeta_zeta)
        except np.linalg.LinAlgError:
            cov = np.full((theta.size, theta.size), np.inf)
        top = self.inputs * (self.m + 1)
        a = theta[top:]
        freqs, zetas = frequencies_from_denominator(a, self.omega_r)
        modes = self.s.modes
        if freqs.size < modes:
            return
        jac = np.zeros((modes, theta.size))
        for j in range(top, theta.size):          # d frequency / d a_j, by differences
            step = 1e-7 * max(1.0, abs(theta[j]))
            d = np.zeros(a.size)
            d[j - top] = step
            moved, _ = frequencies_from_denominator(a + d, self.omega_r)
            if moved.size >= modes:
                jac[:, j] = (moved[:modes] - freqs[:modes]) / step
        sigma = np.sqrt(np.maximum(np.diag(jac @ cov @ jac.T), 0.0))
        fit = 1.0 - s.misfit / s.spread if s.spread > 0 else -math.inf
        self._freqs, self._zetas = freqs[:modes], zetas[:modes]
        self.estimates[:] = self._freqs
        self._error = 1.0 - fit
        self.checks.append(Check(self.k, freqs[:modes].copy(), zetas[:modes].copy(),
                                 sigma / freqs[:modes], fit))

    def _flag(self) -> bool:
        """The flag's tests over the last ``hold_s`` of checks (module docstring), on a
        record that began at rest."""
        if not self._sc.rested:
            return False
        recent = [c for c in self.checks
                  if c.k >= self.k - self.hold_checks * self.check_every]
        if len(recent) < self.hold_checks + 1:
            return False
        s = self.s
        highest = s.max_frequency_ratio / self.dt
        for c in recent:
            if (not np.all(c.relative_sigma * s.uncertainty_factor <= s.uncertainty)
                    or not c.fit >= s.fit_min or not np.all(c.frequencies_hz < highest)
                    or not np.all((c.damping_ratios > 0) & (c.damping_ratios < s.max_damping))):
                return False
        now = recent[-1].frequencies_hz
        for c in recent:
            if not np.all(np.abs(c.frequencies_hz / now - 1.0) <= s.settle_tolerance):
                return False
        self._sc.converged = True
        self._converged_at = (self.k - 1) * self.dt
        return True
