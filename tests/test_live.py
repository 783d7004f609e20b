"""`flexarm run --live`: a running rig on a Foxglove WebSocket, read by a real client.

The client is the `websockets` library speaking the Foxglove WebSocket protocol
(subprotocol foxglove.sdk.v1, the SDK's name for it: JSON advertise and subscribe,
binary message frames of opcode 1, subscription id, log time, payload); the payloads
are decoded by rosbags, an independent CDR reader, with the schema the server advertised.
"""

from __future__ import annotations

import asyncio
import json
import re
import struct
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from rosbags.typesys import Stores, get_typestore

from flexarm_ros.ros import contract as c
from flexarm_ros.runs.domains import allocate_domain
from flexarm_ros.runs.orchestrator import child_env

SUBPROTOCOLS = ["foxglove.sdk.v1"]


async def _collect(url: str, topics: list[str], want: int) -> tuple[dict, dict[str, list]]:
    from websockets.asyncio.client import connect
    from websockets.typing import Subprotocol

    got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in topics}
    async with connect(url, subprotocols=[Subprotocol(s) for s in SUBPROTOCOLS],
                       max_size=None) as ws:
        channels: dict[str, dict] = {}
        while not all(t in channels for t in topics):
            msg = json.loads(await asyncio.wait_for(ws.recv(), 30))
            if msg.get("op") == "advertise":
                channels.update({ch["topic"]: ch for ch in msg["channels"]})
        subs = {i + 1: t for i, t in enumerate(topics)}
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": channels[t]["id"]} for i, t in subs.items()]}))
        while min(len(v) for v in got.values()) < want:
            frame = await asyncio.wait_for(ws.recv(), 30)
            if isinstance(frame, bytes) and frame[0] == 1:
                sub, log_ns = struct.unpack_from("<IQ", frame, 1)
                got[subs[sub]].append((log_ns, frame[13:]))
    return channels, got


@pytest.mark.timeout(240)
def test_a_websocket_client_subscribes_and_decodes_the_running_rig(tmp_path: Path) -> None:
    with allocate_domain() as lease:
        proc = subprocess.Popen(
            [sys.executable, "-m", "flexarm_ros", "run", "pd", "--realtime", "--rate", "200",
             "--duration", "12", "--in-process", "--live", "0", "--bag-dir", str(tmp_path)],
            env=child_env(lease.domain_id), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            text=True)
        try:
            lines: list[str] = []
            found = threading.Event()

            def read() -> None:
                for line in proc.stderr:
                    lines.append(line)
                    if "live view: ws://" in line:
                        found.set()
            threading.Thread(target=read, daemon=True).start()
            assert found.wait(120), "".join(lines)
            url = re.search(r"ws://\S+", next(ln for ln in lines if "live view" in ln))[0]
            topics = [c.HUB_STATE.name, c.DIAGNOSTICS.name]
            channels, got = asyncio.run(_collect(url, topics, want=3))
            proc.wait(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode == 0, "".join(lines)
    assert {ch["topic"] for ch in channels.values()} == {t.name for t in c.TOPICS}
    store = get_typestore(Stores.ROS2_JAZZY)
    hub = channels[c.HUB_STATE.name]
    assert (hub["encoding"], hub["schemaEncoding"], hub["schemaName"]) == (
        "cdr", "ros2msg", "sensor_msgs/msg/JointState")
    states = [store.deserialize_cdr(p, "sensor_msgs/msg/JointState") for _, p in
              got[c.HUB_STATE.name]]
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in states]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert [ns for ns, _ in got[c.HUB_STATE.name]] == stamps    # logged at their stamps
    assert all(m.name[0] == c.HUB_JOINT and len(m.position) >= 1 for m in states)
    reports = [store.deserialize_cdr(p, "diagnostic_msgs/msg/DiagnosticArray")
               for _, p in got[c.DIAGNOSTICS.name]]
    names = {s.name for r in reports for s in r.status}
    assert names <= {"plant_node", "shaper_node", "pd_node", "recorder_node"} and names


@pytest.mark.timeout(120)
def test_a_taken_port_is_one_line_exit_2_and_no_bag(tmp_path: Path) -> None:
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with allocate_domain() as lease:
            res = subprocess.run([sys.executable, "-m", "flexarm_ros", "run", "pd", "--live",
                                  str(port), "--in-process", "--duration", "0.5",
                                  "--bag-dir", str(tmp_path)], env=child_env(lease.domain_id),
                                 capture_output=True, text=True, timeout=100)
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip().startswith(f"flexarm run: error: --live {port}: cannot serve "
                                         "on 127.0.0.1: ")
    assert res.stderr.strip().endswith("allowed: a free port")
    assert len(res.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []
