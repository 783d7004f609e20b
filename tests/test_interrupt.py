"""Ctrl-C of a running graph, as a terminal sends it (SIGINT to the whole process group):
no [FATAL], no traceback and no rcl error in any node's log or on the terminal, exit 1 saying
'interrupted', and the bag recorded so far complete."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from conftest import dask_workers, flexarm_while, gone

from flexarm_ros.bag.reader import read_run
from flexarm_ros.ros import contract as c


def _recording(bag_root: Path, timeout_s: float = 120.0) -> None:
    """Wait until the run's bag holds more than its first chunks (the graph is running)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        bags = list(bag_root.glob("*/*.mcap"))
        if bags and bags[0].stat().st_size > 300_000:
            return
        time.sleep(0.1)
    raise AssertionError("the run never recorded")


@pytest.mark.timeout(300)
@pytest.mark.parametrize("layout", [[], ["--in-process"]], ids=["processes", "in-process"])
def test_ctrl_c_of_a_running_graph_is_clean(tmp_path: Path, layout: list[str]) -> None:
    def ctrl_c(proc: subprocess.Popen[str]) -> None:
        _recording(tmp_path)
        os.killpg(proc.pid, signal.SIGINT)                # the terminal's Ctrl-C

    _, status, _, err = flexarm_while(["run", "pd_appf", "--duration", "60", "--bag-dir",
                                       str(tmp_path), *layout], ctrl_c, timeout_s=120)
    assert status == 1, err
    assert "interrupted" in err and "Traceback" not in err and "[FATAL]" not in err, err
    assert "Failed to publish log message" not in err, err
    (bag,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert not (bag / "command.key").exists(), "the run's key outlived it"
    for log in (bag / "logs").glob("*.log"):
        text = log.read_text()
        assert "[FATAL]" not in text and "Traceback" not in text, f"{log.name}:\n{text}"
        # a node logging its last line after the signal shut its context down: rcl
        # printed its own error under it (flexarm_ros.ros.spin.log_at_exit)
        assert "Failed to publish log message" not in text, f"{log.name}:\n{text}"
    hub = read_run(bag).series[c.HUB_STATE.name]          # complete up to the interrupt
    assert hub.t.size > 100
    # ... and no further: the graph stopped at the Ctrl-C, not at the end of its 60 s
    # (in one process rclpy's EventsExecutor kept spinning while events kept coming,
    # and the run went on to its end: flexarm_ros.ros.spin.Waker)
    assert hub.t[-1] < 30.0, f"{hub.t[-1]:.1f} s of 60 s recorded after the Ctrl-C"


@pytest.mark.timeout(300)
def test_ctrl_c_of_a_suite_with_runs_side_by_side_closes_every_bag(tmp_path: Path) -> None:
    """``flexarm suite paper --jobs 2``: the runs go in Dask workers, which ignore the
    terminal's Ctrl-C; the suite tells each to stop its run, and every bag, finished or
    cut short, is closed (its MCAP summary written, read by the mcap library itself).
    The workers are gone after the exit."""
    from mcap.reader import make_reader

    def ctrl_c(proc: subprocess.Popen[str]) -> list[int]:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:    # a run ended (the largest bag), two under way
            bags = sorted(tmp_path.glob("*/*/*.mcap"), key=lambda p: p.stat().st_size)
            if len(bags) >= 3 and bags[-1].stat().st_size > 300_000:  # one run ended
                break
            time.sleep(0.1)
        else:
            raise AssertionError("the suite never began a third run")
        workers = dask_workers(proc.pid)
        assert len(workers) == 2, workers
        os.killpg(proc.pid, signal.SIGINT)                # the terminal's Ctrl-C
        return workers

    workers, status, _, err = flexarm_while(["suite", "paper", "--in-process", "--jobs", "2",
                                             "--bag-dir", str(tmp_path)], ctrl_c,
                                            timeout_s=120)
    assert status == 1, err
    assert "interrupted" in err and "Traceback" not in err, err
    assert not gone(workers, 30.0), "a worker outlived the suite"
    spans = {}
    for bag in tmp_path.glob("*/*/*.mcap"):
        with bag.open("rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics is not None, f"{bag}: not closed"
        assert not (bag.parent / "command.key").exists(), f"{bag.parent}: its key outlived it"
        stats = summary.statistics
        spans[bag.parent.name] = (stats.message_end_time - stats.message_start_time) / 1e9
    assert len(spans) >= 3, spans
    assert min(spans.values()) < 29.0, spans        # a run cut short, and its bag closed
    _check_index(tmp_path, least=1)


@pytest.mark.timeout(300)
def test_ctrl_c_of_a_suite_run_by_run_keeps_its_index(tmp_path: Path) -> None:
    """``flexarm suite paper --jobs 1``: Ctrl-C in the second run; the suite's index is
    written all the same, with the first run in it and the rest named not finished."""
    def ctrl_c(proc: subprocess.Popen[str]) -> None:
        deadline = time.monotonic() + 180
        while len(list(tmp_path.glob("*/*/*.mcap"))) < 2:
            assert time.monotonic() < deadline, "the suite never began its second run"
            time.sleep(0.1)
        os.killpg(proc.pid, signal.SIGINT)

    _, status, _, err = flexarm_while(["suite", "paper", "--in-process", "--jobs", "1",
                                       "--duration", "4", "--bag-dir", str(tmp_path)],
                                      ctrl_c, timeout_s=120)
    assert status == 1 and "interrupted" in err and "Traceback" not in err, err
    _check_index(tmp_path, least=1)


def _check_index(root: Path, least: int) -> None:
    """The interrupted suite's ``suite.json``: ``interrupted``, the runs that ended (at
    least ``least``, each with its bag), and every other scenario of the suite named in
    ``not_finished``, none twice."""
    import json

    from flexarm_ros.runs.scenarios import load_suite

    indexes = list(root.glob("*/suite.json"))
    assert len(indexes) == 1, f"the interrupted suite left {len(indexes)} suite.json"
    summary = json.loads(indexes[0].read_text())
    assert summary["interrupted"] is True, summary
    ended = [r["scenario"] for r in summary["runs"]]
    assert len(ended) >= least, summary
    assert all(r["status"] == 0 and Path(r["bag"]).is_dir() for r in summary["runs"]), summary
    names = [s.name for s in load_suite("paper").scenarios]
    assert sorted(ended + summary["not_finished"]) == sorted(names), summary
    assert summary["not_finished"], summary           # the run under way did not end
