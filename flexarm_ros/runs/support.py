"""What the orchestrator's two runners share: the run's plan, failures, discovery.

The runners are :mod:`flexarm_ros.runs.processes` (a process per node, or the
grouped layout) and :mod:`flexarm_ros.runs.in_process` (one executor).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controllers.config import Config
from flexarm_ros.model.plant_io import PlantSummary
from flexarm_ros.ros import contract as c
from flexarm_ros.runs.graph import (
    NODE_TOPICS,
    PLANT_PUBLISHES,
    STARTED,
    NodeSpec,
    expected_connections,
)

GRACE_S = 3.0
POLL_S = 0.05
WATCH_POLL_S = 0.01
"""How often the orchestrator looks at what it waits for that wakes no executor [s]:
the graph's discovery before a run, a node process's exit (the plant's through a run,
the recorder's after its drain). At :data:`POLL_S` each of these waits added 25 ms on
average to a run (the discovery of a grouped run was seen only at multiples of 50 ms).
The orchestrator's own CPU time in 30 s grouped ``pd_appf`` runs stayed within the
machine's noise (0.59-0.64 s against 0.51-0.66 s at :data:`POLL_S`, three runs each
taking turns, 2026-12-24)."""
POST_FAILURE_S = 0.2
"""Realtime: how long the plant and the recorder run on after a node failed [s], so the
bag shows the plant's watchdog at work."""

HEARING_TIMEOUT_S = 10.0
"""How long a run waits for each node to have matched the plant's (or a driver's)
publishers before it starts [s]."""

Progress = Callable[[float], None]


class RunError(RuntimeError):
    """A run that could not complete; the message names what failed."""

    def __init__(self, message: str, detail: str = "", timed: bool = False) -> None:
        super().__init__(message + (f"\n  {detail}" if detail else ""))
        self.detected_unix = time.time()
        """When the orchestrator noticed [s since the epoch]."""
        self.message, self.detail, self.timed = message, detail, timed

    def at_sample(self, clock_count: int, rate_hz: float) -> str:
        """The reason with the simulated time the graph had reached: the last of the
        ``clock_count`` samples the bag holds on /clock (or the message as it is)."""
        if not self.timed or clock_count <= 0:
            return str(self)
        return (f"{self.message} at t = {(clock_count - 1) / rate_hz:.3f} s"
                + (f"\n  {self.detail}" if self.detail else ""))


@dataclass
class Plan:
    """A validated run: its configuration, nodes, bag folder, rate and length."""

    cfg: Config
    nodes: list[NodeSpec]
    bag_dir: Path
    rate_hz: float
    duration_s: float
    summary_file: Path


BEHIND_FACTOR, BEHIND_EXTRA_S = 2.0, 10.0
"""A realtime run whose plant has not finished after this many times its duration plus
this many seconds of wall time has fallen behind the wall clock for good, and is
stopped (seen: SCHED_FIFO loop nodes at 1 kHz on 2 cores that kept both CPUs busy and
starved the plant)."""


def check_behind(wall_s: float, duration_s: float) -> None:
    """Raise :class:`RunError` once a realtime run has run :data:`BEHIND_FACTOR` times
    its duration plus :data:`BEHIND_EXTRA_S` of wall time."""
    limit = BEHIND_FACTOR * duration_s + BEHIND_EXTRA_S
    if wall_s > limit:
        raise RunError(f"plant_node fell behind the wall clock: {wall_s:.1f} s of wall "
                       f"time for a {duration_s:g} s realtime run (limit {limit:g} s); "
                       "stopped", timed=True)


def wait_for_graph(node: Any, spin_once: Callable[[], None], nodes: list[NodeSpec],
                   realtime: bool, timeout_s: float, alive: Callable[[], None],
                   notify: Callable[[int, bool, list[str]], None] | None = None,
                   start_client: Any = None) -> None:
    """Spin until every expected connection and the plant's start service exist
    (``start_client``: the client that will call it, kept; else one made here for the
    wait and destroyed after it); ``notify`` hears what is still missing, once a
    second."""
    from std_srvs.srv import Trigger

    external = all(n.name != "plant_node" for n in nodes)
    made = not external and start_client is None
    client = node.create_client(Trigger, "/plant_node/start") if made else (
        None if external else start_client)
    try:
        _wait_for_graph(node, spin_once, nodes, realtime, timeout_s, alive, notify, client,
                        external)
    finally:
        if made:
            node.destroy_client(client)


def _wait_for_graph(node: Any, spin_once: Callable[[], None], nodes: list[NodeSpec],
                    realtime: bool, timeout_s: float, alive: Callable[[], None],
                    notify: Callable[[int, bool, list[str]], None] | None, client: Any,
                    external: bool) -> None:
    expected = expected_connections(nodes, realtime, external_plant=external)
    start = time.monotonic()
    deadline = start + timeout_s
    missing: list[str] = []
    told = 0
    while time.monotonic() < deadline:
        alive()
        spin_once()
        missing = [
            f"{t} ({node.count_publishers(t)}/{p} publishers, "
            f"{node.count_subscribers(t)}/{s} subscribers)"
            for t, (p, s) in expected.items()
            if node.count_publishers(t) < p or node.count_subscribers(t) < s]
        if not missing and (client is None or client.service_is_ready()):
            if not external:
                refuse_other_plants(node, expected)
            return
        waited = int(time.monotonic() - start)
        if notify is not None and waited > told:
            told = waited
            notify(waited, node.count_publishers(c.HUB_STATE.name) > 0, missing)
    raise RunError(f"discovery did not complete in {timeout_s:g} s: "
                    + ("; ".join(missing) if missing else "no /plant_node/start service"))


UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"
"""rmw's name for a remote node whose name discovery has not brought yet (its writer
comes first)."""
NAMES_WAIT_S = 1.0
"""How long a refused run waits for the names of the publishers it names [s]."""


def refuse_other_plants(node: Any, expected: dict[str, tuple[int, int]]) -> None:
    """Raise :class:`RunError` if a plant topic of the run
    (:data:`~flexarm_ros.runs.graph.PLANT_PUBLISHES`, in ``expected`` from
    :func:`~flexarm_ros.runs.graph.expected_connections`) has more publishers than the
    graph has, naming the others: only the run's plant publishes there, so another
    publisher is another plant (a graph or a replay on the same ROS domain), whose
    samples the run's controllers would answer as the plant's own. In lockstep a
    controller answered a stale writer's sample for step 0 instead of the plant's (seen
    in the tests: the run then failed with "no torque command for step 0"); in realtime
    it would mix two plants' samples. Discovery is not a promise: an intruder not yet
    discovered when the graph is complete is not seen here."""
    for topic in PLANT_PUBLISHES:
        if topic not in expected:
            continue
        want = expected[topic][0]
        if node.count_publishers(topic) <= want:   # 8 us; the names below, 45 us a topic
            continue
        infos = node.get_publishers_info_by_topic(topic)
        if len(infos) <= want:
            continue
        named_by = time.monotonic() + NAMES_WAIT_S
        while (any(i.node_name == UNKNOWN_NODE for i in infos)
               and time.monotonic() < named_by):      # the run ends: waiting costs nothing
            time.sleep(0.01)
            infos = node.get_publishers_info_by_topic(topic)
        names = sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                       if i.node_name != UNKNOWN_NODE else "a node not yet named"
                       for i in infos)
        raise RunError(
            f"{topic} has {len(infos)} publishers on this run's ROS domain, where the "
            f"run's graph has {want} ({', '.join(names)}): another plant, graph or "
            "replay publishes there; allowed: a domain no other graph uses (stop it, or "
            "give this run another ROS_DOMAIN_ID)")


OTHER_PLANTS_EVERY_S = 1.0
"""How often a running graph looks again for another plant on its domain [s]."""


class OtherPlantWatch:
    """:func:`refuse_other_plants` during the run, at most every
    :data:`OTHER_PLANTS_EVERY_S`: an intruder discovered only after the graph was
    complete (an in-process graph is complete within a fraction of a second, before a
    participant elsewhere is discovered) still ends the run, naming it."""

    def __init__(self, node: Any, nodes: list[NodeSpec], realtime: bool) -> None:
        self._node = node
        self._expected = expected_connections(nodes, realtime)
        self._next = time.monotonic() + OTHER_PLANTS_EVERY_S

    def check(self) -> None:
        """Raise :class:`RunError` if another plant publishes on the domain."""
        now = time.monotonic()
        if now >= self._next:
            self._next = now + OTHER_PLANTS_EVERY_S
            refuse_other_plants(self._node, self._expected)


SERVICE_TIMEOUT_S = 10.0
"""How long a service call waits for the service and its answer [s]."""


def call_service(node: Any, spin_once: Callable[[], None], name: str,
                 timeout_s: float = SERVICE_TIMEOUT_S, client: Any = None) -> Any:
    """Call the Trigger service ``name`` and return its answer, asking again each
    :data:`RESEND_S` without one. The graph's ``~/start`` and ``~/finish`` services are
    idempotent (a repeated call leaves the node as the first left it), so a second request
    is safe; a first answer lost cost a run "service /plant_node/start did not answer"
    (test_safety, in a full ``make test`` on a loaded machine).

    ``client``: one made earlier (:func:`trigger_clients`), kept; else one is made for
    this call and destroyed after it."""
    from std_srvs.srv import Trigger

    made = client is None
    if made:
        client = node.create_client(Trigger, name)
    try:
        return _ask(client, spin_once, name, time.monotonic() + timeout_s, RESEND_S)
    finally:
        if made:
            node.destroy_client(client)


def trigger_clients(node: Any, names: list[str]) -> dict[str, Any]:
    """Trigger clients of the services ``names``, made before they are needed: a client
    made at its call waited for the service's process to discover it (its answer goes
    to a reader that process must match first), 60-110 ms of a grouped run's
    ``/recorder_node/finish`` or ``/plant_node/start`` now and then here; made at the
    run's start, that discovery happens while the graph's does."""
    from std_srvs.srv import Trigger

    return {name: node.create_client(Trigger, name) for name in names}


RESEND_S = 0.5
"""How long a call waits for its answer before it asks again [s]."""


def _ask(client: Any, spin_once: Callable[[], None], name: str, deadline: float,
         resend_s: float | None = None) -> Any:
    """Call ``client`` once it is ready; with ``resend_s``, ask again each time that much
    passes without an answer (only for a service that may be asked twice). The service
    being ready means its request reader has matched this client, not that its reply
    writer has: a request sent before that gets no answer (seen against a driver:
    "service /pd_node/ready did not answer" after 10 s)."""
    from std_srvs.srv import Trigger

    while not client.service_is_ready():
        if time.monotonic() > deadline:
            raise RunError(f"service {name} is not available")
        spin_once()
    future, sent = client.call_async(Trigger.Request()), time.monotonic()
    while not future.done():
        now = time.monotonic()
        if now > deadline:
            raise RunError(f"service {name} did not answer")
        if resend_s is not None and now - sent > resend_s:
            client.remove_pending_request(future)
            future, sent = client.call_async(Trigger.Request()), now
        spin_once()
    return future.result()


def wait_hearing(node: Any, spin_once: Callable[[], None], nodes: list[NodeSpec],
                 timeout_s: float = HEARING_TIMEOUT_S) -> None:
    """Ask ``~/ready`` of each controller node that takes the plant's outputs until it
    answers success: its own readers have matched the publishers, so it hears the run
    from its first sample. Discovery showing every endpoint (:func:`wait_for_graph`)
    does not mean that: against a driver, an RLS node matched 0.5 s after the run began,
    missed the start of the slew and raised no flag."""
    from std_srvs.srv import Trigger

    deadline = time.monotonic() + timeout_s
    plant_side = set(NODE_TOPICS["plant_node"][0])
    for spec in nodes:
        if spec.name == "recorder_node" or not plant_side & set(NODE_TOPICS[spec.name][1]):
            continue
        name = f"/{spec.name}/ready"
        client = node.create_client(Trigger, name)
        while not (answer := _ask(client, spin_once, name,
                                  time.monotonic() + SERVICE_TIMEOUT_S, RESEND_S)).success:
            if time.monotonic() > deadline:
                raise RunError(f"{spec.name} has not heard the plant's side in "
                               f"{timeout_s:g} s: {answer.message}")
            pause = time.monotonic() + POLL_S
            while time.monotonic() < pause:
                spin_once()
        node.destroy_client(client)


def start_external(node: Any, spin_once: Callable[[], None], nodes: list[NodeSpec]) -> float:
    """A run against a driver already running starts now, once each node hears the
    driver (:func:`wait_hearing`): the recorder records from here, and the shaper's
    reference and the excitation take this as t = 0 (``~/start``). Returns the
    monotonic time [s] the recorder's ``~/start`` answered: its window (``window_s``,
    the run's duration) opened before that, so a run that lasts its duration from then
    fills the window, whatever the answer's delay (1.55 s once, and 28.45 s recorded
    of 30, when the duration counted from the call), and the other nodes' starts fall
    inside it.

    The recorder is started first (:data:`STARTED` is in start order). Each call waits
    for its answer, which took up to a second on a loaded machine; with the recorder
    last, the bag began after the chirp had (-1.8 V at its first sample), and
    ``flexarm identify``, which fits its record as starting from rest, came out
    biased."""
    wait_hearing(node, spin_once, nodes)
    present = {n.name for n in nodes}
    begun = time.monotonic()
    for name in STARTED:                    # in its order: the recorder first
        if name in present:
            call_service(node, spin_once, f"/{name}/start")
            if name == "recorder_node":     # answered: its window is open
                begun = time.monotonic()
    return begun


def say_waiting(domain_id: int) -> Callable[[int, bool, list[str]], None]:
    """The once-a-second line while a run waits for a driver (or, once it is seen, for the
    rest of the graph)."""
    import sys

    def say(waited: int, driver_seen: bool, missing: list[str]) -> None:
        what = (f"the driver is up; waiting for the graph ({'; '.join(missing)})"
                if driver_seen else f"waiting for a driver on ROS_DOMAIN_ID={domain_id}: no "
                f"publisher of {c.HUB_STATE.name} yet")
        print(f"flexarm run: {waited} s: {what}", file=sys.stderr, flush=True)
    return say


def watch_external(duration_s: float, alive: Callable[[], None],
                   spin_once: Callable[[], None], progress: Progress | None,
                   start: float) -> float:
    """Record until ``duration_s`` of wall time from ``start`` (monotonic [s]) while
    watching the nodes; return the wall time from ``start``."""
    while (elapsed := time.monotonic() - start) < duration_s:
        alive()
        spin_once()
        if progress is not None:
            progress(elapsed)
    return time.monotonic() - start


def read_summary(path: Path) -> PlantSummary:
    """The plant's summary, or an empty one if it wrote none (it died first)."""
    return PlantSummary.read(path) or PlantSummary()
