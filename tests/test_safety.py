"""Safety on a shared network: only the graph commands the plant (signed commands), the
e-stop, and the hub's travel limits."""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import PAPER_YAML, REPO
from rosutil import executor_for, spin_for

from controllers.config import load_config
from flexarm_ros.bag.reader import iter_raw, read_run
from flexarm_ros.model.plant import Plant, build_plant_model
from flexarm_ros.model.plant_io import LIMIT_MARGIN_RAD, PlantRun
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.authority import new_key_file, sign, verify
from flexarm_ros.ros.cdr import decode_joint_state, encode_joint_state
from flexarm_ros.runs.domains import allocate_domain
from flexarm_ros.runs.orchestrator import run
from flexarm_ros.runs.request import RunRequest
from flexarm_ros.runs.scenarios import load_scenario


def test_a_signature_binds_the_commander_the_topic_the_stamp_and_the_value(tmp_path: Path
                                                                        ) -> None:
    from flexarm_ros.ros.authority import load_key, refusal

    key = load_key(new_key_file(tmp_path / "k"))
    assert (tmp_path / "k").stat().st_mode & 0o777 == 0o600
    t = "/flexarm/hub/torque_command"
    sig = sign(key, t, 1_000_000, 2.5, "pd_node")
    assert sig.startswith("hmac-sha256:pd_node:")
    assert verify(key, t, 1_000_000, 2.5, sig)
    assert verify(key, t, 1_000_000, 2.5, sig, ("pd_node", "ppf_node"))
    for topic, ns, value in (("/flexarm/pzt/actuator_command", 1_000_000, 2.5),
                             (t, 2_000_000, 2.5),   # replayed
                             (t, 1_000_000, 2.6)):
        assert not verify(key, topic, ns, value, sig)
    other = load_key(new_key_file(tmp_path / "other"))
    assert not verify(other, t, 1_000_000, 2.5, sig)
    assert refusal(key, t, 1_000_000, 2.5, "") == "not signed"
    # the name is signed: claiming another commander's name breaks the signature
    forged = sig.replace(":pd_node:", ":ppf_node:")
    assert refusal(key, t, 1_000_000, 2.5, forged) == "no valid signature"
    mine = sign(key, t, 1_000_000, 2.5, "my_controller")
    why = refusal(key, t, 1_000_000, 2.5, mine, ("pd_node", "ppf_node"))
    assert why is not None and "my_controller" in why and "allowed_commanders" in why
    assert refusal(key, t, 1_000_000, 2.5, mine, ("pd_node", "my_controller")) is None


def test_signatures_are_hmac_sha256_of_the_exact_value_also_when_recalled() -> None:
    """The last signatures are kept (the signer, the plant and the recorder of one
    process compute the same ones): a kept one must still be the HMAC of the exact
    bytes, so that 0.0 and -0.0 (equal as floats) sign differently."""
    import hashlib
    import hmac
    import struct

    key, t = bytes(range(32)), "/flexarm/hub/torque_command"
    for value in (0.0, -0.0, 0.0, -0.0):              # the second pair comes from the cache
        text = b"pd_node\0" + t.encode() + struct.pack("<qd", 7, value)
        want = hmac.new(key, text, hashlib.sha256).hexdigest()[:32]
        assert sign(key, t, 7, value, "pd_node") == f"hmac-sha256:pd_node:{want}"
    zero, minus = sign(key, t, 7, 0.0, "pd_node"), sign(key, t, 7, -0.0, "pd_node")
    assert zero != minus
    assert verify(key, t, 7, -0.0, minus) and not verify(key, t, 7, 0.0, minus)
    assert verify(key, t, 7, 0.0, zero) and not verify(key, t, 7, -0.0, zero)


def test_allowed_commanders_must_be_node_names() -> None:
    from flexarm_ros.model.schema import ConfigError
    from flexarm_ros.ros.authority import check_commanders

    assert check_commanders(["pd_node", "my_ctrl2"]) == ("pd_node", "my_ctrl2")
    for bad, words in (([], "empty"), (["pd node"], "'pd node' is not a node name"),
                       (["2nd"], "'2nd' is not a node name")):
        with pytest.raises(ConfigError, match=words):
            check_commanders(bad)


def _pd_run(limits: tuple[float, ...], setpoint: float, estop: tuple[float, float] = ()
            ) -> tuple[np.ndarray, np.ndarray, PlantRun]:
    """The PD on PlantRun (realtime inputs), as plant_node steps it: true hub angles and
    the applied torques, per sample."""
    cfg = load_config(PAPER_YAML).model
    cfg = dataclasses.replace(cfg, plant=dataclasses.replace(cfg.plant, hub_limits_rad=limits))
    plant = Plant(build_plant_model(cfg))
    pr = PlantRun(plant, ("torque",), 1000, 6000, "realtime")
    pr.start()
    angles, applied = [], []
    for k in range(6000):
        s = plant.sample()
        angles.append(plant.truth().hub_angle)
        applied.append(pr.applied_torque)
        if estop and k == round(estop[0] * 1000):
            pr.estop(True)
        if estop and k == round(estop[1] * 1000):
            pr.estop(False)
        pr.command("torque", 55.0 * (setpoint - s.hub_angle) - 45.0 * s.hub_rate, k)
        pr.step()
    return np.array(angles), np.array(applied), pr


def test_a_set_point_beyond_the_travel_limit_stops_at_it() -> None:
    angles, _, pr = _pd_run((-0.5, 0.3), 1.0)
    assert angles.max() <= 0.3                            # never past the limit
    assert angles[-1] > 0.3 - 2 * LIMIT_MARGIN_RAD        # and it gets there
    assert pr.guard is not None and pr.guard.limited > 1000
    free, _, free_run = _pd_run((), 1.0)
    assert free.max() > 0.9 and free_run.guard is None    # without limits: it goes on


def test_the_e_stop_zeroes_the_inputs_until_a_command_after_its_release() -> None:
    _angles, applied, pr = _pd_run((), 0.5, estop=(1.0, 3.0))
    # applied[k] is the torque over [t_{k-1}, t_k): zero from the step after the e-stop
    assert np.all(applied[1001:3001] == 0.0) and np.any(applied[:1000] != 0.0)
    assert applied[3002] != 0.0                          # the next command after release
    assert pr.summary.estop_at_s == pytest.approx(1.0, abs=1e-9)


def _intruder(domain: int, key: bytes | None = None, name: str = "intruder",
              torque: float = 20.0, lockstep: bool = True):
    """A node on the run's domain that answers every hub-state sample with ``torque``
    [N m] on the contract's topic, with the right stamp, signed with ``key`` under its
    own name (without a key: a signature of zeros). ``lockstep``: it asks for every
    sample, as the graph's nodes do there (realtime: volatile, as they do there)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = Node(name, context=ctx)
    pub = node.create_publisher(c.message_class(c.TORQUE_COMMAND.type_name),
                                c.TORQUE_COMMAND.name, c.qos_profile(c.SENSOR))
    sent = [0]

    def on_hub(data: bytes) -> None:
        m = decode_joint_state(data)
        frame = (sign(key, c.TORQUE_COMMAND.name, m.ns, torque, name) if key is not None
                 else "hmac-sha256:" + "0" * 32)
        pub.publish(encode_joint_state(m.ns, (c.HUB_JOINT,), effort=(torque,),
                                       frame_id=frame))
        sent[0] += 1
    node.create_subscription(c.message_class(c.HUB_STATE.type_name), c.HUB_STATE.name,
                             on_hub, c.qos_profile(c.SENSOR, durable=lockstep,
                                                   keep_all=lockstep), raw=True)
    return ctx, node, sent


def _attacked_run(request: RunRequest, **intruder: object) -> tuple[object, int]:
    """``request`` run on a domain of its own with :func:`_intruder` publishing all
    through it: the result and how many commands the intruder sent."""
    import threading

    lease = allocate_domain()
    try:
        ctx, node, sent = _intruder(lease.domain_id, **intruder)
        ex = executor_for(ctx, node)
        stop = threading.Event()
        spinner = threading.Thread(target=lambda: spin_for(ex, stop.is_set, 300),
                                   daemon=True)
        spinner.start()
        try:
            result = run(dataclasses.replace(request, domain_id=lease.domain_id))
        finally:
            stop.set()
            spinner.join(timeout=30)
            node.destroy_node()
            ctx.try_shutdown()
    finally:
        lease.release()
    return result, sent[0]


def _messages(bag: str) -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = {}
    for topic, _, _, data in iter_raw(Path(bag)):
        out.setdefault(topic, []).append(data)
    return out


@pytest.mark.timeout(300)
def test_a_foreign_commander_is_refused_and_the_bag_equals_a_clean_runs(tmp_path: Path
                                                                       ) -> None:
    """Lockstep, separate processes: a foreign node publishes torque commands with the
    right stamps all through the run. The plant refuses them (counted, logged with the
    intruder's name), the recorder leaves them out, and the bag equals a clean run's bit
    for bit."""
    sc = load_scenario("pd")
    clean = run(RunRequest(sc, PAPER_YAML, tmp_path / "clean", duration_s=2.0))
    assert clean.status == 0, clean.reason
    attacked, sent = _attacked_run(RunRequest(sc, PAPER_YAML, tmp_path / "attacked",
                                              duration_s=2.0))
    assert attacked.status == 0, attacked.reason
    assert sent > 1000
    # counted as they are handled: those still queued when the last sample is stepped
    # are not (measured: 1736 and 1999 of 2000; fewer on a loaded machine)
    refused = attacked.rejected.get("torque (not authorized)", 0)
    assert 0 < refused <= sent, attacked.rejected
    a, b = _messages(clean.bag), _messages(attacked.bag)
    assert set(a) == set(b)
    for topic in set(a) - {c.DIAGNOSTICS.name}:   # the nodes' health differs, by design
        assert a[topic] == b[topic], topic
    log = (Path(attacked.bag) / "logs" / "plant_node.log").read_text()
    assert "not authorized" in log and "/intruder" in log
    # the recorder's closing line counts the commands it left out, in the attacked run only
    closing = {name: re.findall(r"closed .* with \{.*\}(?:; (\d+) unsigned commands not "
                                r"recorded)?$", (Path(bag) / "logs" / "recorder_node.log")
                                .read_text(), re.M)
               for name, bag in (("clean", clean.bag), ("attacked", attacked.bag))}
    assert closing["clean"] == [""], closing
    assert len(closing["attacked"]) == 1 and 0 < int(closing["attacked"][0]) <= sent, closing
    # /diagnostics says so, in the attacked run only (one report at t = 1 s of each run)
    plant = {name: [r for r in read_run(Path(bag)).diagnostics if r.node == "plant_node"]
             for name, bag in (("clean", clean.bag), ("attacked", attacked.bag))}
    assert [r.t for r in plant["clean"]] == [r.t for r in plant["attacked"]] == [1.0]
    clean_1, attacked_1 = plant["clean"][0], plant["attacked"][0]
    assert clean_1.level == 0 and clean_1.values["rejected_inputs"] == "0"
    assert attacked_1.level == 1 and "inputs rejected" in attacked_1.message
    assert 0 < int(attacked_1.values["rejected_torque_(not_authorized)"]) <= refused


def _applied(bag: str) -> np.ndarray:
    """The torque the plant applied over each interval (the hub state's effort) [N m]."""
    hub = read_run(Path(bag)).series[c.HUB_STATE.name]
    return hub.get("hub/effort")


@pytest.mark.timeout(300)
def test_allowed_commanders_names_a_users_own_controller(tmp_path: Path) -> None:
    """A node holding the run's key, signing under its own name 'my_controller', with a
    torque of 3.25 N m on every sample: refused by default (logged with its name, the
    bag as a clean run's), accepted when the run allows it (--allow-commander)."""
    sc = load_scenario("pd")
    key = new_key_file(tmp_path / "run.key")
    from flexarm_ros.ros.authority import load_key

    mine = {"key": load_key(key), "name": "my_controller", "torque": 3.25}
    clean = run(RunRequest(sc, PAPER_YAML, tmp_path / "clean", duration_s=1.0,
                           command_key=key))
    assert clean.status == 0, clean.reason
    refused, sent = _attacked_run(RunRequest(sc, PAPER_YAML, tmp_path / "refused",
                                             duration_s=1.0, command_key=key), **mine)
    assert refused.status == 0 and sent > 500, refused.reason
    assert 0 < refused.rejected.get("torque (not authorized)", 0) <= sent, refused.rejected
    a, b = _messages(clean.bag), _messages(refused.bag)
    assert all(a[t] == b[t] for t in set(a) - {c.DIAGNOSTICS.name}) and set(a) == set(b)
    log = (Path(refused.bag) / "logs" / "plant_node.log").read_text()
    assert "signed by my_controller, which is not in allowed_commanders" in log, log
    allowed, sent = _attacked_run(RunRequest(sc, PAPER_YAML, tmp_path / "allowed",
                                             duration_s=1.0, command_key=key,
                                             also_allowed=("my_controller",)), **mine)
    assert allowed.status == 0 and sent > 500, allowed.reason
    assert "torque (not authorized)" not in allowed.rejected, allowed.rejected
    # the recorder keeps every authorized command: my_controller's 3.25 N m are in the
    # bag now (the PD's torque is never exactly that), and none were before. Which of two
    # commanders' commands for a sample the plant steps on is a race (measured: 1 and 12
    # of 2000 samples applied my_controller's), so the applied torque is not asserted.
    assert _commanded(allowed.bag).count(3.25) >= 0.9 * sent
    assert _commanded(refused.bag).count(3.25) == 0 == _commanded(clean.bag).count(3.25)
    print("samples applying 3.25 N m:", int(np.count_nonzero(_applied(allowed.bag) == 3.25)))


def _commanded(bag: str) -> list[float]:
    """The torque commands [N m] the recorder kept (the authorized ones)."""
    return [decode_joint_state(d).effort[0] for d in _messages(bag)[c.TORQUE_COMMAND.name]]


@pytest.mark.timeout(300)
def test_estop_at_holds_the_inputs_at_zero_and_the_run_says_so(tmp_path: Path) -> None:
    res = subprocess.run([sys.executable, "-m", "flexarm_ros", "run", "pd_appf",
                          "--duration", "3", "--estop-at", "1.0", "--bag-dir", str(tmp_path),
                          "--json"], capture_output=True, text=True, timeout=240, cwd=REPO)
    assert res.returncode == 1, res.stderr
    import json

    r = json.loads(res.stdout)
    assert "e-stop at t = 1.000 s" in r["reason"] and r["estop_at_s"] == pytest.approx(1.0)
    data = read_run(Path(r["bag"]))
    hub = data.series[c.HUB_STATE.name]
    assert hub.t.size == 3000                                    # the bag is complete
    t = hub.t - hub.t[0]
    applied = hub.get(f"{c.HUB_JOINT}/effort")
    assert np.all(applied[t > 1.0 + 1e-6] == 0.0) and np.any(applied[t < 1.0] != 0.0)
    act = data.series[c.ACTUATOR_COMMAND.name]
    assert np.all(act.get(f"{c.PZT_ACTUATOR}/effort")[act.t - hub.t[0] > 1.0 + 1e-6] == 0.0)
    estop = [decode for topic, _, _, decode in iter_raw(Path(r["bag"]), {c.ESTOP.name})]
    assert len(estop) >= 1                                        # recorded
    # the estimator pauses while the e-stop holds: its estimates stay as they were (the
    # flag of this run would rise at 1.157 s without the e-stop), no adaptation on the
    # held samples
    est = data.series[c.ESTIMATES.name]
    after = est.t - hub.t[0] > 1.0 + 0.01
    for key in ("mode_1/position", "mode_2/position", f"{c.CONVERGED_ENTRY}/position"):
        values = est.get(key)[after]
        assert values.size > 100 and np.all(values == values[0]), key
    sensor = data.series[c.PZT_SENSOR_TOPIC.name].get(f"{c.PZT_SENSOR}/effort")
    assert np.abs(sensor[t > 2.0]).max() > 1e-3                  # the beam rings down alone


@pytest.mark.timeout(300)
def test_travel_limits_through_the_graph(tmp_path: Path) -> None:
    cfg = tmp_path / "limited.yaml"
    cfg.write_text(f"base: {PAPER_YAML}\nplant: {{hub_limits_rad: [-0.2, 0.3]}}\n")
    r = run(RunRequest(load_scenario("pd"), cfg, tmp_path, duration_s=4.0, in_process=True))
    assert r.status == 0, r.reason
    hub = read_run(Path(r.bag)).series[c.HUB_STATE.name]
    assert hub.get(f"{c.HUB_JOINT}/position").max() <= 0.3
    assert r.limit_hits > 100


def _with_stale_plant(request: RunRequest, after_s: float | None = None):
    """``request`` run on a domain of its own where a node ``stale_plant`` offers the hub
    state (from before the run, or ``after_s`` into it): the result."""
    import threading

    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    lease = allocate_domain()
    ctx = Context()
    made: list = []

    def stale() -> None:
        node = Node("stale_plant", context=ctx)
        node.create_publisher(c.message_class(c.HUB_STATE.type_name), c.HUB_STATE.name,
                              c.qos_profile(c.SENSOR, durable=True, keep_all=True))
        made.append(node)

    try:
        rclpy.init(context=ctx, domain_id=lease.domain_id)
        later = None
        if after_s is None:
            stale()
        else:
            later = threading.Timer(after_s, stale)
            later.start()
        result = run(dataclasses.replace(request, domain_id=lease.domain_id))
        if later is not None:
            later.cancel()
            later.join(timeout=10)
    finally:
        for node in made:
            node.destroy_node()
        ctx.try_shutdown()
        lease.release()
    return result, bool(made)


def _names_in(reason: str) -> list[str]:
    assert (f"{c.HUB_STATE.name} has 2 publishers on this run's ROS domain, where the "
            "run's graph has 1 (") in reason, reason
    assert len(reason.splitlines()) == 1
    return reason.split("graph has 1 (", 1)[1].split(")", 1)[0].split(", ")


@pytest.mark.timeout(300)
@pytest.mark.parametrize("in_process", [True, False], ids=["in_process", "processes"])
def test_another_plant_on_the_runs_domain_is_refused_by_name(tmp_path: Path,
                                                             in_process: bool) -> None:
    """A node that offers the hub state on the run's domain (a stale plant, another
    graph, a replay): the run does not go on, and says which node, instead of letting
    its controllers answer that node's samples (in lockstep the plant then waited in
    vain for its own step 0's torque, and said only that). Found at the graph's start,
    or (in process, where the graph is complete before another participant may be
    discovered) within the run's first seconds."""
    result, _ = _with_stale_plant(RunRequest(load_scenario("pd"), PAPER_YAML,
                                             tmp_path / "r", duration_s=30.0,
                                             in_process=in_process))
    assert result.status != 0
    assert _names_in(result.reason) == ["/plant_node", "/stale_plant"]


@pytest.mark.timeout(300)
def test_another_plant_that_comes_during_the_run_ends_it(tmp_path: Path) -> None:
    """The same node appearing 1.5 s into a running graph ends the run, naming it. The
    run is long (900 s simulated, minutes in process) so that it cannot end before the
    intruder is discovered on a loaded machine (a 60 s run once did, in make test); it
    ends within seconds of that."""
    result, came = _with_stale_plant(RunRequest(load_scenario("pd"), PAPER_YAML,
                                                tmp_path / "r", duration_s=900.0,
                                                in_process=True), after_s=1.5)
    assert came and result.status != 0, result.reason
    assert "/stale_plant" in _names_in(result.reason)


@pytest.mark.timeout(300)
def test_a_run_alone_on_its_domain_passes_the_other_plant_check(tmp_path: Path) -> None:
    """The check counts the graph's own publishers right: a run with a subscriber of
    every plant topic on its domain (a user's monitor, which publishes nothing) runs."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    lease = allocate_domain()
    ctx = Context()
    try:
        rclpy.init(context=ctx, domain_id=lease.domain_id)
        monitor = Node("monitor", context=ctx)
        for t in (c.HUB_STATE, c.PZT_SENSOR_TOPIC):
            monitor.create_subscription(c.message_class(t.type_name), t.name,
                                        lambda _: None, c.qos_profile(c.SENSOR), raw=True)
        result = run(RunRequest(load_scenario("pd"), PAPER_YAML, tmp_path / "r",
                                duration_s=0.5, in_process=True, domain_id=lease.domain_id))
        monitor.destroy_node()
    finally:
        ctx.try_shutdown()
        lease.release()
    assert result.status == 0, result.reason
