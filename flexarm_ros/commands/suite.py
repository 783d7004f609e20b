"""``flexarm suite NAME``: every scenario of a suite, recorded under one folder."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from flexarm_ros.commands.paths import output_dir
from flexarm_ros.commands.run import PLANTS, add_common, cpu_latency_from
from flexarm_ros.model.paths import default_bag_root, default_config
from flexarm_ros.model.schema import UsageError
from flexarm_ros.runs.orchestrator import RunRequest, RunResult, check
from flexarm_ros.runs.scenarios import MAX_DURATION_S, load_suite
from flexarm_ros.runs.suite_jobs import Finished, default_jobs, run_all


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``flexarm suite``."""
    parser.add_argument("suite", help="a name from config/suites (the paper's: paper), or a "
                                      ".yaml path")
    add_common(parser)
    add_jobs(parser)


def add_jobs(parser: argparse.ArgumentParser) -> None:
    """``--jobs N`` (``flexarm suite`` and ``flexarm demo``)."""
    parser.add_argument("--jobs", type=int, default=None, metavar="N",
                        help="runs side by side, each in a worker process (default: one "
                             "per core with --in-process or --grouped, else 1)")


def check_jobs(jobs: int | None) -> None:
    """``--jobs`` is at least 1 (None: the default).

    Raises
    ------
    UsageError
        In one line, else.
    """
    if jobs is not None and jobs < 1:
        raise UsageError(f"--jobs {jobs}; allowed: 1 or more runs side by side")


def suite_dir(root: Path, suite: str, plant: str) -> Path:
    """``<root>/suite-<name>-<plant>-<date-time>``."""
    return root / f"suite-{suite}-{plant}-{time.strftime('%Y%m%d-%H%M%S')}"


def run(args: argparse.Namespace) -> int:
    """Run the suite; exit 1 if any run failed."""
    return run_suite(args)[0]


def run_suite(args: argparse.Namespace) -> tuple[int, Path]:
    """Run the suite; return the exit status and the suite's folder."""
    suite = load_suite(args.suite)
    base_config = args.config or suite.config or default_config()
    if args.duration is not None and not 0 < args.duration <= MAX_DURATION_S:
        raise UsageError(f"--duration {args.duration:g}; allowed: > 0 s and at most "
                         f"{MAX_DURATION_S:g} s (a day)")
    jobs = getattr(args, "jobs", None)
    check_jobs(jobs)
    folder = suite_dir(output_dir(args.bag_dir or default_bag_root(), "--bag-dir"),
                       Path(args.suite).stem, args.plant)
    latency = cpu_latency_from(getattr(args, "cpu_latency", "auto"))
    requests = [RunRequest(scenario=sc, base_config=base_config, bag_root=folder,
                           duration_s=args.duration, in_process=args.in_process,
                           grouped=args.grouped, overrides=PLANTS[args.plant],
                           run_id=sc.name, cpu_latency_us=latency,
                           reader_scheduling=getattr(args, "reader_scheduling", "batch"),
                           plant_transport=getattr(args, "plant_transport", "auto"))
                for sc in suite.scenarios]
    for request in requests:            # every run refused before the first one starts
        check(request)
    jobs = jobs or default_jobs(args.in_process, args.grouped, len(requests))
    bar = tqdm(total=len(requests), unit="run", disable=args.json)
    running: list[str] = []         # the bar names the runs under way
    ended: dict[int, RunResult] = {}

    def begun(i: int) -> None:
        running.append(requests[i].scenario.name)
        bar.set_description(", ".join(running))

    def finished(f: Finished) -> None:
        ended[f.index] = f.result
        running.remove(f.result.scenario)
        bar.set_description(", ".join(running), refresh=False)
        bar.update(1)

    def summary_of(results: list[RunResult], interrupted: bool) -> dict[str, Any]:
        out = {"suite": args.suite, "plant": args.plant, "config": str(base_config),
               "folder": str(folder), "runs": [r.as_dict() for r in results]}
        if interrupted:
            out |= {"interrupted": True, "not_finished": [
                r.scenario.name for i, r in enumerate(requests) if i not in ended]}
        return out

    try:
        results = run_all(requests, jobs, finished, begun)
    except KeyboardInterrupt:           # what ended is kept: its bags, and this index
        try:
            folder.mkdir(parents=True, exist_ok=True)
            (folder / "suite.json").write_text(json.dumps(
                summary_of([ended[i] for i in sorted(ended)], interrupted=True), indent=2))
        except OSError as exc:
            print(f"flexarm suite: cannot write {folder / 'suite.json'}: "
                  f"{exc.strerror or exc}", file=sys.stderr)
        raise
    finally:
        bar.close()
    summary = summary_of(results, interrupted=False)
    (folder / "suite.json").write_text(json.dumps(summary, indent=2))
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{'scenario':18} {'status':7} {'wall [s]':>8} {'RTF':>6}  estimates [Hz]  flag [s]")
        for r in results:
            est = ", ".join(f"{f:.4f}" for f in r.estimates_hz) or "-"
            flag = f"{r.flag_time_s:.3f}" if r.flag_time_s is not None else "-"
            status = "ok" if r.status == 0 else "FAILED"
            print(f"{r.scenario:18} {status:7} {r.wall_s:8.2f} {r.realtime_factor:6.2f}  "
                  f"{est:14}  {flag}")
            if r.status:
                print(f"  {r.reason}")
        print(f"bags: {folder}")
    return (1 if any(r.status for r in results) else 0), folder
