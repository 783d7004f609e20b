"""A suite's runs side by side, two suites at once, and the user's own hardware driver in
place of plant_node."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import dask_workers, flexarm_while, proc_table

from flexarm_ros.bag.reader import read_run
from flexarm_ros.runs.domains import allocate_domain
from flexarm_ros.runs.orchestrator import child_env

SUITE = ["pd_appf", "zvd_p50_is_appf", "zv_p10_is", "pd"]


def _suite(tmp: Path, name: str, jobs: int) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "flexarm_ros", "suite", str(tmp / "mini.yaml"),
         "--duration", "1.5", "--in-process", "--json", "--bag-dir", str(tmp / name),
         "--jobs", str(jobs)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _overlaps(folder: Path) -> int:
    """How many pairs of the folder's runs stepped at the same time (the plants' own
    start and end, ``plant_summary.json``)."""
    spans = [(s["started_unix"], s["finished_unix"]) for s in (
        json.loads(p.read_text()) for p in folder.glob("*/plant_summary.json"))]
    assert len(spans) == len(SUITE), spans
    return sum(1 for i, a in enumerate(spans) for b in spans[i + 1:]
               if a[0] < b[1] and b[0] < a[1])


def _values(folder: Path) -> dict[str, dict[str, np.ndarray]]:
    out = {}
    for bag in sorted(p for p in folder.iterdir() if (p / "metadata.yaml").is_file()):
        run = read_run(bag)
        out[bag.name] = {f"{topic} {key}": v for topic, s in run.series.items()
                         for key, v in {**s.values, "t": s.t}.items()}
    return out


@pytest.mark.timeout(600)
def test_runs_side_by_side_record_what_one_after_the_other_records(tmp_path: Path) -> None:
    """One suite's runs one at a time (``--jobs 1``), then two at a time in Dask workers
    (``--jobs 2``), then two suites at once: every value of every bag the same."""
    (tmp_path / "mini.yaml").write_text(json.dumps({"scenarios": SUITE}))
    folders = {}
    for name, jobs in (("first", 1), ("second", 2)):
        proc = _suite(tmp_path, name, jobs)
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err[-2000:]
        folders[name] = Path(json.loads(out)["folder"])
    assert _overlaps(folders["first"]) == 0
    assert _overlaps(folders["second"]) >= 1           # the workers' runs overlapped
    together = {name: _suite(tmp_path, name, 1) for name in ("a", "b")}   # at the same time
    for name, proc in together.items():
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err[-2000:]
        folders[name] = Path(json.loads(out)["folder"])
    reference = _values(folders["first"])
    assert sorted(reference) == sorted(SUITE)
    for name in ("second", "a", "b"):
        other = _values(folders[name])
        assert sorted(other) == sorted(reference)
        for scenario, series in reference.items():
            for key, values in series.items():
                np.testing.assert_array_equal(values, other[scenario][key],
                                              err_msg=f"{name} {scenario} {key}")


def _worker_well_into_a_run(suite: int) -> int | None:
    """A Dask worker of the suite ``suite`` whose run is under way with 200 kB in its bag:
    the worker's child that writes the bag (an in-process run's writer process, ``python
    -m flexarm_ros.bag.writer_process DIR ...``) lives as long as the run."""
    table = proc_table()
    for worker in dask_workers(suite):
        for _pid, (ppid, _, argv) in table.items():
            if ppid == worker and "flexarm_ros.bag.writer_process" in argv:
                bag = Path(argv[argv.index("flexarm_ros.bag.writer_process") + 1])
                if sum(f.stat().st_size for f in bag.glob("*.mcap")) > 200_000:
                    return worker
    return None


@pytest.mark.timeout(300)
def test_a_worker_that_dies_fails_its_run_and_the_others_go_on(tmp_path: Path) -> None:
    """``--jobs 2``: a worker process killed under its run (as a crash or the OOM killer
    would) fails that run, once, with the reason; the suite's other runs all end well."""
    from mcap.reader import make_reader

    def kill_a_worker(proc: subprocess.Popen[str]) -> None:
        deadline = time.monotonic() + 180
        while (victim := _worker_well_into_a_run(proc.pid)) is None:
            assert time.monotonic() < deadline, "no worker ever got well into a run"
            time.sleep(0.05)
        os.kill(victim, signal.SIGKILL)

    (tmp_path / "mini.yaml").write_text(json.dumps({"scenarios": SUITE}))
    _, status, out, err = flexarm_while(
        ["suite", str(tmp_path / "mini.yaml"), "--duration", "12", "--in-process", "--json",
         "--jobs", "2", "--bag-dir", str(tmp_path)], kill_a_worker)
    assert status == 1, err[-2000:]
    runs = json.loads(out)["runs"]
    assert sorted(r["scenario"] for r in runs) == sorted(SUITE)
    died = [r for r in runs if r["status"] != 0]
    assert [r["reason"] for r in died] == ["the worker process running it died"], runs
    bag = Path(died[0]["bag"])
    assert not (bag / "command.key").exists(), "the dead run's key outlived it"
    with next(bag.glob("*.mcap")).open("rb") as f:      # what reached it, closed by its
        summary = make_reader(f).get_summary()          # writer's process (mcap's reader)
    assert summary is not None and summary.statistics.message_count > 1000, summary
    assert "exists" not in err and "Traceback" not in err, err[-2000:]


DRIVER = textwrap.dedent('''
    """A two-mode "hardware driver" honouring the flexarm_ros topic contract.

    It uses nothing of flexarm_ros: plain rclpy and standard messages, as a driver for
    a real rig would. A rigid hub (inertia J) carries two flexible modes excited by
    the hub's acceleration; the collocated sensor reads them, the actuator drives them.
    """
    import sys

    import numpy as np
    import rclpy
    import rclpy.executors
    import scipy.linalg
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header

    RATE = 500.0
    FREQS = (2.3, 12.0)            # Hz: not the FE model's
    ZETAS = (0.01, 0.02)
    J = 10.4
    SENSE = (150.0, -1000.0)       # V per unit of modal coordinate
    DRIVE = 1e-4                   # actuator: collocated, weak

    def plant():
        a = np.zeros((6, 6)); b = np.zeros((6, 2))
        a[0, 1] = 1.0; b[1, 0] = 1.0 / J
        for i, (f, z) in enumerate(zip(FREQS, ZETAS)):
            w = 2 * np.pi * f; r = 2 + 2 * i
            a[r, r + 1] = 1.0; a[r + 1, r] = -w * w; a[r + 1, r + 1] = -2 * z * w
            b[r + 1, 0] = -1.0 / J; b[r + 1, 1] = DRIVE * SENSE[i]
        m = np.zeros((8, 8)); m[:6, :6] = a; m[:6, 6:] = b
        e = scipy.linalg.expm(m / RATE)
        return e[:6, :6], e[:6, 6:]

    class Driver(Node):
        def __init__(self):
            super().__init__("two_mode_driver")
            self.ad, self.bd = plant()
            self.x = np.zeros(6)
            self.u = [0.0, 0.0]
            self.applied = 0.0
            qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)  # the contract
            self.state = self.create_publisher(JointState, "/flexarm/hub/state", qos)
            self.sensor = self.create_publisher(JointState, "/flexarm/pzt/sensor", qos)
            self.create_subscription(JointState, "/flexarm/hub/torque_command",
                                     lambda m: self.command(0, m), qos)
            self.create_subscription(JointState, "/flexarm/pzt/actuator_command",
                                     lambda m: self.command(1, m), qos)
            self.create_timer(1.0 / RATE, self.tick)

        def command(self, i, msg):
            if msg.effort:
                self.u[i] = float(msg.effort[0])

        def tick(self):
            header = Header(stamp=self.get_clock().now().to_msg())
            self.state.publish(JointState(header=header, name=["hub"],
                                          position=[self.x[0]], velocity=[self.x[1]],
                                          effort=[self.applied]))
            volts = float(np.clip(SENSE[0] * self.x[2] + SENSE[1] * self.x[4], -10, 10))
            self.sensor.publish(JointState(header=header, name=["pzt_sensor"],
                                           effort=[volts]))
            self.applied = self.u[0]
            self.x = self.ad @ self.x + self.bd @ np.array(self.u)

    rclpy.init()
    node = Driver()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
''')


@pytest.mark.realtime
@pytest.mark.timeout(300)
def test_controllers_run_unchanged_against_a_users_driver(tmp_path: Path) -> None:
    driver_py = tmp_path / "two_mode_driver.py"
    driver_py.write_text(DRIVER)
    with allocate_domain() as lease:
        env = child_env(lease.domain_id)
        driver = subprocess.Popen([sys.executable, str(driver_py)], env=env,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            res = subprocess.run(
                [sys.executable, "-m", "flexarm_ros", "run", "pd_appf", "--realtime",
                 "--rate", "500", "--external-plant", "--duration", "6", "--json",
                 "--bag-dir", str(tmp_path / "bags")], env=env, capture_output=True,
                text=True, timeout=240)
        finally:
            driver.terminate()
            driver.communicate(timeout=30)
    assert res.returncode == 0, res.stderr[-3000:]
    result = json.loads(res.stdout)
    assert result["flag_time_s"] is not None
    print("driver estimates", result["estimates_hz"], "flag", result["flag_time_s"],
          "hub states", result["message_counts"]["/flexarm/hub/state"])
    np.testing.assert_allclose(result["estimates_hz"], [2.3, 12.0], rtol=0.01)
    # the driver's samples of the 6 s at 500 Hz: its plain rclpy timer falls behind its
    # clock on a loaded 2-core machine (1997 of 3000 measured, a run that otherwise
    # passed), so the bound is half, as for the driver of test_external_driver: how far
    # behind it falls is the machine's figure, not the graph's
    assert 0.5 * 6 * 500 <= result["message_counts"]["/flexarm/hub/state"] <= 1.01 * 6 * 500
