"""Start anywhere: ``rls_node`` started on a stream already running converges correctly on
the excitation it sees, or does not flag.

The graph runs in realtime, every node its own process (as ``ros2 run`` starts them), and
rls_node's process is started late on purpose: before a slew (it must converge on it), or
in the middle of one (it must not flag wrongly; it waits). In lockstep its
``start_after_s`` gives the same late start deterministically, equal to the loop's.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO
from rosutil import executor_for, ros_context, spin_for

from flexarm_ros.model.modal import modes_of
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.cdr import decode_joint_state
from flexarm_ros.runs.closed_loop import run_closed_loop
from flexarm_ros.runs.graph import compose
from flexarm_ros.runs.orchestrator import run
from flexarm_ros.runs.processes import child_env
from flexarm_ros.runs.request import RunRequest
from flexarm_ros.runs.scenarios import Scenario, load_scenario

RIG = REPO / "config" / "rig.yaml"


def _config(tmp_path: Path, slew_at_s: float) -> Path:
    path = tmp_path / "late.yaml"
    path.write_text(f"base: {RIG}\nreference: {{start_s: {slew_at_s}}}\n")
    return path


def _late_graph(tmp_path: Path, slew_at_s: float, late_s: float, duration_s: float
                ) -> tuple[list[tuple[float, tuple[float, ...], bool]], np.ndarray, str]:
    """Run the realtime graph with rls_node started ``late_s`` after the plant; the
    estimates it published (plant time [s], frequencies, flag), the model's truth, and
    what rls_node logged."""
    from flexarm_ros.model.config import load_model_config

    config = _config(tmp_path, slew_at_s)
    nodes = compose(config, tmp_path / "bag", True, duration_s, 500.0, True,
                    tmp_path / "summary.json")
    nodes = [dataclasses.replace(n, params={**n.params, "autostart": True})
             if n.name == "plant_node" else n for n in nodes if n.name != "recorder_node"]
    got: list[tuple[float, tuple[float, ...], bool]] = []
    with ros_context() as (ctx, domain):
        env = child_env(domain)
        from rclpy.node import Node

        node = Node("late_start_test", context=ctx)
        first: list[int] = []

        def on_hub(data: bytes) -> None:
            if not first:
                first.append(decode_joint_state(data).ns)

        def on_est(data: bytes) -> None:
            m = decode_joint_state(data)
            t = (m.ns - first[0]) * 1e-9 if first else 0.0
            got.append((t, tuple(m.position[:-1]), m.position[-1] >= 0.5))

        node.create_subscription(c.message_class(c.HUB_STATE.type_name), c.HUB_STATE.name,
                                 on_hub, c.qos_profile(c.HUB_STATE.qos), raw=True)
        node.create_subscription(c.message_class(c.ESTIMATES.type_name), c.ESTIMATES.name,
                                 on_est, c.qos_profile(c.ESTIMATES.qos), raw=True)
        ex = executor_for(ctx, node)
        procs: dict[str, subprocess.Popen] = {}
        try:
            for n in [n for n in nodes if n.name not in ("rls_node", "plant_node")]:
                procs[n.name] = subprocess.Popen([sys.executable, "-m", n.module,
                                                  *n.ros_args()], env=env,
                                                 stdout=subprocess.DEVNULL,
                                                 stderr=subprocess.DEVNULL)
            time.sleep(2.0)                     # the controllers up, then the plant
            plant = next(n for n in nodes if n.name == "plant_node")
            procs["plant_node"] = subprocess.Popen(
                [sys.executable, "-m", plant.module, *plant.ros_args()], env=env,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            assert spin_for(ex, lambda: bool(first), 60.0), "the plant never started"
            spin_for(ex, lambda: False, late_s)  # the stream runs without an estimator
            rls = next(n for n in nodes if n.name == "rls_node")
            procs["rls_node"] = subprocess.Popen([sys.executable, "-m", rls.module,
                                                  *rls.ros_args()], env=env,
                                                 stdout=subprocess.DEVNULL,
                                                 stderr=subprocess.PIPE)
            spin_for(ex, lambda: procs["plant_node"].poll() is not None, duration_s + 60)
            spin_for(ex, lambda: False, 0.5)
        finally:
            for p in procs.values():
                if p.poll() is None:
                    p.send_signal(2)
            for p in procs.values():
                try:
                    p.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    p.kill()
            node.destroy_node()
    log = procs["rls_node"].stderr.read().decode() if "rls_node" in procs else ""
    truth = modes_of(load_model_config(config)).frequencies_hz[:2]
    return got, truth, log


@pytest.mark.realtime
@pytest.mark.timeout(300)
def test_rls_node_started_before_a_slew_converges_on_it(tmp_path: Path) -> None:
    """The plant idles at 0 rad, rls_node starts 1 s into the stream, the slew comes at
    6 s of plant time: the flag rises on it, with both modes within 1 %."""
    # 16 s: in the graph the flag comes 1.6-2.9 s after the slew in most runs, but
    # later in a few (10.2, 10.6 and 11.0 s in 42 runs on 2026-12-21, and after 12 s,
    # the run's end then, in one of 13 more), with the estimates right; the ROS-free
    # loop flags at 8.07-8.40 s for every start from 1.0 to 5.5 s
    got, truth, log = _late_graph(tmp_path, slew_at_s=6.0, late_s=1.0, duration_s=16.0)
    assert got, "rls_node published nothing"
    assert got[0][0] > 0.5                               # it did join late
    if got[0][0] > 5.5:
        # A loaded machine can take this long to start a process. Joined this close to
        # the slew (or on it, under way), waiting is a right answer and so is a flag on
        # right estimates, as the next test checks; a flag on wrong ones never is.
        for t, freqs, up in got:
            if up:
                np.testing.assert_allclose(freqs, truth, rtol=1e-2,
                                           err_msg=f"joined at {got[0][0]:.2f} s, flag at {t}")
        pytest.skip(f"rls_node took until {got[0][0]:.2f} s to join: not before the slew")
    flags = [(t, f) for t, f, up in got if up]
    if not flags and "samples missed" in log:
        # A stalled node lost samples; its filters restarted after the gap, and with the
        # slew over no record could converge: not flagging is the right answer then.
        # (The other "no flag", in 2 of 12 runs and a fresh make test on 2026-12-21 with
        # nothing missed, was the estimator refining its model of the pre-slew noise:
        # controllers/srivc.py's WARM_START_FIT, and tests/test_estimation.py.)
        pytest.skip(f"rls_node lost samples and waited, as it must: {log[-600:]}")
    assert flags, (f"no flag; joined at {got[0][0]:.2f} s; last estimates {got[-1]}; "
                   f"rls_node said: {log[-1500:]}")
    t, freqs = flags[0]
    print(f"joined at {got[0][0]:.2f} s, flag at {t:.3f} s: {freqs} Hz, model {truth}")
    assert t > 6.0
    np.testing.assert_allclose(freqs, truth, rtol=1e-2)


@pytest.mark.realtime
@pytest.mark.timeout(300)
def test_rls_node_started_mid_slew_never_flags_wrong(tmp_path: Path) -> None:
    """rls_node starts 1.2 s into a slew already under way: its record cannot start from
    rest, so it waits; any flag it raises is within 1 %."""
    got, truth, _log = _late_graph(tmp_path, slew_at_s=0.0, late_s=1.2, duration_s=8.0)
    assert got and got[0][0] > 0.7
    up_at = next((t for t, _, up in got if up), None)
    print(f"joined at {got[0][0]:.2f} s, flag {up_at}, last {got[-1][1]} Hz, model {truth}")
    for t, freqs, up in got:
        if up:
            np.testing.assert_allclose(freqs, truth, rtol=1e-2, err_msg=f"flag at {t}")


@pytest.mark.timeout(300)
def test_start_after_s_in_lockstep_equals_the_loops_late_start(tmp_path: Path) -> None:
    """Lockstep, rls_node ignoring the first 2 s (``start_after_s``) of a slew at 3 s:
    its flag time and estimates are the loop's with ``estimator_start_s`` 2 s."""
    config = _config(tmp_path, 3.0)
    sc = Scenario("late", "late estimator", 7.0, True, {}, config)
    r = run(RunRequest(sc, config, tmp_path / "bags", estimator_start_s=2.0))
    assert r.status == 0, r.reason
    h = run_closed_loop(load_scenario("pd_appf").config(config), 7.0, True,
                        estimator_start_s=2.0)
    assert h.flag_time_s is not None and r.flag_time_s == pytest.approx(h.flag_time_s,
                                                                        abs=1e-9)
    np.testing.assert_allclose(r.estimates_hz, h.final_estimates_hz, rtol=1e-12)
