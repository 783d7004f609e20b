"""The project's Fast DDS profiles: what they set, and when they are left out.

The files are read with xml.etree (not Fast DDS); that Fast DDS applies them is shown
by a process that makes a participant with the profile and fails on a bad one.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from flexarm_ros.ros.dds_profile import (
    BUILTIN_TRANSPORTS,
    GRAPH,
    GRAPH_UDP,
    RANGE,
    REPLAY,
    VARIABLE,
    use_profile,
)

NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def _seconds(node: ET.Element | None) -> float:
    assert node is not None
    return float(node.findtext("f:sec", "0", NS)) + float(node.findtext("f:nanosec", "0",
                                                                           NS)) * 1e-9


@pytest.mark.parametrize("path, heartbeat_s, suppression_s", [
    (GRAPH, 0.05, 0.01), (GRAPH_UDP, 0.05, 0.01), (REPLAY, 0.001, None)])
def test_the_profiles_set_the_announcement_and_the_heartbeat(
        path: Path, heartbeat_s: float, suppression_s: float | None) -> None:
    root = ET.parse(path).getroot()
    participant = root.find("f:participant[@is_default_profile='true']", NS)
    writer = root.find("f:data_writer[@is_default_profile='true']", NS)
    assert participant is not None and writer is not None
    lease = participant.find("f:rtps/f:builtin/f:discovery_config/f:leaseAnnouncement", NS)
    assert _seconds(lease) == pytest.approx(0.25)       # the default is 3 s
    assert _seconds(writer.find("f:times/f:heartbeatPeriod", NS)) == pytest.approx(heartbeat_s)
    suppression = writer.find("f:times/f:nackSupressionDuration", NS)  # Fast DDS's spelling
    if suppression_s is None:
        assert suppression is None
    else:
        assert _seconds(suppression) == pytest.approx(suppression_s)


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


def test_the_plants_process_keeps_shared_memory_out_unless_the_user_chose() -> None:
    localhost = {RANGE: "LOCALHOST"}
    assert use_profile(env=localhost, shared_memory=False)
    assert localhost == {RANGE: "SYSTEM_DEFAULT", VARIABLE: str(GRAPH_UDP)}
    for unset_or_wide in ({}, {RANGE: "SUBNET"}, {RANGE: "SYSTEM_DEFAULT"}):
        env = dict(unset_or_wide)
        assert use_profile(env=env, shared_memory=False)
        assert env == {**unset_or_wide, VARIABLE: str(GRAPH), BUILTIN_TRANSPORTS: "UDPv4"}
    peers = {RANGE: "LOCALHOST", "ROS_STATIC_PEERS": "10.0.0.2"}   # rmw adds the peers
    assert use_profile(env=peers, shared_memory=False)
    assert peers[RANGE] == "LOCALHOST" and peers[VARIABLE] == str(GRAPH)
    chosen = {RANGE: "LOCALHOST", BUILTIN_TRANSPORTS: "SHM"}
    assert use_profile(env=chosen, shared_memory=False)
    assert chosen == {RANGE: "LOCALHOST", BUILTIN_TRANSPORTS: "SHM", VARIABLE: str(GRAPH)}
    default = {RANGE: "LOCALHOST"}
    assert use_profile(env=default) and default == {RANGE: "LOCALHOST", VARIABLE: str(GRAPH)}


SCRIPT = """
import os, rclpy, sys
from flexarm_ros.ros.dds_profile import use_profile
use_profile(shared_memory=sys.argv[1] == "shm")
rclpy.init()
node = rclpy.create_node("profile_probe")
print("made", node.get_name())
with open(f"/proc/{os.getpid()}/maps") as maps:
    print("shm", len({line.split()[-1] for line in maps if "/dev/shm/fastrtps" in line}))
node.destroy_node()
rclpy.shutdown()
"""


@pytest.mark.timeout(120)
@pytest.mark.parametrize("transport, path", [("shm", GRAPH), ("udp", GRAPH_UDP)])
def test_fast_dds_reads_the_graph_profile(tmp_path: Path, transport: str, path: Path
                                          ) -> None:
    """A participant is made with the profile and Fast DDS's XML parser says nothing; a
    broken copy of it is reported by that parser (so the variable is what it reads).
    Under LOCALHOST the plant's profile leaves the participant no shared-memory segment
    (Fast DDS's ``/dev/shm/fastrtps*``), where the graph's has them."""
    env = {k: v for k, v in os.environ.items() if k not in (VARIABLE, BUILTIN_TRANSPORTS)}
    env |= {"ROS_DOMAIN_ID": "231", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    ok = subprocess.run([sys.executable, "-c", SCRIPT, transport], env=env,
                        capture_output=True, text=True, timeout=100)
    assert ok.returncode == 0 and "made profile_probe" in ok.stdout, ok.stderr
    assert "XMLPARSER" not in ok.stdout + ok.stderr, ok.stdout + ok.stderr
    segments = int(ok.stdout.split("shm ")[1].split()[0])
    assert (segments == 0) == (transport == "udp"), ok.stdout
    broken = tmp_path / "broken.xml"
    broken.write_text(path.read_text().replace("<nanosec>250000000</nanosec>",
                                               "<nanosec>oops</nanosec>"))
    bad = subprocess.run([sys.executable, "-c", SCRIPT.replace(
        "use_profile(", "(lambda **_: None)("), "shm"], env={**env, VARIABLE: str(broken)},
        capture_output=True, text=True, timeout=100)
    said = bad.stdout + bad.stderr           # Fast DDS logs to stdout
    assert "XMLPARSER" in said and f"Error parsing '{broken}'" in said, said


LISTENER = """
import rclpy, time
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("listener")
got = []
node.create_subscription(String, "chatter", lambda m: got.append(m.data), 10)
end = time.monotonic() + 6
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
print("heard", len(got), "nodes", sorted(node.get_node_names()))
"""

TALKER = """
import rclpy, sys, time
from std_msgs.msg import String
from flexarm_ros.ros.dds_profile import use_profile
use_profile(shared_memory=sys.argv[1] == "shm")
rclpy.init()
node = rclpy.create_node("talker")
pub = node.create_publisher(String, "chatter", 10)
end = time.monotonic() + 7
while time.monotonic() < end:
    pub.publish(String(data="x"))
    rclpy.spin_once(node, timeout_sec=0.1)
"""


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None,
                    reason="needs root and iproute2 (network namespaces)")
@pytest.mark.realtime       # a network namespace: make test runs it alone, after the rest
@pytest.mark.timeout(300)
@pytest.mark.parametrize("discovery, transport, heard", [
    ("SUBNET", "shm", True),            # the control: the link carries discovery
    ("LOCALHOST", "shm", False),        # rmw_fastrtps's own LOCALHOST
    ("LOCALHOST", "udp", False)])       # the plant's profile
def test_the_plants_profile_keeps_discovery_on_the_host_as_localhost_does(
        discovery: str, transport: str, heard: bool) -> None:
    """A listener on "another host" (a network namespace on a veth pair, multicast on)
    hears a talker of the default range, and neither a LOCALHOST talker nor one with the
    plant's UDP profile (graph_dds_udp.xml)."""
    from test_across_hosts import other_host

    from flexarm_ros.runs.domains import allocate_domain

    base = {k: v for k, v in os.environ.items()
            if k not in (RANGE, "ROS_STATIC_PEERS", VARIABLE, BUILTIN_TRANSPORTS)}
    with allocate_domain() as lease, other_host(os.getpid() % 10000) as (ns, _, _):
        base["ROS_DOMAIN_ID"] = str(lease.domain_id)
        listener = subprocess.Popen(
            ["ip", "netns", "exec", ns, sys.executable, "-c", LISTENER],
            env={**base, RANGE: "SUBNET"}, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True)
        talker = subprocess.run([sys.executable, "-c", TALKER, transport],
                                env={**base, RANGE: discovery}, capture_output=True,
                                text=True, timeout=100)
        said = listener.communicate(timeout=100)[0]
    assert talker.returncode == 0, talker.stderr[-2000:]
    line = said.strip().splitlines()[-1]
    assert line.startswith("heard "), said[-2000:]
    count = int(line.split()[1])
    assert (count > 0) == heard and ("'talker'" in line) == heard, line
