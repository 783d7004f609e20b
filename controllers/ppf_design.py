"""The multimode PPF's design (paper section III.B, eqs. 49-54 and 57): its parameters,
the participation factors and gains, and the stability check of eq. 52, from the FE
model or from measured modes. The filters that run it are :mod:`controllers.ppf`'s
(a compiled kernel); this part loads no numba, so that validating a configuration
(``flexarm run``, before it starts the nodes) needs none.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from controllers.modal import ModalParams
from flexarm_ros.model.modal import Modes
from flexarm_ros.model.schema import ConfigError, spec, spec_default

Array = NDArray[np.float64]


class PpfStabilityError(ValueError):
    """The PPF gains violate eq. 52; the message says by how much, in one line."""


@dataclass(frozen=True)
class PpfParams:
    """Multimode PPF, eqs. 55-63."""

    gains: tuple[float, ...] = spec("1", "normalised gains g_i, one per controlled mode "
                                    "(eq. 50: 0 < g < 1)", low=0.0, low_open=True,
                                    high=1.0, high_open=True)
    damping: tuple[float, ...] = spec("1", "filter damping ratios zeta_f, one per mode",
                                      low=0.0, low_open=True, high=2.0)
    limit_v: float = spec("V", "saturation of the PPF output", low=0.0, low_open=True)
    gain_follows_estimate: bool = spec_default(
        False, "1", "scale each gain G_i by (f_i,estimated / f_i,model)^2, so that the "
        "normalised gain g_i holds for the estimated mode (re-adaptation to a payload); "
        "false: the model's gains (the paper)")

    def validate(self, where: str) -> None:
        """One damping ratio per gain."""
        if len(self.gains) != len(self.damping):
            raise ConfigError(f"ppf.damping has {len(self.damping)} values for "
                              f"{len(self.gains)} gains; allowed: one per mode")


@dataclass(frozen=True)
class PpfDesign:
    """Everything the PPF filters need besides the filter frequencies."""

    participation: Array
    """E_i of the controlled modes (eq. 57)."""
    gains: Array
    """G_i of eq. 56 [V per unit of eta]."""
    damping: Array
    """Filter damping ratios zeta_f [1]."""
    limit: float
    """Output saturation [V]."""
    margin: float
    """1 - sum_i g_i Omega_i / v_i^2 x sum_j v_j^2 / Omega_j: how far inside eq. 52 [1]."""
    frequencies_hz: Array = field(default_factory=lambda: np.zeros(0))
    """The model's frequencies of the controlled modes [Hz] (what the gains are for)."""
    follow: bool = False
    """Scale the gains to the estimated frequencies (:class:`PpfParams`)."""


def collocation_ratio(modes: Modes) -> float:
    """c in h = c p; raises if the sensor and actuator are not collocated."""
    fe = modes.fe
    mask = fe.sensor_output != 0
    ratios = fe.actuator_input[mask] / fe.sensor_output[mask]
    if (ratios.size == 0 or not np.allclose(ratios, ratios[0], rtol=1e-9)
            or np.any(fe.actuator_input[~mask] != 0) or ratios[0] <= 0):
        raise PpfStabilityError(
            "PPF needs a collocated sensor/actuator pair (h = c p with c > 0); "
            "allowed: pzt.actuator_load = 'moments'")
    return float(ratios[0])


def collocated_residues(modes: Modes | None, count: int, modal: ModalParams | None = None
                        ) -> Array:
    """The residues ``r_i = (p . s_i)(h . s_i)`` of the actuator-to-sensor path
    ``G_22(s) = sum_i r_i / (s^2 + 2 zeta_i omega_i s + omega_i^2)`` [V/V] of the first
    ``count`` flexible modes (positive for a collocated pair): from the modal data when
    given, else from the FE model."""
    if modal is not None and modal.given:
        return modal.residues(count)
    if modes is None:
        raise ValueError("collocated residues need the FE model or a modal: section")
    shapes = modes.shapes[:, 1:count + 1]
    return (modes.fe.sensor_output @ shapes) * (modes.fe.actuator_input @ shapes)


def stability_matrix(modes: Modes, participation: Array, gains: Array) -> Array:
    """``Omega - c C^T G C`` of eq. 52 over all flexible modes, with ``C = E v^T``."""
    c = collocation_ratio(modes)
    v = modes.fe.sensor_output @ modes.shapes[:, 1:]
    kappa = c * float(np.sum(gains * participation**2))
    return np.diag(modes.omega2[1:]) - kappa * np.outer(v, v)


def design_ppf(modes: Modes, normalised_gains: tuple[float, ...],
               damping: tuple[float, ...], limit: float) -> PpfDesign:
    """Turn normalised gains into G (eq. 56) and check eq. 52.

    Raises
    ------
    PpfStabilityError
        When ``Omega - C^T G C`` is not positive definite.
    """
    n = len(normalised_gains)
    c = collocation_ratio(modes)
    e = modes.participation()[:n]
    v = (modes.fe.sensor_output @ modes.shapes[:, 1:])[:n]
    omega2 = modes.omega2[1:n + 1]
    g = np.array(normalised_gains) * omega2 / (c * e**2 * v**2)
    # C^T G C is rank one (one sensor), so Omega - C^T G C > 0 exactly when this is < 1:
    v_all = modes.fe.sensor_output @ modes.shapes[:, 1:]
    load = float(np.sum(np.array(normalised_gains) * omega2 / v**2)
                 * np.sum(v_all**2 / modes.omega2[1:]))
    if load >= 1.0:
        raise PpfStabilityError(
            f"ppf.gains = {list(normalised_gains)} violate eq. 52 (Omega - C^T G C is not "
            f"positive definite over the {v_all.size} flexible modes); allowed: "
            f"sum_i g_i Omega_i / v_i^2 x sum_j v_j^2 / Omega_j < 1, here {load:.3g} "
            f"(scale the gains by less than {1 / load:.3g})")
    return PpfDesign(e, g, np.array(damping), limit, 1.0 - load,
                     np.sqrt(omega2) / (2.0 * math.pi))


def design_ppf_modal(modal: ModalParams, normalised_gains: tuple[float, ...],
                     damping: tuple[float, ...], limit: float) -> PpfDesign:
    """:func:`design_ppf` from modal data alone (:mod:`controllers.modal`).

    In modal coordinates eq. 56's gain on mode i enters as ``k_i = E_i^2 G_i`` (the
    filter is driven by ``E_i y`` and fed back through ``E_i G_i``), and with
    ``G_i = g_i Omega_i / (c E_i^2 v_i^2)``, ``r_i = c v_i^2`` and ``s_i = r_i / Omega_i``:
    ``k_i = g_i / s_i``. Eq. 52's rank-one condition ``sum_i g_i Omega_i / v_i^2 x
    sum_j v_j^2 / Omega_j < 1`` becomes ``sum_i k_i x sum_j s_j < 1``, the sum over j
    being G_22(0) of every flexible mode (the listed ones and ``residual_gain_vv``). So
    the design is ``E_i = 1, G_i = k_i``.

    Raises
    ------
    PpfStabilityError
        Too few modes for the gains, or gains that break eq. 52 on the data.
    """
    n = len(normalised_gains)
    if len(modal.modes) < n:
        raise PpfStabilityError(f"ppf.gains control {n} modes but modal.modes lists "
                                f"{len(modal.modes)}; allowed: at least one mode per gain")
    s = np.array([m.static_gain_vv for m in modal.modes[:n]])
    k = np.array(normalised_gains) / s
    load = float(np.sum(k) * modal.static_gain_vv())
    if load >= 1.0:
        raise PpfStabilityError(
            f"ppf.gains = {list(normalised_gains)} violate eq. 52 on the modal data "
            f"({len(modal.modes)} modes, residual {modal.residual_gain_vv:g} V/V); allowed: "
            f"sum_i g_i / s_i x G_22(0) < 1, here {load:.3g} (scale the gains by less than "
            f"{1 / load:.3g})")
    return PpfDesign(np.ones(n), k, np.array(damping), limit, 1.0 - load,
                     modal.frequencies_hz()[:n])


def build_ppf(params: PpfParams, modes: Modes | None, modal: ModalParams | None = None
              ) -> PpfDesign:
    """PPF gains and participation factors from the modal data when the configuration
    gives them, else from the FE model (raises on eq. 52)."""
    if modal is not None and modal.given:
        design = design_ppf_modal(modal, params.gains, params.damping, params.limit_v)
    elif modes is not None:
        design = design_ppf(modes, params.gains, params.damping, params.limit_v)
    else:
        raise PpfStabilityError("the PPF needs the FE model or a modal: section")
    return dataclasses.replace(design, follow=params.gain_follows_estimate)
