"""Sweeps on the real engine: a LocalCluster, a scheduler and two workers started with
Dask's own command line, a worker killed mid-sweep, resume after an interrupt, bad specs,
and the report (with its loop-against-graph check)."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import REPO
from distributed.diagnostics.plugin import WorkerPlugin

from controllers.config import load_config
from flexarm_ros.commands.cli import main as flexarm
from flexarm_ros.runs.closed_loop import run_closed_loop
from flexarm_ros.runs.scenarios import load_scenario
from flexarm_ros.runs.sweep.spec import load_spec

DASK = str(Path(sys.executable).with_name("dask"))
SMALL = """\
description: a small test sweep
config: paper.yaml
scenario: pd
duration_s: {duration}
sampling: grid
axes:
  shaper.name: {{values: [zv, zvd]}}
  shaper.design_error: {{linspace: [-0.2, 0.2, {count}]}}
  adaptive_ppf: {{values: [false, true]}}
"""


def _spec(tmp_path: Path, duration: float = 6.0, count: int = 3, name: str = "small") -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(SMALL.format(duration=duration, count=count))
    return path


def _rows(out: Path) -> list[dict]:
    rows = []
    for part in sorted((out / "results").glob("part-*.parquet")):
        rows.extend(pq.read_table(part).to_pylist())    # pyarrow, not our reader
    return rows


def _cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flexarm_ros", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=REPO)


def test_grid_and_random_points(tmp_path: Path) -> None:
    spec = load_spec(_spec(tmp_path, count=5))
    points = spec.points()
    assert len(points) == spec.size == 2 * 5 * 2
    assert [p.index for p in points] == list(range(20))
    assert sorted({p.values["shaper.design_error"] for p in points}) == pytest.approx(
        [-0.2, -0.1, 0.0, 0.1, 0.2])
    assert points[0].overrides == {"shaper": {"name": "zv", "design_error": -0.2}}
    assert points[1].adaptive and not points[0].adaptive
    flags = load_spec("flag_safety")
    a, b = flags.points(), flags.points()
    assert len(a) == 600 and [p.values for p in a] == [p.values for p in b]   # seeded
    noise = np.array([p.values["rig.sensor_noise_v"] for p in a])
    assert 0.0 <= noise.min() and noise.max() <= 0.05 and noise.std() > 0.01
    assert {p.values["rig.delay_samples"] for p in a} == {0, 1, 2}


def test_a_local_cluster_sweep_records_every_point_and_its_measures(tmp_path: Path) -> None:
    out = tmp_path / "out"
    res = _cli("sweep", str(_spec(tmp_path)), "--workers", "2", "--out", str(out), "--json")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["points"] == 12 and summary["run_now"] == 12 and summary["workers"] == 2
    rows = sorted(_rows(out), key=lambda r: r["index"])
    assert [r["index"] for r in rows] == list(range(12))
    assert len({r["worker"] for r in rows}) == 2                  # both workers ran points
    # Each row against the loop run here and measured by hand (numpy, not our measures).
    base = load_config(REPO / "config" / "paper.yaml")
    for r in rows[::5]:
        cfg = load_scenario("pd").config(REPO / "config" / "paper.yaml",
                                         json.loads(r["overrides"]))
        h = run_closed_loop(cfg, 6.0, adaptive=r["adaptive_ppf"])
        last = h.t >= h.t[-1] - 5.0 + 1e-9
        assert r["residual_sensor_v"] == pytest.approx(
            math.sqrt(np.mean(h.sensor_voltage_true[last] ** 2)), rel=1e-12)
        assert r["peak_torque_nm"] == pytest.approx(np.abs(h.torque).max(), rel=1e-12)
        assert r["shaper.name"] == cfg.shaper.name == json.loads(r["overrides"])[
            "shaper"]["name"]
        if r["adaptive_ppf"]:
            assert r["flagged"] and r["flag_s"] == pytest.approx(
                h.t[np.flatnonzero(h.converged)[0]])
            assert r["est_error"] < 1e-3 and not r["wrong_flag"]
    assert base.plant.rate_hz == 1000.0
    info = json.loads((out / "sweep.json").read_text())
    assert info["points"] == 12 and (out / "base_config.yaml").is_file()


@pytest.fixture
def scheduler(tmp_path: Path):
    """A scheduler and two workers, each started with Dask's command line (no nanny, so
    that a test can kill a worker for good)."""
    file = tmp_path / "scheduler.json"
    env = dict(os.environ)
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(file)], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not file.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(file.read_text())["address"]
        for name in ("a", "b"):
            procs.append(subprocess.Popen(
                [DASK, "worker", address, "--nthreads", "1", "--no-nanny", "--name", name,
                 "--no-dashboard"], env=env, cwd=REPO,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(address, timeout=30) as c:
            c.wait_for_workers(2, timeout=60)
        yield address, procs
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=30)


def _wait_parts(out: Path, proc: subprocess.Popen, timeout: float = 120,
                workers: int = 1) -> int:
    """Wait for the first rows, from at least ``workers`` distinct workers."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        rows = _rows(out) if (out / "results").is_dir() else []
        if rows and len({r["worker"] for r in rows}) >= workers:
            return len(rows)
        time.sleep(0.05)
    raise AssertionError(f"no results within {timeout} s: {proc.poll()}")


def test_a_worker_killed_mid_sweep_loses_and_repeats_no_point(tmp_path: Path,
                                                              scheduler) -> None:
    address, procs = scheduler
    out = tmp_path / "out"
    spec = _spec(tmp_path, duration=15.0, count=40)               # 160 points
    sweep = subprocess.Popen([sys.executable, "-m", "flexarm_ros", "sweep", str(spec),
                              "--scheduler", address, "--chunk", "1", "--out", str(out),
                              "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, cwd=REPO)
    try:
        _wait_parts(out, sweep, workers=2)                       # both have delivered
        procs[1].kill()                                          # worker "a", for good
        stdout, stderr = sweep.communicate(timeout=300)
    finally:
        if sweep.poll() is None:
            sweep.kill()
    assert sweep.returncode == 0, stderr
    rows = _rows(out)
    indices = [r["index"] for r in rows]
    assert sorted(indices) == list(range(160))                   # none lost, none twice
    by_worker = {w: sum(r["worker"] == w for r in rows) for w in {r["worker"] for r in rows}}
    assert len(by_worker) == 2                                   # "a" ran some, then died
    assert procs[1].poll() is not None and min(by_worker.values()) < 80
    assert json.loads(stdout)["run_now"] == 160


def test_interrupted_and_resumed_with_the_same_out(tmp_path: Path) -> None:
    out = tmp_path / "out"
    # 200 points of 15 s, some 3 s of sweep on one worker (the Ctrl-C comes within 0.1 s
    # of the first part), so that it cannot end before the Ctrl-C reaches it, and the
    # resumed half is short. (A make test started as a script's background job ran the
    # sweep on to its end after the Ctrl-C: SIGINT was ignored from the start, see
    # conftest's _take_ctrl_c.)
    spec = _spec(tmp_path, duration=15.0, count=50)
    total = 200
    args = [sys.executable, "-m", "flexarm_ros", "sweep", str(spec), "--workers", "1",
            "--chunk", "1", "--out", str(out), "--json"]
    first = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             cwd=REPO)
    try:
        _wait_parts(out, first)
        first.send_signal(signal.SIGINT)                         # Ctrl-C
        stdout, stderr = first.communicate(timeout=120)
    finally:
        if first.poll() is None:
            first.kill()
    assert "Traceback" not in stderr and "interrupted" in stderr, (first.returncode, stderr,
                                                                   stdout[-300:])
    before = sorted(r["index"] for r in _rows(out))
    assert 0 < len(before) < total and len(set(before)) == len(before)
    again = subprocess.run(args, capture_output=True, text=True, timeout=600, cwd=REPO)
    assert again.returncode == 0, again.stderr
    summary = json.loads(again.stdout)
    assert summary["done_before"] == len(before)
    assert summary["run_now"] == total - len(before)
    assert sorted(r["index"] for r in _rows(out)) == list(range(total))


def test_a_terminals_ctrl_c_reaches_the_workers_too_and_prints_one_line(
        tmp_path: Path) -> None:
    """A terminal's Ctrl-C goes to the whole foreground process group: the LocalCluster's
    forked workers get it too. Each raised KeyboardInterrupt in its event loop and printed
    its traceback; now they ignore it and the sweep says one line. The group is the
    sweep's own session here, as a terminal's job would be."""
    out = tmp_path / "out"
    args = [sys.executable, "-m", "flexarm_ros", "sweep",
            str(_spec(tmp_path, duration=30.0, count=100)), "--workers", "2", "--chunk", "1",
            "--out", str(out)]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=REPO, start_new_session=True)
    try:
        _wait_parts(out, proc, workers=2)
        os.killpg(proc.pid, signal.SIGINT)                        # Ctrl-C, to the group
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 1 and stderr.strip() == "flexarm sweep: interrupted", (
        proc.returncode, stderr[-3000:])
    indices = [r["index"] for r in _rows(out)]
    assert 0 < len(indices) < 400 and len(set(indices)) == len(indices)
    deadline = time.monotonic() + 30            # the workers end with their parent
    while time.monotonic() < deadline:
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        raise AssertionError("a process of the interrupted sweep's group is still alive")


@pytest.mark.parametrize("text, message", [
    ("axes: {shaper.nme: {values: [zv]}}", "shaper.nme is not a known parameter"),
    ("axes: {shaper.design_error: {values: []}}", "axis shaper.design_error is empty"),
    ("axes: {shaper.design_error: {range: [3, 3]}}", "axis shaper.design_error is empty"),
    ("axes: {}", "axes = {}"),
    ("axis: {shaper.name: {values: [zv]}}", "axis is not a sweep key"),
    ("axes: {shaper.design_error: {values: [-2.5]}}", "shaper.design_error = -2.5"),
    ("axes: {shaper.name: {uniform: [0, 1]}}", "uniform with sampling grid"),
    ("sampling: random\naxes: {shaper.name: {values: [zv]}}", "samples = None"),
    ("axes: {adaptive_ppf: {values: [maybe]}}", "axis adaptive_ppf value 'maybe'"),
])
def test_bad_specs_get_one_line_and_exit_2(tmp_path: Path, capsys, text: str,
                                           message: str) -> None:
    spec = tmp_path / "bad.yaml"
    spec.write_text(text + "\n")
    assert flexarm(["sweep", str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("args, message", [
    (["--scheduler", "not an address"], "not an address"),
    (["--scheduler", "tcp://127.0.0.1:9"], "cannot reach it"),
    (["--workers", "0"], "--workers 0"),
])
def test_bad_options_get_one_line_and_exit_2(tmp_path: Path, args: list[str],
                                             message: str) -> None:
    res = _cli("sweep", str(_spec(tmp_path)), "--out", str(tmp_path / "o"), *args)
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1 and message in res.stderr, res.stderr


def test_another_sweeps_folder_is_refused(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    # in a process of its own: the LocalCluster forks, and a fork of a test process with
    # threads left by earlier tests can hang
    first = _cli("sweep", str(_spec(tmp_path, duration=2.0, count=1)), "--workers", "1",
                 "--out", str(out), "--json")
    assert first.returncode == 0, first.stderr[-2000:]
    assert flexarm(["sweep", str(_spec(tmp_path, duration=3.0, count=1, name="other")),
                    "--out", str(out)]) == 2                     # refused before a cluster
    err = capsys.readouterr().err
    assert "holds another sweep" in err and len(err.strip().splitlines()) == 1
    assert len(_rows(out)) == 4                                  # nothing recorded is lost


def test_the_report_draws_the_map_and_the_graph_agrees_with_the_loop(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert _cli("sweep", str(_spec(tmp_path, duration=2.0, count=3)), "--workers", "2",
                "--out", str(out)).returncode == 0
    res = _cli("report", str(out), "--verify", "2")
    assert res.returncode == 0, res.stderr
    assert res.stdout.count("agrees") == 2
    md = (out / "report" / "report.md").read_text()
    assert "![map](sensitivity_map.png)" in md and (out / "report" /
                                                   "sensitivity_map.png").stat().st_size > 1e4
    table = [line for line in md.splitlines() if line.startswith("| ZV alone")]
    rows = sorted((r for r in _rows(out) if r["shaper.name"] == "zv" and not
                   r["adaptive_ppf"]), key=lambda r: r["shaper.design_error"])
    cells = table[0].strip("|").split("|")[1:]
    want = [r["residual_sensor_v"] * 1e3 for r in rows]          # -20 %, 0, +20 %
    got = [float(x) for x in cells if x.strip()]
    assert [float(f"{w:.3g}") for w in want] == pytest.approx(got, rel=1e-12)
    graph_rows = [line for line in md.splitlines() if line.startswith("| 0 |") or
                  line.startswith("| 11 |")]
    assert len(graph_rows) == 2 and all(line.endswith("| yes |") for line in graph_rows)


def test_a_graph_sweep_equals_the_loop_sweep(tmp_path: Path) -> None:
    """--graph: each point through the node graph in lockstep, on its own ROS domain,
    two workers at once; every measure within 1e-9 of the loop's."""
    spec = tmp_path / "g.yaml"
    spec.write_text("config: paper.yaml\nscenario: pd\nduration_s: 1.5\naxes:\n"
                    "  shaper.name: {values: [zvd]}\n  adaptive_ppf: {values: [false, true]}\n")
    for mode in ("loop", "graph"):
        extra = ["--graph"] if mode == "graph" else []
        res = _cli("sweep", str(spec), "--workers", "2", "--out", str(tmp_path / mode),
                   "--json", *extra)
        assert res.returncode == 0, res.stderr
        assert json.loads(res.stdout)["mode"] == mode
    loop = {r["index"]: r for r in _rows(tmp_path / "loop")}
    graph = {r["index"]: r for r in _rows(tmp_path / "graph")}
    assert sorted(graph) == [0, 1] and all(not r["error"] for r in graph.values())
    from flexarm_ros.runs.sweep.point import MEASURES
    from flexarm_ros.runs.sweep.verify import difference

    for i in (0, 1):
        worst = max(difference(graph[i][k], loop[i][k]) for k in MEASURES)
        assert worst <= 1e-9, (i, worst)
    assert graph[1]["flag_s"] is None or math.isnan(graph[1]["flag_s"]) or \
        graph[1]["flag_s"] == pytest.approx(loop[1]["flag_s"], abs=1e-9)
    res = _cli("sweep", str(spec), "--out", str(tmp_path / "graph"))   # not a loop resume
    assert res.returncode == 2 and "holds a graph sweep" in res.stderr


def test_the_envelope_table_is_the_rows_median_and_worst(tmp_path: Path) -> None:
    spec = tmp_path / "env.yaml"
    spec.write_text("config: paper.yaml\nscenario: pd_appf\nduration_s: 6.0\naxes:\n"
                    "  rls.method: {values: [paper, srivc]}\n  rig.adc_bits: {values: [12]}\n"
                    "  rig.sensor_noise_v: {values: [0.0, 0.02]}\n  rig.seed: {range: [0, 3]}\n")
    out = tmp_path / "out"
    assert _cli("sweep", str(spec), "--workers", "2", "--out", str(out)).returncode == 0
    assert _cli("report", str(out), "--verify", "0").returncode == 0
    md = (out / "report" / "report.md").read_text()
    assert (out / "report" / "estimate_error_vs_noise.png").stat().st_size > 1e4
    rows = _rows(out)
    for method, label in (("paper", "paper's RLS"), ("srivc", "SRIVC")):
        for noise in (0.0, 0.02):
            errors = np.array([r["est_error"] for r in rows if r["rls.method"] == method
                               and r["rig.sensor_noise_v"] == noise])
            assert errors.size == 3
            line = next(x for x in md.splitlines()
                        if x.startswith(f"| {label} | {noise * 1e3:g} |"))
            cells = [c.strip() for c in line.strip("|").split("|")]

            def pct(x: float) -> str:
                return f"{x:.3%}" if math.isfinite(x) else "no estimate"
            assert cells[2] == pct(float(np.median(errors)))
            assert cells[3] == pct(float(np.max(errors)))
    paper_20 = [r for r in rows if r["rls.method"] == "paper" and r["rig.sensor_noise_v"]]
    assert all(r["est_error"] > 0.1 and not r["flagged"] for r in paper_20)   # biased, waits


def test_a_ctrl_c_silences_the_engine_before_it_is_raised() -> None:
    """distributed's loop thread logs a traceback when a Ctrl-C comes before the task of
    its ``sync`` began: the engine's loggers must be quiet by the time the
    KeyboardInterrupt exists, not only once it has been caught."""
    import logging

    import distributed  # noqa: F401  (its logging configuration, as in a sweep)

    from flexarm_ros.runs.sweep.engine import quiet_on_ctrl_c

    original = signal.signal(signal.SIGINT, signal.default_int_handler)  # a terminal's
    # The one that logged the traceback in CI: distributed gives it its own level.
    loggers = [logging.getLogger(n) for n in ("tornado.application", "tornado",
                                              "distributed.client", "distributed", "asyncio")]
    before = [lg.level for lg in loggers]
    speaking_when_raised: list[str] = ["not raised"]
    try:
        for lg in loggers:
            lg.setLevel(logging.ERROR)
        with pytest.raises(KeyboardInterrupt):
            with quiet_on_ctrl_c():
                try:
                    os.kill(os.getpid(), signal.SIGINT)
                    time.sleep(5)                   # the handler raises in here
                except KeyboardInterrupt:
                    speaking_when_raised = [lg.name for lg in loggers
                                            if lg.isEnabledFor(logging.ERROR)]
                    raise
        assert speaking_when_raised == []
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        # an ignored SIGINT (a background job's) stays ignored: nothing is raised
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        with quiet_on_ctrl_c():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.1)
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, original)
        for lg, level in zip(loggers, before, strict=True):
            lg.setLevel(level)


RACE = '''
import os, signal, sys, threading, time
from distributed.utils import LoopRunner, sync
from flexarm_ros.runs.sweep.engine import quiet_on_ctrl_c

runner = LoopRunner(asynchronous=False)
runner.start()
busy = threading.Event()
def block():
    busy.set()
    time.sleep(1.0)                 # the loop is busy: sync's task has not begun
runner.loop.add_callback(block)
busy.wait(10)
async def work():
    return 1
threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGINT)).start()
try:
    with quiet_on_ctrl_c():
        sync(runner.loop, work)
except KeyboardInterrupt:
    print("interrupted", file=sys.stderr)
time.sleep(1.5)                     # the loop runs sync's task, then the cancel
runner.stop()
'''


def test_a_ctrl_c_before_the_engines_task_began_prints_no_traceback() -> None:
    """CI's failure, made certain: the Ctrl-C reaches distributed's ``sync`` while its loop
    is busy, so the cancel it schedules runs before the task exists and fails with a
    NameError that tornado.application logs with its traceback (without quiet_on_ctrl_c,
    or with only ``tornado`` quieted, this script prints one)."""
    done = subprocess.run([sys.executable, "-c", RACE], capture_output=True, text=True,
                          timeout=120, cwd=REPO)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stderr.strip() == "interrupted", done.stderr[-2000:]


class _LevelAtClose(WorkerPlugin):
    """A worker plugin that writes, as its worker closes, which of the engine's loggers
    in that worker process would still print an error."""

    def __init__(self, path: str) -> None:
        self.path = path

    def teardown(self, worker: object) -> None:
        import logging

        from flexarm_ros.runs.sweep.engine import engine_loggers
        speaking = [lg.name for lg in engine_loggers() if lg.isEnabledFor(logging.ERROR)]
        Path(self.path).write_text(json.dumps(speaking))


def test_an_interrupted_sweeps_workers_are_quiet_before_their_cluster_closes(
        tmp_path: Path) -> None:
    """make test's failure: after a Ctrl-C a worker process, whose heartbeat met the
    scheduler already gone, logged "Failed to communicate with scheduler during
    heartbeat" with its traceback. The parent's quiet_engine does not reach the worker's
    loggers; the interrupted client must quiet them before it closes the cluster. The
    plugin reads them in the worker at its close, independent of that race's timing."""
    from flexarm_ros.runs.sweep.engine import client

    seen = tmp_path / "speaking.json"
    with pytest.raises(KeyboardInterrupt):
        with client(None, 1) as c:
            c.register_plugin(_LevelAtClose(str(seen)), name="level_at_close")
            assert c.submit(sum, [1, 2]).result(timeout=60) == 3
            raise KeyboardInterrupt
    assert json.loads(seen.read_text()) == []
