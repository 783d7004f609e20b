"""The orchestrator's runner for separate processes: a process per node, or grouped.

Each node (or the :mod:`flexarm_ros.runs.container` of the controllers and the
recorder) is started with its parameters and its own log file, in its own
session, so only the orchestrator stops it: SIGINT, then SIGTERM, then SIGKILL.
It is forked from the zygote (:mod:`flexarm_ros.runs.forked`), or with
``FLEXARM_ZYGOTE=0`` started with exec; either way it runs
``python -m flexarm_ros.runs.launch MODULE ...``.
"""

from __future__ import annotations

import os
import signal
import struct
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import yaml

from flexarm_ros.model.plant_io import PlantSummary
from flexarm_ros.ros import contract as c
from flexarm_ros.ros import interrupt
from flexarm_ros.ros.dds_profile import PLANT_TRANSPORT_VARIABLE, use_profile
from flexarm_ros.ros.threads import SETTLE_S, senders_round_robin
from flexarm_ros.runs.external import ExternalReport, ExternalWatch
from flexarm_ros.runs.forked import Launcher, ZygoteError
from flexarm_ros.runs.graph import CONTAINABLE, SOFT_NODES, NodeSpec, params_file, soft_apart
from flexarm_ros.runs.request import RunRequest
from flexarm_ros.runs.support import (
    GRACE_S,
    POLL_S,
    POST_FAILURE_S,
    WATCH_POLL_S,
    OtherPlantWatch,
    Plan,
    Progress,
    RunError,
    call_service,
    check_behind,
    read_summary,
    say_waiting,
    start_external,
    trigger_clients,
    wait_for_graph,
    wait_hearing,
    watch_external,
)

Process = Any
"""A node process: a ``subprocess.Popen`` or a :class:`~.forked.ForkedProcess`."""

PLANT_START, RECORDER_FINISH = "/plant_node/start", "/recorder_node/finish"
"""The services a run of separate processes calls: the plant's start of a lockstep or
realtime run, and the recorder's drain at its end."""


def _describe_exit(code: int) -> str:
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit status {code}"


def _stop(procs: Mapping[str, Process], order: list[str]) -> None:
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
            time.sleep(WATCH_POLL_S)    # at POLL_S, 50 ms of every run's end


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
    use_profile(env=env)
    return env


LAUNCH = [sys.executable, "-m", "flexarm_ros.runs.launch"]
"""How a node process starts (a Ctrl-C during its imports ends it quietly)."""

CONTAINER = "controllers"
"""Name of the process that hosts the controllers and the recorder (grouped layout; the
controllers alone when the soft nodes are apart, :data:`SOFT_CONTAINER`)."""

SOFT_CONTAINER = "estimator"
"""Name of the process that hosts the estimator and the recorder in a realtime grouped
run that schedules the estimator otherwise than the controllers
(:data:`~flexarm_ros.runs.graph.SOFT_NODES`, :func:`~flexarm_ros.runs.graph.soft_apart`)."""


def _process_groups(nodes: list[NodeSpec], grouped: bool, bag_dir: Path,
                    apart: bool = False
                    ) -> dict[str, tuple[list[NodeSpec], list[str]]]:
    """Process name -> (its nodes, its command line). One node per process, or with
    ``grouped`` the containable nodes together in :mod:`flexarm_ros.runs.container`;
    with ``apart`` the soft nodes in a second container, so that the two run at
    different priorities (:func:`~flexarm_ros.runs.graph.soft_apart`)."""
    together = [n for n in nodes if grouped and n.name in CONTAINABLE]
    groups = {n.name: ([n], [*LAUNCH, n.module, *n.ros_args()])
              for n in nodes if n not in together}
    soft = [n for n in together if apart and n.name in SOFT_NODES]
    for name, members, params in (
            (CONTAINER, [n for n in together if n not in soft], "container_params.yaml"),
            (SOFT_CONTAINER, soft, "estimator_params.yaml")):
        if members:
            path = bag_dir / params
            path.write_text(yaml.safe_dump(params_file(members), sort_keys=False))
            groups[name] = (members, [
                *LAUNCH, "flexarm_ros.runs.container", *(n.name for n in members),
                "--ros-args", "--params-file", str(path)])
    return groups


def run_processes(p: Plan, request: RunRequest, domain_id: int,
                  progress: Progress | None
                  ) -> tuple[PlantSummary, float, ExternalReport | None]:
    """Run the plan in separate processes: the plant's summary, its wall time [s], and
    with a driver what the graph saw of it. A Ctrl-C is held while the orchestrator's
    callbacks run and raised between spins; the nodes, in sessions of their own, are
    stopped by :func:`_stop`."""
    with interrupt.Held() as held:
        return _run(p, request, domain_id, progress, held.check)


def _run(p: Plan, request: RunRequest, domain_id: int, progress: Progress | None,
         check: Callable[[], None]) -> tuple[PlantSummary, float, ExternalReport | None]:
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    logs = p.bag_dir / "logs"
    logs.mkdir(exist_ok=True)
    env = child_env(domain_id, localhost=not request.external_plant)
    procs: dict[str, Process] = {}
    groups = _process_groups(p.nodes, request.grouped, p.bag_dir,
                             soft_apart(request.scheduling, request.realtime))
    modules = {n.module for n in p.nodes} | {command[3] for _, command in groups.values()}
    launcher = Launcher(sorted(modules), env, logs)     # its imports overlap ours
    order = list(groups)
    recorder_proc = next(g for g, (nodes, _) in groups.items()
                         if any(n.name == "recorder_node" for n in nodes))
    ctx = Context()
    use_profile()       # the graph's discovery and heartbeat settings (graph_dds.xml)
    rclpy.init(context=ctx, domain_id=domain_id)
    monitor = Node("flexarm_orchestrator", context=ctx)
    senders_round_robin(SETTLE_S)   # under an inherited SCHED_FIFO (flexarm_ros.ros.threads)
    reported = [0.0]

    def follow_reports() -> None:
        """Follow a lockstep run's progress, for the display only (a failure's simulated
        time comes from the bag afterwards), in the nodes' ``/diagnostics``: each node
        reports once a simulated second, stamped with its latest sample's time
        (:mod:`flexarm_ros.ros.diagnostics`), so this process wakes a few times a
        simulated second. It followed /clock until 2026-12-24, one more delivery per
        sample to another process, and a terminal's run (the bar) took longer than the
        same run with ``--json``: 10 s of ``pd_appf``, stepping 4.75 against 4.27 s
        grouped and 7.82 against 5.90 s with six processes (medians of 5 and 4, taking
        turns). Subscribed after the start, so that it counts in no discovery wait."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from flexarm_ros.ros.cdr import cdr_stamp_ns

        def on_report(data: bytes) -> None:
            try:
                reported[0] = max(reported[0], cdr_stamp_ns(data) * 1e-9)
            except struct.error:        # not a DiagnosticArray's header: not ours
                pass

        monitor.create_subscription(
            c.message_class(c.DIAGNOSTICS.type_name), c.DIAGNOSTICS.name, on_report,
            QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)
    from flexarm_ros.ros.spin import make_executor

    ex = make_executor(context=ctx)
    ex.add_node(monitor)
    from rclpy.task import Future

    never = Future()

    def spin_once() -> None:
        ex.spin_once(timeout_sec=POLL_S)
        check()

    def spin_poll(timeout_s: float = POLL_S) -> None:
        """Handle events for ``timeout_s`` (in C++), so the checks run at that interval
        and not once per received message."""
        ex.spin_until_future_complete(never, timeout_sec=timeout_s)
        check()

    def wait_exit(proc: Process, deadline: float) -> None:
        """Spin until ``proc`` has exited or ``deadline`` (monotonic) has passed, looking
        every :data:`WATCH_POLL_S`."""
        while proc.poll() is None and time.monotonic() < deadline:
            spin_poll(WATCH_POLL_S)

    def stop_others() -> None:
        """Stop every node process the run started but the recorder's."""
        _stop(procs, [n for n in order if n != recorder_proc and n in procs])

    def alive(finished_ok: tuple[str, ...] = ()) -> None:
        for name, proc in procs.items():
            code = proc.poll()
            if code is not None and name not in finished_ok:
                raise RunError(f"{name} died ({_describe_exit(code)})",
                               _log_tail(logs / f"{name}.log"), timed=True)

    clients: dict[str, Any] = {}
    try:
        plant_env = {PLANT_TRANSPORT_VARIABLE: "shared-memory"
                     if request.plant_shared_memory else "udp"}
        for name, (_, command) in groups.items():
            try:
                procs[name] = launcher.start(name, command,
                                             plant_env if name == "plant_node" else None)
            except ZygoteError as exc:
                raise RunError(f"cannot start {name}", str(exc)) from None
        watch = ExternalWatch(monitor, p.rate_hz) if request.external_plant else None
        clients = trigger_clients(monitor, [RECORDER_FINISH] + (
            [] if request.external_plant else [PLANT_START]))
        wait_for_graph(monitor, lambda: spin_poll(WATCH_POLL_S), p.nodes, request.realtime,
                       request.discovery_timeout_s, alive,
                       say_waiting(domain_id) if request.external_plant else None,
                       clients.get(PLANT_START))
        if watch is not None:
            begun = start_external(monitor, spin_once, p.nodes)
            watch.start()
            wall = watch_external(p.duration_s, alive, spin_poll, progress, begun)
            summary = PlantSummary(mode="realtime", wall_s=wall)
        else:
            if request.realtime:         # the plant's samples go out from its start
                wait_hearing(monitor, spin_once, p.nodes)
            call_service(monitor, spin_once, PLANT_START, client=clients[PLANT_START])
            if progress is not None and not request.realtime:
                follow_reports()
            start = time.monotonic()
            plant = procs["plant_node"]
            others = OtherPlantWatch(monitor, p.nodes, request.realtime)
            while plant.poll() is None:
                alive(("plant_node",))
                spin_poll(WATCH_POLL_S)
                others.check()
                if request.realtime:
                    check_behind(time.monotonic() - start, p.duration_s)
                if progress is not None:     # realtime: the plant keeps to the wall clock
                    progress(time.monotonic() - start if request.realtime else reported[0])
            wall = time.monotonic() - start
            summary = read_summary(p.summary_file)
            if plant.returncode != 0:
                reason = summary.error or _log_tail(logs / "plant_node.log")
                raise RunError(f"plant_node died ({_describe_exit(plant.returncode)})", reason,
                               timed=True)
        alive(("plant_node",))
        call_service(monitor, spin_once, RECORDER_FINISH, client=clients[RECORDER_FINISH])
        wait_exit(procs[recorder_proc], time.monotonic() + 30.0)
        return summary, wall, None if watch is None else watch.report()
    except RunError:
        if request.realtime:    # the plant runs on: record what it did after the failure
            deadline = time.monotonic() + POST_FAILURE_S
            while time.monotonic() < deadline:
                spin_poll()
        stop_others()
        if recorder_proc in procs and procs[recorder_proc].poll() is None:
            _drain_recorder(monitor, spin_once, procs[recorder_proc],
                            clients.get(RECORDER_FINISH))
        raise
    finally:
        stop_others()
        _stop(procs, [recorder_proc] if recorder_proc in procs else [])
        launcher.close()
        ex.shutdown()           # it holds the context: its readers would outlive the run
        monitor.destroy_node()
        ctx.try_shutdown()


DRAIN_AFTER_FAILURE_S = 10.0
"""After a failure, how long the recorder may take to record what is still on its way to
it (``~/finish``, as at a run's end) before it is stopped with SIGINT [s]."""


def _drain_recorder(monitor: Any, spin_once: Callable[[], None], recorder: Process,
                    client: Any = None) -> None:
    """After a failure, once the other nodes are stopped: ask the recorder to finish (it
    closes once nothing has come for ``drain_s``) and wait for it to exit, for at most
    :data:`DRAIN_AFTER_FAILURE_S` or until a Ctrl-C (``spin_once`` raises it). A
    recorder that has fallen behind (a loaded machine: at least 0.7 s of the plant's
    samples in a CI run) still holds what the plant published in its readers' history,
    which a SIGINT would have thrown away."""
    deadline = time.monotonic() + DRAIN_AFTER_FAILURE_S
    try:
        call_service(monitor, spin_once, RECORDER_FINISH, DRAIN_AFTER_FAILURE_S, client)
        while recorder.poll() is None and time.monotonic() < deadline:
            spin_once()
    except (RunError, KeyboardInterrupt):   # no answer, or Ctrl-C: it is stopped anyway
        return


PROBLEMS = ("[FATAL]", "[ERROR]", "[WARN]", ": error:", "Error:", "Exception:")
"""What marks a log line as the node's own account of a problem (its last INFO line,
say about convergence, would read as the cause)."""


def _log_tail(path: Path) -> str:
    """The last error or warning in a node's log, named as such ('' if there is none)."""
    try:
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines()
                 if ln.strip()]
    except OSError:
        return ""
    for ln in reversed(lines):
        if any(p in ln for p in PROBLEMS):
            return f"last error or warning in {path.name}: {ln[-300:]}"
    return ""
