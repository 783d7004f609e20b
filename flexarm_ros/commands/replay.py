"""``flexarm replay BAG``: republish a bag's topics on this machine's ROS domain."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from tqdm import tqdm

from flexarm_ros.bag.reader import BagError
from flexarm_ros.model.schema import UsageError
from flexarm_ros.runs.replay import ReplayOptions, play


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``flexarm replay``."""
    parser.add_argument("bag", type=Path, help="a bag directory or .mcap file")
    timing = parser.add_mutually_exclusive_group()
    timing.add_argument("--rate", type=float, default=1.0, metavar="R",
                        help="speed-up of the recorded timing (default 1)")
    timing.add_argument("--fast", action="store_true",
                        help="as fast as the subscribers keep up")
    parser.add_argument("--topics", nargs="+", default=None, metavar="TOPIC",
                        help="only these topics (default: all in the bag)")
    parser.add_argument("--wait", type=float, default=5.0, metavar="S",
                        help="seconds to wait for subscribers before playing (default 5)")
    parser.add_argument("--clock", action=argparse.BooleanOptionalAction, default=True,
                        help="publish /clock from the bag's log times, for nodes with "
                             "use_sim_time:=true (default: on)")
    parser.add_argument("--start", type=float, default=0.0, metavar="S",
                        help="play from S seconds after the bag's first message")
    parser.add_argument("--end", type=float, default=None, metavar="S",
                        help="play up to S seconds after the bag's first message")


def run(args: argparse.Namespace) -> int:
    """Play the bag on ROS_DOMAIN_ID; exit 0 when every message went out."""
    if not args.rate > 0 or not math.isfinite(args.rate):
        raise UsageError(f"--rate {args.rate:g}; allowed: a finite number > 0")
    if not (math.isfinite(args.start) and args.start >= 0):
        raise UsageError(f"--start {args.start:g}; allowed: a finite number >= 0 s")
    if args.end is not None and not (math.isfinite(args.end) and args.end > args.start):
        raise UsageError(f"--end {args.end:g}; allowed: a finite number > --start "
                         f"({args.start:g} s)")
    if not (math.isfinite(args.wait) and args.wait >= 0):
        raise UsageError(f"--wait {args.wait:g}; allowed: a finite number >= 0 s")
    import rclpy
    from rclpy.node import Node

    from flexarm_ros.bag.repair import damage_warning
    from flexarm_ros.ros.dds_profile import use_fast_acknowledgements
    from flexarm_ros.ros.spin import executor_for
    from flexarm_ros.ros.threads import SETTLE_S, senders_round_robin

    try:
        if (warning := damage_warning(args.bag)) is not None:
            print(warning, file=sys.stderr)
    except (BagError, OSError) as exc:
        raise UsageError(str(exc)) from None
    use_fast_acknowledgements()
    rclpy.init()
    node = Node("flexarm_replay")
    senders_round_robin(SETTLE_S)   # under an inherited SCHED_FIFO (ros/threads.py)
    bars: list[tqdm] = []       # made at the first progress report: none for a bad bag

    def progress(done: int, total: int | None) -> None:
        if not bars:
            bars.append(tqdm(unit="msg", leave=False, total=total))
        bars[0].update(done - bars[0].n)

    try:
        with executor_for(node) as ex:          # shut down before the node and context
            done = play(node, lambda: ex.spin_once(timeout_sec=0.001), args.bag,
                        ReplayOptions(rate=args.rate, fast=args.fast, topics=args.topics,
                                      wait_s=args.wait, clock=args.clock,
                                      start_s=args.start, end_s=args.end), progress)
    except BagError as exc:
        raise UsageError(str(exc)) from None
    finally:
        for bar in bars:
            bar.close()
        node.destroy_node()
        rclpy.try_shutdown()
    for line in done.warnings:
        print(f"warning: {line}", file=sys.stderr)
    factor = done.bag_s / done.wall_s if done.wall_s > 0 else float("inf")
    clock = f", {done.clock_ticks} /clock" if args.clock else ""
    print(f"replayed {done.sent} messages{clock} ({done.bag_s:.3f} s of {args.bag}) in "
          f"{done.wall_s:.2f} s, {factor:.1f}x the recorded time")
    return 0
