"""Several of the graph's nodes in one process and one executor (ROS 2 composition).

``python -m flexarm_ros.runs.container shaper_node pd_node ...
--ros-args --params-file F`` builds the named nodes, each reading its own section of the
parameters file (``<node name>: ros__parameters: ...``, the standard ROS 2 layout), and
spins them in one executor, so messages between them never leave the process. The
orchestrator's ``grouped`` layout runs the plant (or a hardware driver) in one
process and the controllers with the recorder in this one; a realtime run that
schedules the estimator apart, the estimator and the recorder in a second one
(:func:`flexarm_ros.runs.graph.soft_apart`).

It exits when ROS shuts down (SIGINT, SIGTERM) or, when it hosts the recorder,
once the recorder has closed its bag.
"""

from __future__ import annotations

import sys
from typing import Any

from flexarm_ros.model.schema import ConfigError
from flexarm_ros.ros.params import run_nodes
from flexarm_ros.runs.graph import CONTAINABLE, node_spec


def build(names: list[str]) -> list[Any]:
    """The nodes called ``names``, in order (rclpy must be initialised)."""
    allowed = ", ".join(CONTAINABLE)
    unknown = [n for n in names if n not in CONTAINABLE]
    if unknown:
        raise ConfigError(f"unknown node {unknown[0]!r}; allowed: {allowed}")
    if not names:
        raise ConfigError(f"no nodes named; allowed: {allowed}")
    return [node_spec(name, {}).node_class()() for name in names]


def spin(nodes: list[Any]) -> int:
    """Spin the nodes in one executor until ROS shuts down or the recorder has closed;
    1 if the recorder could not write its bag."""
    from flexarm_ros.ros.spin import executor_for, spin_until

    recorder = next((n for n in nodes if n.get_name() == "recorder_node"), None)
    with executor_for(*nodes) as executor:
        spin_until(executor, lambda: recorder is not None and recorder.finished)
    return 1 if recorder is not None and recorder.error else 0


def main(args: list[str] | None = None) -> None:
    """Entry point: build the nodes named on the command line, spin them, shut down."""
    from rclpy.utilities import remove_ros_args

    argv = sys.argv if args is None else args
    run_nodes("container", lambda: build(remove_ros_args(argv)[1:]), spin, argv)


if __name__ == "__main__":
    main()
