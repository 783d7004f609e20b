"""The recorder's helper-process bag writer: what it writes, and how it ends.

Bags are read back with rosbags (an independent reader) and checked with the
repair module's strict scan.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from flexarm_ros.bag.repair import check
from flexarm_ros.bag.writer_process import BagWriteError, BagWriterProcess
from flexarm_ros.ros import contract as c
from flexarm_ros.ros.cdr import decode_joint_state, encode_clock, encode_joint_state

TOPICS = (c.CLOCK_TOPIC, c.HUB_STATE, c.PZT_SENSOR_TOPIC)


def _messages(n: int) -> list[tuple[str, bytes, int]]:
    out = []
    for k in range(n):
        ns = k * 1_000_000
        out.append((c.CLOCK_TOPIC.name, encode_clock(ns), ns))
        out.append((c.HUB_STATE.name, encode_joint_state(ns, ("hub",), (0.001 * k,), (0.0,),
                                                         (0.0,)), ns))
        out.append((c.PZT_SENSOR_TOPIC.name,
                    encode_joint_state(ns, ("pzt_sensor",), effort=(-0.5 * k,)), ns))
    return out


def _read(bag: Path) -> list[tuple[str, int, bytes]]:
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        return [(conn.topic, t, raw) for conn, t, raw in reader.messages()]


def _children_of(pid: int) -> list[int]:
    kids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(entry.name))
    return kids


@pytest.mark.timeout(120)
def test_every_message_reaches_the_bag_in_order(tmp_path: Path) -> None:
    sent = _messages(3000)                   # 9000 messages: many batches and chunks
    w = BagWriterProcess(tmp_path / "run", chunk_bytes=16 * 1024)
    for topic in TOPICS:
        w.add_topic(topic)
    for topic, data, ns in sent:
        w.write(topic, data, ns)
    w.close()
    got = _read(tmp_path / "run")
    assert [(t, n, d) for t, d, n in sent] == [(t, n, bytes(d)) for t, n, d in got]
    assert w.counts == {t.name: 3000 for t in TOPICS}
    health = check(tmp_path / "run")
    assert health.complete and health.messages == w.counts
    last = decode_joint_state(got[-2][2])
    assert last.position[0] == pytest.approx(2.999)


@pytest.mark.timeout(120)
def test_a_killed_parent_still_leaves_a_complete_bag(tmp_path: Path) -> None:
    """What was handed over survives the recorder's death: the child sees end of file
    on its pipe and finishes the bag, summary and metadata.yaml included."""
    script = textwrap.dedent(f"""
        import os, signal, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_writer_process import TOPICS, _messages
        from flexarm_ros.bag.writer_process import BagWriterProcess
        w = BagWriterProcess({str(tmp_path / "run")!r}, chunk_bytes=16 * 1024)
        for topic in TOPICS:
            w.add_topic(topic)
        for topic, data, ns in _messages(1000):
            w.write(topic, data, ns)
        w.flush()
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    deadline = time.monotonic() + 30
    while not (tmp_path / "run" / "metadata.yaml").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    health = check(tmp_path / "run")
    assert health.complete
    assert health.messages == {t.name: 1000 for t in TOPICS}


@pytest.mark.timeout(120)
def test_the_writer_ignores_ctrl_c_and_finishes_on_close(tmp_path: Path) -> None:
    w = BagWriterProcess(tmp_path / "run", chunk_bytes=16 * 1024)
    for topic in TOPICS:
        w.add_topic(topic)
    msgs = _messages(200)
    for topic, data, ns in msgs[:300]:
        w.write(topic, data, ns)
    w.flush()
    child = w._proc.pid
    assert child in _children_of(os.getpid())
    os.kill(child, signal.SIGINT)            # a Ctrl-C reaches the whole process group
    os.kill(child, signal.SIGTERM)
    time.sleep(0.5)
    assert w._proc.poll() is None
    for topic, data, ns in msgs[300:]:
        w.write(topic, data, ns)
    w.close()
    assert check(tmp_path / "run").messages == {t.name: 200 for t in TOPICS}


@pytest.mark.timeout(120)
def test_a_dead_writer_is_one_clear_error(tmp_path: Path) -> None:
    w = BagWriterProcess(tmp_path / "run", chunk_bytes=16 * 1024)
    for topic in TOPICS:
        w.add_topic(topic)
    w._proc.kill()
    w._proc.wait(timeout=30)
    with pytest.raises(BagWriteError) as err:
        for topic, data, ns in _messages(2000):
            w.write(topic, data, ns)
        w.close()
    text = str(err.value)
    assert "\n" not in text and "run_0.mcap" in text and "signal 9" in text


@pytest.mark.timeout(60)
def test_a_directory_that_cannot_be_made_is_one_clear_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(BagWriteError) as err:
        BagWriterProcess(blocker / "run", chunk_bytes=16 * 1024)
    text = str(err.value)
    assert "\n" not in text and str(blocker / "run") in text
    assert "Not a directory" in text or "File exists" in text


@pytest.mark.timeout(60)
def test_a_bag_file_the_child_cannot_open_is_one_clear_error(tmp_path: Path) -> None:
    """The child's start is not waited for (the caller goes on at once), so a failure
    of the child itself (here its .mcap path is a directory) surfaces at the first
    batch or at close: one line, the child's own, and no child left running."""
    (tmp_path / "run" / "run_0.mcap").mkdir(parents=True)
    w = None
    with pytest.raises(BagWriteError) as err:
        w = BagWriterProcess(tmp_path / "run", chunk_bytes=16 * 1024)
        for topic in TOPICS:
            w.add_topic(topic)
        for topic, data, ns in _messages(10):
            w.write(topic, data, ns)
        w.close()
    text = str(err.value)
    assert "\n" not in text and str(tmp_path / "run") in text, text
    assert "Is a directory" in text, text
    assert w is not None and w._proc.poll() is not None         # the child has ended


@pytest.mark.timeout(60)
def test_the_recorder_rejects_an_unwritable_bag_dir_in_one_line(tmp_path: Path) -> None:
    from flexarm_ros.runs.domains import allocate_domain
    from flexarm_ros.runs.orchestrator import child_env

    blocker = tmp_path / "file"
    blocker.write_text("x")
    for process in ("true", "false"):
        with allocate_domain() as lease:
            proc = subprocess.run(
                [sys.executable, "-m", "flexarm_ros.bag.recorder_node", "--ros-args",
                 "-p", f"bag_dir:={blocker / 'run'}", "-p", f"writer_process:={process}"],
                capture_output=True, text=True, timeout=60, env=child_env(lease.domain_id))
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in proc.stderr
        assert lines[0].startswith("recorder_node: error: parameter bag_dir: cannot write")
