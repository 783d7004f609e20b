"""Exact discretisation of linear time-invariant systems.

Pure functions on arrays, after scipy's ``cont2discrete``: the matrix
exponential of an augmented block matrix gives the exact sampled system for an
input that is held (ZOH) or ramped (FOH) between samples.
"""

from __future__ import annotations

import flexarm_ros.model.scipy_start  # noqa: F401  before scipy: see it

# isort: split
import numpy as np
import scipy.linalg
from numpy.typing import NDArray

Array = NDArray[np.float64]


def zoh(a: Array, b: Array, dt: float) -> tuple[Array, Array]:
    """Zero-order-hold discretisation.

    ``exp([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]``, so that
    ``x[k+1] = Ad x[k] + Bd u[k]`` is exact when ``u`` is constant on
    ``[t_k, t_k + dt)``.

    Parameters
    ----------
    a : (n, n) array
    b : (n, m) array
    dt : float
        Sample period [s].
    """
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a
    block[:n, n:] = b
    e = scipy.linalg.expm(block * dt)
    return e[:n, :n], e[:n, n:]


def foh(a: Array, b: Array, dt: float) -> tuple[Array, Array, Array]:
    """First-order-hold (triangle) discretisation, causal form.

    For ``u`` linear between samples, ``u(t_k + s) = u[k] + (u[k+1] - u[k]) s / dt``,

    ``x[k+1] = Ad x[k] + B0 u[k] + B1 u[k+1]``

    is exact. ``exp([[A, B, 0], [0, 0, I / dt], [0, 0, 0]] dt)`` holds
    ``Ad`` in its first block row, and the integrals
    ``G0 = int_0^dt exp(A r) B dr`` and ``G1 = int_0^dt exp(A r) B (dt - r) / dt dr``
    in the next blocks; then ``B0 = G0 - G1`` and ``B1 = G1``.
    """
    n, m = b.shape
    block = np.zeros((n + 2 * m, n + 2 * m))
    block[:n, :n] = a * dt
    block[:n, n:n + m] = b * dt
    block[n:n + m, n + m:] = np.eye(m)
    e = scipy.linalg.expm(block)
    ad = e[:n, :n]
    g0 = e[:n, n:n + m]
    g1 = e[:n, n + m:]
    # x(dt) = Ad x0 + int_0^dt exp(A r) B u(dt - r) dr, and with r = dt - s the ramp is
    # u(dt - r) = u0 r / dt + u1 (dt - r) / dt. The exponential gives
    # g0 = int_0^dt exp(A r) B dr and g1 = int_0^dt exp(A r) B (dt - r) / dt dr.
    return ad, g0 - g1, g1
