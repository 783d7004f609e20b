"""Compile (or load from the on-disk cache) every numba kernel: ``python -m
flexarm_ros.runs.warm`` (``make kernels``), by one short run of the ROS-free loop and a
warm-up of the SRIVC estimator."""

from __future__ import annotations

import dataclasses

from controllers.config import load_config
from controllers.estimator import make_estimator
from flexarm_ros.model.paths import default_config
from flexarm_ros.runs.closed_loop import run_closed_loop


def warm() -> None:
    """Run 1.5 s of the adaptive loop, which calls every kernel once, then the SRIVC
    estimator's own warm-up: its refinement's kernels (``hold_states``,
    ``regressors``) are called from Python only, and an RLS node with ``method: srivc``
    (the rig profile's) compiled them at its start, 4.0 s on an empty cache."""
    cfg = load_config(default_config())
    run_closed_loop(cfg, 1.5, adaptive=True)
    make_estimator(dataclasses.replace(cfg.rls, method="srivc"),
                   1.0 / cfg.plant.rate_hz).warm_up()


if __name__ == "__main__":
    warm()
