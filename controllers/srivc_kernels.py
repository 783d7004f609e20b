"""Kernels of the SRIVC estimator: filter a whole record, and the normal equations.

The prefilter is ``1 / A_hat(s')`` in controllable canonical form, so its states are
``[1, s', ..., s'^{n-1}] / A_hat`` applied to the input: :func:`zoh_states` runs it
exactly on the held torque, :func:`hold_states` on the sensor voltage with the causal
polynomial hold of :func:`~controllers.rls_filters.polynomial_hold` (the same
discretisation as the paper's regressor filters). Both start at rest.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from flexarm_ros.model.kernels import kernel

Array = NDArray[np.float64]


@kernel
def zoh_states(ad: Array, bd: Array, u: Array, count: int, states: Array) -> None:
    """``states[k] = x_k = ad x_{k-1} + bd u_k`` for k < count: ``u_k`` is held over
    ``[t_{k-1}, t_k)`` (the torque that ends at sample k), from rest at ``t_{-1}``, so
    ``x_0 = bd u_0``.

    A record starts at rest: ``u_0`` is the first torque after a quiet sample, and on a
    slew that begins with the record it is the slew's first. Dropping it (rest at
    ``t_0``) once moved a driver's 13.5 Hz mode to 13.67 Hz with a standard deviation
    of 0.08 %, and the flag rose on it (``tests/test_estimation.py``)."""
    n = ad.shape[0]
    x = np.zeros(n)
    nxt = np.zeros(n)
    for k in range(count):
        for i in range(n):
            acc = bd[i] * u[k]
            for j in range(n):
                acc += ad[i, j] * x[j]
            nxt[i] = acc
        x[:] = nxt
        states[k] = x


@kernel
def hold_states(ad: Array, g: Array, y: Array, count: int, states: Array) -> None:
    """``states[k] = x_k = ad x_{k-1} + sum_j g_j y_{k-j}`` for k < count (the polynomial
    hold through the last samples); sample 0 only fills the hold's history."""
    n = ad.shape[0]
    h = g.shape[0]
    x = np.zeros(n)
    nxt = np.zeros(n)
    hist = np.zeros(h)
    for k in range(count):
        if k == 0:
            hist[:] = y[0]
        else:
            for j in range(h - 1, 0, -1):
                hist[j] = hist[j - 1]
            hist[0] = y[k]
            for i in range(n):
                acc = 0.0
                for j in range(n):
                    acc += ad[i, j] * x[j]
                for j in range(h):
                    acc += g[j, i] * hist[j]
                nxt[i] = acc
            x[:] = nxt
        states[k] = x


class Sums(NamedTuple):
    """The sums over the record (IV normal equations, residual, fit)."""

    zeta_phi: Array
    """sum zeta phi^T."""
    zeta_zeta: Array
    """sum zeta zeta^T."""
    phi_phi: Array
    """sum phi phi^T."""
    zeta_z: Array
    """sum zeta z."""
    phi_z: Array
    """sum phi z."""
    zz: float
    """sum z^2."""
    misfit: float
    """sum (y - x_hat)^2: how far the model's simulated output is from the measured."""
    spread: float
    """sum (y - mean y)^2."""


@kernel
def regressors(in_states: Array, y_states: Array, x_states: Array, y: Array, a: Array,
               b: Array, count: int, phi: Array, zeta: Array, z: Array) -> None:
    """Rows 0 .. count - 1 of the regression, from the prefiltered states.

    With ``n`` states per filter, ``W`` inputs (``in_states`` has shape (W, N, n)) and
    ``m + 1 = b.shape[1]`` numerator terms per input:
    ``phi = [s^m u_1, ..., u_1, ..., s^m u_W, ..., u_W, -s^{n-1} y, ..., -y] / A_hat``
    (eq. 71 with the refined prefilter), ``zeta`` the same with the auxiliary output
    ``x_hat = sum_w B_w / A_hat u_w`` in place of y (the instruments), and
    ``z = s^n / A_hat y = y - sum_i a_i y_f^(i)``. ``a`` is ``[a_{n-1}, ..., a_0]``, row
    w of ``b`` is ``[b_m, ..., b_0]`` of input w.
    """
    n = y_states.shape[1]
    inputs, mb = b.shape
    top = inputs * mb
    for k in range(count):
        for w in range(inputs):
            for j in range(mb):
                value = in_states[w, k, mb - 1 - j]
                phi[k, w * mb + j] = value
                zeta[k, w * mb + j] = value
        zk = y[k]
        for i in range(n):
            zk -= a[n - 1 - i] * y_states[k, i]
            phi[k, top + i] = -y_states[k, n - 1 - i]
            zeta[k, top + i] = -x_states[k, n - 1 - i]
        z[k] = zk


def normal_sums(phi: Array, zeta: Array, z: Array, y: Array, xhat: Array) -> Sums:
    """The sums of :class:`Sums` over the rows given (matrix products, BLAS)."""
    misfit = y - xhat
    centred = y - y.mean()
    return Sums(zeta.T @ phi, zeta.T @ zeta, phi.T @ phi, zeta.T @ z, phi.T @ z,
                float(z @ z), float(misfit @ misfit), float(centred @ centred))


@kernel
def auxiliary_output(in_states: Array, b: Array, count: int, out: Array) -> None:
    """``out[k] = x_hat_k = sum_w sum_j b_wj s^j / A_hat u_w`` (row w of ``b`` is
    ``[b_m, ..., b_0]`` of input w)."""
    inputs, mb = b.shape
    for k in range(count):
        acc = 0.0
        for w in range(inputs):
            for j in range(mb):
                acc += b[w, j] * in_states[w, k, mb - 1 - j]
        out[k] = acc
