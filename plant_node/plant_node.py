"""``plant_node``: the FE plant as a ROS 2 node (a thin shell around the model). Topics:
:mod:`flexarm_ros.ros.plant_topics`, and ``/diagnostics``. :class:`~flexarm_ros.model.
plant_io.PlantRun` steps: ``lockstep``, once every input of ``inputs`` answered the sample
(an error after ``command_timeout_s``); ``realtime``, a timer with a watchdog. Its process
is scheduled as :class:`~flexarm_ros.ros.realtime.SchedulingParams` say."""

from __future__ import annotations

import dataclasses
from typing import Any

from rclpy.node import Node
from rclpy.task import Future

from flexarm_ros.model.config import load_model_config
from flexarm_ros.model.plant import Plant, build_plant_model
from flexarm_ros.model.plant_io import PlantRun
from flexarm_ros.ros.dds_profile import plant_shared_memory
from flexarm_ros.ros.diagnostics import Diagnostics, plant_health
from flexarm_ros.ros.inputs import RejectionLog, quiet_at_shutdown
from flexarm_ros.ros.messages import index_of, stamp_ns
from flexarm_ros.ros.params import EXIT_FAILED, declare, declare_config_file, run_node
from flexarm_ros.ros.plant_topics import COMMANDS, PlantNodeParams, PlantTopics, node_defaults
from flexarm_ros.ros.realtime import schedule
from flexarm_ros.ros.services import serve_trigger
from flexarm_ros.ros.spin import spin_run


class PlantNode(Node):
    """The plant node. See the module docstring for the two modes."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("plant_node", **node_kwargs)
        base = load_model_config(declare_config_file(self))
        self.params = p = declare(self, PlantNodeParams, node_defaults(base.plant))
        self.plant = Plant(build_plant_model(dataclasses.replace(
            base, plant=dataclasses.replace(base.plant, rate_hz=p.rate_hz, modes=p.modes))))
        self.plant.warm_up()
        self.lockstep = p.mode == "lockstep"
        self.run = PlantRun(self.plant, p.inputs, p.watchdog_samples, p.steps, p.mode,
                            p.estop_at_s)
        self.rejections = RejectionLog(self.get_logger())
        self.done, self._t0_ns = Future(), 0   # the run's end (spin until it); t = 0 [ns]
        self.topics = PlantTopics(self, self.lockstep, p.expect_subscribers)
        self.topics.listen(self.rejections, self.run.inputs.check, self._on_command,
                           p.command_key_file, p.allowed_commanders, self._on_estop)
        serve_trigger(self, "~/start", lambda: self.start() or "started")
        self.create_timer(0.05 if self.lockstep else 1.0 / p.rate_hz, quiet_at_shutdown(
            self, self._on_watch if self.lockstep else self._on_tick))
        schedule(self)
        self.diagnostics = Diagnostics(self, lambda last: plant_health(
            self.run, self.rejections, last), lockstep=self.lockstep)
        self.get_logger().info(f"{p.mode} plant at {p.rate_hz:g} Hz, {self.plant.model.ss.kept} "
                               "flexible modes")

    finished = property(lambda self: self.run.finished, doc="The run is over.")

    def start(self) -> None:
        """Publish the first sample (t = 0) and begin stepping."""
        if not self.run.started:
            self.topics.gate.wait()
            self._t0_ns = 0 if self.lockstep else self.get_clock().now().nanoseconds
            self.run.start()
            self._publish()

    def _publish(self) -> None:
        self.diagnostics.count(ns := self._t0_ns + stamp_ns(self.plant.k, self.params.rate_hz))
        self.run.sent()
        self.topics.publish(ns, self.plant.sample(), self.run.applied_torque,
                            self.plant.truth() if self.plant.rig.active else None)

    def _on_command(self, name: str, value: float, ns: int) -> None:
        clip, ready = self.run.command(name, value,
                                       index_of(ns - self._t0_ns, self.params.rate_hz))
        if clip:
            self.get_logger().warning(clip)
        if ready:
            self._step()

    def _on_estop(self, on: bool) -> None:
        if said := self.run.estop(on):
            self.get_logger().warning(said)

    def _step(self) -> None:
        going = self.run.step()
        if said := self.run.announce_estop:              # estop_at_s reached: announce it
            self.run.announce_estop = None
            self.topics.publish_estop(True)
            self.get_logger().warning(said)
        if going:
            self._publish()
        else:
            self.done.set_result(self.run.summary.exit_status)

    def _on_watch(self) -> None:
        """Lockstep: start when connected, and fail clearly when commands stop."""
        if not self.run.started and self.params.autostart and all(
                self.count_publishers(COMMANDS[i][0].name) for i in self.params.inputs):
            self.start()
        if (error := self.run.timed_out(self.params.command_timeout_s)) is not None:
            self.get_logger().error(error)
            self.run.finish(EXIT_FAILED, error)
            self.done.set_result(EXIT_FAILED)

    def _on_tick(self) -> None:
        """Realtime: hold the latest commands over one period, with the watchdog."""
        if not self.run.started and self.params.autostart:
            self.start()   # a real rig does not wait for its controllers
        elif self.run.started and not self.run.finished:
            for name in self.run.tick():
                self.get_logger().warning(f"{name} commands stopped: driven to zero")
            self._step()

    def write_summary(self) -> str:
        """End the run if it is still going, write its summary (if asked), and return it
        in one line."""
        self.run.close(self.rejections.counts, self.params.summary_file)
        return self.run.summary.describe(self.rejections.total)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run flexarm_ros plant_node``. Its participant uses no
    shared memory, so that a stopped reader cannot stop the plant, unless
    ``FLEXARM_PLANT_TRANSPORT=shared-memory`` (a lockstep run's:
    :mod:`flexarm_ros.ros.dds_profile`)."""
    run_node("plant_node", PlantNode, spin_run, args, shared_memory=plant_shared_memory)


if __name__ == "__main__":
    main()
