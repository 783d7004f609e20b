"""``flexarm demo``: the main job of ``make demo``.

Prints the model's frequencies, runs the paper's suite (14 scenarios on the
paper's plant), says where the bags are, and writes the report from them.
"""

from __future__ import annotations

import argparse

from flexarm_ros.commands import model as model_cmd
from flexarm_ros.commands import suite as suite_cmd
from flexarm_ros.report.build import build_report


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``flexarm demo [--in-process] [--duration S]``."""
    parser.add_argument("--in-process", action="store_true",
                        help="run each graph in one process (faster on small machines)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="simulated seconds per scenario (default: the scenario's)")
    suite_cmd.add_jobs(parser)


def run(args: argparse.Namespace) -> int:
    """Model, then ``flexarm suite paper``, then ``flexarm report`` on its bags."""
    model_cmd.run(argparse.Namespace(config=None, json=False))
    print()
    status, folder = suite_cmd.run_suite(argparse.Namespace(
        suite="paper", config=None, duration=args.duration, bag_dir=None,
        in_process=args.in_process, grouped=False, plant="paper", json=False,
        jobs=args.jobs))
    report = build_report([folder], folder / "report")
    print(f"report: {report}")
    return status
