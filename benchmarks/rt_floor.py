"""The realtime floor: the graph's messaging alone against the wall clock, across processes.

The bare realtime graph has the graph's nodes in the grouped layout's processes (the
plant; the five others in one) or in six, the realtime QoS, the Fast DDS profile, the
EventsExecutor with raw bytes, messages of the graph's sizes (:mod:`floor`'s), and the
loop's processes under ``SCHED_FIFO`` 80 with ``mlockall`` (:func:`apply_scheduling`,
the nodes' own; a recorder alone in its process keeps the normal scheduler, as the
graph's does). The plant's ROS timer ticks at the rate, as the plant node's does; each
tick counts a miss when the two commands answering the previous sample have not both
come, and sends the next sample, stamped with its index. The other callbacks only pass
the sample on, copying its stamp into what they send (8 bytes): no decoding, model,
controller, signing or recording. Its misses are what this machine, its kernel, rclpy
and Fast DDS give that message pattern at that rate, whatever the nodes compute.

With ``RATE`` 0 the same processes run in lockstep instead (also all six in one process,
:data:`ONE`), for :func:`floor.floor`: the lockstep QoS (reliable, transient-local,
readers keeping all), the normal scheduler, and the plant sending the next sample as soon
as both commands answering the last have come. In one process the nodes hand each other
their messages (:mod:`flexarm_ros.ros.handoff`, as an in-process run does) unless
``FLEXARM_HANDOFF=dds``. Its time per sample is the floor of a lockstep run in that
layout.

``python benchmarks/rt_floor.py NODES DOMAIN RATE DURATION PRESENT`` is one process of
it (``NODES`` and every node of the run, ``PRESENT``, comma-separated); :func:`rt_floor`
and :func:`floor.floor` start them, and the real graph taking turns with them.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import time
from pathlib import Path
from statistics import median
from typing import Any

from floor import READERS, TOPICS, WRITERS, payloads

from flexarm_ros.model.latency import percentiles_us
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.cdr import cdr_stamp_ns

HERE = Path(__file__).resolve().parent
PRIORITY = 80
LOCKSTEP_LIMIT_S = 600.0
"""How long a lockstep bare run may take before its processes give up [s]."""
GROUPED = [["plant_node"], ["shaper_node", "pd_node", "rls_node", "ppf_node", "recorder_node"]]
SIX = [[name] for names in GROUPED for name in names]
ONE = [[name for names in GROUPED for name in names]]
"""The process layouts: grouped (the plant; the five others in one), six, and one."""


def _stamped(payload: bytes, ns: int) -> bytes:
    """``payload`` with its leading Time set to ``ns`` (CDR: after the 4-byte
    encapsulation, sec int32 then nanosec uint32)."""
    return payload[:4] + struct.pack("<iI", ns // 1_000_000_000, ns % 1_000_000_000) \
        + payload[12:]


def _process(names: list[str], domain_id: int, rate: float, duration: float,
             present: set[str]) -> None:
    """One process of the bare graph: build ``names``, say ``ready`` once its writers
    have their readers among the ``present`` nodes, and (the plant) start on ``go`` and
    print its counts. ``rate`` 0: lockstep (``duration`` at 1 kHz of samples)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    from flexarm_ros.ros.dds_profile import use_profile
    from flexarm_ros.ros.handoff import Handoff
    from flexarm_ros.ros.handoff import wanted as handing_over
    from flexarm_ros.ros.realtime import SchedulingParams, apply_scheduling
    from flexarm_ros.ros.spin import make_executor, spin_until

    ctx = Context()
    use_profile()
    rclpy.init(context=ctx, domain_id=domain_id)
    try:
        nodes = {n: Node(n, context=ctx) for n in names}
        data = payloads()
        pub = {t: nodes[w].create_publisher(c.message_class(TOPICS[t].type_name), t,
                                            c.qos_profile(TOPICS[t].qos))
               for t, w in WRITERS.items() if w in nodes}
        expected = {t: len(present.intersection(READERS[t])) for t in pub}
        s: dict[str, Any] = {"k": 0, "cmds": 0, "pd": 0, "misses": 0, "sent": 0,
                             "trips": [], "done": False, "end": 0}
        lockstep = rate == 0
        samples = round((rate or 1000.0) * duration)

        def send(topic: str, received: bytes) -> None:     # the sample's stamp passed on
            payload = data[topic]
            pub[topic].publish(payload[:4] + received[4:12] + payload[12:])

        def pd_input(m: bytes) -> None:          # the PD answers once hub and reference are in
            s["pd"] += 1
            if s["pd"] == 2:
                s["pd"] = 0
                send(c.TORQUE_COMMAND.name, m)

        def plant_command(m: bytes) -> None:
            if cdr_stamp_ns(m) != s["k"] - 1:        # an answer to an earlier sample
                return
            s["cmds"] += 1
            if s["cmds"] == 2:
                s["trips"].append((time.perf_counter_ns() - s["sent"]) / 1e9)
                if lockstep:                         # the next sample at once
                    if s["k"] < samples:
                        send_sample()
                    else:
                        s["end"], s["done"] = time.perf_counter_ns(), True

        handlers: dict[tuple[str, str], Any] = {
            (c.PZT_SENSOR_TOPIC.name, "ppf_node"): lambda m: send(c.ACTUATOR_COMMAND.name, m),
            (c.PZT_SENSOR_TOPIC.name, "rls_node"): lambda m: send(c.ESTIMATES.name, m),
            (c.HUB_STATE.name, "shaper_node"): lambda m: send(c.REFERENCE.name, m),
            (c.HUB_STATE.name, "pd_node"): pd_input,
            (c.REFERENCE.name, "pd_node"): pd_input,
            (c.TORQUE_COMMAND.name, "plant_node"): plant_command,
            (c.ACTUATOR_COMMAND.name, "plant_node"): plant_command,
        }
        for topic, readers in READERS.items():      # a reader's QoS, as the graph's
            cls = c.message_class(TOPICS[topic].type_name)
            qos = (c.qos_profile(TOPICS[topic].qos, durable=True, keep_all=True) if lockstep
                   else c.qos_profile(TOPICS[topic].qos))
            for r in readers:
                if r in nodes:
                    nodes[r].create_subscription(cls, topic, handlers.get(
                        (topic, r), lambda _: None), qos, raw=True)
        executor = make_executor(context=ctx)
        for node in nodes.values():
            executor.add_node(node)
        if not spin_until(executor, lambda: all(p.get_subscription_count() == expected[t]
                                                for t, p in pub.items()), 30.0, ctx):
            raise SystemExit(f"{names}: readers not matched in 30 s")
        print("ready", flush=True)
        wanted = SchedulingParams(rt_priority=PRIORITY, lock_memory=True)
        realtime_loop = not lockstep and names != ["recorder_node"]   # alone, the recorder
        if "plant_node" not in nodes:                                 # keeps the normal one
            if realtime_loop:
                print(f"{names}: {', '.join(apply_scheduling(wanted))}", file=sys.stderr)
            limit = LOCKSTEP_LIMIT_S if lockstep else duration + 60.0
            spin_until(executor, lambda: False, limit, ctx)
            return
        sys.stdin.readline()                       # go: every process is ready
        stamps = {t: [_stamped(data[t], k) for k in range(samples)]   # made before the run
                  for t in (c.PZT_SENSOR_TOPIC.name, c.HUB_STATE.name, c.CLOCK_TOPIC.name)}

        def send_sample() -> None:
            s["cmds"], s["sent"] = 0, time.perf_counter_ns()
            for t in (c.PZT_SENSOR_TOPIC.name, c.HUB_STATE.name, c.CLOCK_TOPIC.name):
                pub[t].publish(stamps[t][s["k"]])
            s["k"] += 1

        def tick() -> None:
            if s["k"] and s["cmds"] < 2:
                s["misses"] += 1
            if s["k"] >= samples:       # the last sample's answers are counted: the end
                s["done"] = True
                return
            send_sample()

        handoff = Handoff(executor)      # all six here: what an in-process run hands over
        if lockstep and set(nodes) == present and handing_over():
            handoff.take_over(nodes.values())
        start = time.perf_counter_ns()
        if lockstep:
            send_sample()
            spin_until(executor, lambda: handoff.check() or s["done"], LOCKSTEP_LIMIT_S, ctx)
        else:
            nodes["plant_node"].create_timer(1.0 / rate, tick)
            print(f"{names}: {', '.join(apply_scheduling(wanted))}", file=sys.stderr)
            spin_until(executor, lambda: s["done"], duration + 60.0, ctx)
        out: dict[str, Any] = {"samples": samples, "misses": s["misses"],
                               "round_trip_us": percentiles_us(s["trips"])}
        if lockstep:
            out["per_sample_us"] = (s["end"] - start) / 1e3 / samples if s["done"] else None
        print(json.dumps(out), flush=True)
    finally:
        ctx.try_shutdown()


def _cpu_times() -> tuple[int, int]:
    """The machine's CPU time so far, all of it and the hypervisor's steal (``/proc/stat``,
    in ticks)."""
    fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:9]]
    return sum(fields), fields[7]


def _stolen(before: tuple[int, int]) -> float:
    """The share of the CPU time since ``before`` that the hypervisor took (steal)."""
    total, steal = _cpu_times()
    return (steal - before[1]) / max(1, total - before[0])


def bare_run(layout: list[list[str]], rate: float, duration: float) -> dict[str, Any]:
    """One run of the bare realtime graph in ``layout``'s processes."""
    from flexarm_ros.runs.domains import allocate_domain

    with allocate_domain() as lease:
        env = {**os.environ, "ROS_DOMAIN_ID": str(lease.domain_id)}
        present = ",".join(n for names in layout for n in names)
        procs = [subprocess.Popen([sys.executable, str(HERE / "rt_floor.py"), ",".join(names),
                                   str(lease.domain_id), str(rate), str(duration), present],
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                  env=env) for names in layout]
        try:
            for p in procs:
                if p.stdout is None or p.stdout.readline().strip() != "ready":
                    raise RuntimeError("a bare process did not get ready")
            plant = procs[0]
            assert plant.stdin is not None and plant.stdout is not None
            plant.stdin.write("go\n")
            plant.stdin.flush()
            out = json.loads(plant.stdout.readline())
        finally:
            for p in procs:
                p.terminate()
            for p in procs:
                try:
                    p.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
    return out


def rt_floor(repeats: int = 3, rate: float = 1000.0, duration: float = 30.0) -> list[str]:
    """The bare realtime graph against the real one (:data:`graph.SCENARIO`, realtime,
    the loop's nodes under SCHED_FIFO 80 + mlockall as ``flexarm run --rt-priority 80
    --lock-memory`` puts them), per layout, taking turns."""
    import graph

    from flexarm_ros.runs.graph import realtime_scheduling

    rows = []
    for label, layout, grouped in (("grouped", GROUPED, True),
                                   ("six processes", SIX, False)):
        sched = realtime_scheduling(graph.FIFO, grouped)
        what = {"bare": "bare: callbacks that only pass the sample on"
                        + (" (two processes)" if grouped else ""),
                "graph": f"the graph (`{graph.SCENARIO}`"
                         + (f"; the estimator and the recorder in a third process, at "
                            f"{sched['rls_node']['rt_priority']})" if grouped else ")")}
        got: dict[str, list[tuple[float, dict[str, float], float]]] = {"bare": [],
                                                                          "graph": []}
        for _ in range(repeats):
            before = _cpu_times()
            b = bare_run(layout, rate, duration)
            got["bare"].append((b["misses"] / b["samples"], b["round_trip_us"],
                                _stolen(before)))
            before = _cpu_times()
            r = graph._run(duration, in_process=False, realtime=True, rate=rate,
                           grouped=grouped, scheduling=sched)
            got["graph"].append((r.deadline_misses / max(1, r.steps), r.round_trip_us,
                                 _stolen(before)))
        for kind, runs in got.items():
            shares = " / ".join(f"{m * 100:.3f} % ({st * 100:.1f} %)" for m, _, st in runs)
            q = " | ".join(f"{median(t.get(k, float('nan')) for _, t, _ in runs):.0f}"
                           for k in ("p50", "p99", "p99.9", "max"))
            rows.append(f"| {label} | {what[kind]} | {shares} | {q} |")
    return [f"## The realtime floor ({rate:g} Hz, SCHED_FIFO {PRIORITY} + mlockall)", "",
            f"{repeats} runs of {duration:g} s each, the bare graph and the graph taking "
            "turns; the misses of every run, with the share of the machine's CPU time "
            "that the hypervisor stole meanwhile (`/proc/stat`), and round trip medians "
            "over the runs [us].", "",
            "| layout | graph | deadline misses (steal) | round trip p50 | p99 | p99.9 | "
            "max |",
            "|---|---|---|---:|---:|---:|---:|", *rows, "",
            "A miss is a tick at which the two commands answering the previous sample "
            "had not both come. The bare graph's misses are what this machine, its kernel, "
            "rclpy and Fast DDS give the graph's message pattern at this rate, in the same "
            "minutes as the graph's own; on a shared machine both vary from run to run.",
            ""]


if __name__ == "__main__":
    _process(sys.argv[1].split(","), int(sys.argv[2]), float(sys.argv[3]),
             float(sys.argv[4]), set(sys.argv[5].split(",")))
