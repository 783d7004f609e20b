"""The hardware path end to end, against ``examples/two_mode_driver.py`` (a driver written
from the contract, with a beam of its own: 2.3 and 13.5 Hz, not the FE model's): the
identify scenario through the unchanged graph, ``flexarm identify`` on its bag, and a
PPF designed from the identified file alone that damps the driver's beam far below PD.
The run summaries say what the graph measured of the driver, and "unknown" for what only
the driver knows."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from conftest import REPO, log_tails

from flexarm_ros.bag.reader import read_run
from flexarm_ros.runs.domains import allocate_domain

sys.path.insert(0, str(REPO / "examples"))
from two_mode_beam import TwoModePlant

pytestmark = pytest.mark.realtime   # make test runs it alone, after the rest

DRIVER = REPO / "examples" / "two_mode_driver.py"
FREQS = (2.3, 13.5)
RATE = 200.0


@contextmanager
def domain_env() -> Iterator[dict[str, str]]:
    lease = allocate_domain()
    try:
        yield {**os.environ, "ROS_DOMAIN_ID": str(lease.domain_id),
               "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    finally:
        lease.release()


@contextmanager
def driver(env: dict[str, str], *params: str) -> Iterator[subprocess.Popen]:
    args = [a for p in (f"rate_hz:={RATE}", *params) for a in ("-p", p)]
    proc = subprocess.Popen([sys.executable, str(DRIVER), "--ros-args", *args], env=env,
                            stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        yield proc
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def flexarm(env: dict[str, str], *args: str, timeout: float = 300) -> dict:
    res = subprocess.run([sys.executable, "-m", "flexarm_ros", *args, "--json"], env=env,
                         capture_output=True, text=True, timeout=timeout, cwd=REPO)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    return json.loads(res.stdout)


def residual_v(bag: str) -> float:
    """RMS of the sensor voltage over the last 5 s, from the bag (measured: the driver
    has no true signal to give)."""
    run = read_run(Path(bag))
    s = run.series["/flexarm/pzt/sensor"]
    y = s.get("pzt_sensor/effort")
    return float(np.sqrt(np.mean(y[s.t >= s.t[-1] - 5.0] ** 2)))


@pytest.mark.timeout(900)
def test_identify_a_foreign_driver_and_damp_it_with_the_identified_ppf(tmp_path: Path
                                                                        ) -> None:
    truth = TwoModePlant(1 / RATE, list(FREQS), [0.006, 0.015], 1, 0.0).static_gains
    with domain_env() as env:
        with driver(env):
            ident = flexarm(env, "run", "identify", "--realtime", "--rate", str(RATE),
                            "--external-plant", "--duration", "30", "--config",
                            str(REPO / "config" / "rig.yaml"), "--bag-dir", str(tmp_path))
        # What the graph measured, and what only the driver knows.
        assert ident["driver"] == "external" and ident["rejected"] == "unknown"
        assert ident["step_us"] == "unknown"
        assert ident["sim_time_s"] == pytest.approx(30.0, abs=0.5)   # what was recorded
        # the driver's samples: never more than those stamped in 30 s (the recorder's
        # window; 6063 before it, with the other nodes' starts and ~/finish late); a
        # loaded 2-core machine's driver falls behind its clock (14237 of 15000 measured
        # in CI), so no lower bound but half: how far behind is the machine's figure
        assert 0.5 * 30.0 * RATE <= ident["steps"] <= 30.0 * RATE + 1
        assert isinstance(ident["deadline_misses"], int)
        late = ident["command_lateness_ms"]
        assert 0 <= late["median"] <= late["p99"] <= late["max"]
        assert isinstance(ident["stamp_gaps"], int)
        # the bag begins before the chirp (the fit takes its record as starting from rest)
        applied = read_run(Path(ident["bag"])).series["/flexarm/pzt/sensor"].get(
            "pzt_actuator/effort")
        assert applied[0] == 0.0, f"the bag began with {applied[0]:+.3f} V applied"
        modal = tmp_path / "modal.yaml"
        fit = flexarm(env, "identify", ident["bag"], "--out", str(modal))
        print("identified", [(m["frequency_hz"], m["static_gain_vv"]) for m in fit["modes"]],
              "truth", FREQS, truth)
        for m, f, g in zip(fit["modes"], FREQS, truth, strict=True):
            assert m["frequency_hz"] == pytest.approx(f, rel=1e-2)
            # within 1 %, or within 3 of the fit's own standard deviations where the
            # noise allows no better (13.5 Hz: sigma 0.8 % at 5 mV noise over 30 s)
            sigma = m["static_gain_sigma_vv"] / g
            print(f"gain {m['static_gain_vv'] / g - 1:+.2%} (sigma {sigma:.2%})")
            assert abs(m["static_gain_vv"] / g - 1) <= max(0.01, 3 * sigma)
        text = yaml.safe_load(modal.read_text())
        assert Path(text["base"]) == (REPO / "config" / "rig.yaml").resolve()
        runs = {}
        for scenario, config in (("pd", REPO / "config" / "rig.yaml"), ("pd_appf", modal)):
            with driver(env):                       # a fresh beam at rest each time
                runs[scenario] = flexarm(env, "run", scenario, "--realtime", "--rate",
                                         str(RATE), "--external-plant", "--duration", "20",
                                         "--config", str(config), "--bag-dir",
                                         str(tmp_path))
    pd, appf = residual_v(runs["pd"]["bag"]), residual_v(runs["pd_appf"]["bag"])
    flag = runs["pd_appf"]["flag_time_s"]
    print(f"residual over the last 5 s: PD {pd * 1e3:.2f} mV, PPF {appf * 1e3:.2f} mV; "
          f"flag {flag}, estimates {runs['pd_appf']['estimates_hz']}, lateness "
          f"{runs['pd_appf']['command_lateness_ms']}, steps {runs['pd_appf']['steps']}")
    logs = log_tails(runs["pd_appf"]["bag"])      # what the nodes said, if it fails
    # the run began once each node heard the driver: the estimator's first answer is
    # to one of the bag's first samples (it matched 0.5 s late once, and flagged nothing)
    series = read_run(Path(runs["pd_appf"]["bag"])).series
    first_hub, first_estimate = series["/flexarm/hub/state"].t[0], series[
        "/flexarm/rls/estimates"].t[0]
    assert first_estimate - first_hub <= 10 / RATE, (first_hub, first_estimate)
    assert appf * 10 <= pd, logs
    assert flag is not None and 0.0 < flag <= 15.0, logs    # counted from the slew's start
    np.testing.assert_allclose(runs["pd_appf"]["estimates_hz"], FREQS, rtol=1e-2,
                               err_msg=logs)


@pytest.mark.timeout(120)
def test_waiting_for_a_driver_says_so_once_a_second(tmp_path: Path) -> None:
    with domain_env() as env:
        proc = subprocess.Popen([sys.executable, "-m", "flexarm_ros", "run", "pd",
                                 "--realtime", "--external-plant", "--duration", "5",
                                 "--bag-dir", str(tmp_path)], env=env, cwd=REPO,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        lines: list[str] = []
        start = time.monotonic()
        try:
            assert proc.stderr is not None
            while len(lines) < 3 and time.monotonic() - start < 60:
                line = proc.stderr.readline()
                if "waiting for a driver" in line:
                    lines.append(line)
        finally:
            proc.send_signal(signal.SIGINT)
            _, rest = proc.communicate(timeout=60)
    assert len(lines) == 3, rest
    domain = env["ROS_DOMAIN_ID"]
    assert all(f"ROS_DOMAIN_ID={domain}" in x and "/flexarm/hub/state" in x for x in lines)
    seconds = [int(x.split(":")[1].split()[0]) for x in lines]
    assert seconds == sorted(seconds) and len(set(seconds)) == 3
    assert "Traceback" not in rest and math.isfinite(proc.returncode)


FOREIGN_NM = 17.125
"""The intruder's torque [N m]: the graph's PD never commands exactly that."""


@contextmanager
def intruding(env: dict[str, str], **kwargs: object) -> Iterator[list[int]]:
    """:func:`test_safety._intruder` on the run's domain, spun in a thread, for the
    block; yields [commands sent]."""
    import threading

    from rosutil import executor_for, spin_for
    from test_safety import _intruder

    ctx, node, sent = _intruder(int(env["ROS_DOMAIN_ID"]), torque=FOREIGN_NM,
                                lockstep=False, **kwargs)
    ex = executor_for(ctx, node)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: spin_for(ex, stop.is_set, 300), daemon=True)
    spinner.start()
    try:
        yield sent
    finally:
        stop.set()
        spinner.join(timeout=30)
        node.destroy_node()
        ctx.try_shutdown()


def applied_torques(bag: str) -> np.ndarray:
    """The torque the plant or the driver applied over each interval (the hub state's
    effort) [N m], from the bag."""
    return read_run(Path(bag)).series["/flexarm/hub/state"].get("hub/effort")


@pytest.mark.timeout(300)
def test_realtime_plant_and_the_example_driver_refuse_a_foreign_commander(tmp_path: Path
                                                                          ) -> None:
    """Realtime, a foreign node answering every hub sample with 17.125 N m: the plant
    (unsigned intruder) and the example driver given the run's key (an intruder holding
    the key, signing as 'intruder', not an allowed commander) apply none of it, and the
    graph's PD still drives the hub."""
    from flexarm_ros.ros.authority import load_key, new_key_file
    from flexarm_ros.runs.orchestrator import run
    from flexarm_ros.runs.request import RunRequest
    from flexarm_ros.runs.scenarios import load_scenario

    key = new_key_file(tmp_path / "run.key")
    with domain_env() as env:
        with intruding(env) as sent:       # a run of ours takes the domain it is given
            plant = run(RunRequest(load_scenario("pd"), REPO / "config" / "paper.yaml",
                                   tmp_path, duration_s=5.0, realtime=True, rate_hz=RATE,
                                   domain_id=int(env["ROS_DOMAIN_ID"])))
        assert plant.status == 0 and sent[0] > 100, plant.reason
        assert plant.rejected.get("torque (not authorized)", 0) > 100, plant.rejected
        with driver(env, f"command_key_file:={key}") as proc:
            with intruding(env, key=load_key(key)) as sent:
                ext = flexarm(env, "run", "pd", "--realtime", "--rate", str(RATE),
                              "--external-plant", "--command-key", str(key),
                              "--duration", "5", "--bag-dir", str(tmp_path))
        out = proc.stdout.read() if proc.stdout is not None else ""
    assert sent[0] > 100
    assert "signed by intruder, which is not in allowed_commanders" in out, out
    for bag in (plant.bag, ext["bag"]):
        torque = applied_torques(bag)
        print(bag, "applied", torque.size, "samples, max", float(np.abs(torque).max()))
        assert torque.size > 100 and not np.any(torque == FOREIGN_NM)
        assert np.count_nonzero(torque) > 100          # the graph's PD commands it


@pytest.mark.timeout(300)
def test_the_example_driver_obeys_the_e_stop(tmp_path: Path) -> None:
    """The graph's PD commands a slew; 400 of its commands after the recorder reports on
    /diagnostics that it records (the run has started), a node latches
    /flexarm/estop true: from the next sample on the driver applies zero torque (the
    hub state's effort, in the bag) although the PD goes on commanding (the e-stop's
    arrival at the recorder, plus the skew of two deliveries, marks "from")."""
    import threading

    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rosutil import executor_for, spin_for

    from flexarm_ros.ros import contract as c
    from flexarm_ros.ros.cdr import encode_bool

    with domain_env() as env, driver(env) as proc:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
        node = Node("operator", context=ctx)
        estop = node.create_publisher(c.message_class(c.ESTOP.type_name), c.ESTOP.name,
                                      c.qos_profile(c.LATCHED))
        seen = [0]
        recording = threading.Event()

        def on_command(_: bytes) -> None:    # counted once the recorder records
            seen[0] += recording.is_set()
            if seen[0] == 400:
                estop.publish(encode_bool(True))

        def on_diagnostics(msg: Any) -> None:   # the recorder says when ~/start came
            if any(s.name == "recorder_node" and any(
                    kv.key == "state" and kv.value == "recording" for kv in s.values)
                   for s in msg.status):
                recording.set()
        node.create_subscription(c.message_class(c.TORQUE_COMMAND.type_name),
                                 c.TORQUE_COMMAND.name, on_command,
                                 c.qos_profile(c.SENSOR), raw=True)
        node.create_subscription(c.message_class(c.DIAGNOSTICS.type_name),
                                 c.DIAGNOSTICS.name, on_diagnostics, c.qos_profile(c.SENSOR))
        ex = executor_for(ctx, node)
        stop = threading.Event()
        spinner = threading.Thread(target=lambda: spin_for(ex, stop.is_set, 300),
                                   daemon=True)
        spinner.start()
        try:
            res = flexarm(env, "run", "pd", "--realtime", "--rate", str(RATE),
                          "--external-plant", "--duration", "8", "--bag-dir", str(tmp_path))
        finally:
            stop.set()
            spinner.join(timeout=30)
            node.destroy_node()
            ctx.try_shutdown()
    out = proc.stdout.read() if proc.stdout is not None else ""
    assert seen[0] > 600 and "e-stop engaged" in out, out
    from flexarm_ros.bag.reader import iter_raw
    from flexarm_ros.ros.cdr import decode_bool

    (engaged,) = [ns * 1e-9 for _, _, ns, data in iter_raw(Path(res["bag"]), {c.ESTOP.name})
                  if decode_bool(data)]            # logged on arrival (the system clock)
    hub = read_run(Path(res["bag"])).series[c.HUB_STATE.name]
    torque = hub.get(f"{c.HUB_JOINT}/effort")
    # the recorder and the driver receive the e-stop in their own processes: from the
    # driver's first zero after the e-stop reached the recorder, every torque is zero
    k0 = int(np.argmax((hub.t > engaged) & (torque == 0.0)))
    skew = hub.t[k0] - engaged
    after = np.arange(torque.size) >= k0
    print(f"e-stop reached the recorder at {engaged:.3f}; zero torque from {skew:+.4f} s; "
          f"before: max {np.abs(torque[:k0]).max():.2f} N m; after: "
          f"{np.count_nonzero(torque[after])} of {after.sum()} nonzero")
    assert torque[k0] == 0.0 and skew < 1.0
    assert np.abs(torque[:k0]).max() > 1.0 and after.sum() > 100
    assert np.all(torque[after] == 0.0)
