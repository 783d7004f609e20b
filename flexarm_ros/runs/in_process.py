"""The orchestrator's runner for one process: every node in one executor."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from flexarm_ros.model.plant_io import PlantSummary
from flexarm_ros.ros import interrupt
from flexarm_ros.ros.dds_profile import use_profile
from flexarm_ros.runs.external import ExternalReport, ExternalWatch
from flexarm_ros.runs.request import RunRequest
from flexarm_ros.runs.support import (
    POLL_S,
    WATCH_POLL_S,
    OtherPlantWatch,
    Plan,
    Progress,
    RunError,
    check_behind,
    say_waiting,
    start_external,
    wait_for_graph,
    wait_hearing,
    watch_external,
)


def run_in_process(p: Plan, request: RunRequest, domain_id: int,
                   progress: Progress | None
                   ) -> tuple[PlantSummary, float, ExternalReport | None]:
    """Run the plan in this process: the plant's summary, its wall time [s], and with a
    driver what the graph saw of it. A Ctrl-C is held while the nodes' callbacks run
    (Python would raise it inside one of them) and raised between spins.

    The linear algebra libraries get one thread meanwhile, as in a node process of its
    own (:func:`flexarm_ros.runs.launch.one_math_thread`; here numpy has loaded
    already, so threadpoolctl sets it): a node's matrices are small, and OpenBLAS's idle
    threads spun on the other CPU (``blas_thread_server``, 4.7 % of a 15 s
    ``pd_appf`` run's cycles under ``perf``)."""
    from threadpoolctl import threadpool_limits

    with interrupt.Held() as held, threadpool_limits(limits=1):
        return _run(p, request, domain_id, progress, held.check)


def _run(p: Plan, request: RunRequest, domain_id: int, progress: Progress | None,
         check: Callable[[], None]) -> tuple[PlantSummary, float, ExternalReport | None]:
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from flexarm_ros.ros.handoff import Handoff, wanted
    from flexarm_ros.ros.params import freeze_heap
    from flexarm_ros.ros.spin import Waker, executor_for

    ctx = Context()
    use_profile()       # the graph's discovery and heartbeat settings (graph_dds.xml)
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
        freeze_heap()           # what the imports and the nodes allocated, as a node does
        with executor_for(*made.values(), context=ctx) as ex:   # shut down before the
            # nodes go: else it kept the context, its participant and the nodes' readers
            # alive, matched, never taking, to a later run on that domain

            def spin_once() -> None:
                ex.spin_once(timeout_sec=POLL_S)
                check()

            def spin_watch() -> None:
                ex.spin_once(timeout_sec=WATCH_POLL_S)
                check()

            watch = ExternalWatch(monitor, p.rate_hz) if request.external_plant else None
            wait_for_graph(monitor, spin_watch, p.nodes, request.realtime,
                           request.discovery_timeout_s, lambda: None,
                           say_waiting(domain_id) if request.external_plant else None)
            recorder = made["recorder_node"]
            if watch is not None:
                begun = start_external(monitor, spin_once, p.nodes)
                watch.start()
                wall = watch_external(p.duration_s, lambda: None, spin_once, progress, begun)
                recorder.request_finish()
                while not recorder.finished:
                    spin_once()
                return PlantSummary(mode="realtime", wall_s=wall), wall, watch.report()
            if request.realtime:             # the plant's samples go out from its start
                wait_hearing(monitor, spin_once, p.nodes)
            plant = made["plant_node"]
            handoff = Handoff(ex)           # messages between the nodes, past Fast DDS
            if wanted():
                handoff.take_over(made.values())
            waker = Waker(monitor, 0.1, plant.done)
            others = OtherPlantWatch(monitor, p.nodes, request.realtime)
            start = time.monotonic()
            plant.start()
            while not plant.finished:   # events run in C++ between the 0.1 s checks
                if not rclpy.ok(context=ctx):
                    raise RunError("interrupted")
                waker.spin(ex, 0.1)
                handoff.check()
                check()
                others.check()
                if request.realtime:
                    check_behind(time.monotonic() - start, p.duration_s)
                if progress is not None:
                    progress(plant.plant.time)
            wall = time.monotonic() - start
            plant.write_summary()
            recorder.request_finish()
            deadline = time.monotonic() + 30.0
            while not recorder.finished and time.monotonic() < deadline:
                spin_once()
                handoff.check()
            if plant.run.summary.exit_status != 0:
                raise RunError(f"plant_node: {plant.run.summary.error}")
            if recorder.error:
                raise RunError(f"recorder_node: {recorder.error}")
            return plant.run.summary, wall, None
    finally:
        for node in reversed(list(made.values())):
            node.destroy_node()
        ctx.try_shutdown()
