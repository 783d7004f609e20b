"""Identify the beam's modes from a record of the identification experiment.

The sensor voltage is modelled as the output of the collocated pair's modes driven by
every input the record has, plus a direct term per input (the static part of the modes
left out)::

    y = sum_i H_i(s) (a_i tau + r_i v + f_i sgn + d_i rate) + D_tau tau + D_v v + e,
    H_i(s) = 1 / (s^2 + 2 zeta_i omega_i s + omega_i^2)

with the torque ``tau`` the drive applied, the actuator command ``v`` (delayed by a whole
number of samples, estimated), and the hub friction's shape ``sgn = -sign(rate)`` and the
rate for its Coulomb and viscous parts. ``r_i`` is the residue of G_22, so the mode's
static actuator-to-sensor gain is ``r_i / omega_i^2`` (:mod:`controllers.modal`) and
``D_v`` the residual static gain. Inputs are held over each sample (ZOH), so each H_i is
discretised exactly (``scipy.signal.cont2discrete``) and run with ``lfilter``.

Two ways to get the poles, compared in :func:`identify`:

- ``n4sid``: subspace identification (``nfoursid``) on the record decimated to
  :data:`N4SID_RATE_HZ`, for several block-row counts; the modes from the state-space
  model's eigenvalues and the residues by least squares with those poles fixed;
- ``oe`` (the default): the ``n4sid`` poles refined by output-error least squares
  (``scipy.optimize.least_squares``, the residues solved linearly inside, then all the
  parameters together for their covariance).

Standard deviations come from the final Jacobian, with the residual's variance inflated
for its correlation (``1 + 2 sum rho_k`` over the lags where it stays positive).
"""

from __future__ import annotations

import flexarm_ros.model.scipy_start  # noqa: F401  before scipy: see it

# isort: split
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.signal import cont2discrete, decimate, lfilter

Array = NDArray[np.float64]

N4SID_RATE_HZ = 100.0
"""The record is decimated to this rate for the subspace step (the modes of interest are
a few to tens of Hz; at 1 kHz the subspace problem is ill-conditioned)."""
BLOCK_ROWS = (10, 20)
DELAYS = (0, 1, 2, 3)
STICK_RATE_RAD_S = 2e-3


class IdentificationError(ValueError):
    """The record cannot give the modes asked for; the message says why, in one line."""


@dataclass(frozen=True)
class Record:
    """One experiment, on the sample grid ``dt``; sample k of each input is the value held
    over ``[t_{k-1}, t_k)`` (what drove the plant into sample k)."""

    dt: float
    torque: Array
    """Torque the drive applied [N m] (the hub state's effort)."""
    actuator: Array
    """Actuator command [V] held into each sample."""
    sensor: Array
    """PZT sensor voltage [V]."""
    rate: Array
    """Hub rate [rad/s] at the previous sample (its friction's shape), NaN if unknown."""
    irregular: int = 0
    """Sample intervals that were not ``dt`` (a driver's stamps); the fit takes the
    samples as evenly spaced."""

    @property
    def samples(self) -> int:
        """Samples in the record."""
        return int(self.sensor.size)


@dataclass(frozen=True)
class IdentifiedMode:
    """One mode with its standard deviations."""

    frequency_hz: float
    damping: float
    static_gain_vv: float
    frequency_sigma_hz: float
    damping_sigma: float
    static_gain_sigma_vv: float
    torque_residue: float
    """a_i: the mode's residue of G_21 [V/(N m) (rad/s)^2] (information)."""


@dataclass(frozen=True)
class Identification:
    """What :func:`identify` found."""

    method: str
    modes: tuple[IdentifiedMode, ...]
    residual_gain_vv: float
    """D_v: the static actuator-to-sensor gain of the modes left out [V/V] (>= 0)."""
    residual_gain_sigma_vv: float
    delay_samples: int
    """The actuator's delay found [samples]."""
    rms_v: float
    """RMS of the output error [V]."""
    fit: float
    """1 - sum e^2 / sum (y - mean y)^2."""
    samples: int
    notes: list[str] = field(default_factory=list)


def _inputs(rec: Record, delay: int) -> list[Array]:
    v = np.concatenate([np.zeros(delay), rec.actuator[:rec.samples - delay]]) if delay \
        else rec.actuator
    out = [rec.torque, v]
    rate = np.nan_to_num(rec.rate)
    if np.any(rate != 0.0):
        shape = np.where(np.abs(rate) > STICK_RATE_RAD_S, -np.sign(rate), 0.0)
        out += [shape, rate]
    return out


def _mode_columns(inputs: list[Array], omega: float, zeta: float, dt: float) -> list[Array]:
    num, den, _ = cont2discrete(([1.0], [1.0, 2.0 * zeta * omega, omega**2]), dt,
                                method="zoh")
    num = np.ravel(num)
    # lfilter's input k drives its output k+1 (num[0] = 0): the input held into sample
    # k + 1, which is input k + 1 of the record.
    return [lfilter(num, den, np.concatenate([u[1:], [0.0]])) for u in inputs]


def _design(inputs: list[Array], poles: Array, dt: float) -> Array:
    cols: list[Array] = []
    for omega, zeta in poles.reshape(-1, 2):
        cols += _mode_columns(inputs, float(omega), float(zeta), dt)
    cols += inputs[:2]                                  # D_tau, D_v
    return np.column_stack(cols)


def _projected_residual(poles: Array, inputs: list[Array], y: Array, dt: float) -> Array:
    x = _design(inputs, poles, dt)
    c, *_ = np.linalg.lstsq(x, y, rcond=None)
    return x @ c - y


def n4sid_poles(rec: Record, modes: int) -> list[Array]:
    """Candidate poles ``[omega_1, zeta_1, ...]`` (ascending) from ``nfoursid`` at several
    block-row counts: those whose ``modes`` pairs are stable, underdamped and below the
    Nyquist frequency of the decimated record."""
    import pandas as pd
    from nfoursid.nfoursid import NFourSID

    q = max(1, round(1.0 / (rec.dt * N4SID_RATE_HZ)))
    dt = rec.dt * q
    cols = {f"u{i}": decimate(u, q, ftype="fir", zero_phase=True) if q > 1 else u
            for i, u in enumerate(_inputs(rec, 0)[:2])}     # the torque and the actuator
    cols["y"] = decimate(rec.sensor, q, ftype="fir", zero_phase=True) if q > 1 else rec.sensor
    frame = pd.DataFrame(cols)
    found = []
    for rows in BLOCK_ROWS:
        try:
            n4 = NFourSID(frame, output_columns=["y"],
                          input_columns=[k for k in cols if k != "y"], num_block_rows=rows)
            n4.subspace_identification()
            ss, _ = n4.system_identification(rank=2 * modes)
        except (np.linalg.LinAlgError, ValueError):
            continue
        s = np.log(np.linalg.eigvals(ss.a).astype(complex)) / dt
        upper = s[s.imag > 0]
        if upper.size != modes:
            continue
        omega = np.abs(upper)
        zeta = -upper.real / omega
        if np.any(zeta <= 0) or np.any(zeta >= 1) or np.any(omega >= math.pi / dt):
            continue
        order = np.argsort(omega)
        found.append(np.column_stack([omega[order], zeta[order]]).ravel())
    return found


def _inflation(e: Array, max_lag: int = 500) -> float:
    """1 + 2 sum rho_k over the lags where the residual's autocorrelation stays positive."""
    e = e - e.mean()
    var = float(e @ e)
    if var == 0.0:
        return 1.0
    total = 1.0
    for k in range(1, min(max_lag, e.size // 4)):
        rho = float(e[:-k] @ e[k:]) / var
        if rho <= 0.0:
            break
        total += 2.0 * rho
    return total


def _jacobian(fun: object, theta: Array, f0: Array) -> Array:
    """Forward differences of ``fun`` at ``theta`` (a relative step of 1e-7)."""
    jac = np.empty((f0.size, theta.size))
    for j in range(theta.size):
        h = 1e-7 * max(abs(theta[j]), 1e-9)
        step = theta.copy()
        step[j] += h
        jac[:, j] = (fun(step) - f0) / h  # type: ignore[operator]
    return jac


def _finish(method: str, rec: Record, inputs: list[Array], poles: Array, delay: int,
            joint: bool) -> Identification:
    """Residues by least squares at ``poles`` (with ``joint``: then every parameter
    refined together), and the standard deviations."""
    y = rec.sensor
    x = _design(inputs, poles, rec.dt)
    c, *_ = np.linalg.lstsq(x, y, rcond=None)
    nm, k = poles.size // 2, len(inputs)

    def full(theta: Array) -> Array:
        return _design(inputs, theta[:2 * nm], rec.dt) @ theta[2 * nm:] - y

    theta = np.concatenate([poles, c])
    if joint:
        theta = least_squares(full, theta, x_scale=np.maximum(np.abs(theta), 1e-12),
                              method="lm", max_nfev=50).x
    e = full(theta)
    jac = _jacobian(full, theta, e)
    dof = max(1, y.size - theta.size)
    s2 = float(e @ e) / dof * _inflation(e)
    try:
        cov = s2 * np.linalg.pinv(jac.T @ jac)
    except np.linalg.LinAlgError:
        cov = np.full((theta.size, theta.size), np.inf)
    sd = np.sqrt(np.abs(np.diag(cov)))
    modes = []
    for i in range(nm):
        w, z = theta[2 * i], theta[2 * i + 1]
        iw, iz, ir = 2 * i, 2 * i + 1, 2 * nm + k * i + 1
        r = theta[ir]
        g = r / w**2
        grad = np.zeros(theta.size)
        grad[ir], grad[iw] = 1.0 / w**2, -2.0 * r / w**3
        modes.append(IdentifiedMode(
            w / (2 * math.pi), z, g, sd[iw] / (2 * math.pi), sd[iz],
            float(math.sqrt(max(grad @ cov @ grad, 0.0))), theta[2 * nm + k * i]))
    d_v = theta[-1]
    spread = float(np.sum((y - y.mean()) ** 2))
    notes = []
    if d_v < 0:
        notes.append(f"residual static gain {d_v:.3g} V/V < 0 (within its noise: "
                     f"{sd[-1]:.2g}); written as 0")
    return Identification(method, tuple(modes), max(float(d_v), 0.0), float(sd[-1]),
                          delay, float(np.sqrt(np.mean(e**2))),
                          1.0 - float(e @ e) / spread if spread > 0 else 0.0, rec.samples,
                          notes)


def identify(rec: Record, modes: int, method: str = "oe") -> Identification:
    """The first ``modes`` modes of the record (``method``: ``oe`` or ``n4sid``, see the
    module docstring), with the actuator delay that fits best.

    Raises
    ------
    IdentificationError
        Too short a record, no excitation on the actuator, or no stable model.
    """
    if method not in ("oe", "n4sid"):
        raise IdentificationError(f"method {method!r}; allowed: oe, n4sid")
    if rec.samples < 200 * modes:
        raise IdentificationError(f"{rec.samples} samples; allowed: at least {200 * modes}")
    if not np.any(rec.actuator != 0.0):
        raise IdentificationError("the actuator command is 0 throughout: the record has "
                                  "no excitation of G22 (run the identify scenario)")
    starts = n4sid_poles(rec, modes)
    if not starts:
        raise IdentificationError(f"no stable model with {modes} modes from the record "
                                  "(subspace step); allowed: fewer modes, or a longer "
                                  "record with more excitation")
    # The start and the delay that fit best as they are, then that start refined at its
    # delay and at the delays beside it.
    costs = []
    for delay in DELAYS:
        inputs = _inputs(rec, delay)
        for p0 in starts:
            e = _projected_residual(p0, inputs, rec.sensor, rec.dt)
            costs.append((float(e @ e), delay, p0))
    _, delay0, p0 = min(costs, key=lambda c: c[0])
    best: tuple[float, Array, int] | None = None
    for delay in (delay0 - 1, delay0, delay0 + 1) if method == "oe" else (delay0,):
        if delay not in DELAYS:
            continue
        inputs = _inputs(rec, delay)
        if method == "oe":
            start = p0 if best is None else best[1]
            r = least_squares(_projected_residual, start, args=(inputs, rec.sensor, rec.dt),
                              x_scale=np.abs(start), method="lm")
            poles, cost = r.x, float(r.fun @ r.fun)
        else:
            poles = p0
            e = _projected_residual(p0, inputs, rec.sensor, rec.dt)
            cost = float(e @ e)
        w = poles[0::2]
        if np.any(poles[1::2] <= 0) or np.any(np.diff(w) <= 0) or np.any(w <= 0):
            continue
        if best is None or cost < best[0]:
            best = (cost, poles, delay)
    if best is None:
        raise IdentificationError("no stable, ordered modes after refinement")
    _, poles, delay = best
    return _finish(method, rec, _inputs(rec, delay), poles, delay, joint=method == "oe")
