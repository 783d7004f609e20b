"""The regressor filters of the RLS estimator (paper eqs. 68-71), in scaled time.

Filtering eq. 68 by ``1/Lambda(s)`` (eq. 70) gives the linear model
``z = Phi^T phi`` (eq. 71): ``phi`` holds the filtered torque and its derivatives up
to ``s^m`` and the filtered sensor voltage up to ``s^{n-1}``, and ``z`` is
``s^n / Lambda`` applied to the voltage.

* **Time scaling.** The filters work in ``s' = s / omega_r`` (omega_r = 2 pi 4 rad/s
  by default), so that the coefficients are of order one.
* **Lambda(s') = (s' + lambda)^n**, monic Hurwitz as eq. 70 asks, in controllable
  canonical form.
* **Exact discretisation.** The torque is held between samples, so its path is
  discretised by ZOH, exactly. The sensor voltage is not held: its path uses a causal
  polynomial hold through the last ``order + 1`` samples (cubic by default),
  integrated exactly (:func:`polynomial_hold`).
"""

from __future__ import annotations

import flexarm_ros.model.scipy_start  # noqa: F401  before scipy: see it

# isort: split
import functools
import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from flexarm_ros.model.discretize import zoh
from flexarm_ros.model.kernels import kernel

if TYPE_CHECKING:
    from controllers.rls_params import RlsParams

Array = NDArray[np.float64]


def lambda_coefficients(n: int, pole: float) -> Array:
    """Coefficients ``[l_0, ..., l_{n-1}]`` of ``(s + pole)^n`` without the leading 1."""
    return np.poly(np.full(n, -pole))[1:][::-1].real


def companion(n: int, pole: float) -> tuple[Array, Array]:
    """Controllable canonical form of ``1 / Lambda(s')``.

    The states are ``[1, s', ..., s'^{n-1}] / Lambda(s')`` applied to the input.
    """
    a = np.zeros((n, n))
    a[:-1, 1:] = np.eye(n - 1)
    a[-1, :] = -lambda_coefficients(n, pole)
    b = np.zeros((n, 1))
    b[-1, 0] = 1.0
    return a, b


def polynomial_hold(a: Array, b: Array, dt: float, order: int) -> tuple[Array, list[Array]]:
    """Exact sampled response to an input interpolated through recent samples.

    On ``[t_{k-1}, t_k]`` the input is the polynomial of degree ``order`` through
    ``u_k, u_{k-1}, ..., u_{k-order}`` (causal). Returns ``Ad`` and the matrices
    ``G_j`` of ``x_k = Ad x_{k-1} + sum_j G_j u_{k-j}``. The integrals
    ``int exp(A (dt - s)) B l_j(s) ds`` of the Lagrange basis are evaluated by
    12-point Gauss-Legendre quadrature, exact here to round-off (the integrand is
    an entire function over one short interval).
    """
    ad = scipy.linalg.expm(a * dt)
    if order == 0:
        _, bd = zoh(a, b, dt)
        return ad, [np.zeros_like(bd), bd]   # ZOH holds u_{k-1} over the interval
    xg, wg = np.polynomial.legendre.leggauss(12)
    s = (xg + 1.0) / 2.0 * dt
    w = wg * dt / 2.0
    nodes = dt - np.arange(order + 1) * dt       # u_k at dt, u_{k-1} at 0, ...
    kernels = [scipy.linalg.expm(a * (dt - si)) @ b for si in s]
    g = []
    for j in range(order + 1):
        basis = np.ones_like(s)
        for i in range(order + 1):
            if i != j:
                basis *= (s - nodes[i]) / (nodes[j] - nodes[i])
        g.append(sum(wi * bi * ki for wi, bi, ki in zip(w, basis, kernels, strict=True)))
    return ad, g


class FilterMatrices(NamedTuple):
    """The sampled filters of eq. 71 (kernel constants), n = 2 x modes states each."""

    ad_u: Array
    """Torque path: ZOH transition matrix (n, n)."""
    bd_u: Array
    """Torque path: ZOH input vector (n,)."""
    ad_y: Array
    """Sensor path: transition matrix (n, n)."""
    g_y: Array
    """Sensor path: hold vectors, row j multiplies y_{k-j} (order + 1, n)."""
    coeffs: Array
    """``[l_0, ..., l_{n-1}]`` of Lambda(s')."""


class FilterState(NamedTuple):
    """The filters' state (kernel state, updated in place)."""

    xu: Array
    """Torque-path states ``[1, s', ..., s'^{n-1}] u / Lambda``."""
    xy: Array
    """Sensor-path states, the same for y."""
    history: Array
    """``y_k, y_{k-1}, ...``: the samples the sensor-path hold runs through."""
    started: NDArray[np.bool_]
    """One element: False before the first sample, which only fills the history."""


def polynomial_hold_block(a: Array, b: Array, dt: float, order: int
                          ) -> tuple[Array, list[Array]]:
    """:func:`polynomial_hold` by one matrix exponential (Van Loan's block form).

    On ``[t_{k-1}, t_k]`` the input is ``u(s) = sum_i c_i s^i / i!``; its derivatives
    ``v_i = u^(i)`` obey ``v_i' = v_{i+1}`` and ``v_order' = 0``, so the state
    ``[x, v_0, ..., v_order]`` is linear with the block matrix
    ``[[A, B, 0, ...], [0, 0, 1, 0, ...], ..., [0, ..., 0]]``, whose exponential over
    ``dt`` gives ``x_k = Ad x_{k-1} + sum_i E_i c_i``. The ``c_i`` are the derivatives at
    ``s = 0`` of the polynomial through ``u_k, u_{k-1}, ..., u_{k-order}`` (at
    ``s = dt, 0, -dt, ...``): ``c = D [u_k, u_{k-1}, ...]`` with D the inverse of the
    Vandermonde matrix of those nodes, scaled by ``i!``. Exact, as the quadrature is,
    at the cost of one exponential instead of order + 10 (the robust estimator
    re-discretises its prefilter at every iteration).
    """
    ad, _, g = zoh_and_polynomial_hold(a, b, dt, order)
    return ad, g


def zoh_and_polynomial_hold(a: Array, b: Array, dt: float, order: int
                            ) -> tuple[Array, Array, list[Array]]:
    """``Ad``, the ZOH input matrix ``Bd`` (:func:`~flexarm_ros.model.discretize.zoh`)
    and the hold matrices ``G_j`` of :func:`polynomial_hold_block`, from its one
    exponential.

    The block matrix is upper block triangular, and its leading ``n + 1`` square,
    ``[[A, B], [0, 0]]``, is ZOH's own: the exponential's leading square is ZOH's
    ``[[Ad, Bd], [0, 1]]``, exactly (``E_0`` is the response to a held input). The
    robust estimator needs both at every refinement, so this saves one exponential of
    two."""
    if order == 0:
        ad, g = polynomial_hold(a, b, dt, order)
        return ad, g[1], g
    n = a.shape[0]
    size = n + order + 1
    block = np.zeros((size, size))
    block[:n, :n] = a
    block[:n, n] = b[:, 0]
    for i in range(order):
        block[n + i, n + i + 1] = 1.0
    e = scipy.linalg.expm(block * dt)
    nodes = dt - np.arange(order + 1) * dt            # u_k at dt, u_{k-1} at 0, ...
    vander = np.vander(nodes, order + 1, increasing=True)      # row j: nodes_j^i
    coeffs = np.linalg.inv(vander)                   # poly coefficients from the samples
    factorial = np.array([math.factorial(i) for i in range(order + 1)])
    derivs = coeffs * factorial[:, None]             # c_i = i! x coefficient i
    g = [sum(e[:n, n + i:n + i + 1] * derivs[i, j] for i in range(order + 1))
         for j in range(order + 1)]
    return e[:n, :n], e[:n, n:n + 1], g


@kernel
def filters_update(m: FilterMatrices, s: FilterState, u_prev: float, y: float, phi: Array,
                   scratch: Array) -> float:
    """One sample of the regressor filters (eq. 71); writes ``phi`` and returns ``z``.

    The filters start at rest: the first sample only fills the history.
    phi = [s^m u, ..., u, -s^{n-1} y, ..., -y] / Lambda and z = s^n y / Lambda.
    """
    xu, xy, history = s.xu, s.xy, s.history
    n = xu.size
    mm = n - 2
    hold = history.size
    if not s.started[0]:
        history[:] = y
        s.started[0] = True
    else:
        for j in range(hold - 1, 0, -1):
            history[j] = history[j - 1]
        history[0] = y
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += m.ad_u[i, j] * xu[j]
            scratch[i] = acc + m.bd_u[i] * u_prev
        xu[:] = scratch
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += m.ad_y[i, j] * xy[j]
            for j in range(hold):
                acc += m.g_y[j, i] * history[j]
            scratch[i] = acc
        xy[:] = scratch
    for i in range(mm + 1):
        phi[i] = xu[mm - i]
    for i in range(n):
        phi[mm + 1 + i] = -xy[n - 1 - i]
    z = y
    for i in range(n):
        z -= m.coeffs[i] * xy[i]
    return z


@functools.lru_cache(maxsize=32)
def sampled_filters(n: int, time_scale_hz: float, pole: float, hold_order: int,
                    dt: float) -> FilterMatrices:
    """The sampled filters of eq. 71 for ``n`` states (torque path by ZOH, sensor path by
    :func:`polynomial_hold`): 13 matrix exponentials, some 7 ms, computed once per
    process for each setting (a sweep builds an estimator per point, with the same
    filters). Shared: a user takes copies (:class:`RegressorFilters` does)."""
    wr = 2.0 * math.pi * time_scale_hz
    a, b = companion(n, pole)
    ad_u, bd_u = zoh(wr * a, wr * b, dt)
    ad_y, g_y = polynomial_hold(wr * a, wr * b, dt, hold_order)
    return FilterMatrices(ad_u, np.ascontiguousarray(bd_u[:, 0]), ad_y,
                          np.ascontiguousarray(np.array([g[:, 0] for g in g_y])),
                          lambda_coefficients(n, pole))


class RegressorFilters:
    """The filters of eq. 71 in scaled time: phi and z from sampled tau and V_s.

    Parameters
    ----------
    modes
        Flexible modes of the model: ``n = 2 modes`` filter states.
    time_scale_hz
        omega_r / 2 pi [Hz]: the filters run in ``s' = s / omega_r``.
    pole
        lambda of Lambda(s') = (s' + lambda)^n, in scaled units.
    hold_order
        Polynomial hold of the sensor path (0 ZOH .. 3).
    dt
        Sample period [s].
    """

    def __init__(self, modes: int, time_scale_hz: float, pole: float, hold_order: int,
                 dt: float) -> None:
        n = 2 * modes
        self.n, self.m = n, n - 2
        self.matrices = FilterMatrices(*(m.copy() for m in sampled_filters(
            n, time_scale_hz, pole, hold_order, dt)))
        self.state = FilterState(np.zeros(n), np.zeros(n),
                                 np.zeros(self.matrices.g_y.shape[0]),
                                 np.zeros(1, dtype=np.bool_))
        self.phi = np.zeros(2 * n - 1)
        self._scratch = np.zeros(n)

    def restart(self) -> None:
        """Back to rest: the next sample only fills the history (after lost samples)."""
        self.state.xu[:] = 0.0
        self.state.xy[:] = 0.0
        self.state.started[0] = False

    def update(self, u_prev: float, y: float) -> tuple[Array, float]:
        """Advance to the new sample and return ``(phi, z)``.

        ``u_prev`` is the (scaled) torque held over the interval just ended and ``y``
        the (scaled) sensor voltage at the new sample.
        """
        z = filters_update(self.matrices, self.state, float(u_prev), float(y), self.phi,
                           self._scratch)
        return self.phi.copy(), z


def regressor_filters(settings: RlsParams, dt: float) -> RegressorFilters:
    """The regressor filters of eq. 71 that ``settings`` describe, at period ``dt`` [s]."""
    return RegressorFilters(settings.modes, settings.time_scale_hz, settings.filter_pole,
                            settings.sensor_hold_order, dt)
