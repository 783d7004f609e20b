"""The plant's model, built and discretised from a configuration (exact ZOH of the
modal model with the rig's linear parts), and the checks a run makes of it before it
starts. :class:`~flexarm_ros.model.plant.Plant` steps it with compiled kernels; this
module loads none, so that validating a configuration (``flexarm run``, before it starts
the nodes) needs no numba.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flexarm_ros.model.config import ModelConfig, PayloadEvent, TipParams
from flexarm_ros.model.discretize import zoh
from flexarm_ros.model.modal import Modes, StateSpace, modes_of, state_space
from flexarm_ros.model.rig import augment
from flexarm_ros.model.schema import ConfigError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class PlantModel:
    """Everything needed to step the plant; built once from a configuration."""

    modes: Modes
    ss: StateSpace
    ad: Array
    bd: Array
    dt: float
    """Sample period [s]."""
    sensor_limit: float
    actuator_limit: float
    torque_limit: float
    cfg: ModelConfig
    """The configuration it comes from (its tip mass is the current one)."""


def check_rate(cfg: ModelConfig, modes: Modes) -> None:
    """Reject a sample rate too low for the second flexible mode.

    The controllers act on the first two modes. The rate must give at least
    ``plant.min_samples_per_period`` samples per period of the second one.
    """
    f2 = float(modes.frequencies_hz[min(1, modes.frequencies_hz.size - 1)])
    need = cfg.plant.min_samples_per_period * f2
    if cfg.plant.rate_hz < need:
        raise ConfigError(
            f"plant.rate_hz = {cfg.plant.rate_hz:g} is too low for the second flexible mode "
            f"({f2:.4g} Hz); allowed: >= {need:.4g} Hz "
            f"({cfg.plant.min_samples_per_period:g} samples per period)"
        )


def with_payload(cfg: ModelConfig, event: PayloadEvent) -> ModelConfig:
    """``cfg`` with the tip mass of ``event``."""
    return dataclasses.replace(cfg, tip=TipParams(event.mass_kg, event.inertia_kgm2))


def build_plant_model(cfg: ModelConfig, modes: Modes | None = None) -> PlantModel:
    """Build and discretise the plant of ``cfg`` (exact ZOH at ``plant.rate_hz``); the
    modes are the process's shared ones (:func:`~flexarm_ros.model.modal.modes_of`)
    unless given. The tip masses of the payload events are checked now, before a run."""
    modes = modes if modes is not None else modes_of(cfg)
    check_rate(cfg, modes)
    for event in cfg.rig.payload:
        check_rate(cfg, modes_of(with_payload(cfg, event)))
    total = modes.omega2.size - 1
    if cfg.plant.modes != "all" and int(cfg.plant.modes) > total:
        raise ConfigError(
            f"plant.modes = {cfg.plant.modes} exceeds the {total} flexible modes of "
            f"{cfg.beam.elements} elements; allowed: 1 to {total} or 'all'"
        )
    ss = augment(state_space(modes, cfg.plant.modes), cfg.rig)
    dt = 1.0 / cfg.plant.rate_hz
    ad, bd = zoh(ss.a, ss.b, dt)
    return PlantModel(modes, ss, ad, bd, dt, cfg.plant.sensor_limit_v,
                      cfg.plant.actuator_limit_v, cfg.plant.torque_limit_nm, cfg)
