"""What the graph's messaging alone costs in lockstep, per layout, against the whole graph.

The bare graph has the in-process graph's nodes, topics, QoS (lockstep's: reliable,
transient-local, readers keeping all), Fast DDS profile, subscriptions and
lockstep (the plant sends the next sample once both commands of the last have come),
messages of the same sizes, and the same executor (rclpy's EventsExecutor, raw bytes),
but callbacks that only pass the sample on: no decoding, no model, no controller, no
signing, no recording. Its time per sample is the floor that rclpy and Fast DDS set
under any Python node code with this message pattern; the rest of a real sample's time
is the nodes'. The bare processes are :mod:`rt_floor`'s, in lockstep; this module holds
the pattern they share (who writes and who reads each topic, and the messages' sizes).
"""

from __future__ import annotations

import os
from statistics import median

from flexarm_ros.ros import contract as c
from flexarm_ros.ros.authority import PREFIX, SIGNATURE_HEX
from flexarm_ros.ros.cdr import encode_clock, encode_joint_state

READERS = {          # topic: the nodes that read it in the in-process graph (lockstep)
    c.PZT_SENSOR_TOPIC.name: ("ppf_node", "rls_node", "recorder_node"),
    c.HUB_STATE.name: ("shaper_node", "pd_node", "rls_node", "recorder_node"),
    c.CLOCK_TOPIC.name: ("recorder_node",),
    c.REFERENCE.name: ("pd_node", "recorder_node"),
    c.TORQUE_COMMAND.name: ("plant_node", "recorder_node"),
    c.ACTUATOR_COMMAND.name: ("plant_node", "rls_node", "recorder_node"),
    c.ESTIMATES.name: ("ppf_node", "recorder_node"),
}
WRITERS = {c.PZT_SENSOR_TOPIC.name: "plant_node", c.HUB_STATE.name: "plant_node",
           c.CLOCK_TOPIC.name: "plant_node", c.REFERENCE.name: "shaper_node",
           c.TORQUE_COMMAND.name: "pd_node", c.ACTUATOR_COMMAND.name: "ppf_node",
           c.ESTIMATES.name: "rls_node"}
TOPICS = {t.name: t for t in (c.PZT_SENSOR_TOPIC, c.HUB_STATE, c.CLOCK_TOPIC, c.REFERENCE,
                              c.TORQUE_COMMAND, c.ACTUATOR_COMMAND, c.ESTIMATES)}
"""The contract's rows of those topics (message type and QoS kind)."""


def payloads() -> dict[str, bytes]:
    """One message per topic, of the size the graph sends (signed commands)."""
    sig = f"{PREFIX}pd_node:" + "0" * SIGNATURE_HEX
    return {
        c.PZT_SENSOR_TOPIC.name: encode_joint_state(1, ("pzt_sensor",), effort=(0.1,)),
        c.HUB_STATE.name: encode_joint_state(1, ("hub", "tip"), (0.1, 0.0), (0.2, 0.0),
                                             (0.3, 0.0)),
        c.CLOCK_TOPIC.name: encode_clock(1),
        c.REFERENCE.name: encode_joint_state(1, ("hub",), (0.1,), (0.2,)),
        c.TORQUE_COMMAND.name: encode_joint_state(1, ("hub",), effort=(0.3,), frame_id=sig),
        c.ACTUATOR_COMMAND.name: encode_joint_state(1, ("pzt_actuator",), effort=(0.3,),
                                                    frame_id=sig),
        c.ESTIMATES.name: encode_joint_state(1, ("mode_1", "mode_2", "converged"),
                                             (9.0, 60.0, 0.0), (0.01, 0.01, 0.0)),
    }


GOALS = {"one process": 5.0, "two processes (grouped)": 3.0, "six processes": 2.0}
"""The whole-run real-time factor each layout's goal asks (issue 18)."""


def floor(repeats: int = 5, duration: float = 15.0) -> list[str]:
    """The bare graph (:mod:`rt_floor`'s processes in lockstep) against the graph
    (scenario of the lockstep table), in process and in the grouped and six-process
    layouts, each pair taking turns, ``repeats`` each."""
    import graph
    import rt_floor

    def bare(layout: list[list[str]]) -> float:
        us = rt_floor.bare_run(layout, 0.0, duration)["per_sample_us"]
        if us is None:
            raise RuntimeError("the bare lockstep graph did not finish in "
                               f"{rt_floor.LOCKSTEP_LIMIT_S:g} s")
        return float(us)

    layouts = {"one process": (rt_floor.ONE, {"in_process": True}, "local"),
               "one process, every message through Fast DDS": (
                   rt_floor.ONE, {"in_process": True}, "dds"),
               "two processes (grouped)": (rt_floor.GROUPED,
                                           {"in_process": False, "grouped": True}, "local"),
               "six processes": (rt_floor.SIX, {"in_process": False, "grouped": False},
                                 "local")}
    got: dict[str, tuple[list[float], list[float]]] = {k: ([], []) for k in layouts}
    before = os.environ.get("FLEXARM_HANDOFF")
    try:
        for _ in range(repeats):
            for label, (layout, how, handoff) in layouts.items():
                os.environ["FLEXARM_HANDOFF"] = handoff     # flexarm_ros.ros.handoff
                got[label][0].append(bare(layout))
                got[label][1].append(1e3 / graph._run(duration, **how).realtime_factor)
    finally:
        os.environ.pop("FLEXARM_HANDOFF", None)
        if before is not None:
            os.environ["FLEXARM_HANDOFF"] = before
    rows = []
    for label, (bare_us, graph_us) in got.items():
        b, g = median(bare_us), median(graph_us)
        goal = GOALS[label.split(",")[0]]
        rows.append(f"| {label} | bare | {b:.0f} | {min(bare_us):.0f}-{max(bare_us):.0f} | "
                    f"{1e3 / b:.2f} | {b / g * 100:.0f} % | {1e3 / goal:.0f} |")
        rows.append(f"| {label} | the graph | {g:.0f} | {min(graph_us):.0f}-"
                    f"{max(graph_us):.0f} | {1e3 / g:.2f} | 100 % | |")
    return ["## The messaging's floor (lockstep, 1 kHz)", "",
            f"Median of {repeats}, the bare graph and the graph taking turns in each "
            f"layout; {duration:g} s simulated each.", "",
            "| layout | graph | per sample [us] (median) | range | real-time factor | share "
            "of the graph's time | a sample within the goal [us] |",
            "|---|---|---:|---:|---:|---:|---:|", *rows, "",
            f"The bare graph is rclpy's and Fast DDS's part: {len(WRITERS)} messages and "
            f"{sum(len(r) for r in READERS.values())} deliveries a sample, with the "
            "executor's dispatch of each; across processes, the commands' round trip "
            "between the plant's process and the controllers'. The difference is the "
            "nodes' Python: decoding, the model and the controllers, signing and checking "
            "the commands, the recorder. The last column is the time a sample may take in "
            "all for the layout's goal (in process 5x, grouped 3x, six processes 2x), "
            "before start-up is counted. In one process the nodes hand each other their "
            "messages past Fast DDS (`flexarm_ros.ros.handoff`), as an in-process run does; "
            "the row through Fast DDS is `FLEXARM_HANDOFF=dds` on both sides.", ""]
