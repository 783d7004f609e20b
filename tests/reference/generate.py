"""Record (or check) the paper suite's results on the ROS-free loop.

``python tests/reference/generate.py`` writes ``paper_suite.json`` beside this file: for
each of the 14 scenarios of ``config/suites/paper.yaml`` on both plants (rigid + 2 modes,
and the full FE model), the flag time, the final estimates, a SHA-256 of every history
array, and every 100th sample of the hub angle, the sensor voltage and the actuator
voltage. ``--check`` compares the current code with the file and prints the OpenBLAS
kernels in use and, per run, whether the histories are identical bit for bit, and if
not the largest difference of each stored signal as a fraction of its peak (another
kernel rounds the FE model differently: ``tests/test_reference.py``).

The file was written from commit b32bf7f, before the architecture change, and is the
reference that ``tests/test_reference.py`` holds every later change to.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
REFERENCE = HERE / "paper_suite.json"
EVERY = 100
"""Subsampling of the stored histories (300 points of a 30 s run at 1 kHz)."""
PLANTS = {"paper": {}, "full": {"plant": {"modes": "all"}}}
ARRAYS = ("hub_angle", "hub_rate", "reference", "torque", "applied_torque", "sensor_voltage",
          "actuator_voltage", "tip_deflection", "estimates_hz", "converged", "error")
STORED = ("hub_angle", "sensor_voltage", "actuator_voltage")


def _run_suite() -> dict[str, dict[str, Any]]:
    """Every scenario of the paper suite on both plants, as the suite configures them."""
    sys.path.insert(0, str(HERE.parents[1]))
    from flexarm_ros.model.paths import default_config
    from flexarm_ros.runs.closed_loop import run_closed_loop
    from flexarm_ros.runs.scenarios import load_suite

    out: dict[str, dict[str, Any]] = {}
    for plant, extra in PLANTS.items():
        for sc in load_suite("paper").scenarios:
            cfg = sc.config(default_config(), extra)
            h = run_closed_loop(cfg, sc.duration_s, sc.adaptive_ppf)
            hashes = {name: hashlib.sha256(np.ascontiguousarray(getattr(h, name))
                                           .tobytes()).hexdigest() for name in ARRAYS}
            out[f"{plant}/{sc.name}"] = {
                "flag_time_s": h.flag_time_s,
                "final_estimates_hz": [float(f) for f in h.final_estimates_hz],
                "sha256": hashes,
                **{name: [float(v) for v in getattr(h, name)[::EVERY]] for name in STORED},
            }
    return out


def blas_kernels() -> str:
    """The OpenBLAS kernel numpy's and scipy's wheels picked for this CPU (the runs are
    identical bit for bit only under the kernel that recorded the file; set
    ``OPENBLAS_CORETYPE`` to choose another)."""
    import ctypes
    import glob

    import scipy

    found = []
    for package, symbol in ((np, "scipy_openblas_get_corename64_"),
                            (scipy, "scipy_openblas_get_corename")):
        root = Path(package.__file__).resolve().parent
        libs = glob.glob(str(root.parent / f"{root.name}.libs" / "libscipy_openblas*.so"))
        try:
            get = getattr(ctypes.CDLL(libs[0]), symbol)
            get.restype = ctypes.c_char_p
            found.append(f"{root.name} {get().decode()}")
        except (IndexError, OSError, AttributeError):
            found.append(f"{root.name} unknown")
    return ", ".join(found)


def largest_difference(run: dict[str, Any], ref: dict[str, Any]) -> str:
    """The largest difference of each stored signal, as a fraction of its peak."""
    parts = []
    for name in STORED:
        recorded = np.asarray(ref[name])
        diff, peak = np.max(np.abs(np.asarray(run[name]) - recorded)), np.max(np.abs(recorded))
        parts.append(f"{name} {diff / peak:.1e}" if peak > 0 else
                     f"{name} {diff:.1e} (absolute: recorded all zero)")
    return "largest difference of the peak: " + ", ".join(parts)


def main() -> int:
    """Write the reference, or with --check compare the code with it."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args()
    runs = _run_suite()
    if not args.check:
        REFERENCE.write_text(json.dumps(runs, separators=(",", ":")) + "\n")
        print(f"wrote {REFERENCE} ({len(runs)} runs)")
        return 0
    ref = json.loads(REFERENCE.read_text())
    print(f"BLAS kernels: {blas_kernels()}")
    same = 0
    for key, run in runs.items():
        diff = [n for n in ARRAYS if run["sha256"][n] != ref[key]["sha256"][n]]
        same += not diff
        print(f"{key:28} {'identical' if not diff else 'differs: ' + ', '.join(diff)}")
        if diff:
            print(f"{'':28} {largest_difference(run, ref[key])}")
    print(f"{same} of {len(runs)} runs identical bit for bit")
    return 0 if same == len(runs) else 1


if __name__ == "__main__":
    sys.exit(main())
