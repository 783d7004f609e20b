"""``flexarm run``: one scenario's graph, recorded to a bag."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from flexarm_ros.commands.paths import output_dir
from flexarm_ros.model.paths import default_bag_root, default_config
from flexarm_ros.model.schema import UsageError
from flexarm_ros.ros.authority import NODE_NAME
from flexarm_ros.ros.cpu_latency import MAX_US
from flexarm_ros.runs import orchestrator
from flexarm_ros.runs.graph import realtime_scheduling
from flexarm_ros.runs.orchestrator import RunRequest, RunResult
from flexarm_ros.runs.request import PLANT_TRANSPORT, READER_SCHEDULING
from flexarm_ros.runs.scenarios import MAX_DURATION_S, load_scenario

if TYPE_CHECKING:
    from tqdm import tqdm

PLANTS = {"paper": {}, "full": {"plant": {"modes": "all"}}}
"""--plant: the paper's truncation (rigid + 2 modes, from the config) or the full FE."""


def add_common(parser: argparse.ArgumentParser) -> None:
    """Options shared by ``run`` and ``suite``."""
    parser.add_argument("--config", type=Path, default=None,
                        help="base configuration (default: config/paper.yaml)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="simulated seconds (default: the scenario's)")
    parser.add_argument("--bag-dir", type=Path, default=None, metavar="DIR",
                        help="where bags go (default: bags/)")
    parser.add_argument("--in-process", action="store_true",
                        help="all nodes in one process and one executor")
    parser.add_argument("--grouped", action="store_true",
                        help="two processes: the plant, and the controllers with the "
                             "recorder (flexarm_ros.runs.container)")
    parser.add_argument("--plant", choices=sorted(PLANTS), default="paper",
                        help="paper: rigid + 2 flexible modes; full: the whole FE model")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--cpu-latency", default="auto", metavar="US",
                        help="while a run's nodes run, keep every CPU able to wake within "
                             "US microseconds (/dev/cpu_dma_latency; 0: idle CPUs poll "
                             "instead of sleeping; off: ask nothing; auto, the default: 0 "
                             "with node processes, off with --in-process); where the "
                             "kernel refuses, the run says so and goes on")
    parser.add_argument("--reader-scheduling", choices=READER_SCHEDULING, default="batch",
                        help="lockstep with node processes: every node process but the "
                             "plant's runs under SCHED_BATCH (batch, the default: woken by "
                             "the plant's messages, they leave it its CPU until it waits "
                             "for the commands) or the normal scheduler")
    parser.add_argument("--plant-transport", choices=PLANT_TRANSPORT, default="auto",
                        help="what plant_node's process talks over with node processes: "
                             "shared-memory (Fast DDS's, beside UDP), udp (a stopped "
                             "reader cannot hold the plant), or auto, the default: shared "
                             "memory in lockstep, UDP in realtime")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``flexarm run``."""
    parser.add_argument("scenario", help="a name from config/scenarios, or a .yaml path")
    add_common(parser)
    parser.add_argument("--realtime", action="store_true",
                        help="run against the wall clock and report deadline misses")
    parser.add_argument("--rate", type=float, default=None, metavar="HZ",
                        help="sample rate (default: the config's; 500 Hz with --realtime)")
    parser.add_argument("--estop-at", type=float, default=None, metavar="S",
                        help="engage the e-stop at plant time S (the run goes on with the "
                             "inputs at zero, then exits 1)")
    parser.add_argument("--command-key", type=Path, default=None, metavar="FILE",
                        help="the run's command key (default: a fresh one per run; with "
                             "--external-plant none unless given: your driver verifies it)")
    parser.add_argument("--allow-commander", action="append", default=[], metavar="NODE",
                        help="also apply commands signed with the run's key by node NODE "
                             "(your own controller; repeatable)")
    parser.add_argument("--live", type=int, nargs="?", const=8765, default=None,
                        metavar="PORT", help="serve the topics to Foxglove on "
                        "ws://127.0.0.1:PORT while the run goes (default port 8765; 0: any)")
    parser.add_argument("--rt-priority", type=int, default=None, metavar="N",
                        help="with --realtime: every thread of the loop's processes under "
                             "SCHED_FIFO at priority N (1-98; with --grouped the process of "
                             "the estimator and the recorder at N-10); where the kernel "
                             "refuses, each node says so and runs on")
    parser.add_argument("--lock-memory", action="store_true",
                        help="with --realtime: mlockall in the loop's processes")
    parser.add_argument("--max-missed-percent", type=float, default=None, metavar="P",
                        help="with --realtime: exit 1 if more than P %% of the deadlines "
                             "were missed (default: report them, exit 0)")
    parser.add_argument("--external-plant", action="store_true",
                        help="a hardware driver replaces plant_node (needs --realtime); "
                             "record for --duration seconds of wall time")


def request_from(args: argparse.Namespace, scenario_name: str, bag_root: Path,
                 run_id: str | None = None) -> RunRequest:
    """A RunRequest from the parsed options."""
    if args.duration is not None and not 0 < args.duration <= MAX_DURATION_S:
        raise UsageError(f"--duration {args.duration:g}; allowed: > 0 s and at most "
                         f"{MAX_DURATION_S:g} s (a day)")
    limit = getattr(args, "max_missed_percent", None)
    if limit is not None:
        if not getattr(args, "realtime", False):
            raise UsageError(f"--max-missed-percent {limit:g} without --realtime; allowed: "
                             "with --realtime only (a lockstep run meets every deadline)")
        if not 0.0 <= limit <= 100.0:
            raise UsageError(f"--max-missed-percent {limit:g}; allowed: 0 to 100")
    for name in getattr(args, "allow_commander", ()):
        if not NODE_NAME.fullmatch(name):
            raise UsageError(f"--allow-commander {name!r}: not a node name; allowed: "
                             "letters, digits and _, not starting with a digit")
    return RunRequest(
        scenario=load_scenario(scenario_name), base_config=args.config or default_config(),
        bag_root=bag_root, duration_s=args.duration, in_process=args.in_process,
        grouped=args.grouped, realtime=getattr(args, "realtime", False),
        rate_hz=getattr(args, "rate", None),
        overrides=PLANTS[args.plant], run_id=run_id,
        external_plant=getattr(args, "external_plant", False),
        command_key=getattr(args, "command_key", None),
        also_allowed=tuple(getattr(args, "allow_commander", ())),
        estop_at_s=getattr(args, "estop_at", None), live_port=getattr(args, "live", None),
        scheduling=scheduling_from(args), max_missed_percent=limit,
        cpu_latency_us=cpu_latency_from(args.cpu_latency),
        reader_scheduling=getattr(args, "reader_scheduling", "batch"),
        plant_transport=getattr(args, "plant_transport", "auto"))


def cpu_latency_from(text: str) -> int | Literal["auto"] | None:
    """``RunRequest.cpu_latency_us`` from --cpu-latency: microseconds, "auto", or None for
    off."""
    word = text.strip().lower()
    if word == "off":
        return None
    if word == "auto":
        return "auto"
    try:
        us = int(text)
    except ValueError:
        us = -1
    if not 0 <= us <= MAX_US:
        raise UsageError(f"--cpu-latency {text!r}; allowed: 0 to {MAX_US} (microseconds), "
                         "off or auto")
    return us


def scheduling_from(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """``RunRequest.scheduling`` from --rt-priority and --lock-memory: the same for every
    node of the loop, and with --grouped the estimator's process 10 priorities lower
    (:func:`~flexarm_ros.runs.graph.realtime_scheduling`)."""
    values: dict[str, Any] = {}
    if getattr(args, "rt_priority", None) is not None:
        values["rt_priority"] = args.rt_priority
    if getattr(args, "lock_memory", False):
        values["lock_memory"] = True
    return realtime_scheduling(values, bool(getattr(args, "grouped", False)))


def describe(r: RunResult) -> str:
    """The human summary of one run."""
    lines = [f"{r.scenario}: {'ok' if r.status == 0 else 'FAILED: ' + r.reason}",
             f"  {r.mode}, {r.layout}, {r.rate_hz:g} Hz: {r.steps} steps "
             f"({r.sim_time_s:.3f} s simulated) in {r.wall_s:.2f} s wall, "
             f"real-time factor {r.realtime_factor:.2f}"]
    if r.estimates_hz:
        est = ", ".join(f"{f:.4f}" for f in r.estimates_hz)
        flag = f"{r.flag_time_s:.3f} s" if r.flag_time_s is not None else "never"
        lines.append(f"  estimates {est} Hz, converged flag at {flag}")
    if r.driver == "external":
        late = r.command_lateness_ms
        lat = (f"{late['median']:.2f} / {late['p99']:.2f} / {late['max']:.2f} ms"
               if isinstance(late, dict) and late else "unknown")
        lines.append(f"  driver: external; commands later than a period: "
                     f"{r.deadline_misses}; lateness median / p99 / max {lat}; gaps in its "
                     f"stamps: {r.stamp_gaps} (largest {r.largest_stamp_gap_s * 1e3:.1f} ms)")
    elif r.mode == "realtime":
        lines.append(f"  deadline misses: {r.deadline_misses} of {r.steps} samples")
        if (trip := r.round_trip_us) and (late := r.tick_late_us):
            lines.append("  round trip p50 / p99 / p99.9 / max: " + " / ".join(
                f"{trip[q]:.0f}" for q in ("p50", "p99", "p99.9", "max")) + " us; ticks "
                f"late p99 / max: {late['p99']:.0f} / {late['max']:.0f} us")
    if r.cpu_latency != "not asked":
        lines.append(f"  CPU wake-up latency: {r.cpu_latency}")
    if r.reader_scheduling != "normal":
        lines.append(f"  the plant's readers: {r.reader_scheduling}")
    if r.plant_transport:
        lines.append(f"  the plant's transport: {r.plant_transport}")
    if r.rejected:
        lines.append(f"  rejected commands: {r.rejected}")
    lines.append(f"  bag: {r.bag}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Run the scenario; exit 0 on success, 1 if the run failed."""
    bag_root = output_dir(args.bag_dir or default_bag_root(), "--bag-dir")
    request = request_from(args, args.scenario, bag_root)
    total = request.duration_s or request.scenario.duration_s
    bar: tqdm | None = None

    def progress(t: float) -> None:   # called once the run has started
        nonlocal bar
        if args.json:
            return
        if bar is None:        # tqdm imported here, after the first sample (56 ms)
            from tqdm import tqdm

            bar = tqdm(total=round(total, 3), unit="sim s", leave=False,
                       bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}]")
        step = round(min(t, bar.total), 3) - bar.n
        if step > 0:
            bar.update(step)   # tqdm throttles the redraw itself

    try:
        result = orchestrator.run(request, None if args.json else progress)
    finally:
        if bar is not None:
            bar.close()
    print(json.dumps(result.as_dict()) if args.json else describe(result))
    return result.status
