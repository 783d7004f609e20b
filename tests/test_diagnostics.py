"""/diagnostics: every node's health, once a second of its own time, in the bag.

Truths: the run's own per-sample topics (the estimates' flag sample, the plant's sample
count) read back by rosbags, an independent reader of the bag, and the levels
diagnostic_msgs defines.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from rclpy.node import Node
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from rosutil import executor_for, ros_context, spin_for

from flexarm_ros.model.paths import default_config
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.diagnostics import Diagnostics, Health, input_health
from flexarm_ros.ros.inputs import RejectionLog
from flexarm_ros.runs.orchestrator import RunRequest, run
from flexarm_ros.runs.scenarios import load_scenario

NODES = {"plant_node", "shaper_node", "pd_node", "rls_node", "ppf_node", "recorder_node"}


def test_the_level_is_the_worst_of_what_is_said() -> None:
    assert (Health().level, Health().message) == (0, "ok")
    assert (Health(warnings=["w"]).level, Health(warnings=["w"]).message) == (1, "w")
    h = Health(warnings=["w"], errors=["e"])
    assert (h.level, h.message) == (2, "e; w")


def test_rejections_warn_only_while_they_grow() -> None:
    class _Logger:
        def warning(self, _: str) -> None:
            pass

    log, last = RejectionLog(_Logger()), {}
    assert input_health(log, False, last).level == 0
    log.reject("hub state", "NaN")
    log.reject("hub state", "NaN")
    h = input_health(log, False, last)
    assert (h.level, h.values["rejected_inputs"], h.values["rejected_hub_state"]) == (1, 2, 2)
    assert "2 inputs rejected since the last report" in h.message
    assert input_health(log, False, last).level == 0       # none new
    assert input_health(log, True, last).message == "e-stop engaged"


@pytest.mark.timeout(60)
def test_in_lockstep_a_report_goes_out_at_each_whole_second_of_the_stamps() -> None:
    from diagnostic_msgs.msg import DiagnosticArray

    with ros_context() as (ctx, _):
        node = Node("probe", context=ctx)
        got: list[DiagnosticArray] = []
        node.create_subscription(DiagnosticArray, c.DIAGNOSTICS.name, got.append,
                                 c.qos_profile(c.SENSOR))
        diag = Diagnostics(node, lambda last: Health({"k": 7}), lockstep=True)
        assert diag.timer is None
        ex = executor_for(ctx, node)
        assert spin_for(ex, lambda: diag.pub.get_subscription_count() > 0, 20)
        for k in range(0, 3500, 2):             # 500 Hz stamps, 0 to 3.498 s
            diag.count(k * 1_000_000)
        assert spin_for(ex, lambda: len(got) >= 3, 20)
        spin_for(ex, lambda: False, 0.3)
        stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in got]
        assert stamps == [1.0, 2.0, 3.0]
        status = got[0].status[0]
        assert (status.name, status.level, status.message) == ("probe", b"\x00", "ok")
        assert {kv.key: kv.value for kv in status.values}["k"] == "7"
        node.destroy_node()


@pytest.mark.timeout(300)
def test_every_node_reports_in_the_bag(tmp_path: Path) -> None:
    r = run(RunRequest(load_scenario("zv_p50_is_appf"), default_config(), tmp_path,
                       duration_s=3.0, grouped=True))
    assert r.status == 0, r.reason
    reports: dict[str, list[tuple[float, int, dict[str, str]]]] = {}
    flag_t = None
    with AnyReader([Path(r.bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as rd:
        for conn, _, raw in rd.messages():
            if conn.topic == c.ESTIMATES.name and flag_t is None:
                m = rd.deserialize(raw, conn.msgtype)
                if m.position[m.name.index(c.CONVERGED_ENTRY)] == 1.0:
                    flag_t = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
            if conn.topic != c.DIAGNOSTICS.name:
                continue
            assert conn.msgtype == "diagnostic_msgs/msg/DiagnosticArray"
            msg = rd.deserialize(raw, conn.msgtype)
            t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            for s in msg.status:
                reports.setdefault(s.name, []).append(
                    (t, int(s.level), {kv.key: kv.value for kv in s.values}))
    assert NODES <= set(reports), sorted(reports)
    assert flag_t is not None and 1.0 < flag_t < 2.0
    for name in NODES - {"recorder_node"}:      # one per simulated second of samples
        assert [t for t, _, _ in reports[name]][:2] == [1.0, 2.0], name
        assert all(level == 0 for _, level, _ in reports[name]), name
        assert float(reports[name][0][2]["rate_hz"]) > 0
    plant = {t: v for t, _, v in reports["plant_node"]}
    assert plant[1.0]["steps"] == "1000" and plant[2.0]["steps"] == "2000"
    rls = {t: v for t, _, v in reports["rls_node"]}
    assert rls[1.0]["state"] == "estimating" and rls[2.0]["state"] == "converged"
    ppf = {t: v for t, _, v in reports["ppf_node"]}
    assert ppf[1.0]["active"] == "false" and ppf[2.0]["active"] == "true"
    assert 0 < float(ppf[1.0]["eq52_margin"]) < 1
    recorder = reports["recorder_node"]
    assert all(0 <= t <= 3.0 for t, _, _ in recorder)        # logged in simulated time
    written = [int(v["messages"]) for _, _, v in recorder]
    assert written == sorted(written) and written[-1] > 0
