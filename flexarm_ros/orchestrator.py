"""The launch-free orchestrator: run one scenario's graph and record it.

Each run gets its own ROS domain (:mod:`flexarm_ros.domains`) with localhost-only
discovery. The orchestrator validates everything before it creates a bag,
starts the nodes (as separate processes, or all in one process and one
executor), waits until discovery shows every connection, starts the plant,
watches the nodes while the run lasts, drains the recorder, and stops the rest:
SIGINT, then SIGTERM, then SIGKILL after a grace period.

Exit status of a run: 0 success, 1 a run that failed (the reason is named).
Bad configuration raises :class:`~flexarm_ros.schema.ConfigError` before any
bag exists.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from flexarm_ros import contract as c
from flexarm_ros.bag.reader import estimator_outcome_fast, message_counts
from flexarm_ros.closed_loop import build_ppf, build_shaper
from flexarm_ros.config import Config
from flexarm_ros.domains import allocate_domain
from flexarm_ros.graph import CONTAINABLE, NodeSpec, compose, expected_connections, params_file
from flexarm_ros.plant import build_plant_model
from flexarm_ros.scenarios import Scenario
from flexarm_ros.schema import ConfigError

REALTIME_DEFAULT_HZ = 500.0
GRACE_S = 3.0
POLL_S = 0.05
POST_FAILURE_S = 0.2
"""Realtime: how long the plant and the recorder run on after a node failed [s], so the
bag shows the plant's watchdog at work."""

Progress = Callable[[float], None]


class RunError(RuntimeError):
    """A run that could not complete; the message names what failed."""

    def __init__(self, message: str, detail: str = "", timed: bool = False) -> None:
        super().__init__(message + (f": {detail}" if detail else ""))
        self.detected_unix = time.time()
        """When the orchestrator noticed [s since the epoch]."""
        self.message, self.detail, self.timed = message, detail, timed

    def at_sample(self, clock_count: int, rate_hz: float) -> str:
        """The reason with the simulated time the graph had reached: the last of the
        ``clock_count`` samples the bag holds on /clock (or the message as it is)."""
        if not self.timed or clock_count <= 0:
            return str(self)
        return (f"{self.message} at t = {(clock_count - 1) / rate_hz:.3f} s"
                + (f": {self.detail}" if self.detail else ""))


@dataclass(frozen=True)
class RunRequest:
    """What to run, and how."""

    scenario: Scenario
    base_config: Path
    bag_root: Path
    duration_s: float | None = None
    in_process: bool = False
    grouped: bool = False
    """Separate processes, but the controllers and the recorder share one
    (:mod:`flexarm_ros.container`); the plant keeps its own."""
    realtime: bool = False
    rate_hz: float | None = None
    overrides: Mapping[str, Any] = field(default_factory=dict)
    run_id: str | None = None
    discovery_timeout_s: float = 60.0
    external_plant: bool = False
    """A hardware driver (or any node honouring the contract) replaces plant_node: the
    graph runs in realtime, and the run lasts ``duration_s`` of wall time."""


@dataclass
class RunResult:
    """The summary printed by ``flexarm run`` (and written as ``run.json``)."""

    scenario: str
    status: int
    reason: str
    bag: str
    layout: str
    mode: str
    rate_hz: float
    steps: int = 0
    sim_time_s: float = 0.0
    wall_s: float = 0.0
    realtime_factor: float = 0.0
    estimates_hz: list[float] = field(default_factory=list)
    flag_time_s: float | None = None
    rejected: dict[str, int] = field(default_factory=dict)
    deadline_misses: int = 0
    message_counts: dict[str, int] = field(default_factory=dict)
    step_us: dict[str, float] = field(default_factory=dict)
    """Lockstep wall time per step: median, p99, max [us]."""
    failure_detected_unix: float | None = None

    def as_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return dataclasses.asdict(self)


@dataclass
class _Plan:
    cfg: Config
    nodes: list[NodeSpec]
    bag_dir: Path
    rate_hz: float
    duration_s: float
    summary_file: Path


def _validate(cfg: Config, adaptive: bool) -> None:
    """Everything the nodes would refuse at start-up, checked before any bag exists."""
    pm = build_plant_model(cfg.model)
    try:
        build_shaper(cfg.shaper, pm.modes)
        if adaptive:
            build_ppf(cfg.ppf, pm.modes)
    except ValueError as exc:   # shaper design and PPF eq. 52 errors
        raise ConfigError(str(exc)) from None


def plan(request: RunRequest) -> _Plan:
    """Validate the request, then create the bag directory and its ``config.yaml``."""
    sc = request.scenario
    rate = request.rate_hz
    extra = dict(request.overrides)
    if request.external_plant and not request.realtime:
        raise ConfigError("--external-plant needs --realtime: a driver runs on the wall "
                          "clock")
    if request.realtime and rate is None:
        rate = REALTIME_DEFAULT_HZ
    if rate is not None:
        extra = {**extra, "plant": {**extra.get("plant", {}), "rate_hz": float(rate)}}
    cfg = sc.config(request.base_config, extra)
    _validate(cfg, sc.adaptive_ppf)
    duration = request.duration_s if request.duration_s is not None else sc.duration_s
    if not duration > 0:
        raise ConfigError(f"--duration {duration}; allowed: > 0 s")
    run_id = request.run_id or f"{sc.name}-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"
    bag_dir = Path(request.bag_root) / run_id
    if bag_dir.exists():
        raise ConfigError(f"bag directory {bag_dir} exists; allowed: a new run id")
    bag_dir.mkdir(parents=True)
    config_file = bag_dir / "config.yaml"
    config_file.write_text(yaml.safe_dump(sc.merged_mapping(request.base_config, extra),
                                          sort_keys=False))
    summary = bag_dir / "plant_summary.json"
    nodes = compose(config_file, bag_dir, sc.adaptive_ppf, duration, cfg.plant.rate_hz,
                    request.realtime, summary, in_process=request.in_process)
    if request.external_plant:
        nodes = [n for n in nodes if n.name != "plant_node"]
    return _Plan(cfg, nodes, bag_dir, cfg.plant.rate_hz, duration, summary)


def run(request: RunRequest, progress: Progress | None = None) -> RunResult:
    """Run one scenario and return its summary (status 0 or 1).

    Raises
    ------
    ConfigError
        For bad configuration or usage, before any bag is created.
    """
    if request.in_process and request.grouped:
        raise ConfigError("--grouped is a layout of separate processes; allowed: "
                          "--grouped or --in-process, not both")
    p = plan(request)
    layout = ("in-process" if request.in_process else
              "grouped" if request.grouped else "processes")
    result = RunResult(request.scenario.name, 0, "", str(p.bag_dir), layout,
                       "realtime" if request.realtime else "lockstep", p.rate_hz)
    runner = _run_in_process if request.in_process else _run_processes
    # A run of ours gets a private domain; with a driver, the graph joins the driver's
    # (ROS_DOMAIN_ID of the environment, as any ROS node would).
    lease = (_EnvironmentDomain() if request.external_plant else allocate_domain())
    failure: RunError | None = None
    with lease:
        try:
            summary, wall = runner(p, request, lease.domain_id, progress)
        except RunError as exc:
            result.status, result.reason = 1, str(exc)
            result.failure_detected_unix = exc.detected_unix
            summary, wall = _read_summary(p.summary_file), 0.0
            failure = exc
    result.steps = int(summary.get("steps", 0))
    result.sim_time_s = result.steps / p.rate_hz
    result.wall_s = float(summary.get("wall_s", wall))   # the plant's own start-to-end
    result.realtime_factor = result.sim_time_s / wall if wall > 0 else 0.0
    result.rejected = dict(summary.get("rejected", {}))
    result.deadline_misses = int(summary.get("deadline_misses", 0))
    result.step_us = dict(summary.get("step_us", {}))
    if result.status == 0 and summary.get("exit_status", 0) != 0:
        result.status, result.reason = 1, f"plant_node: {summary.get('error', 'failed')}"
    _add_bag_facts(result, p.bag_dir)
    if failure is not None:
        result.reason = failure.at_sample(result.message_counts.get(c.CLOCK_TOPIC.name, 0),
                                          p.rate_hz)
    if request.external_plant:   # the driver's samples, as the bag holds them
        result.steps = result.message_counts.get(c.HUB_STATE.name, 0)
        result.sim_time_s = result.steps / p.rate_hz
        result.realtime_factor = result.sim_time_s / wall if wall > 0 else 0.0
    (p.bag_dir / "run.json").write_text(json.dumps(result.as_dict(), indent=2))
    return result


class _EnvironmentDomain:
    """The domain of the environment (``ROS_DOMAIN_ID``, default 0), held by nobody."""

    def __init__(self) -> None:
        try:
            self.domain_id = int(os.environ.get("ROS_DOMAIN_ID", "0"))
        except ValueError:
            raise ConfigError(f"ROS_DOMAIN_ID = {os.environ['ROS_DOMAIN_ID']!r}; allowed: "
                              "an integer 0-232") from None

    def __enter__(self) -> _EnvironmentDomain:
        return self

    def __exit__(self, *_exc: object) -> None:
        return None


def _add_bag_facts(result: RunResult, bag_dir: Path) -> None:
    try:
        result.message_counts = message_counts(bag_dir)
        result.estimates_hz, result.flag_time_s = estimator_outcome_fast(bag_dir)
    except Exception as exc:   # a failed run may leave a bag without messages
        if not result.reason:
            result.status, result.reason = 1, f"bag unreadable: {exc}"


def _read_summary(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


# --- discovery ----------------------------------------------------------------------------

def _wait_for_graph(node: Any, spin_once: Callable[[], None], nodes: list[NodeSpec],
                    realtime: bool, timeout_s: float, alive: Callable[[], None]) -> None:
    """Spin until every expected connection and the plant's start service exist."""
    from std_srvs.srv import Trigger

    external = all(n.name != "plant_node" for n in nodes)
    expected = expected_connections(nodes, realtime, external_plant=external)
    client = None if external else node.create_client(Trigger, "/plant_node/start")
    deadline = time.monotonic() + timeout_s
    missing: list[str] = []
    while time.monotonic() < deadline:
        alive()
        spin_once()
        missing = [
            f"{t} ({node.count_publishers(t)}/{p} publishers, "
            f"{node.count_subscribers(t)}/{s} subscribers)"
            for t, (p, s) in expected.items()
            if node.count_publishers(t) < p or node.count_subscribers(t) < s]
        if not missing and (client is None or client.service_is_ready()):
            return
    raise RunError(f"discovery did not complete in {timeout_s:g} s: "
                    + ("; ".join(missing) if missing else "no /plant_node/start service"))


def _call(node: Any, spin_once: Callable[[], None], name: str, timeout_s: float = 10.0
          ) -> None:
    from std_srvs.srv import Trigger

    client = node.create_client(Trigger, name)
    deadline = time.monotonic() + timeout_s
    while not client.service_is_ready():
        if time.monotonic() > deadline:
            raise RunError(f"service {name} is not available")
        spin_once()
    future = client.call_async(Trigger.Request())
    while not future.done():
        if time.monotonic() > deadline:
            raise RunError(f"service {name} did not answer")
        spin_once()


# --- separate processes -----------------------------------------------------------------

def _describe_exit(code: int) -> str:
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit status {code}"


def _stop(procs: Mapping[str, subprocess.Popen[bytes]], order: list[str]) -> None:
    """SIGINT, then SIGTERM, then SIGKILL, each after a grace period."""
    for sig, grace in ((signal.SIGINT, GRACE_S), (signal.SIGTERM, GRACE_S),
                       (signal.SIGKILL, GRACE_S)):
        live = [n for n in order if procs[n].poll() is None]
        if not live:
            return
        for n in live:
            procs[n].send_signal(sig)
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline and any(procs[n].poll() is None for n in live):
            time.sleep(POLL_S)


def child_env(domain_id: int, localhost: bool = True) -> dict[str, str]:
    """Environment of the node processes: the run's domain, localhost discovery (not with
    an external driver, which may be on another machine)."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    if localhost:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    prefixes = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        prefixes.append(sys.prefix)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(prefixes)
    env["PYTHONUNBUFFERED"] = "1"
    return env


CONTAINER = "controllers"
"""Name of the process that hosts the controllers and the recorder (grouped layout)."""


def _process_groups(nodes: list[NodeSpec], grouped: bool, bag_dir: Path
                    ) -> dict[str, tuple[list[NodeSpec], list[str]]]:
    """Process name -> (its nodes, its command line). One node per process, or with
    ``grouped`` the containable nodes together in :mod:`flexarm_ros.container`."""
    together = [n for n in nodes if grouped and n.name in CONTAINABLE]
    groups = {n.name: ([n], [sys.executable, "-m", n.module, *n.ros_args()])
              for n in nodes if n not in together}
    if together:
        params = bag_dir / "container_params.yaml"
        params.write_text(yaml.safe_dump(params_file(together), sort_keys=False))
        groups[CONTAINER] = (together, [
            sys.executable, "-m", "flexarm_ros.container", *(n.name for n in together),
            "--ros-args", "--params-file", str(params)])
    return groups


def _run_processes(p: _Plan, request: RunRequest, domain_id: int,
                   progress: Progress | None) -> tuple[dict[str, Any], float]:
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    logs = p.bag_dir / "logs"
    logs.mkdir(exist_ok=True)
    env = child_env(domain_id, localhost=not request.external_plant)
    procs: dict[str, subprocess.Popen[bytes]] = {}
    handles = []
    groups = _process_groups(p.nodes, request.grouped, p.bag_dir)
    order = list(groups)
    recorder_proc = next(g for g, (nodes, _) in groups.items()
                         if any(n.name == "recorder_node" for n in nodes))
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    monitor = Node("flexarm_orchestrator", context=ctx)
    clock = [0.0]
    if progress is not None:
        # one more delivery per sample, to another process: only for a progress display
        # (a failure's simulated time comes from the bag afterwards)
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from flexarm_ros.cdr import decode_clock

        monitor.create_subscription(
            c.message_class(c.CLOCK_TOPIC.type_name), c.CLOCK_TOPIC.name,
            lambda data: clock.__setitem__(0, decode_clock(data) * 1e-9),
            QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)
    from flexarm_ros.node_util import make_executor

    ex = make_executor(context=ctx)
    ex.add_node(monitor)
    from rclpy.task import Future

    never = Future()

    def spin_once() -> None:
        ex.spin_once(timeout_sec=POLL_S)

    def spin_poll() -> None:
        """Handle events for POLL_S (in C++), so the checks run 20 times a second and
        not once per received message."""
        ex.spin_until_future_complete(never, timeout_sec=POLL_S)

    def alive(finished_ok: tuple[str, ...] = ()) -> None:
        for name, proc in procs.items():
            code = proc.poll()
            if code is not None and name not in finished_ok:
                raise RunError(f"{name} died ({_describe_exit(code)})",
                               _log_tail(logs / f"{name}.log"), timed=True)

    try:
        for name, (_, command) in groups.items():
            log = open(logs / f"{name}.log", "wb")
            handles.append(log)
            procs[name] = subprocess.Popen(command, env=env, stdout=log,
                                           stderr=subprocess.STDOUT, start_new_session=True)
        _wait_for_graph(monitor, spin_once, p.nodes, request.realtime,
                        request.discovery_timeout_s, alive)
        if request.external_plant:
            wall = _watch_external(p.duration_s, alive, spin_poll, progress)
            summary: dict[str, Any] = {"mode": "realtime", "wall_s": wall}
        else:
            _call(monitor, spin_once, "/plant_node/start")
            start = time.monotonic()
            plant = procs["plant_node"]
            while plant.poll() is None:
                alive(("plant_node",))
                spin_poll()
                if progress is not None:
                    progress(clock[0])
            wall = time.monotonic() - start
            summary = _read_summary(p.summary_file)
            if plant.returncode != 0:
                reason = summary.get("error") or _log_tail(logs / "plant_node.log")
                raise RunError(f"plant_node died ({_describe_exit(plant.returncode)})", reason,
                               timed=True)
        alive(("plant_node",))
        _call(monitor, spin_once, "/recorder_node/finish")
        deadline = time.monotonic() + 30.0
        while procs[recorder_proc].poll() is None and time.monotonic() < deadline:
            spin_once()
        return summary, wall
    except RunError:
        if request.realtime:    # the plant runs on: record what it did after the failure
            deadline = time.monotonic() + POST_FAILURE_S
            while time.monotonic() < deadline:
                spin_poll()
        raise
    finally:
        _stop(procs, [n for n in order if n != recorder_proc and n in procs])
        _stop(procs, [recorder_proc] if recorder_proc in procs else [])
        for h in handles:
            h.close()
        monitor.destroy_node()
        ctx.try_shutdown()


def _watch_external(duration_s: float, alive: Callable[[], None],
                    spin_once: Callable[[], None], progress: Progress | None) -> float:
    """Record for ``duration_s`` of wall time while watching the nodes."""
    start = time.monotonic()
    while (elapsed := time.monotonic() - start) < duration_s:
        alive()
        spin_once()
        if progress is not None:
            progress(elapsed)
    return time.monotonic() - start


def _log_tail(path: Path) -> str:
    """The last error-looking line of a node's log, for the failure reason."""
    try:
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines()
                 if ln.strip()]
    except OSError:
        return ""
    for ln in reversed(lines):
        if "ERROR" in ln or "error" in ln:
            return ln[-300:]
    return lines[-1][-300:] if lines else ""


# --- one process, one executor ------------------------------------------------------------

def _run_in_process(p: _Plan, request: RunRequest, domain_id: int,
                    progress: Progress | None) -> tuple[dict[str, Any], float]:
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from flexarm_ros.node_util import make_executor

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    made: dict[str, Any] = {}
    try:
        from rclpy.logging import LoggingSeverity, get_logger

        for spec in p.nodes:
            get_logger(spec.name).set_level(LoggingSeverity.WARN)   # the summary says it
            overrides = [Parameter(k, value=v) for k, v in spec.params.items()]
            made[spec.name] = spec.node_class()(context=ctx, parameter_overrides=overrides)
        monitor = Node("flexarm_orchestrator", context=ctx)
        made["flexarm_orchestrator"] = monitor
        ex = make_executor(context=ctx)
        for node in made.values():
            ex.add_node(node)

        def spin_once() -> None:
            ex.spin_once(timeout_sec=POLL_S)

        _wait_for_graph(monitor, spin_once, p.nodes, request.realtime,
                        request.discovery_timeout_s, lambda: None)
        recorder = made["recorder_node"]
        if request.external_plant:
            wall = _watch_external(p.duration_s, lambda: None, spin_once, progress)
            recorder.request_finish()
            while not recorder.finished:
                spin_once()
            return {"mode": "realtime", "wall_s": wall}, wall
        plant = made["plant_node"]
        start = time.monotonic()
        plant.start()
        while not plant.finished:   # events run in C++ between the 0.1 s checks
            if not rclpy.ok(context=ctx):
                raise RunError("interrupted")
            ex.spin_until_future_complete(plant.done, timeout_sec=0.1)
            if progress is not None:
                progress(plant.plant.time)
        wall = time.monotonic() - start
        plant.write_summary()
        recorder.request_finish()
        deadline = time.monotonic() + 30.0
        while not recorder.finished and time.monotonic() < deadline:
            spin_once()
        if plant.exit_status != 0:
            raise RunError(f"plant_node: {plant.error}")
        if recorder.error:
            raise RunError(f"recorder_node: {recorder.error}")
        return plant.summary(), wall
    finally:
        for node in reversed(list(made.values())):
            node.destroy_node()
        ctx.try_shutdown()
