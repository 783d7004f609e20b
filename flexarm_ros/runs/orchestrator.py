"""The launch-free orchestrator: run one scenario's graph and record it.

Each run gets its own ROS domain (:mod:`flexarm_ros.runs.domains`) with localhost-only
discovery. The orchestrator validates everything before it creates a bag,
starts the nodes (as separate processes, or all in one process and one
executor), waits until discovery shows every connection, starts the plant,
watches the nodes while the run lasts, drains the recorder, and stops the rest:
SIGINT, then SIGTERM, then SIGKILL after a grace period.

The runners live in :mod:`flexarm_ros.runs.processes` and
:mod:`flexarm_ros.runs.in_process`; what they share in :mod:`flexarm_ros.runs.support`.

Exit status of a run: 0 success, 1 a run that failed (the reason is named).
Bad configuration raises :class:`~flexarm_ros.model.schema.ConfigError` before any
bag exists.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path
from typing import Any

import yaml

from controllers.config import Config
from controllers.ppf_design import build_ppf
from controllers.shapers import build_shaper
from flexarm_ros.bag.reader import estimator_outcome_fast, hub_span_s, message_counts
from flexarm_ros.model.plant_model import build_plant_model
from flexarm_ros.model.schema import ConfigError, build
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.authority import check_commanders, load_key, new_key_file
from flexarm_ros.ros.cpu_latency import MAX_US, CpuLatency
from flexarm_ros.ros.realtime import SchedulingParams
from flexarm_ros.runs.domains import allocate_domain
from flexarm_ros.runs.external import ExternalReport
from flexarm_ros.runs.graph import LOOP_NODES, compose
from flexarm_ros.runs.in_process import run_in_process
from flexarm_ros.runs.live import serving
from flexarm_ros.runs.processes import child_env, run_processes
from flexarm_ros.runs.request import (
    PLANT_TRANSPORT,
    READER_SCHEDULING,
    REALTIME_DEFAULT_HZ,
    RunRequest,
    RunResult,
)
from flexarm_ros.runs.support import Plan, Progress, RunError, read_summary

__all__ = ["RunError", "RunRequest", "RunResult", "child_env", "plan", "run"]

KEY_FILE = "command.key"
"""The run's fresh command key, in its bag folder (mode 0600) while it runs."""


def _validate(cfg: Config, adaptive: bool) -> None:
    """Everything the nodes would refuse at start-up, checked before any bag exists."""
    pm = build_plant_model(cfg.model)
    try:
        build_shaper(cfg.shaper, pm.modes)
        if adaptive:
            build_ppf(cfg.ppf, pm.modes, cfg.modal)
    except ValueError as exc:   # shaper design and PPF eq. 52 errors
        raise ConfigError(str(exc)) from None


def _check_scheduling(request: RunRequest) -> None:
    """Each node's scheduling is a valid :class:`SchedulingParams`, for a realtime run."""
    if request.scheduling and not request.realtime:
        raise ConfigError("--rt-priority and --lock-memory keep a graph to the wall clock; "
                          "allowed: with --realtime")
    for name, values in request.scheduling.items():
        if name not in LOOP_NODES:
            raise ConfigError(f"scheduling of {name!r}; allowed: {', '.join(LOOP_NODES)}")
        build(SchedulingParams, values, name)


def check(request: RunRequest) -> tuple[Config, float, dict[str, Any]]:
    """Validate the request as :func:`run` does before it creates anything: its
    configuration (the scenario's and the request's overrides merged), the duration [s],
    and those overrides. ``flexarm suite`` checks each of its runs so before the first.

    Raises
    ------
    ConfigError
        In one line: what is wrong, and what is allowed.
    """
    if request.in_process and request.grouped:
        raise ConfigError("--grouped is a layout of separate processes; allowed: "
                          "--grouped or --in-process, not both")
    sc = request.scenario
    rate = request.rate_hz
    extra = dict(request.overrides)
    if request.estop_at_s is not None and request.external_plant:
        raise ConfigError("--estop-at drives plant_node's e-stop; allowed: without "
                          "--external-plant (publish /flexarm/estop to stop a driver)")
    if request.estop_at_s is not None and not request.estop_at_s > 0:
        raise ConfigError(f"--estop-at {request.estop_at_s}; allowed: > 0 s")
    if request.external_plant and not request.realtime:
        raise ConfigError("--external-plant needs --realtime: a driver runs on the wall "
                          "clock")
    if request.realtime and rate is None:
        rate = REALTIME_DEFAULT_HZ
    _check_scheduling(request)
    asked = request.cpu_latency_us
    if asked not in (None, "auto") and not (isinstance(asked, int) and 0 <= asked <= MAX_US):
        raise ConfigError(f"--cpu-latency {asked!r}; allowed: 0 to {MAX_US} us, off or auto")
    _one_of("--reader-scheduling", request.reader_scheduling, READER_SCHEDULING)
    _one_of("--plant-transport", request.plant_transport, PLANT_TRANSPORT)
    if rate is not None:
        extra = {**extra, "plant": {**extra.get("plant", {}), "rate_hz": float(rate)}}
    cfg = sc.config(request.base_config, extra)
    _validate(cfg, sc.adaptive_ppf)
    duration = request.duration_s if request.duration_s is not None else sc.duration_s
    if not duration > 0:
        raise ConfigError(f"--duration {duration}; allowed: > 0 s")
    return cfg, duration, extra


def _one_of(option: str, value: str, allowed: tuple[str, ...]) -> None:
    """Refuse ``value`` of ``option`` unless it is one of ``allowed``, in one line."""
    if value not in allowed:
        raise ConfigError(f"{option} {value!r}; allowed: {', '.join(allowed[:-1])} or "
                          f"{allowed[-1]}")


def plan(request: RunRequest) -> Plan:
    """Validate the request (:func:`check`), then create the bag directory and its
    ``config.yaml``."""
    sc = request.scenario
    cfg, duration, extra = check(request)
    run_id = request.run_id or f"{sc.name}-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"
    bag_dir = Path(request.bag_root) / run_id
    if bag_dir.exists():
        raise ConfigError(f"bag directory {bag_dir} exists; allowed: a new run id")
    bag_dir.mkdir(parents=True)
    config_file = bag_dir / "config.yaml"
    config_file.write_text(yaml.safe_dump(sc.merged_mapping(request.base_config, extra),
                                          sort_keys=False))
    summary = bag_dir / "plant_summary.json"
    key = request.command_key
    if key is not None:
        load_key(key)                                  # a bad file: one line, now
    elif not request.external_plant:
        key = new_key_file(bag_dir / KEY_FILE)         # removed at the end of the run
    nodes = compose(config_file, bag_dir, sc.adaptive_ppf, duration, cfg.plant.rate_hz,
                    request.realtime, summary, in_process=request.in_process,
                    estimator_start_s=request.estimator_start_s,
                    excitation=sc.excitation, external_plant=request.external_plant,
                    command_key_file=str(Path(key).resolve()) if key is not None else "",
                    estop_at_s=request.estop_at_s or 0.0, grouped=request.grouped,
                    also_allowed=check_commanders(request.also_allowed)
                    if request.also_allowed else ())
    nodes = [dataclasses.replace(n, params={**n.params, **request.scheduling[n.name]})
             if n.name in request.scheduling else n for n in nodes]
    if request.readers_batched:     # the plant's readers: SCHED_BATCH (RunRequest)
        nodes = [dataclasses.replace(n, params={**n.params, "batch": True})
                 if n.name != "plant_node" else n for n in nodes]
    return Plan(cfg, nodes, bag_dir, cfg.plant.rate_hz, duration, summary)


def _plant_transport(request: RunRequest) -> str:
    """What plant_node's process talks over, for the run's summary ('' where there is
    no such process apart)."""
    if request.in_process or request.external_plant:
        return ""
    return "shared memory" if request.plant_shared_memory else "UDP"


def run(request: RunRequest, progress: Progress | None = None) -> RunResult:
    """Run one scenario and return its summary (status 0 or 1).

    Raises
    ------
    ConfigError
        For bad configuration or usage, before any bag is created.
    """
    # A run of ours gets a private domain; with a driver, the graph joins the driver's
    # (ROS_DOMAIN_ID of the environment, as any ROS node would).
    lease = (_EnvironmentDomain() if request.external_plant
             else _EnvironmentDomain(request.domain_id) if request.domain_id is not None
             else allocate_domain())
    failure: RunError | None = None
    report: ExternalReport | None = None
    # the live view listens before the plan makes the bag: a taken port leaves no bag
    with lease, serving(request.live_port, lease.domain_id):
        p = plan(request)
        result = RunResult(request.scenario.name, 0, "", str(p.bag_dir),
                           str(Path(request.base_config).resolve()), request.layout,
                           "realtime" if request.realtime else "lockstep", p.rate_hz,
                           reader_scheduling="SCHED_BATCH" if request.readers_batched
                           else "normal", plant_transport=_plant_transport(request))
        runner = run_in_process if request.in_process else run_processes
        started = time.monotonic()
        try:
            with CpuLatency(request.cpu_latency_asked) as wake:    # while the nodes run
                result.cpu_latency = wake.said
                summary, wall, report = runner(p, request, lease.domain_id, progress)
        except RunError as exc:
            result.status, result.reason = 1, str(exc)
            result.failure_detected_unix = exc.detected_unix
            # the wall time it really ran: start-up included, the plant's own if it wrote it
            summary, wall = read_summary(p.summary_file), time.monotonic() - started
            failure = exc
        except BaseException:                          # a Ctrl-C: the key dies with it too
            (p.bag_dir / KEY_FILE).unlink(missing_ok=True)
            raise
    result.steps = summary.steps
    result.sim_time_s = result.steps / p.rate_hz
    result.wall_s = summary.wall_s or wall              # the plant's own start-to-end
    result.realtime_factor = result.sim_time_s / wall if wall > 0 else 0.0
    result.rejected = dict(summary.rejected)
    result.deadline_misses = summary.deadline_misses
    result.step_us = dict(summary.step_us)
    result.round_trip_us, result.tick_late_us = summary.round_trip_us, summary.tick_late_us
    result.estop_at_s, result.limit_hits = summary.estop_at_s, summary.limit_hits
    if result.status == 0 and summary.estop_at_s is not None:
        result.status = 1
        result.reason = (f"e-stop at t = {summary.estop_at_s:.3f} s: the inputs were held at "
                         f"zero for the last {summary.estop_samples} samples")
    if result.status == 0 and summary.exit_status != 0:
        result.status, result.reason = 1, f"plant_node: {summary.error or 'failed'}"
    _add_bag_facts(result, p.bag_dir)
    if failure is not None:
        result.reason = failure.at_sample(result.message_counts.get(c.CLOCK_TOPIC.name, 0),
                                          p.rate_hz)
    if request.external_plant:   # the driver's samples, as the bag and the graph saw them
        _add_external_facts(result, p.bag_dir, p.rate_hz, wall, report)
    over = over_budget(result, request.max_missed_percent)
    if over is not None:
        result.status, result.reason = 1, over
    (p.bag_dir / KEY_FILE).unlink(missing_ok=True)     # the run's key dies with it
    (p.bag_dir / "run.json").write_text(json.dumps(result.as_dict(), indent=2))
    return result


def over_budget(r: RunResult, limit_percent: float | None) -> str | None:
    """Why a realtime run that ended well missed more deadlines than ``limit_percent``
    allows (``flexarm run --max-missed-percent``), or None. Misses that were not counted
    (a driver's run whose commands could not be timed) fail the check: it cannot be
    met."""
    if limit_percent is None or r.status != 0 or r.mode != "realtime":
        return None
    misses = r.deadline_misses
    if not isinstance(misses, int) or r.steps <= 0:
        return (f"deadline misses {misses} of {r.steps} samples: --max-missed-percent "
                f"{limit_percent:g} cannot be checked")
    share = 100.0 * misses / r.steps
    if share <= limit_percent:
        return None
    return (f"{misses} of {r.steps} deadlines missed ({share:.3f} %), more than "
            f"--max-missed-percent {limit_percent:g}")


class _EnvironmentDomain:
    """The domain of the environment (``ROS_DOMAIN_ID``, default 0), held by nobody."""

    def __init__(self, domain_id: int | None = None) -> None:
        if domain_id is not None:            # a domain the caller holds
            self.domain_id = domain_id
            return
        try:
            self.domain_id = int(os.environ.get("ROS_DOMAIN_ID", "0"))
        except ValueError:
            raise ConfigError(f"ROS_DOMAIN_ID = {os.environ['ROS_DOMAIN_ID']!r}; allowed: "
                              "an integer 0-232") from None

    def __enter__(self) -> _EnvironmentDomain:
        return self

    def __exit__(self, *_exc: object) -> None:
        return None


def _add_external_facts(result: RunResult, bag_dir: Path, rate_hz: float, wall: float,
                        report: ExternalReport | None) -> None:
    """A driver's run: what the bag holds and what the graph measured; "unknown" for what
    only the driver knows (its rejected inputs, its loop timing)."""
    result.driver = "external"
    result.steps = result.message_counts.get(c.HUB_STATE.name, 0)
    span = hub_span_s(bag_dir, rate_hz)
    result.sim_time_s = span
    result.realtime_factor = span / wall if wall > 0 else 0.0
    result.rejected = "unknown"
    result.step_us = "unknown"
    if report is None:
        result.deadline_misses = "unknown"
        return
    result.deadline_misses = report.late_commands
    result.command_lateness_ms = report.lateness_ms or "unknown"
    result.stamp_gaps = report.stamp_gaps
    result.largest_stamp_gap_s = report.largest_gap_s


def _add_bag_facts(result: RunResult, bag_dir: Path) -> None:
    try:
        result.message_counts = message_counts(bag_dir)
        result.estimates_hz, result.flag_time_s = estimator_outcome_fast(bag_dir)
    except Exception as exc:   # a failed run may leave a bag without messages
        if not result.reason:
            result.status, result.reason = 1, f"bag unreadable: {exc}"
