"""The model's sections of the configuration (``config/paper.yaml``), and how it is read.

Every value lives in a frozen dataclass whose fields carry a
:class:`~flexarm_ros.model.schema.Spec` (unit, description, range). This module holds
the sections of the model (hub, beam, tip, PZT, damping, plant) and the reading of a
YAML file; each controller's section belongs to its core, and the whole rig's
configuration is :class:`controllers.config.Config`. Failures raise
:class:`~flexarm_ros.model.schema.ConfigError` with one line naming the parameter.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml

from flexarm_ros.model.schema import ConfigError, build, spec, spec_default

T = TypeVar("T")


class _Loader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):  # type: ignore[misc]
    """Safe YAML loader that reads ``70e9`` and ``1.9e-10`` as floats (YAML 1.2).

    PyYAML follows YAML 1.1, where an exponent needs a sign and a dot
    (``70.0e+9``), and ``70e9`` would otherwise load as a string. A key given twice
    in one mapping is refused (YAML says keys are unique; PyYAML lets the last win).

    It parses with libyaml (``CSafeLoader``, in PyYAML's wheels) where there is one:
    config/paper.yaml in 1.0 ms against 11.3 ms with the pure-Python parser, the same
    mapping; an in-process ``pd_appf`` run reads a configuration 8 times before its
    first sample (87 ms of it with the pure-Python parser).
    """

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False
                          ) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} given twice; allowed: each key once",
                    key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                  |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                  |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                  |[-+]?\.(?:inf|Inf|INF)
                  |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."),
)
HUB_SETPOINT_LIMIT_RAD = 10.0
"""Largest commanded hub angle [rad]: in the configuration, on the set-point topic,
and in the plausibility check of a received reference."""


@dataclass(frozen=True)
class HubParams:
    """Rigid hub (Table 1)."""

    inertia: float = spec("kg m^2", "hub inertia I_h", low=0.0, low_open=True)
    radius: float = spec("m", "hub radius b", low=0.0)


@dataclass(frozen=True)
class BeamParams:
    """Aluminium beam (Table 1)."""

    length: float = spec("m", "beam length L", low=0.0, low_open=True)
    thickness: float = spec("m", "beam thickness t_b", low=0.0, low_open=True)
    height: float = spec("m", "beam height, the width b_b of eq. 19", low=0.0, low_open=True)
    density: float = spec("kg/m^3", "beam density rho_b", low=0.0, low_open=True)
    youngs_modulus: float = spec("Pa", "beam Young's modulus E_b", low=0.0, low_open=True)
    poisson_ratio: float = spec("1", "beam Poisson ratio (Table 1; unused by the beam model)",
                                low=0.0, high=0.5, high_open=True)
    elements: int = spec("1", "number of finite elements n, the PZT element included",
                         low=2, high=2000)


@dataclass(frozen=True)
class TipParams:
    """Tip mass and its rotary inertia (eqs. 1, 4, 11)."""

    mass: float = spec("kg", "tip mass m_tip", low=0.0)
    inertia: float = spec("kg m^2", "rotary inertia of the tip mass I_tip", low=0.0)


@dataclass(frozen=True)
class PztParams:
    """Collocated PZT sensor/actuator pair (Table 1 and the values the paper leaves out)."""

    length: float = spec("m", "patch length l_p", low=0.0, low_open=True)
    width: float = spec("m", "patch width b_p", low=0.0, low_open=True)
    thickness: float = spec("m", "patch thickness t_p", low=0.0, low_open=True)
    density: float = spec("kg/m^3", "patch density rho_p", low=0.0, low_open=True)
    youngs_modulus: float = spec("Pa", "patch Young's modulus E_p", low=0.0, low_open=True)
    poisson_ratio: float = spec("1", "patch Poisson ratio (Table 1; unused by the beam model)",
                                low=0.0, high=0.5, high_open=True)
    position: float = spec("m", "distance from the beam root to the start of the patch",
                           low=0.0)
    d31: float = spec("m/V", "piezoelectric strain constant |d31|", low=0.0, low_open=True)
    e33: float = spec("F/m", "permittivity at constant stress e33^sigma", low=0.0, low_open=True)
    sensor_gain: float = spec("1", "sensor signal-conditioning gain G_s (eq. 32)",
                              low=0.0, low_open=True)
    amplifier_gain: float = spec("1", "actuator amplifier gain G_a (eq. 35)",
                                 low=0.0, low_open=True)
    actuator_load: str = spec("1", "form of the actuator load vector (eq. 43): end moments "
                              "[0 -1 0 1] or the printed nodal forces [-1 0 1 0]",
                              choices=("moments", "forces"))


@dataclass(frozen=True)
class DampingParams:
    """Rayleigh damping D = alpha M + beta K (eq. 46)."""

    rayleigh_alpha: float = spec("1/s", "mass-proportional Rayleigh coefficient", low=0.0)
    rayleigh_beta: float = spec("s", "stiffness-proportional Rayleigh coefficient", low=0.0)


@dataclass(frozen=True)
class PlantParams:
    """How the plant is truncated, stepped and protected."""

    modes: int | str = spec("1", "flexible modes kept beside the rigid mode, or 'all'",
                            low=1, high=4000, choices=("all",))
    rate_hz: float = spec("Hz", "sample rate of the exact ZOH stepping",
                          low=0.0, low_open=True, high=100000.0)
    sensor_limit_v: float = spec("V", "saturation of the PZT sensor output",
                                 low=0.0, low_open=True)
    actuator_limit_v: float = spec("V", "saturation of the PZT actuator input",
                                   low=0.0, low_open=True)
    torque_limit_nm: float = spec("N m", "safety limit on the hub torque input",
                                  low=0.0, low_open=True)
    command_timeout_s: float = spec("s", "lockstep: wall time to wait for a step's commands",
                                    low=0.0, low_open=True, high=3600.0)
    watchdog_samples: int = spec("1", "realtime: missed command samples before inputs go to 0",
                                 low=1, high=1000)
    min_samples_per_period: float = spec(
        "1", "samples required per period of the highest controlled (second) mode",
        low=2.0, high=1000.0)
    hub_limits_rad: tuple[float, ...] = spec_default(
        (), "rad", "travel limits [min, max] of the hub: near one the plant refuses torque "
        "that drives further out and brakes (empty: none)", low=-1000.0, high=1000.0)

    def validate(self, where: str) -> None:
        """Two travel limits, the lower first, or none."""
        lim = self.hub_limits_rad
        if lim and (len(lim) != 2 or not lim[0] < lim[1]):
            raise ConfigError(f"{where or 'plant'}.hub_limits_rad = {list(lim)}; allowed: "
                              "[] or [min, max] with min < max")


@dataclass(frozen=True)
class PayloadEvent:
    """The tip mass changes at ``at_s``: a payload picked up or put down."""

    at_s: float = spec("s", "time of the change", low=0.0)
    mass_kg: float = spec("kg", "tip mass from then on", low=0.0, high=100.0)
    inertia_kgm2: float = spec_default(0.0, "kg m^2", "its rotary inertia", low=0.0,
                                       high=100.0)


@dataclass(frozen=True)
class RigParams:
    """What a lab rig has and the paper's simulation has not. Every default is the ideal
    plant (the paper's); ``config/rig.yaml`` holds a realistic profile."""

    sensor_noise_v: float = spec_default(0.0, "V", "white Gaussian noise on the PZT sensor "
                                         "voltage, RMS", low=0.0, high=10.0)
    adc_bits: int = spec_default(0, "1", "quantisation of the sensor voltage over its "
                                 "+-limit (0: none)", low=0, high=32)
    dac_bits: int = spec_default(0, "1", "quantisation of the actuator command over its "
                                 "+-limit (0: none)", low=0, high=32)
    encoder_counts: int = spec_default(0, "1", "counts per revolution of the hub angle "
                                       "(0: exact angle and rate)", low=0, high=2**40)
    rate_filter_hz: float = spec_default(0.0, "Hz", "with an encoder, the hub rate is the "
                                         "differenced angle through a first-order low-pass "
                                         "at this corner (0: the raw difference)",
                                         low=0.0, high=1e5)
    torque_noise_nm: float = spec_default(0.0, "N m", "motor torque ripple, white, RMS",
                                          low=0.0, high=1e3)
    delay_samples: int = spec_default(0, "1", "transport delay of both commands [samples]",
                                      low=0, high=1000)
    amplifier_bandwidth_hz: float = spec_default(0.0, "Hz", "first-order lag of the PZT "
                                                 "amplifier (0: ideal)", low=0.0, high=1e7)
    friction_coulomb_nm: float = spec_default(0.0, "N m", "Coulomb (and static) friction "
                                              "of the hub", low=0.0, high=1e3)
    friction_viscous_nms: float = spec_default(0.0, "N m s/rad", "viscous friction of the "
                                               "hub", low=0.0, high=1e3)
    payload: tuple[PayloadEvent, ...] = spec_default((), "1", "tip-mass changes during a "
                                                     "run: [{at_s, mass_kg, inertia_kgm2}]")
    seed: int = spec_default(0, "1", "seed of every random draw (a run is reproducible)",
                             low=0, high=2**63 - 1)

    @property
    def ideal(self) -> bool:
        """True when nothing differs from the paper's plant."""
        return self == RigParams()

    def validate(self, where: str) -> None:
        """Converters of 0 or at least 2 bits; payload events in time order."""
        for name in ("adc_bits", "dac_bits"):
            if getattr(self, name) == 1:
                raise ConfigError(f"rig.{name} = 1; allowed: 0 (none) or 2 to 32 bits")
        times = [e.at_s for e in self.payload]
        if times != sorted(times):
            raise ConfigError(f"rig.payload at_s = {times}; allowed: in increasing order")


@dataclass(frozen=True)
class ModelConfig:
    """Everything the finite-element model and the plant need."""

    hub: HubParams
    beam: BeamParams
    tip: TipParams
    pzt: PztParams
    damping: DampingParams
    plant: PlantParams
    rig: RigParams = field(default_factory=RigParams)

    def validate(self, where: str) -> None:
        """Check the constraints that involve more than one field."""
        end = self.pzt.position + self.pzt.length
        if end > self.beam.length:
            raise ConfigError(
                f"pzt.position + pzt.length = {end:g} m exceeds beam.length = "
                f"{self.beam.length:g} m; allowed: pzt.position <= "
                f"{self.beam.length - self.pzt.length:g} m"
            )


BASE_KEY = "base"
"""A configuration file may start from another: ``base: paper.yaml`` (relative to the
file) is read first, and this file's sections are merged over it."""


def read_config(path: Path, seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """Read a configuration file, resolving its ``base:`` chain (see :data:`BASE_KEY`)."""
    data = read_yaml(path)
    base = data.pop(BASE_KEY, None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ConfigError(f"{path}: base = {base!r}; allowed: the path of a configuration "
                          "file")
    base_path = (Path(path).parent / base).resolve()
    if base_path in seen:
        raise ConfigError(f"{path}: base {base} includes itself; allowed: a chain without "
                          "a cycle")
    return deep_merge(read_config(base_path, (*seen, base_path)), data)


def read_yaml(path: Path) -> dict[str, Any]:
    """Read one YAML mapping, turning every failure into a one-line ConfigError."""
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        data = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        kind = "YAML" if isinstance(exc, yaml.constructor.ConstructorError) else "YAML syntax"
        raise ConfigError(f"{path}: {kind} error{at}: {problem}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a mapping of sections")
    return data


def deep_merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Return ``base`` with ``override`` merged in, recursing into nested mappings."""
    merged = dict(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = deep_merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def load_sections(cls: type[T], path: Path, overrides: Mapping[str, Any] | None = None,
                  only_known: bool = False) -> T:
    """Read ``path``, merge ``overrides``, and validate it as the dataclass ``cls``.

    ``only_known`` keeps the sections ``cls`` has and ignores the others (the model's
    sections of a whole configuration); otherwise an unknown section is an error.
    """
    data = read_config(Path(path).resolve())
    if overrides:
        data = deep_merge(data, overrides)
    if only_known:
        known = {f.name for f in dataclasses.fields(cls)}
        data = {k: v for k, v in data.items() if k in known}
    try:
        return build(cls, data, "")
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def load_model_config(path: Path, overrides: Mapping[str, Any] | None = None) -> ModelConfig:
    """Read ``path``, merge ``overrides``, and validate the model sections."""
    return load_sections(ModelConfig, path, overrides, only_known=True)
