"""Multimode positive position feedback (paper section III.B, eqs. 49-63).

One second-order filter per controlled mode, driven by the collocated sensor
voltage and fed back through the actuator::

    eta_i'' + 2 zeta_f,i omega_f,i eta_i' + omega_f,i^2 eta_i = omega_f,i^2 E_i y   (55)
    u = sum_i E_i G_i eta_i                                                         (56)

with the modal participation factors ``E = S^T M r`` of eq. 57.

Gains are given normalised, ``g_i``, so that the scalar condition of eq. 50 reads
``0 < g_i < 1``: ``G_i = g_i Omega_i / (c E_i^2 v_i^2)``, where ``v_i = p^T s_i`` is
the sensor's view of mode i and ``c`` the ratio h = c p of the collocated pair.
The multimode condition (eq. 52), ``Omega - C^T G C > 0`` with ``C = E v^T``, is
then checked on every flexible mode of the model, because the static part of the
high modes counts too.

The design (the gains, the participation factors, eq. 52) is
:mod:`controllers.ppf_design`'s, and is exported here too; this module holds the
filters and their compiled kernel.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from controllers.ppf_design import (
    PpfDesign,
    PpfParams,
    PpfStabilityError,
    build_ppf,
    collocated_residues,
    collocation_ratio,
    design_ppf,
    design_ppf_modal,
    stability_matrix,
)
from flexarm_ros.model.discretize import foh
from flexarm_ros.model.kernels import bind, kernel

__all__ = ["PpfController", "PpfDesign", "PpfFilters", "PpfParams", "PpfStabilityError",
           "build_ppf", "collocated_residues", "collocation_ratio", "design_ppf",
           "design_ppf_modal", "idle_controller", "ppf_filters", "stability_matrix"]

Array = NDArray[np.float64]


class PpfFilters(NamedTuple):
    """The filters of eq. 55, discretised by :func:`PpfController.activate` (kernel state).

    Filter i: ``eta_i <- ad[i] eta_i + b0[i] y_prev + b1[i] y`` (exact for a sensor
    voltage linear between samples), and it adds ``gain[i] eta_i[0]`` to V_in (eq. 56).
    """

    ad: Array
    """Transition matrices, shape (n, 2, 2)."""
    b0: Array
    """Input vectors of the previous sample y_prev, shape (n, 2)."""
    b1: Array
    """Input vectors of the current sample y, shape (n, 2)."""
    gain: Array
    """E_i G_i of eq. 56 [V per V], shape (n,)."""
    eta: Array
    """Filter states (eta_i, eta_i') [V, V/s], shape (n, 2), updated in place."""
    y_prev: Array
    """The previous sensor sample [V], one element."""


@kernel
def ppf_filters(f: PpfFilters, y: float, limit: float) -> float:
    """Advance the PPF filters one sample (eq. 55, FOH) and return V_in [V] (eq. 56),
    saturated at +-``limit`` [V]; ``f.y_prev`` becomes ``y``."""
    y_prev = f.y_prev[0]
    f.y_prev[0] = y
    u = 0.0
    for i in range(f.gain.size):
        x0 = f.eta[i, 0]
        x1 = f.eta[i, 1]
        ad = f.ad[i]
        f.eta[i, 0] = ad[0, 0] * x0 + ad[0, 1] * x1 + f.b0[i, 0] * y_prev + f.b1[i, 0] * y
        f.eta[i, 1] = ad[1, 0] * x0 + ad[1, 1] * x1 + f.b0[i, 1] * y_prev + f.b1[i, 1] * y
        u += f.gain[i] * f.eta[i, 0]
    return min(max(u, -limit), limit)


class PpfController:
    """The PPF filters of eqs. 55-63, discretised exactly for a linearly
    interpolated sensor voltage (first-order hold), and the saturated output."""

    def __init__(self, design: PpfDesign, dt: float) -> None:
        self.design = design
        self.dt = dt
        self.active = False
        self.frequencies_hz: Array | None = None
        n = len(design.gains)
        self.filters = PpfFilters(np.zeros((n, 2, 2)), np.zeros((n, 2)), np.zeros((n, 2)),
                                  np.zeros(n), np.zeros((n, 2)), np.zeros(1))
        self._filters = bind(ppf_filters, self.filters, floats=2)
        """:func:`ppf_filters` on these filters (written in place only)."""

    def activate(self, frequencies_hz: Array, y_now: float) -> None:
        """Tune filter i to ``frequencies_hz[i]`` (the estimates) and switch on.

        The filters start at rest, with the current sample as the previous one.
        """
        n = len(self.design.gains)
        freqs = np.asarray(frequencies_hz, dtype=float)[:n]
        if freqs.size < n or not np.all(np.isfinite(freqs)) or np.any(freqs <= 0):
            raise ValueError(f"PPF needs {n} positive finite frequencies, got {freqs}")
        f = self.filters
        for i, (wf, zf, e, g) in enumerate(zip(2 * math.pi * freqs, self.design.damping,
                                               self.design.participation, self.design.gains,
                                               strict=True)):
            a = np.array([[0.0, 1.0], [-wf**2, -2.0 * zf * wf]])
            b = np.array([[0.0], [wf**2 * e]])
            f.ad[i], b0, b1 = foh(a, b, self.dt)
            f.b0[i], f.b1[i] = b0[:, 0], b1[:, 0]
            scale = (freqs[i] / self.design.frequencies_hz[i]) ** 2 if self.design.follow else 1.0
            f.gain[i] = e * g * scale
        self.frequencies_hz = freqs
        f.eta[:] = 0.0
        f.y_prev[0] = y_now
        self.active = True

    def deactivate(self) -> None:
        """Switch off (the output is 0 until :meth:`activate`): the estimator has lowered
        its flag, and the model the filters are tuned to is in doubt."""
        self.active = False
        self.filters.eta[:] = 0.0

    def warm_up(self) -> None:
        """Load the compiled kernels (a first call costs tens of milliseconds) on
        throwaway state, so that the first sample of a run does not pay for it."""
        spare = PpfController(self.design, self.dt)
        spare.activate(np.ones(len(self.design.gains)), 0.0)
        spare.step(0.0)

    def step(self, y: float) -> float:
        """Consume the sensor voltage [V] at this sample; return V_in [V] (eq. 56)."""
        if not self.active:
            return 0.0
        return self._filters(float(y), self.design.limit)


def idle_controller(n_modes: int, dt: float) -> PpfController:
    """A PPF that stays off (zero gains): the loop's PPF when the scenario has none."""
    return PpfController(PpfDesign(*np.zeros((3, n_modes)), 0.0, 1.0), dt)
