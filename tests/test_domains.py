"""ROS domains per run: exclusive while held, and not handed out again at once."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from flexarm_ros.runs import domains


def test_a_held_domain_is_never_given_twice_and_a_released_one_cools_down() -> None:
    a = domains.allocate_domain()
    b = domains.allocate_domain()
    assert a.domain_id != b.domain_id
    # another process cannot take a held one either (flock, not an in-process table)
    code = ("from flexarm_ros.runs.domains import allocate_domain as a; "
            f"print(sorted({{a().domain_id for _ in range(3)}} & {{{a.domain_id}, "
            f"{b.domain_id}}}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True).stdout.strip()
    assert out == "[]"
    first = a.domain_id
    a.release()
    c = domains.allocate_domain()         # the released one is cooling down
    assert c.domain_id != first
    b.release()
    c.release()


def test_with_no_cool_down_the_first_free_domain_is_taken(monkeypatch: pytest.MonkeyPatch,
                                                          tmp_path: Path) -> None:
    monkeypatch.setattr(domains, "lock_dir", lambda: tmp_path)   # no other test's domains
    monkeypatch.setattr(domains, "COOL_DOWN_S", 0.0)
    a = domains.allocate_domain()
    first = a.domain_id
    a.release()
    b = domains.allocate_domain()
    assert b.domain_id == first
    b.release()


def test_a_killed_nodes_shared_memory_ports_go_and_live_ones_stay() -> None:
    """Fast DDS leaves a killed process's ports in /dev/shm, where they piled up (and a
    realtime test failed twice with them there; the link is not proven:
    flexarm_ros/ros/shm.py). A port no process maps is removed with its mutex and lock
    files; a mapped one, and another domain's, stay."""
    import mmap
    import shutil
    import tempfile

    from flexarm_ros.ros.shm import DOMAIN_GAIN, PORT_BASE, dead_ports, remove_dead_ports

    shm = Path(tempfile.mkdtemp(prefix="flexarm-test-", dir="/dev/shm"))
    domain = 7
    first = PORT_BASE + DOMAIN_GAIN * domain
    dead, live, other = first + 11, first + 13, first + DOMAIN_GAIN + 11
    try:
        for port in (dead, live, other):
            (shm / f"fastrtps_port{port}").write_bytes(b"\0" * 4096)
            (shm / f"sem.fastrtps_port{port}_mutex").write_bytes(b"\0" * 32)
        (shm / f"fastrtps_port{dead}_el").write_bytes(b"")
        (shm / f"fastrtps_port{first - 1}").write_bytes(b"")   # below the domain's range
        with open(shm / f"fastrtps_port{live}", "r+b") as f, mmap.mmap(f.fileno(), 4096):
            assert [p.name for p in dead_ports(domain, shm)] == [
                f"fastrtps_port{dead}", f"fastrtps_port{dead}_el",
                f"sem.fastrtps_port{dead}_mutex"]
            assert remove_dead_ports(domain, shm) == 3
            assert sorted(p.name for p in shm.iterdir()) == sorted([
                f"fastrtps_port{first - 1}", f"fastrtps_port{live}",
                f"sem.fastrtps_port{live}_mutex", f"fastrtps_port{other}",
                f"sem.fastrtps_port{other}_mutex"])
        # unmapped now: the live port's holder has gone
        assert remove_dead_ports(domain, shm) == 2
    finally:
        shutil.rmtree(shm, ignore_errors=True)


@pytest.mark.timeout(60)
def test_a_domain_handed_back_carries_no_node_of_its_holder() -> None:
    """A node that a test leaves alive on a ``ros_context`` (here still referenced) is
    destroyed before the domain is handed back: a participant on that domain sees its
    transient-local writer while the context is open, and not after."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rosutil import ros_context
    from sensor_msgs.msg import JointState

    from flexarm_ros.ros import contract as c

    topic = c.HUB_STATE.name

    def writers(looker: Node) -> list[str]:
        return sorted(i.node_name for i in looker.get_publishers_info_by_topic(topic))

    def wait_for(looker: Node, want: list[str]) -> list[str]:
        deadline = time.monotonic() + 10.0
        while (seen := writers(looker)) != want and time.monotonic() < deadline:
            time.sleep(0.05)
        return seen

    observer = Context()
    with ros_context() as (ctx, domain):
        left = Node("left_behind", context=ctx)
        pub = left.create_publisher(JointState, topic, c.qos_profile(c.SENSOR))
        pub.publish(JointState())
        rclpy.init(context=observer, domain_id=domain)
        looker = Node("looker", context=observer)
        try:
            assert wait_for(looker, ["left_behind"]) == ["left_behind"]
        except BaseException:
            looker.destroy_node()
            observer.try_shutdown()
            raise
    try:
        assert left is not None                  # still referenced here
        assert wait_for(looker, []) == []
    finally:
        looker.destroy_node()
        observer.try_shutdown()
