"""``flexarm sweep SPEC``: many runs over a grid or a random sample, on Dask.

Without ``--scheduler`` the runs go to a LocalCluster of this machine's cores; with it,
to a running scheduler (``dask scheduler`` and ``dask worker`` on the cluster's hosts).
The results stream to ``OUT/results/*.parquet``; the same command with the same
``--out`` resumes an interrupted sweep.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

from tqdm import tqdm

from flexarm_ros.commands.paths import output_dir
from flexarm_ros.model.paths import default_bag_root
from flexarm_ros.model.schema import UsageError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``flexarm sweep``."""
    parser.add_argument("spec", help="a name from config/sweeps (e.g. paper_map), or a .yaml "
                                     "path")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="a running Dask scheduler (tcp://HOST:PORT); default: a "
                             "LocalCluster on this machine")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="LocalCluster worker processes (default: one per core)")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="results folder; an existing one of the same sweep is resumed "
                             "(default: bags/sweep-NAME-DATE)")
    parser.add_argument("--graph", action="store_true",
                        help="run each point through the node graph in lockstep, each on "
                             "its own ROS domain (default: the ROS-free loop)")
    parser.add_argument("--chunk", type=int, default=None, metavar="N",
                        help="points per Dask task (default: automatic, at most 25)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def run(args: argparse.Namespace) -> int:
    """Run the sweep; exit 1 if a point failed."""
    from flexarm_ros.runs.launch import one_math_thread

    one_math_thread()       # a worker (forked from here) runs one point on one core
    from flexarm_ros.runs.sweep.engine import check_address, run_sweep
    from flexarm_ros.runs.sweep.spec import load_spec

    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise UsageError(f"--workers {args.workers}; allowed: 1-1024")
    if args.chunk is not None and not 1 <= args.chunk <= 100000:
        raise UsageError(f"--chunk {args.chunk}; allowed: 1-100000")
    if args.scheduler is not None:
        check_address(args.scheduler)
        if args.workers is not None:
            raise UsageError("--workers starts a LocalCluster; allowed: --workers or "
                             "--scheduler, not both")
    spec = load_spec(args.spec)
    out = output_dir(args.out or default_bag_root()
                     / f"sweep-{spec.name}-{time.strftime('%Y%m%d-%H%M%S')}", "--out")
    bar = tqdm(total=None, unit="run", disable=args.json or None, desc=spec.name)

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()

    try:
        summary = run_sweep(spec, out, args.scheduler, args.workers, args.graph, args.chunk,
                            progress)
    finally:
        bar.close()
    if args.json:
        print(json.dumps(dataclasses.asdict(summary)))
    else:
        print(f"{summary.name}: {summary.points} points, {summary.done_before} done before, "
              f"{summary.run_now} run now ({summary.failed} failed) on {summary.workers} "
              f"workers in {summary.wall_s:.1f} s ({summary.runs_per_s:.1f} runs/s)")
        print(f"results: {summary.out}")
    return 1 if summary.failed else 0
