"""The paper's claims, checked on the bags of `flexarm suite paper` (both plants).

The two suites run at the same time, in process, each on its own ROS domain, each one
run at a time (``--jobs 1``: two runs at once already fill this machine's two cores):
28 runs of 30 s. The claims are read from the bags, as `flexarm report` reads them.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flexarm_ros.report.catalog import Bag, find_bags, load_bag
from flexarm_ros.report.metrics import metrics

ADAPTIVE = ["pd_appf"] + [f"{s}_{e}_is_appf" for s in ("zv", "zvd", "zvdd")
                          for e in ("p50", "p10")]
SHAPED = [(s, e) for s in ("zv", "zvd", "zvdd") for e in ("p50", "p10")]


@pytest.fixture(scope="module")
def suites(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Bag]]:
    root = tmp_path_factory.mktemp("suites")
    procs = {plant: subprocess.Popen(
        [sys.executable, "-m", "flexarm_ros", "suite", "paper", "--plant", plant,
         "--in-process", "--jobs", "1", "--json", "--bag-dir", str(root / plant)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for plant in ("paper", "full")}
    out = {}
    for plant, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=1500)
        assert proc.returncode == 0, stderr[-3000:]
        folder = Path(json.loads(stdout)["folder"])
        out[plant] = {b.scenario: b for b in (load_bag(p) for p in find_bags([folder]))}
        assert len(out[plant]) == 14
    return out


def _residual(bag: Bag) -> float:
    return metrics(bag.data).residual_sensor_v


@pytest.mark.timeout(1800)
@pytest.mark.parametrize("plant, tolerance", [("paper", 5e-3), ("full", 3e-2)])
def test_estimates_within_tolerance_of_the_models_frequencies(
        suites: dict[str, dict[str, Bag]], plant: str, tolerance: float) -> None:
    for name in ADAPTIVE:
        bag = suites[plant][name]
        m = metrics(bag.data)
        np.testing.assert_allclose(m.estimates_hz, bag.model_hz, rtol=tolerance,
                                   err_msg=f"{plant} {name}")


@pytest.mark.timeout(1800)
@pytest.mark.parametrize("plant", ["paper", "full"])
def test_adaptive_ppf_cuts_each_shapers_residual_tenfold(
        suites: dict[str, dict[str, Bag]], plant: str) -> None:
    runs = suites[plant]
    for shaper, err in SHAPED:
        alone = _residual(runs[f"{shaper}_{err}_is"])
        combined = _residual(runs[f"{shaper}_{err}_is_appf"])
        assert combined * 10 <= alone, f"{plant} {shaper} {err}: {combined} vs {alone}"


@pytest.mark.timeout(1800)
@pytest.mark.parametrize("plant", ["paper", "full"])
def test_shaper_only_residual_falls_from_zv_to_zvd_to_zvdd_at_plus_50(
        suites: dict[str, dict[str, Bag]], plant: str) -> None:
    runs = suites[plant]
    zv, zvd, zvdd = (_residual(runs[f"{s}_p50_is"]) for s in ("zv", "zvd", "zvdd"))
    assert zv > zvd > zvdd


@pytest.mark.timeout(1800)
@pytest.mark.parametrize("plant", ["paper", "full"])
def test_pd_with_adaptive_ppf_leaves_a_tenth_of_pd_alone(
        suites: dict[str, dict[str, Bag]], plant: str) -> None:
    runs = suites[plant]
    assert _residual(runs["pd_appf"]) * 10 <= _residual(runs["pd"])
