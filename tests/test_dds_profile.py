"""The project's Fast DDS profiles: what they set, and when they are left out.

The files are read with xml.etree (not Fast DDS); that Fast DDS applies them is shown
by a process that makes a participant with the profile and fails on a bad one.
"""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from flexarm_ros.ros.dds_profile import GRAPH, REPLAY, VARIABLE, use_profile

NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def _seconds(node: ET.Element | None) -> float:
    assert node is not None
    return float(node.findtext("f:sec", "0", NS)) + float(node.findtext("f:nanosec", "0",
                                                                           NS)) * 1e-9


@pytest.mark.parametrize("path, heartbeat_s", [(GRAPH, 0.05), (REPLAY, 0.001)])
def test_the_profiles_set_the_announcement_and_the_heartbeat(path: Path, heartbeat_s: float
                                                              ) -> None:
    root = ET.parse(path).getroot()
    participant = root.find("f:participant[@is_default_profile='true']", NS)
    writer = root.find("f:data_writer[@is_default_profile='true']", NS)
    assert participant is not None and writer is not None
    lease = participant.find("f:rtps/f:builtin/f:discovery_config/f:leaseAnnouncement", NS)
    assert _seconds(lease) == pytest.approx(0.25)       # the default is 3 s
    assert _seconds(writer.find("f:times/f:heartbeatPeriod", NS)) == pytest.approx(heartbeat_s)


def test_a_users_profile_or_another_rmw_is_left_alone(tmp_path: Path) -> None:
    env: dict[str, str] = {}
    assert use_profile(env=env) and env[VARIABLE] == str(GRAPH)
    assert use_profile(REPLAY, env) and env[VARIABLE] == str(REPLAY)    # ours: replaced
    mine = {VARIABLE: str(tmp_path / "mine.xml")}
    assert not use_profile(env=mine) and mine[VARIABLE] == str(tmp_path / "mine.xml")
    other = {"FASTDDS_DEFAULT_PROFILES_FILE": "x.xml"}
    assert not use_profile(env=other) and VARIABLE not in other
    cyclone = {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}
    assert not use_profile(env=cyclone) and VARIABLE not in cyclone


SCRIPT = """
import rclpy, sys
from flexarm_ros.ros.dds_profile import use_profile
use_profile()
rclpy.init()
node = rclpy.create_node("profile_probe")
print("made", node.get_name())
node.destroy_node()
rclpy.shutdown()
"""


@pytest.mark.timeout(120)
def test_fast_dds_reads_the_graph_profile(tmp_path: Path) -> None:
    """A participant is made with the profile and Fast DDS's XML parser says nothing; a
    broken copy of it is reported by that parser (so the variable is what it reads)."""
    env = {k: v for k, v in os.environ.items() if k != VARIABLE}
    env |= {"ROS_DOMAIN_ID": "231", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    ok = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                        text=True, timeout=100)
    assert ok.returncode == 0 and "made profile_probe" in ok.stdout, ok.stderr
    assert "XMLPARSER" not in ok.stdout + ok.stderr, ok.stdout + ok.stderr
    broken = tmp_path / "broken.xml"
    broken.write_text(GRAPH.read_text().replace("<nanosec>250000000</nanosec>",
                                                "<nanosec>oops</nanosec>"))
    bad = subprocess.run([sys.executable, "-c", SCRIPT.replace(
        "use_profile()", "")], env={**env, VARIABLE: str(broken)}, capture_output=True,
        text=True, timeout=100)
    said = bad.stdout + bad.stderr           # Fast DDS logs to stdout
    assert "XMLPARSER" in said and f"Error parsing '{broken}'" in said, said
