"""Which nodes a scenario runs, with which parameters, and the connections to expect.

The same composition serves both layouts: separate processes (``python -m
MODULE --ros-args -p ...``) and one process with one executor.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flexarm_ros.ros import contract as c
from flexarm_ros.ros.authority import DEFAULT_COMMANDERS


@dataclass(frozen=True)
class NodeSpec:
    """One node of the graph: its name (= executable = module name) and parameters."""

    name: str
    module: str
    cls: str
    params: Mapping[str, Any]

    def node_class(self) -> type:
        """The Node subclass, for in-process runs."""
        return getattr(importlib.import_module(self.module), self.cls)

    def ros_args(self) -> list[str]:
        """``--ros-args -p name:=value ...`` for a separate process."""
        args = ["--ros-args"]
        for key, value in self.params.items():
            args += ["-p", f"{key}:={_ros_value(value)}"]
        return args


def _ros_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_ros_value(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    return str(value)


# What each node publishes and subscribes to (its side of the contract).
NODE_TOPICS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "plant_node": ((c.HUB_STATE.name, c.PZT_SENSOR_TOPIC.name),
                   (c.TORQUE_COMMAND.name, c.ACTUATOR_COMMAND.name)),
    "shaper_node": ((c.REFERENCE.name,), (c.HUB_STATE.name, c.SETPOINT.name)),
    "pd_node": ((c.TORQUE_COMMAND.name,), (c.HUB_STATE.name, c.REFERENCE.name)),
    "rls_node": ((c.ESTIMATES.name, c.CONVERGED.name),
                 (c.HUB_STATE.name, c.PZT_SENSOR_TOPIC.name, c.ACTUATOR_COMMAND.name)),
    "ppf_node": ((c.ACTUATOR_COMMAND.name,), (c.PZT_SENSOR_TOPIC.name, c.ESTIMATES.name)),
    "excitation_node": ((c.ACTUATOR_COMMAND.name,), (c.HUB_STATE.name,)),
    "recorder_node": ((), tuple(t.name for t in c.TOPICS)),
}

PLANT_PUBLISHES = NODE_TOPICS["plant_node"][0] + (c.CLOCK_TOPIC.name,)
"""Every topic plant_node publishes: its samples, and in lockstep ``/clock`` after them."""

_MODULES = {
    "plant_node": ("plant_node.plant_node", "PlantNode"),
    "shaper_node": ("controllers.shaper_node", "ShaperNode"),
    "pd_node": ("controllers.pd_node", "PdNode"),
    "rls_node": ("controllers.rls_node", "RlsNode"),
    "ppf_node": ("controllers.ppf_node", "PpfNode"),
    "excitation_node": ("controllers.excitation_node", "ExcitationNode"),
    "recorder_node": ("flexarm_ros.bag.recorder_node", "RecorderNode"),
}


def compose(config_file: Path, bag_dir: Path, adaptive: bool, duration_s: float,
            rate_hz: float, realtime: bool, summary_file: Path, in_process: bool = False,
            estimator_start_s: float = 0.0, excitation: bool = False,
            external_plant: bool = False, command_key_file: str = "",
            estop_at_s: float = 0.0, also_allowed: tuple[str, ...] = (),
            grouped: bool = False) -> list[NodeSpec]:
    """The nodes of one run, plant first and recorder last (without the plant with
    ``external_plant``: a driver already running, so the nodes that keep time and the
    recorder wait for the orchestrator's ``~/start``). With ``command_key_file`` the
    commanders sign, and the plant and the recorder accept the graph's commanders and
    ``also_allowed`` (a user's own controllers). ``in_process`` and ``grouped`` name the
    layout; the recorder's quiet time at the end depends on it (:data:`LOCAL_DRAIN_S`).

    The recorder writes through a helper process in one process (the executor's
    thread is the bottleneck there, and the other core is idle) and in realtime: there
    a chunk's compression in the callback held up the nodes it shares an executor
    with, and at 1 kHz grouped under FIFO it cut the missed deadlines from 0.91-1.38 %
    to 0.37-0.79 % (four runs each, taking turns). In lockstep with separate processes
    both cores are busy and writing in the callback is faster (benchmarks/results.md).
    """
    lockstep = not realtime
    common = {"config_file": str(config_file)}
    control = {**common, "rate_hz": float(rate_hz)}
    inputs = ["torque", "voltage"] if adaptive or excitation else ["torque"]
    specs = [
        ("plant_node", {**common, "mode": "realtime" if realtime else "lockstep",
                        "rate_hz": float(rate_hz), "duration_s": float(duration_s),
                        "inputs": inputs, "autostart": False,
                        "summary_file": str(summary_file), "estop_at_s": float(estop_at_s)}),
        ("shaper_node", {**control, "lockstep": lockstep}),
        ("pd_node", {**common, "lockstep": lockstep}),
    ]
    if excitation:
        specs.append(("excitation_node", {**common, "lockstep": lockstep}))
    if adaptive:
        specs += [("rls_node", {**control, "lockstep": lockstep,
                                "start_after_s": float(estimator_start_s)}),
                  ("ppf_node", {**control, "lockstep": lockstep})]
    specs.append(("recorder_node", {"bag_dir": str(bag_dir), "lockstep": lockstep,
                                    "writer_process": in_process or realtime,
                                    **({"drain_s": LOCAL_DRAIN_S}
                                       if in_process or (grouped and lockstep) else {}),
                                    # a driver's run: keep its duration from ~/start on
                                    **({"window_s": float(duration_s)} if external_plant
                                       else {})}))
    if command_key_file:
        allowed = list(dict.fromkeys((*DEFAULT_COMMANDERS, *also_allowed)))
        specs = [(name, {**params, "command_key_file": command_key_file} if name in SIGNED
                  else params) for name, params in specs]
        specs = [(name, {**params, "allowed_commanders": allowed} if name in CHECKING
                  else params) for name, params in specs]
    if external_plant:
        specs = [(name, {**params, "wait_start": True} if name in STARTED else params)
                 for name, params in specs if name != "plant_node"]
    if lockstep:
        names = [name for name, _ in specs]
        specs = [(name, {**params, "expect_subscribers": expected_subscribers(name, names)})
                 if name != "recorder_node" else (name, params) for name, params in specs]
    return [node_spec(name, params) for name, params in specs]


LOCAL_DRAIN_S = 0.05
"""The recorder's quiet time that ends its drain [s] when nothing is still on its way to
it from another process once the plant has exited: in one process, and in a grouped
lockstep run (every node but the plant shares the recorder's process, where Fast DDS
delivers as it publishes, and the plant waited for its readers' acknowledgements before
it exited; the orchestrator asks for the drain after that). The recorder's default,
0.3 s, is for messages that come from other processes: a six-process run's estimator
may still be working through its queue (a lockstep recorder closes sooner once its bag
is complete: :data:`flexarm_ros.bag.recording.COMPLETE_QUIET_S`). In a grouped 30 s
``pd_appf`` run the drain was most of the 0.51 s from the last sample to the exit
(``benchmarks/results.md``, "Whole commands")."""
SIGNED = ("plant_node", "pd_node", "ppf_node", "excitation_node", "recorder_node")
"""The nodes that hold the run's command key: the commanders sign, the plant and the
recorder check (:mod:`flexarm_ros.ros.authority`)."""
CHECKING = ("plant_node", "recorder_node")
"""The nodes that check the commanders' signatures (``allowed_commanders``)."""
STARTED = ("recorder_node", "shaper_node", "excitation_node")
"""The nodes with a ``~/start`` service: the recording and the time origin (the
reference, the chirp) of a run against a driver that is already running, in the order
they are started: the recorder first, so that its bag begins before the chirp does
(:func:`flexarm_ros.runs.support.start_external`)."""


def expected_subscribers(name: str, names: list[str]) -> str:
    """``expect_subscribers`` of node ``name`` in a lockstep run of ``names``:
    'TOPIC=N,...' for each per-sample topic it publishes (the plant also /clock),
    N = the nodes of the run that subscribe to it (latched topics need no wait)."""
    pubs = PLANT_PUBLISHES if name == "plant_node" else NODE_TOPICS[name][0]
    counts = {t: sum(t in NODE_TOPICS[other][1] for other in names) for t in pubs
              if c.BY_NAME[t].qos != c.LATCHED}
    return ",".join(f"{t}={n}" for t, n in counts.items())


def node_spec(name: str, params: Mapping[str, Any]) -> NodeSpec:
    """The :class:`NodeSpec` of node ``name`` (a key of :data:`NODE_TOPICS`)."""
    return NodeSpec(name, *_MODULES[name], params)


LOOP_NODES = ("plant_node", "shaper_node", "pd_node", "rls_node", "ppf_node", "excitation_node")
"""The nodes in the loop of a sample (all but the recorder): what realtime scheduling is
for (``RunRequest.scheduling``)."""

CONTAINABLE = ("shaper_node", "pd_node", "rls_node", "ppf_node", "excitation_node",
               "recorder_node")
"""The nodes :mod:`flexarm_ros.runs.container` can host (the plant keeps its own process,
where a hardware driver would be)."""

SOFT_NODES = ("rls_node", "recorder_node")
"""The nodes whose answers no realtime tick waits for: the estimator (the PPF takes its
latest estimates) and the recorder. A realtime grouped run that schedules the estimator
apart (:func:`soft_apart`) hosts them in a container of their own, which
:func:`realtime_scheduling` puts below the controllers' priority."""


SOFT_PRIORITY_BELOW = 10
"""How far below the loop's ``rt_priority`` a realtime grouped run's estimator process
runs (at least priority 1)."""


def realtime_scheduling(values: dict[str, Any], grouped: bool) -> dict[str, dict[str, Any]]:
    """``RunRequest.scheduling`` that gives ``values`` (``rt_priority``, ``lock_memory``,
    ...) to the loop's nodes, as ``flexarm run --rt-priority`` does: to all of
    :data:`LOOP_NODES`, and in the grouped layout the estimator's process (with the
    recorder, :data:`SOFT_NODES`) :data:`SOFT_PRIORITY_BELOW` lower.

    Why, grouped at 1 kHz under SCHED_FIFO 80 + mlockall, ``zvd_p50_is_appf``, 60 s runs
    taking turns (2026-12-22): the estimator in the controllers' process missed 0.768,
    0.713 and 1.892 % of the deadlines; in a process of its own at priority 70, 0.060,
    0.118 and 0.108 % (round trip p99 714-796 us against 1312-1832 us). In its own
    process at the same priority 80 it did worse (30 s: 265-748 misses, 3 runs), and at
    the normal scheduler it did well in 30 s runs (3-22 misses, 8 runs) but broke down
    in 2 of 5 runs of 60 s (2.27 and 13.2 %). ``benchmarks/results.md``, "Realtime
    mode"."""
    if not values:
        return {}
    soft = values
    if grouped and "rt_priority" in values:
        soft = {**values, "rt_priority": max(1, int(values["rt_priority"])
                                             - SOFT_PRIORITY_BELOW)}
    return {name: dict(soft if name in SOFT_NODES else values) for name in LOOP_NODES}


def soft_apart(scheduling: Mapping[str, Mapping[str, Any]], realtime: bool) -> bool:
    """Whether a grouped run hosts :data:`SOFT_NODES` in a container of their own: in
    realtime, when the estimator is to be scheduled otherwise than the other controllers
    (as :func:`realtime_scheduling` asks). Under one scheduler for all, a third process
    only costs: at the normal scheduler a realtime grouped run with it missed 0.347 /
    4.227 / 25.740 % at 250 / 500 / 1000 Hz, against 0.013 / 1.267 / 11.418 % in two
    processes an hour and a half before (``benchmarks/results.md``, "Realtime mode")."""
    if not realtime:
        return False
    soft = dict(scheduling.get("rls_node", {}))
    return any(dict(scheduling.get(n, {})) != soft for n in CONTAINABLE
               if n not in SOFT_NODES)


def params_file(nodes: list[NodeSpec]) -> dict[str, Any]:
    """A ROS 2 parameters file (``--params-file``) holding each node's parameters."""
    return {n.name: {"ros__parameters": {k: list(v) if isinstance(v, tuple) else v
                                         for k, v in n.params.items()}} for n in nodes}


def expected_connections(nodes: list[NodeSpec], realtime: bool,
                         external_plant: bool = False) -> dict[str, tuple[int, int]]:
    """Topic -> (publishers, subscribers) that discovery must show before the start.

    With ``external_plant`` a driver outside the run takes plant_node's side.
    """
    names = {n.name for n in nodes} | ({"plant_node"} if external_plant else set())
    out: dict[str, tuple[int, int]] = {}
    for name in names:
        pubs, subs = NODE_TOPICS[name]
        for t in pubs:
            p, s = out.get(t, (0, 0))
            out[t] = (p + 1, s)
        for t in subs:
            p, s = out.get(t, (0, 0))
            out[t] = (p, s + 1)
    # keep only links with someone on each side (the recorder listens to everything)
    linked = {t: (p, s) for t, (p, s) in out.items() if p > 0 and s > 0}
    if not realtime and "recorder_node" in names:
        linked[c.CLOCK_TOPIC.name] = (1, 1)
    return linked
