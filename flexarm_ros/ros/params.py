"""Declare ROS parameters once, from the same :class:`~flexarm_ros.model.schema.Spec` table.

A node describes its parameters as a frozen dataclass. :func:`declare` declares
each field with a descriptor (description, allowed range, read-only), reads the
values back, validates them, and returns one typed, frozen object. A bad value
raises :class:`~flexarm_ros.model.schema.ConfigError` naming the parameter and what is
allowed; :func:`run_node` turns that into one line on stderr and exit status 2.
"""

from __future__ import annotations

import dataclasses
import sys
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from flexarm_ros.model.config import PlantParams
from flexarm_ros.model.paths import default_config
from flexarm_ros.model.schema import (
    ConfigError,
    Spec,
    convert_value,
    same_spec,
    scalar_fields,
    spec,
    spec_default,
    type_name,
)
from flexarm_ros.ros import interrupt
from flexarm_ros.ros.dds_profile import use_profile
from flexarm_ros.ros.threads import SETTLE_S, senders_round_robin

T = TypeVar("T")

EXIT_USAGE = 2
EXIT_FAILED = 1


def _is_union(tp: Any) -> bool:
    return typing.get_origin(tp) in (typing.Union, types.UnionType)


def _descriptor(name: str, tp: Any, sp: Spec, read_only: bool = True) -> Any:
    from rcl_interfaces.msg import (
        FloatingPointRange,
        IntegerRange,
        ParameterDescriptor,
        ParameterType,
    )

    desc = ParameterDescriptor(
        name=name, description=f"{sp.description} [{sp.unit}]",
        additional_constraints=f"allowed: {sp.allowed()}", read_only=read_only)
    closed = sp.low is not None and sp.high is not None and not (sp.low_open or sp.high_open)
    if tp is float and closed:
        desc.floating_point_range = [FloatingPointRange(from_value=float(sp.low),
                                                        to_value=float(sp.high), step=0.0)]
    elif tp is int and closed:
        desc.integer_range = [IntegerRange(from_value=int(sp.low), to_value=int(sp.high),
                                           step=1)]
    scalar = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
              bool: ParameterType.PARAMETER_BOOL, str: ParameterType.PARAMETER_STRING}
    if typing.get_origin(tp) is tuple:
        inner = typing.get_args(tp)[0]
        desc.type = {float: ParameterType.PARAMETER_DOUBLE_ARRAY,
                     str: ParameterType.PARAMETER_STRING_ARRAY}[inner]
    elif tp in scalar:
        desc.type = scalar[tp]
    if desc.type in (ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_DOUBLE_ARRAY):
        # -p kp:=60 means 60.0: the type is checked (and ints taken) by convert_value
        desc.dynamic_typing = True
    elif tp is str or _is_union(tp):
        # int | str (modes: 2 or 'all') is passed as a string, and -p modes:=2 or
        # -p cpus:=1, which the command line reads as an integer, is taken as one
        desc.type = ParameterType.PARAMETER_STRING
        desc.dynamic_typing = True
    return desc


def _to_ros(tp: Any, value: Any) -> Any:
    if typing.get_origin(tp) is tuple:
        return list(value)
    if _is_union(tp):
        return str(value)
    return value


def from_ros(tp: Any, value: Any) -> Any:
    """Undo the string encoding of ``int | str`` parameters ('2' -> 2)."""
    if _is_union(tp):
        text = str(value)
        return int(text) if text.lstrip("-").isdigit() else text
    if tp is str and isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    if typing.get_origin(tp) is tuple:
        return list(value)
    return value


def declare(node: Any, cls: type[T], defaults: Mapping[str, Any],
            tunable: tuple[str, ...] = ()) -> T:
    """Declare every field of ``cls`` on ``node`` and return the validated values.

    ``defaults`` gives each parameter's default (usually from the config file);
    values given with ``--ros-args -p name:=value`` take precedence. The fields named
    in ``tunable`` may be set at run time (:mod:`flexarm_ros.ros.tuning`); the rest are
    read-only.
    """
    from rclpy.exceptions import (
        InvalidParameterTypeException,
        InvalidParameterValueException,
    )

    values: dict[str, Any] = {}
    for name, tp, sp in scalar_fields(cls):
        desc = _descriptor(name, tp, sp, read_only=name not in tunable)
        try:
            param = node.declare_parameter(name, _to_ros(tp, defaults[name]), desc)
        except InvalidParameterTypeException:
            what = type_name(tp) if tp in (str, bool) else sp.allowed()
            raise ConfigError(f"parameter {name} has the wrong type; allowed: {what}") \
                from None
        except InvalidParameterValueException:
            raise ConfigError(f"parameter {name} is out of range; allowed: {sp.allowed()}") \
                from None
        values[name] = convert_value(from_ros(tp, param.value), tp, f"parameter {name}", sp)
    for f in dataclasses.fields(cls):      # lists of records (set-point steps, payload
        if f.name not in values and f.name in defaults:   # events) come from the config
            values[f.name] = defaults[f.name]
    obj = cls(**values)
    validate = getattr(obj, "validate", None)
    if validate is not None:
        validate("parameter")
    return obj


@dataclass(frozen=True)
class SyncParams:
    """How a node pairs its inputs and starts publishing (every lockstep-capable node)."""

    lockstep: bool = spec("1", "wait for inputs stamped with the same sample (simulated "
                          "time); false: use the latest (wall clock, hardware)")
    expect_subscribers: str = spec(
        "1", "before the first publication, wait until each topic listed as "
        "'TOPIC=N,...' has matched N subscribers ('': do not wait)")
    wait_start: bool = spec_default(
        False, "1", "take the time origin from the first sample after the ~/start service "
        "(flexarm run against a driver that is already running); false: from the first "
        "sample")


SYNC_DEFAULTS = {"lockstep": False, "expect_subscribers": "", "wait_start": False}
"""The defaults of :class:`SyncParams` (a node run by hand waits for nobody)."""


@dataclass(frozen=True)
class RateParams:
    """The plant's sample rate, which a controller needs to name the samples."""

    rate_hz: float = same_spec(PlantParams, "rate_hz")


def declare_config_file(node: Any) -> Path:
    """Declare the ``config_file`` parameter and return the path it names."""
    from rcl_interfaces.msg import ParameterDescriptor, ParameterType

    desc = ParameterDescriptor(
        name="config_file", type=ParameterType.PARAMETER_STRING, read_only=True,
        description="YAML configuration (default: the installed config/paper.yaml)")
    value = node.declare_parameter("config_file", "", desc).value
    if not isinstance(value, str):
        raise ConfigError("parameter config_file has the wrong type; allowed: a file path")
    return Path(value) if value else default_config()


def field_values(obj: Any) -> dict[str, Any]:
    """The fields of a dataclass instance as a plain mapping (used as defaults)."""
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}


_DEFERRED = False
"""Whether :func:`collect_later` turned the collector off (and :func:`freeze_heap` is to
turn it on)."""


def freeze_heap() -> None:
    """Move everything the imports allocated (numpy, scipy, numba, rclpy) out of the
    garbage collector's reach, so that a full collection during a run scans only what
    the nodes allocate. Done before the nodes exist: between a node's creation and its
    executor's first spin nothing should delay.

    After :func:`collect_later` (``flexarm run --in-process``) there is nothing to
    collect first: the heap is frozen as it is and the collector turned back on. A
    collector that someone else turned off stays off."""
    import gc

    global _DEFERRED
    if gc.isenabled():
        gc.collect()
    gc.freeze()
    if _DEFERRED:
        _DEFERRED = False
        gc.enable()


def collect_later() -> None:
    """Turn the garbage collector off until :func:`freeze_heap`, for a process whose
    imports are most of its start-up and which freezes its heap before it runs (what
    Python's ``gc.freeze`` documentation advises a parent that forks). The collections
    during imports and node building are skipped: in a 30 s in-process ``pd_appf`` run two
    full collections took 34 and 82 ms, both before the first sample, and 25 of the middle
    generation 36 ms."""
    import gc

    global _DEFERRED
    if gc.isenabled():
        _DEFERRED = True
        gc.disable()


def run_node(name: str, make: Callable[[], Any], spin: Callable[[Any], int | None],
             args: list[str] | None = None,
             shared_memory: bool | Callable[[], bool] = True) -> None:
    """The standard ``main()``: init, build the node, spin, shut down, exit.

    A :class:`ConfigError` (bad parameter or config file) prints one line and exits
    with status 2; Ctrl-C and an external shutdown exit quietly. ``spin`` may return
    an exit status (for example 1 when a lockstep run timed out).
    """
    run_nodes(name, lambda: [make()], lambda nodes: spin(nodes[0]), args, shared_memory)


class _StartInterruptedError(Exception):
    """A Ctrl-C came before the nodes were built."""


def run_nodes(name: str, make: Callable[[], list[Any]],
              spin: Callable[[list[Any]], int | None], args: list[str] | None = None,
              shared_memory: bool | Callable[[], bool] = True) -> None:
    """:func:`run_node` for a process of several nodes (``make`` returns them all).
    ``shared_memory=False`` keeps Fast DDS's shared-memory transport out of the process
    (:func:`~flexarm_ros.ros.dds_profile.use_profile`); a callable says so before
    ``rclpy.init``, and may raise :class:`ConfigError`."""
    import rclpy
    from rclpy._rclpy_pybind11 import RCLError, UnknownROSArgsError
    from rclpy.exceptions import NotInitializedException
    from rclpy.executors import ExternalShutdownException

    status = 0
    argv = list(args if args is not None else sys.argv)
    # Ctrl-C: rclpy's own handler shuts the context down and the spin ends. Python's
    # default one would also raise KeyboardInterrupt inside whatever callback runs, which
    # the executor logs as [FATAL]; rclpy chains to the handler set here, which only
    # records the signal (so one during start-up stops the process quietly).
    interrupt.install()
    try:
        check_params_files(argv)
        use_profile(shared_memory=shared_memory() if callable(shared_memory)
                    else shared_memory)             # discovery, heartbeats, transports
        rclpy.init(args=argv)
    except ConfigError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        sys.exit(EXIT_USAGE)
    except (RCLError, UnknownROSArgsError) as exc:
        what = (f"unknown ROS argument {exc}" if isinstance(exc, UnknownROSArgsError)
                else str(exc).split(", at ")[0])
        print(f"{name}: error: {what}; allowed: ROS 2 arguments "
              "(--ros-args -p NAME:=VALUE, --params-file FILE, -r FROM:=TO)", file=sys.stderr)
        sys.exit(EXIT_USAGE)
    nodes: list[Any] = []
    try:
        if interrupt.requested():
            raise _StartInterruptedError
        freeze_heap()
        nodes = make()
        senders_round_robin(SETTLE_S)   # under a realtime policy (flexarm_ros.ros.threads)
        for node in nodes:
            refuse_unknown(node)
        status = int(spin(nodes) or 0)
    except ConfigError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        status = EXIT_USAGE
    except (KeyboardInterrupt, ExternalShutdownException):
        status = 0
    except (_StartInterruptedError, RCLError, NotInitializedException):
        if rclpy.ok() and not interrupt.requested():
            raise
        interrupt.say_stopped(name)   # a Ctrl-C shut the context down while nodes were built
        status = 0
    finally:
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(status)


def check_params_files(argv: list[str]) -> None:
    """Read each ``--params-file`` given in ``argv`` as this package reads YAML (a key
    given twice refused, a syntax error with its line), before rcl parses it (rcl lets
    the last of two keys win, and fails on the rest with a message of its own)."""
    from flexarm_ros.model.config import read_yaml

    for i, arg in enumerate(argv[:-1]):
        if arg == "--params-file":
            data = read_yaml(Path(argv[i + 1]))
            bad = [k for k, v in data.items()
                   if not isinstance(v, Mapping) or "ros__parameters" not in v]
            if bad:
                raise ConfigError(f"{argv[i + 1]}: {bad[0]!r} has no ros__parameters; "
                                  "allowed: NODE: {ros__parameters: {NAME: VALUE, ...}}")


IMPLICIT = ("use_sim_time", "start_type_description_service")
"""Parameters every rclpy node declares by itself."""


def refuse_unknown(node: Any) -> None:
    """Refuse a parameter given to ``node`` (``-p`` or a params file) that it does not
    declare: a mistyped name would otherwise be ignored and the default used."""
    given = set(getattr(node, "_parameter_overrides", {}))
    declared = set(node._parameters)
    unknown = sorted(n for n in given - declared - set(IMPLICIT)
                     if not n.startswith("qos_overrides."))
    if unknown:
        raise ConfigError(f"parameter {unknown[0]} is not a parameter of "
                          f"{node.get_name()}; allowed: {', '.join(sorted(declared))}")
