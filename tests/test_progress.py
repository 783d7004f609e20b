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
