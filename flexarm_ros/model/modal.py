"""Modal decoupling (eq. 47) and the continuous-time state-space plant.

The generalised eigenproblem ``K s = omega^2 M s`` gives mass-normalised modes
``S`` (``S^T M S = I``, ``S^T K S = Omega``). With Rayleigh damping the modal
equations decouple: ``x'' + Z x' + Omega x = S^T F`` with
``Z = alpha I + beta Omega``.
"""

from __future__ import annotations

import flexarm_ros.model.scipy_start  # noqa: F401  before scipy: see it

# isort: split
import functools
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from flexarm_ros.model.config import (
    BeamParams,
    DampingParams,
    HubParams,
    ModelConfig,
    PztParams,
    TipParams,
)
from flexarm_ros.model.fem import FEModel, assemble

Array = NDArray[np.float64]

INPUTS = ("hub_torque", "actuator_voltage")
"""Plant inputs, in order: hub torque [N m], PZT actuator voltage V_in [V]."""
OUTPUTS = ("hub_angle", "hub_rate", "sensor_voltage", "tip_deflection", "tip_rate")
"""Plant outputs, in order: [rad], [rad/s], [V] (before saturation), [m], [m/s]."""


@dataclass(frozen=True)
class Modes:
    """Mass-normalised modes of the free-hub system, rigid mode first."""

    shapes: Array
    """S, shape (dof, modes), with S^T M S = I."""
    omega2: Array
    """Squared natural frequencies Omega [rad^2/s^2]; 0 for the rigid mode."""
    zeta_rate: Array
    """Diagonal of Z = alpha I + beta Omega [1/s]."""
    fe: FEModel

    @property
    def frequencies_hz(self) -> Array:
        """Undamped natural frequencies of the flexible modes [Hz], lowest first."""
        return np.sqrt(self.omega2[1:]) / (2.0 * np.pi)

    @property
    def damping_ratios(self) -> Array:
        """Modal damping ratios of the flexible modes [1]: Z_ii / (2 omega_i)."""
        return self.zeta_rate[1:] / (2.0 * np.sqrt(self.omega2[1:]))

    def participation(self) -> Array:
        """Modal participation factors E = S^T M r of eq. 57, flexible modes only.

        ``r`` is a column of ones with as many rows as M (one sensor/actuator pair).
        """
        r = np.ones(self.fe.mass.shape[0])
        return (self.shapes.T @ self.fe.mass @ r)[1:]


def decouple(fe: FEModel, alpha: float, beta: float) -> Modes:
    """Solve ``K s = omega^2 M s`` and fix the sign of each mode.

    The rigid mode's eigenvalue is set to exactly zero (it is zero up to round-off,
    since K has a zero row and column for the hub angle). Signs are chosen so that
    the hub angle of the rigid mode and the tip deflection of every flexible mode
    are positive, which makes the modes reproducible across platforms.
    """
    lam, shapes = scipy.linalg.eigh(fe.stiffness, fe.mass)
    lam = np.asarray(lam, dtype=float)
    lam[0] = 0.0
    lam[1:] = np.maximum(lam[1:], 0.0)
    ref = np.where(np.arange(lam.size) == 0, 0, fe.tip_dof)
    signs = np.sign(shapes[ref, np.arange(lam.size)])
    signs[signs == 0] = 1.0
    shapes = shapes * signs
    return Modes(shapes, lam, alpha + beta * lam, fe)


def build_modes(cfg: ModelConfig) -> Modes:
    """Assemble the FE model of ``cfg`` and decouple it."""
    return _modes(cfg.hub, cfg.beam, cfg.tip, cfg.pzt, cfg.damping)


def modes_of(cfg: ModelConfig) -> Modes:
    """The modes of ``cfg``, built once per process and shared (read-only arrays).

    The orchestrator's checks, the plant, the shaper and the PPF of one process all
    ask for the same model; the eigenproblem is solved once.
    """
    return _cached_modes(cfg.hub, cfg.beam, cfg.tip, cfg.pzt, cfg.damping)


def _modes(hub: HubParams, beam: BeamParams, tip: TipParams, pzt: PztParams,
           damping: DampingParams) -> Modes:
    fe = assemble(hub, beam, tip, pzt, damping.rayleigh_alpha, damping.rayleigh_beta)
    return decouple(fe, damping.rayleigh_alpha, damping.rayleigh_beta)


@functools.lru_cache(maxsize=16)
def _cached_modes(hub: HubParams, beam: BeamParams, tip: TipParams, pzt: PztParams,
                  damping: DampingParams) -> Modes:
    modes = _modes(hub, beam, tip, pzt, damping)
    for array in (modes.shapes, modes.omega2, modes.zeta_rate, modes.fe.mass,
                  modes.fe.stiffness, modes.fe.sensor_output, modes.fe.actuator_input,
                  modes.fe.torque_input):
        array.flags.writeable = False
    return modes


@dataclass(frozen=True)
class StateSpace:
    """Continuous-time model ``x' = A x + B u``, ``y = C x`` (D = 0).

    States are the modal displacements then the modal velocities of the kept
    modes; inputs and outputs are named by :data:`INPUTS` and :data:`OUTPUTS`.
    """

    a: Array
    b: Array
    c: Array
    kept: int
    """Number of kept flexible modes."""


def state_space(modes: Modes, flexible: int | str) -> StateSpace:
    """Modal state-space model with the rigid mode and the lowest ``flexible`` modes.

    Parameters
    ----------
    modes
        Output of :func:`decouple`.
    flexible
        Number of flexible modes to keep, or ``"all"`` for the full FE model.
    """
    total = modes.omega2.size - 1
    n_flex = total if flexible == "all" else int(flexible)
    if not 1 <= n_flex <= total:
        raise ValueError(f"plant.modes = {flexible!r}: the model has {total} flexible modes")
    keep = slice(0, n_flex + 1)
    s = modes.shapes[:, keep]
    m = n_flex + 1
    fe = modes.fe
    a = np.zeros((2 * m, 2 * m))
    a[:m, m:] = np.eye(m)
    a[m:, :m] = -np.diag(modes.omega2[keep])
    a[m:, m:] = -np.diag(modes.zeta_rate[keep])
    b = np.zeros((2 * m, 2))
    b[m:, 0] = s.T @ fe.torque_input
    b[m:, 1] = s.T @ fe.actuator_input
    c = np.zeros((len(OUTPUTS), 2 * m))
    c[0, :m] = s[0]
    c[1, m:] = s[0]
    c[2, :m] = fe.sensor_output @ s
    c[3, :m] = s[fe.tip_dof]
    c[4, m:] = s[fe.tip_dof]
    return StateSpace(a, b, c, n_flex)
