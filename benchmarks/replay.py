"""``flexarm replay --fast`` of a 30 s run into a fresh ``rls_node``, timed from outside.

What the README's analysis workflow waits for: the whole ``flexarm replay`` command
(start-up, the wait for the reader, the playing, the last acknowledgement), with the
estimator running as its own process in lockstep (keep-all: it loses nothing).
The factor is the bag's 30 s over that wall time (issue 19's goal: at least 10x).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from statistics import median

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from flexarm_ros.runs.domains import allocate_domain  # noqa: E402

HUB, SENSOR = "/flexarm/hub/state", "/flexarm/pzt/sensor"


def _env(domain: int) -> dict[str, str]:
    return {**os.environ, "ROS_DOMAIN_ID": str(domain),
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


def fast_replay(repeats: int = 5, duration: float = 30.0) -> list[str]:
    """Median wall time of the replay command, with and without the estimator as reader."""
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, "-m", "flexarm_ros", "run", "pd_appf", "--duration",
                        str(duration), "--in-process", "--bag-dir", tmp], check=True,
                       capture_output=True, cwd=REPO, timeout=900)
        bag = next(Path(tmp).iterdir())
        walls: dict[str, list[float]] = {"into rls_node": [], "all topics, no reader": []}
        for _ in range(repeats):
            with allocate_domain() as lease:
                env = _env(lease.domain_id)
                rls = subprocess.Popen([sys.executable, "-m", "flexarm_ros.runs.launch",
                                        "controllers.rls_node", "--ros-args", "-p",
                                        "lockstep:=true"], env=env, cwd=REPO,
                                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                time.sleep(8)      # the estimator is up before the player starts
                t0 = time.time()
                subprocess.run([sys.executable, "-m", "flexarm_ros", "replay", str(bag),
                                "--fast", "--topics", HUB, SENSOR], env=env, cwd=REPO,
                               check=True, capture_output=True, timeout=900)
                walls["into rls_node"].append(time.time() - t0)
                rls.terminate()
                rls.wait(timeout=30)
                t0 = time.time()
                subprocess.run([sys.executable, "-m", "flexarm_ros", "replay", str(bag),
                                "--fast", "--wait", "0"], env=env, cwd=REPO, check=True,
                               capture_output=True, timeout=900)
                walls["all topics, no reader"].append(time.time() - t0)
    rows = [f"| {name} | {median(w):.2f} | {duration / median(w):.1f} |"
            for name, w in walls.items()]
    return ["## Replay: `flexarm replay --fast` of a 30 s pd_appf bag", "",
            f"Whole command, median of {repeats}; the factor is 30 s of bag over the wall "
            "time (goal: at least 10x).", "",
            "| replay | wall [s] | x real time |", "|---|---|---|", *rows, ""]
