"""The paper suite's results, recorded before later changes, do not change.

``tests/reference/paper_suite.json`` was written by ``tests/reference/generate.py`` from
the code as it stood before the architecture change (commit b32bf7f): the 14 runs of the
paper suite on both plants, through the ROS-free loop. Every default of the
configuration is the paper's ideal plant, so these runs must come out the same, to
round-off (``generate.py --check`` tells whether they are identical bit for bit).

Round-off here is a machine's: on the machine and BLAS kernel that recorded the file the
runs are identical bit for bit, but the FE eigenproblem and the matrix exponential round
differently with another OpenBLAS kernel, and the ill-conditioned FE model carries that
into the signals. Measured on one machine (AMD EPYC, AVX2), between the OpenBLAS kernels
Haswell, SandyBridge, Nehalem and Prescott (``OPENBLAS_CORETYPE``) and the recorded file,
as a fraction of each signal's peak: at most 4.8e-11 of the hub angle, 2.9e-8 of the
sensor voltage and 1.3e-7 of the actuator voltage, and 1.0e-9 of an estimate; the flag
times agreed exactly. :data:`TOLERANCE` is ten times that, rounded up.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import REPO

from flexarm_ros.model.paths import default_config
from flexarm_ros.runs.closed_loop import run_closed_loop
from flexarm_ros.runs.scenarios import load_suite

REFERENCE = json.loads((REPO / "tests" / "reference" / "paper_suite.json").read_text())
EVERY = 100
TOLERANCE = {"hub_angle": 5e-10, "sensor_voltage": 3e-7, "actuator_voltage": 2e-6}
"""The largest difference from the recorded samples, as a fraction of the signal's peak."""
ESTIMATE_RTOL = 2e-8
"""The largest relative difference of a final estimate."""
PLANTS = {"paper": {}, "full": {"plant": {"modes": "all"}}}


@pytest.mark.timeout(300)
@pytest.mark.parametrize("plant", sorted(PLANTS))
def test_paper_suite_matches_the_recorded_results(plant: str) -> None:
    suite = load_suite("paper").scenarios
    assert len(suite) == 14
    for sc in suite:
        ref = REFERENCE[f"{plant}/{sc.name}"]
        h = run_closed_loop(sc.config(default_config(), PLANTS[plant]), sc.duration_s,
                            sc.adaptive_ppf)
        assert h.flag_time_s == ref["flag_time_s"], sc.name
        np.testing.assert_allclose(h.final_estimates_hz, ref["final_estimates_hz"],
                                   rtol=ESTIMATE_RTOL, atol=0, err_msg=sc.name)
        for name, fraction in TOLERANCE.items():
            recorded = np.asarray(ref[name])
            np.testing.assert_allclose(getattr(h, name)[::EVERY], recorded, rtol=0,
                                       atol=fraction * np.max(np.abs(recorded)),
                                       err_msg=f"{sc.name} {name}")
