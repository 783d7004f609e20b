"""The whole rig's configuration: the model's sections and each controller's own.

The model's sections (hub, beam, tip, PZT, damping, plant) are in
:mod:`flexarm_ros.model.config`; each controller's section belongs to its core
(:class:`~controllers.shapers.ShaperParams` with the shaper registry, and so on), so a
value is specified once, where it is used. :func:`load_config` reads YAML, deep-merges
overrides, and validates every section, raising
:class:`~flexarm_ros.model.schema.ConfigError` with one line naming the parameter.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from controllers.excitation import ExcitationParams
from controllers.modal import ModalParams
from controllers.pd_params import PdParams
from controllers.ppf_design import PpfParams
from controllers.reference_params import ReferenceParams
from controllers.rls_params import RlsParams
from controllers.shapers import ShaperParams
from flexarm_ros.model.config import (
    BeamParams,
    DampingParams,
    HubParams,
    ModelConfig,
    PlantParams,
    PztParams,
    RigParams,
    TipParams,
    load_sections,
)
from flexarm_ros.model.schema import ConfigError, build


@dataclass(frozen=True)
class Config:
    """The whole rig: the model, the reference, and the four controllers."""

    hub: HubParams
    beam: BeamParams
    tip: TipParams
    pzt: PztParams
    damping: DampingParams
    plant: PlantParams
    reference: ReferenceParams
    shaper: ShaperParams
    pd: PdParams
    ppf: PpfParams
    rls: RlsParams
    rig: RigParams = field(default_factory=RigParams)
    modal: ModalParams = field(default_factory=ModalParams)
    """Measured modes for the PPF and the slew monitor in place of the FE model's."""
    excitation: ExcitationParams = field(default_factory=ExcitationParams)
    """The identification chirp (scenario ``identify``)."""

    @property
    def model(self) -> ModelConfig:
        """The model sections alone."""
        return ModelConfig(self.hub, self.beam, self.tip, self.pzt, self.damping, self.plant,
                           self.rig)

    def validate(self, where: str) -> None:
        """Cross-section checks."""
        self.model.validate(where)
        if len(self.ppf.gains) > self.rls.modes:
            raise ConfigError(f"ppf.gains control {len(self.ppf.gains)} modes but the "
                              f"estimator tracks {self.rls.modes}; allowed: at most "
                              f"rls.modes gains")


def load_config(path: Path, overrides: Mapping[str, Any] | None = None) -> Config:
    """Read ``path``, merge ``overrides``, and validate every section."""
    return load_sections(Config, path, overrides)


def config_from_mapping(data: Mapping[str, Any], where: str = "") -> Config:
    """Validate plain configuration data (a file already read and merged) as a Config."""
    try:
        return build(Config, data, "")
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}" if where else str(exc)) from None
