"""Kernel calls from Python: through numba's dispatcher, and bound (``kernels.bind``).

A node calls one compiled kernel per sample and core. The dispatcher types every
argument at every call; a bound call goes straight to the compiled version. Both run
on the same state here, taking turns, and the figure is the median per call.
"""

from __future__ import annotations

import timeit
from collections.abc import Callable
from statistics import median
from typing import Any

from controllers.config import load_config
from controllers.ppf import PpfController, build_ppf, ppf_filters
from controllers.reference import ShapedReference, reference_at
from controllers.rls import RlsEstimator, rls_update
from flexarm_ros.model.config import load_model_config
from flexarm_ros.model.kernels import bind
from flexarm_ros.model.paths import default_config
from flexarm_ros.model.plant import Plant, build_plant_model
from flexarm_ros.model.plant_kernels import advance

CALLS = 20000
ROUNDS = 7


def _cases() -> list[tuple[str, Callable[[], Any], Callable[[], Any]]]:
    cfg = load_config(default_config())
    plant = Plant(build_plant_model(load_model_config(default_config())))
    plant.warm_up()
    m, lim, rig, s = plant.matrices, plant.limits, plant.rig, plant.state
    rls = RlsEstimator(cfg.rls, plant.model.dt)
    fm, fs = rls.filters.matrices, rls.filters.state
    ref = ShapedReference(None, 0.0)
    ppf = PpfController(build_ppf(cfg.ppf, plant.model.modes, cfg.modal), plant.model.dt)
    bound = [bind(advance, m, lim, rig, s, floats=2),
             bind(rls_update, fm, fs, rls.constants, rls.state, floats=2),
             bind(reference_at, ref.table, ref.steps, floats=1),
             bind(ppf_filters, ppf.filters, floats=2)]
    return [
        ("plant `advance`", lambda: advance(m, lim, rig, s, 0.0, 0.0),
         lambda: bound[0](0.0, 0.0)),
        ("RLS `rls_update`", lambda: rls_update(fm, fs, rls.constants, rls.state, 0.0, 0.0),
         lambda: bound[1](0.0, 0.0)),
        ("shaper `reference_at`", lambda: reference_at(ref.table, ref.steps, 0.0),
         lambda: bound[2](0.0)),
        ("PPF `ppf_filters`", lambda: ppf_filters(ppf.filters, 0.0, 1.0),
         lambda: bound[3](0.0, 1.0)),
    ]


def calls() -> list[str]:
    """The table of per-call times [us], dispatcher against bound."""
    rows = []
    for name, via_dispatcher, direct in _cases():
        a, b = [], []
        for _ in range(ROUNDS):                 # taking turns
            a.append(timeit.timeit(via_dispatcher, number=CALLS) / CALLS * 1e6)
            b.append(timeit.timeit(direct, number=CALLS) / CALLS * 1e6)
        rows.append(f"| {name} | {median(a):.2f} | {median(b):.2f} | "
                    f"{median(a) / median(b):.1f} |")
    return ["## Kernel calls from Python (one call per sample and core)", "",
            f"Median of {ROUNDS} rounds of {CALLS} calls each, the two ways taking turns.",
            "", "| kernel | through the dispatcher [us] | bound [us] | ratio |",
            "|---|---:|---:|---:|", *rows, ""]
