"""Declarative parameter specifications and their validation.

One table drives everything: each field of a configuration dataclass carries a
:class:`Spec` (unit, description, allowed range or choices). The same table
validates YAML configuration files, builds ROS parameter descriptors, and names
the allowed values in error messages.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, TypeVar


class ConfigError(ValueError):
    """A configuration value is missing, of the wrong type or out of range.

    The message is always one line that names the parameter and what is allowed.
    """


class UsageError(ValueError):
    """A command-line mistake: reported in one line, exit status 2."""


@dataclass(frozen=True)
class Spec:
    """What one parameter means and which values it may take.

    Parameters
    ----------
    unit
        Unit in brackets style, e.g. ``"m"``, ``"N m"``, ``"1"`` for dimensionless.
    description
        One sentence, shown in ROS parameter descriptors and error messages.
    low, high
        Inclusive bounds unless ``low_open`` / ``high_open`` make them strict.
    choices
        For strings: the allowed values.
    """

    unit: str
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] | None = None

    def allowed(self) -> str:
        """Describe the allowed values in words, e.g. ``> 0 [m]``."""
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        parts = []
        if self.low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {self.low:g}")
        if self.high is not None:
            parts.append(f"{'<' if self.high_open else '<='} {self.high:g}")
        text = " and ".join(parts) if parts else "any finite value"
        return f"{text} [{self.unit}]"

    def check(self, value: float) -> bool:
        """Return True when ``value`` lies in the allowed range."""
        if not math.isfinite(value):
            return False
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        if self.high is not None and (
            value >= self.high if self.high_open else value > self.high
        ):
            return False
        return True


def spec(unit: str, description: str, **kwargs: Any) -> Any:
    """Declare a dataclass field with its :class:`Spec` (no default: every value is given)."""
    return field(metadata={"spec": Spec(unit, description, **kwargs)})


def spec_default(default: Any, unit: str, description: str, **kwargs: Any) -> Any:
    """Declare an optional dataclass field with a default and its :class:`Spec`."""
    return field(default=default, metadata={"spec": Spec(unit, description, **kwargs)})


def with_spec(sp: Spec, default: Any = dataclasses.MISSING) -> Any:
    """Declare a dataclass field with an existing :class:`Spec` (one source for a value
    that several sections or a registry share)."""
    return field(default=default, metadata={"spec": sp})


def same_spec(cls: type, name: str, default: Any = dataclasses.MISSING) -> Any:
    """Declare a field with the :class:`Spec` of field ``name`` of dataclass ``cls``."""
    return with_spec(field_spec(next(f for f in dataclasses.fields(cls) if f.name == name)),
                     default)


def same_field(cls: type, name: str) -> Any:
    """Declare a field as field ``name`` of dataclass ``cls``: its :class:`Spec` and its
    default."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    return with_spec(field_spec(f), f.default)


def field_spec(f: dataclasses.Field) -> Spec:
    """Return the :class:`Spec` attached to a dataclass field."""
    return f.metadata["spec"]


T = TypeVar("T")


def type_name(tp: Any) -> str:
    """A type in words for an error message ('a number', 'a string'...)."""
    names = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}
    return names.get(tp, str(tp))


def _convert_scalar(value: Any, tp: Any, where: str, sp: Spec) -> Any:
    """Convert and range-check one scalar; raise ConfigError in one line."""
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} = {value!r} has the wrong type; allowed: true or false")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {value!r} has the wrong type; allowed: {sp.allowed()}")
        if sp.choices is not None and value not in sp.choices:
            raise ConfigError(f"{where} = {value!r} is not allowed; allowed: {sp.allowed()}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(
                f"{where} = {value!r} has the wrong type; allowed: an integer {sp.allowed()}"
            )
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(
                f"{where} = {value!r} has the wrong type; allowed: a number {sp.allowed()}"
            )
        value = float(value)
    else:  # pragma: no cover - guarded by the dataclass definitions
        raise TypeError(f"unsupported field type {tp!r} for {where}")
    if not sp.check(float(value)):
        raise ConfigError(f"{where} = {value!r} is out of range; allowed: {sp.allowed()}")
    return value


def convert_value(value: Any, tp: Any, where: str, sp: Spec) -> Any:
    """Convert a YAML or ROS parameter value to the field type ``tp`` and check it.

    Supported types: ``float``, ``int``, ``bool``, ``str``, ``tuple[float, ...]``,
    ``tuple[str, ...]`` and ``int | str`` (an integer or one of ``sp.choices``).
    """
    origin = typing.get_origin(tp)
    if origin is tuple and dataclasses.is_dataclass(typing.get_args(tp)[0]):
        inner = typing.get_args(tp)[0]
        if not isinstance(value, (list, tuple)):
            keys = ", ".join(f.name for f in dataclasses.fields(inner))
            raise ConfigError(f"{where} = {value!r} has the wrong type; allowed: a list of "
                              f"entries with keys {keys}")
        return tuple(build(inner, v, f"{where}[{i}]") for i, v in enumerate(value))
    if origin is tuple:
        inner = typing.get_args(tp)[0]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(
                f"{where} = {value!r} has the wrong type; allowed: a list of "
                f"{type_name(inner)}s, each {sp.allowed()}"
            )
        if len(value) == 0:
            raise ConfigError(f"{where} is an empty list; allowed: at least one value")
        return tuple(
            _convert_scalar(v, inner, f"{where}[{i}]", sp) for i, v in enumerate(value)
        )
    if origin in (typing.Union, types.UnionType):
        # int | str: an integer in range, or one of the named choices (e.g. modes: all)
        if isinstance(value, str):
            if sp.choices is None or value not in sp.choices:
                raise ConfigError(
                    f"{where} = {value!r} is not allowed; allowed: an integer "
                    f"{Spec(sp.unit, '', sp.low, sp.high).allowed()} or "
                    + ", ".join(repr(c) for c in (sp.choices or ()))
                )
            return value
        return _convert_scalar(value, int, where, Spec(sp.unit, "", sp.low, sp.high))
    return _convert_scalar(value, tp, where, sp)


@functools.cache
def _resolve_hints(cls: type) -> dict[str, Any]:
    """The field types of the dataclass ``cls``, resolved once per class (a sweep builds
    a configuration per point: 13 classes each). Read only."""
    return typing.get_type_hints(cls)


def build(cls: type[T], data: Any, where: str) -> T:
    """Build the frozen dataclass ``cls`` from a mapping, validating every field.

    Nested dataclass fields are built recursively. Unknown keys are rejected, so
    that a typo never silently falls back to a default.

    Raises
    ------
    ConfigError
        In one line, naming the dotted parameter path and what is allowed.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(
            f"{where or 'the configuration'} must be a mapping of keys to values, not {data!r}"
        )
    hints = _resolve_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            raise ConfigError(
                f"{_join(where, str(key))} is not a known parameter; allowed keys: "
                + ", ".join(fields)
            )
    values: dict[str, Any] = {}
    for name, f in fields.items():
        path = _join(where, name)
        tp = hints[name]
        if name not in data:
            if f.default is not dataclasses.MISSING:
                values[name] = f.default
                continue
            if f.default_factory is not dataclasses.MISSING:
                values[name] = f.default_factory()
                continue
            if dataclasses.is_dataclass(tp):
                raise ConfigError(f"{path} is missing; it is a required section")
            raise ConfigError(f"{path} is missing; allowed: {field_spec(f).allowed()}")
        raw = data[name]
        if dataclasses.is_dataclass(tp) and raw is None and (
                f.default_factory is not dataclasses.MISSING):
            values[name] = f.default_factory()          # an empty section: its defaults
        elif dataclasses.is_dataclass(tp):
            values[name] = build(tp, raw, path)
        elif _is_optional_dataclass(tp):
            values[name] = None if raw is None else build(_optional_inner(tp), raw, path)
        else:
            values[name] = convert_value(raw, tp, path, field_spec(f))
    obj = cls(**values)
    validate = getattr(obj, "validate", None)
    if validate is not None:
        validate(where)
    return obj


def _join(where: str, name: str) -> str:
    return f"{where}.{name}" if where else name


def _is_optional_dataclass(tp: Any) -> bool:
    args = typing.get_args(tp)
    return (
        typing.get_origin(tp) in (typing.Union, types.UnionType)
        and type(None) in args
        and any(dataclasses.is_dataclass(a) for a in args)
    )


def _optional_inner(tp: Any) -> type:
    return next(a for a in typing.get_args(tp) if dataclasses.is_dataclass(a))


def scalar_fields(cls: type) -> list[tuple[str, Any, Spec]]:
    """List ``(name, type, spec)`` for the non-dataclass fields of ``cls``."""
    hints = _resolve_hints(cls)
    return [
        (f.name, hints[f.name], field_spec(f))
        for f in dataclasses.fields(cls)
        if "spec" in f.metadata and not _is_record_list(hints[f.name])
    ]


def _is_record_list(tp: Any) -> bool:
    """``tuple[SomeDataclass, ...]``: a list of records (not a ROS parameter)."""
    return typing.get_origin(tp) is tuple and dataclasses.is_dataclass(typing.get_args(tp)[0])
