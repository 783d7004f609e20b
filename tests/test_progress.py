"""What a terminal's ``flexarm run`` shows while the graph runs in separate processes: a
progress bar that moves with the run, in lockstep (the nodes' once-a-simulated-second
``/diagnostics``) and in realtime (the wall clock since the plant's start; it stood at
0.0 for the whole run while it followed /clock, which a realtime plant does not send)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO

DURATION_S = 3.0


@pytest.mark.timeout(300)
@pytest.mark.parametrize("mode", [
    [], pytest.param(["--realtime"], marks=pytest.mark.realtime)], ids=["lockstep", "realtime"])
def test_the_progress_bar_follows_the_run(tmp_path: Path, mode: list[str]) -> None:
    run = subprocess.run([sys.executable, "-m", "flexarm_ros", "run", "pd", "--duration",
                          str(DURATION_S), "--bag-dir", str(tmp_path), *mode],
                         capture_output=True, text=True, timeout=240, cwd=REPO)
    assert run.returncode == 0, run.stderr[-2000:]
    shown = [float(x) for x in re.findall(rf"([0-9.]+)/{DURATION_S:.1f} sim s", run.stderr)]
    assert shown, run.stderr[-2000:]
    # it moved during the run (the bar closes at the end without a last redraw) and
    # never went back
    assert 1.0 <= max(shown) <= DURATION_S, shown
    assert shown == sorted(shown), shown


@pytest.mark.timeout(300)
@pytest.mark.parametrize("jobs", [1, 2])
def test_a_suites_bar_names_the_runs_under_way(tmp_path: Path, jobs: int) -> None:
    """``flexarm suite``'s bar counts the runs that ended and names those under way: two
    at a time with ``--jobs 2``, one at a time with ``--jobs 1``, each scenario shown."""
    import json

    scenarios = ["pd", "pd_appf", "zv_p10_is", "zvd_p50_is"]
    (tmp_path / "mini.yaml").write_text(json.dumps({"scenarios": scenarios}))
    run = subprocess.run([sys.executable, "-m", "flexarm_ros", "suite",
                          str(tmp_path / "mini.yaml"), "--duration", "0.5", "--in-process",
                          "--jobs", str(jobs), "--bag-dir", str(tmp_path)],
                         capture_output=True, text=True, timeout=240, cwd=REPO)
    assert run.returncode == 0, run.stderr[-2000:]
    shown = [m.group(1).strip() for line in re.split(r"[\r\n]", run.stderr)
             if (m := re.match(r"^([\w, ]*):\s+\d+%\|", line))]
    under_way = [set(d.split(", ")) for d in shown if d]
    assert set().union(*under_way) == set(scenarios), shown
    assert max(len(u) for u in under_way) == jobs, shown
    assert re.search(r"4/4 \[", run.stderr), run.stderr[-2000:]
