"""What the graph's messaging alone costs in one process, against the whole graph.

The bare graph has the in-process graph's nodes, topics, QoS (lockstep's: reliable,
transient-local, readers keeping all), Fast DDS profile, subscriptions and
lockstep (the plant sends the next sample once both commands of the last have come),
messages of the same sizes, and the same executor (rclpy's EventsExecutor, raw bytes),
but callbacks that only pass the sample on: no decoding, no model, no controller, no
signing, no recording. Its time per sample is the floor that rclpy and Fast DDS set
under any Python node code with this message pattern; the rest of a real sample's time
is the nodes'.
"""

from __future__ import annotations

import time
from statistics import median
from typing import Any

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


def bare_graph(samples: int, domain_id: int) -> float:
    """Wall time per sample [us] of the bare graph over ``samples`` lockstep samples."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    from flexarm_ros.ros.dds_profile import use_profile
    from flexarm_ros.ros.spin import make_executor, spin_until

    ctx = Context()
    use_profile()                       # the graph's discovery and heartbeat settings
    rclpy.init(context=ctx, domain_id=domain_id)
    try:
        names = sorted({*WRITERS.values(), *(n for r in READERS.values() for n in r)})
        nodes = {n: Node(n, context=ctx) for n in names}
        data = payloads()
        pub = {t: nodes[w].create_publisher(c.message_class(TOPICS[t].type_name), t,
                                            c.qos_profile(TOPICS[t].qos))
               for t, w in WRITERS.items()}
        state = {"k": 0, "cmds": 0, "pd": 0}
        end = [0.0]             # when the last sample's commands came (spin_until checks late)

        def send(topic: str) -> None:
            pub[topic].publish(data[topic])

        def sample() -> None:
            state["cmds"] = 0
            for t in (c.PZT_SENSOR_TOPIC.name, c.HUB_STATE.name, c.CLOCK_TOPIC.name):
                send(t)

        def plant_command(_: bytes) -> None:
            state["cmds"] += 1
            if state["cmds"] == 2:
                state["k"] += 1
                if state["k"] < samples:
                    sample()
                else:
                    end[0] = time.perf_counter()

        def pd_input(_: bytes) -> None:          # the PD answers once hub and reference are in
            state["pd"] += 1
            if state["pd"] == 2:
                state["pd"] = 0
                send(c.TORQUE_COMMAND.name)

        handlers: dict[tuple[str, str], Any] = {
            (c.PZT_SENSOR_TOPIC.name, "ppf_node"): lambda _: send(c.ACTUATOR_COMMAND.name),
            (c.PZT_SENSOR_TOPIC.name, "rls_node"): lambda _: send(c.ESTIMATES.name),
            (c.HUB_STATE.name, "shaper_node"): lambda _: send(c.REFERENCE.name),
            (c.HUB_STATE.name, "pd_node"): pd_input,
            (c.REFERENCE.name, "pd_node"): pd_input,
            (c.TORQUE_COMMAND.name, "plant_node"): plant_command,
            (c.ACTUATOR_COMMAND.name, "plant_node"): plant_command,
        }
        for topic, readers in READERS.items():     # a lockstep reader's QoS, as the graph's
            qos = c.qos_profile(TOPICS[topic].qos, durable=True, keep_all=True)
            cls = c.message_class(TOPICS[topic].type_name)
            for r in readers:
                nodes[r].create_subscription(cls, topic, handlers.get((topic, r),
                                                                      lambda _: None),
                                             qos, raw=True)
        executor = make_executor(context=ctx)
        for node in nodes.values():
            executor.add_node(node)
        spin_until(executor, lambda: all(p.get_subscription_count() == len(READERS[t])
                                         for t, p in pub.items()), 10.0, ctx)
        t0 = time.perf_counter()
        sample()
        spin_until(executor, lambda: state["k"] >= samples, 300.0, ctx)
        wall = end[0] - t0
        executor.shutdown()
        return 1e6 * wall / samples
    finally:
        ctx.try_shutdown()


def floor(repeats: int = 5, duration: float = 15.0) -> list[str]:
    """The bare graph against the in-process graph (scenario of the lockstep table),
    taking turns, ``repeats`` each."""
    import graph

    from flexarm_ros.runs.domains import allocate_domain

    bare, real = [], []
    for _ in range(repeats):
        with allocate_domain() as lease:
            bare.append(bare_graph(int(duration * 1000), lease.domain_id))
        r = graph._run(duration, in_process=True)
        real.append(1e3 / r.realtime_factor)
    b, g = median(bare), median(real)
    return ["## The messaging's floor (one process, lockstep, 1 kHz)", "",
            f"Median of {repeats}, the two taking turns; {duration:g} s simulated each.", "",
            "| graph | per sample [us] | real-time factor | share of the graph's time |",
            "|---|---:|---:|---:|",
            f"| bare: the same nodes, topics, QoS and message sizes, callbacks that only "
            f"pass the sample on | {b:.0f} | {1e3 / b:.2f} | {b / g * 100:.0f} % |",
            f"| the graph (`{graph.SCENARIO}`, in process) | {g:.0f} | {1e3 / g:.2f} | "
            "100 % |", "",
            f"The bare graph is rclpy's and Fast DDS's part: {len(WRITERS)} messages and "
            f"{sum(len(r) for r in READERS.values())} deliveries a sample, with the "
            "executor's dispatch of each. The difference is the nodes' "
            "Python: decoding, the model and the controllers, signing and checking the "
            "commands, the recorder. The graph at 5x real time would need "
            f"{1e3 / 5:.0f} us a sample in all.", ""]
