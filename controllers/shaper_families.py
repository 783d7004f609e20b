"""Input-shaper families (paper section III.A): impulse sequences and their residual
vibration.

A shaper is a sequence of impulses ``(amplitudes, times)`` with amplitudes summing
to one; the shaped command is the command convolved with it. The registry that
names them, with their options and ranges, is :mod:`controllers.shapers`.

References
----------
Singer and Seering (1990), "Preshaping command inputs to reduce system vibration":
ZV, ZVD, ZVDD and the residual-vibration expression.
Singhose, Seering and Singer (1994), "Residual vibration reduction using vector
diagrams to generate shaping inputs": EI, MZV.
Singhose, Porter, Tuttle and Singer (1997), "Vibration reduction using multi-hump
input shapers": two- and three-hump EI.
Singhose, Derezinski and Singer (1996), "Extra-insensitive input shapers for
controlling flexible spacecraft": specified insensitivity (SI).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Shaper:
    """An impulse sequence; ``times`` [s] ascending from 0, ``amplitudes`` summing to 1."""

    name: str
    amplitudes: Array
    times: Array

    @property
    def duration(self) -> float:
        """Time of the last impulse [s]."""
        return float(self.times[-1])


def residual_vibration(shaper: Shaper, omega: Array | float, zeta: float = 0.0) -> Array:
    """Residual vibration V(omega, zeta) of an impulse sequence [1].

    ``V = exp(-zeta omega t_N) sqrt(C^2 + S^2)`` with
    ``C = sum A_i exp(zeta omega t_i) cos(omega_d t_i)`` and ``S`` the same with sin:
    the amplitude of vibration after the last impulse relative to a single unit
    impulse, for a mode of natural frequency ``omega`` [rad/s] and damping ``zeta``.
    """
    w = np.atleast_1d(np.asarray(omega, dtype=float))[:, None]
    wd = w * math.sqrt(1.0 - zeta**2)
    t = shaper.times[None, :]
    decay = np.exp(zeta * w * (t - shaper.duration))
    c = (shaper.amplitudes * decay * np.cos(wd * t)).sum(axis=1)
    s = (shaper.amplitudes * decay * np.sin(wd * t)).sum(axis=1)
    return np.hypot(c, s)


def _damped(name: str, base: list[float], periods: list[float], freq_hz: float,
            zeta: float) -> Shaper:
    """Impulses at ``periods`` x damped period, amplitudes ``base_i exp(-zeta w t_i)``.

    Scaling undamped amplitudes by ``exp(-zeta omega t_i)`` keeps every zero of the
    residual vibration at omega_d (the C and S sums become the undamped ones).
    """
    w = 2.0 * math.pi * freq_hz
    wd = w * math.sqrt(1.0 - zeta**2)
    times = np.array(periods) * 2.0 * math.pi / wd
    amps = np.array(base) * np.exp(-zeta * w * times)
    return Shaper(name, amps / amps.sum(), times)


def zv(freq_hz: float, zeta: float = 0.0) -> Shaper:
    """ZV: A = [1, K] / (1 + K), t = [0, pi / omega_d] (section III.A)."""
    return _damped("zv", [1.0, 1.0], [0.0, 0.5], freq_hz, zeta)


def zvd(freq_hz: float, zeta: float = 0.0) -> Shaper:
    """ZVD: A = [1, 2K, K^2] / (1 + K)^2, t = [0, 1, 2] pi / omega_d (section III.A)."""
    return _damped("zvd", [1.0, 2.0, 1.0], [0.0, 0.5, 1.0], freq_hz, zeta)


def zvdd(freq_hz: float, zeta: float = 0.0) -> Shaper:
    """ZVDD: A = [1, 3K, 3K^2, K^3] / (1 + K)^3, t = [0, 1, 2, 3] pi / omega_d."""
    return _damped("zvdd", [1.0, 3.0, 3.0, 1.0], [0.0, 0.5, 1.0, 1.5], freq_hz, zeta)


def mzv(freq_hz: float, zeta: float = 0.0) -> Shaper:
    """MZV: three impulses 3/8 of a damped period apart with zero vibration at omega_d.

    Undamped amplitudes ``[1 - 1/sqrt 2, sqrt 2 - 1, 1 - 1/sqrt 2]``: the vector
    diagram closes with the impulses at 0, 135 and 270 degrees. Shorter than ZVD
    (0.75 T against T), less robust.
    """
    a = 1.0 - 1.0 / math.sqrt(2.0)
    return _damped("mzv", [a, math.sqrt(2.0) - 1.0, a], [0.0, 0.375, 0.75], freq_hz, zeta)


# --- extra-insensitive shapers ------------------------------------------------------------
# Undamped closed forms (Singhose et al.), then, for zeta > 0, the defining conditions
# solved exactly: V = vtol with dV/domega = 0 at each hump, V = 0 at each zero.


def _ei_undamped(humps: int, vtol: float) -> tuple[list[float], list[float]]:
    """Closed-form undamped EI amplitudes and times (in periods) for 1-3 humps."""
    if humps == 1:
        return [(1 + vtol) / 4, (1 - vtol) / 2, (1 + vtol) / 4], [0.0, 0.5, 1.0]
    if humps == 2:
        x = (vtol**2 * (math.sqrt(1 - vtol**2) + 1)) ** (1.0 / 3.0)
        a1 = (3 * x**2 + 2 * x + 3 * vtol**2) / (16 * x)
        return [a1, 0.5 - a1, 0.5 - a1, a1], [0.0, 0.5, 1.0, 1.5]
    a1 = (1 + 3 * vtol + 2 * math.sqrt(2 * vtol * (vtol + 1))) / 16
    a2 = (1 - vtol) / 4
    return [a1, a2, 1 - 2 * (a1 + a2), a2, a1], [0.0, 0.5, 1.0, 1.5, 2.0]


def _extrema(shaper: Shaper, w: float, zeta: float) -> tuple[list[float], list[float]]:
    """Frequencies [rad/s] of the zeros and the humps of V between 0.2 w and 2 w."""
    grid = np.linspace(0.2 * w, 2.0 * w, 20001)
    v = residual_vibration(shaper, grid, zeta)
    inner = np.arange(1, grid.size - 1)
    minima = inner[(v[inner] <= v[inner - 1]) & (v[inner] < v[inner + 1])]
    maxima = inner[(v[inner] >= v[inner - 1]) & (v[inner] > v[inner + 1])]
    return list(grid[minima]), list(grid[maxima])


def _ei(name: str, humps: int, freq_hz: float, zeta: float, vtol: float) -> Shaper:
    base, periods = _ei_undamped(humps, vtol)
    w = 2.0 * math.pi * freq_hz
    undamped = Shaper(name, np.array(base), np.array(periods) * 2 * math.pi / w)
    if zeta == 0.0:
        return undamped
    zeros, peaks = _extrema(undamped, w, 0.0)
    # A hump (odd counts) or a zero (even counts) at the design frequency is pinned
    # there; the other extrema move with the damping.
    free_peaks = [p for p in peaks if abs(p - w) > 1e-3 * w]
    pinned_zero = any(abs(z - w) <= 1e-3 * w for z in zeros)
    zeros = [z for z in zeros if abs(z - w) > 1e-3 * w]
    n = len(base)
    state = {"zeta": zeta}

    def unpack(x: Array) -> tuple[Shaper, Array, Array]:
        amps = x[:n]
        times = np.concatenate([[0.0], x[n:2 * n - 1]])
        rest = x[2 * n - 1:]
        return Shaper(name, amps, times), rest[:len(zeros)], rest[len(zeros):]

    def complex_residual(sh: Shaper, om: float) -> complex:
        z = state["zeta"]
        wd = om * math.sqrt(1 - z**2)
        decay = np.exp(z * om * (sh.times - sh.duration))
        return complex((sh.amplitudes * decay * np.cos(wd * sh.times)).sum(),
                       (sh.amplitudes * decay * np.sin(wd * sh.times)).sum())

    def dvdw(sh: Shaper, om: float) -> float:
        h, z = 1e-6 * w, state["zeta"]
        return float((residual_vibration(sh, om + h, z) - residual_vibration(sh, om - h, z))[0]
                     / (2 * h))

    def equations(x: Array) -> Array:
        sh, zs, ps = unpack(x)
        eq = [sh.amplitudes.sum() - 1.0]
        for om in list(zs) + ([w] if pinned_zero else []):
            r = complex_residual(sh, om)
            eq += [r.real, r.imag]
        humps_at = list(ps) + ([w] if len(ps) < humps else [])
        for om in humps_at:
            eq += [float(residual_vibration(sh, om, state["zeta"])[0]) - vtol, dvdw(sh, om) / w]
        return np.array(eq)

    from scipy import optimize  # here, not at import: the CLI starts without scipy

    import flexarm_ros.model.scipy_start  # noqa: F401  before scipy: see it

    # Continuation in zeta from the undamped closed form keeps Newton on the right branch.
    x = np.concatenate([undamped.amplitudes, undamped.times[1:], zeros, free_peaks])
    for z in np.linspace(0.0, zeta, max(2, math.ceil(zeta / 0.01) + 1))[1:]:
        state["zeta"] = float(z)
        sol = optimize.root(equations, x, method="hybr", options={"xtol": 1e-13})
        x = sol.x
        shaper, _, _ = unpack(x)
        if (np.abs(equations(x)).max() > 1e-9 or np.any(shaper.amplitudes < 0)
                or np.any(np.diff(shaper.times) <= 0)):
            raise ValueError(f"{name}: no EI solution for zeta = {zeta:g}, vtol = {vtol:g}")
    return shaper


def ei(freq_hz: float, zeta: float = 0.0, vtol: float = 0.05) -> Shaper:
    """EI: one hump of height ``vtol`` at the design frequency, three impulses."""
    return _ei("ei", 1, freq_hz, zeta, vtol)


def ei2(freq_hz: float, zeta: float = 0.0, vtol: float = 0.05) -> Shaper:
    """Two-hump EI: zero vibration at the design frequency, humps of ``vtol`` either side."""
    return _ei("ei2", 2, freq_hz, zeta, vtol)


def ei3(freq_hz: float, zeta: float = 0.0, vtol: float = 0.05) -> Shaper:
    """Three-hump EI: humps of ``vtol`` at and either side of the design frequency."""
    return _ei("ei3", 3, freq_hz, zeta, vtol)


def specified_insensitivity(freq_hz: float, zeta: float = 0.0, vtol: float = 0.05,
                            band: float = 0.4) -> Shaper:
    """SI: the shortest positive shaper with V <= vtol over ``omega (1 +- band/2)``.

    Designed numerically: impulses on a grid of 1/32 damped period, amplitudes from a
    linear program (V <= vtol imposed on 16 directions of the complex residual at 60
    frequencies of the band), the duration found by bisection.
    """
    from scipy import optimize  # here, not at import: the CLI starts without scipy

    import flexarm_ros.model.scipy_start  # noqa: F401  before scipy: see it

    w = 2.0 * math.pi * freq_hz
    period = 2.0 * math.pi / (w * math.sqrt(1 - zeta**2))
    freqs = np.linspace(w * (1 - band / 2), w * (1 + band / 2), 60)
    angles = np.linspace(0, 2 * math.pi, 16, endpoint=False)

    def feasible(n_grid: int) -> Array | None:
        times = np.arange(n_grid + 1) * period / 32
        rows = []
        for om in freqs:
            wd = om * math.sqrt(1 - zeta**2)
            decay = np.exp(zeta * om * (times - times[-1]))
            c, s = decay * np.cos(wd * times), decay * np.sin(wd * times)
            rows += [math.cos(a) * c + math.sin(a) * s for a in angles]
        # the polygon inscribed in the circle of radius vtol: |r| <= vtol cos(pi/16) suffices
        bound = vtol * math.cos(math.pi / 16)
        res = optimize.linprog(
            np.zeros(times.size), A_ub=np.array(rows), b_ub=np.full(len(rows), bound),
            A_eq=np.ones((1, times.size)), b_eq=[1.0], bounds=(0, 1), method="highs")
        return res.x if res.status == 0 else None

    lo, hi = 1, 32 * 4
    if feasible(hi) is None:
        raise ValueError(f"si: no shaper within 4 periods meets vtol = {vtol:g} over "
                         f"+-{band / 2:.0%}")
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if feasible(mid) is not None else (mid, hi)
    amps = feasible(hi)
    assert amps is not None
    times = np.arange(hi + 1) * period / 32
    keep = amps > 1e-9
    return Shaper("si", amps[keep] / amps[keep].sum(), times[keep] - times[keep][0])


def convolve(a: Shaper, b: Shaper, name: str | None = None) -> Shaper:
    """Multi-mode shaper: the convolution of two impulse sequences (times add)."""
    times = (a.times[:, None] + b.times[None, :]).ravel()
    amps = (a.amplitudes[:, None] * b.amplitudes[None, :]).ravel()
    order = np.argsort(times, kind="stable")
    times, amps = times[order], amps[order]
    merged_t, merged_a = [times[0]], [amps[0]]
    for t, amp in zip(times[1:], amps[1:], strict=True):
        if abs(t - merged_t[-1]) < 1e-12:
            merged_a[-1] += amp
        else:
            merged_t.append(t)
            merged_a.append(amp)
    return Shaper(name or f"{a.name}*{b.name}", np.array(merged_a), np.array(merged_t))
