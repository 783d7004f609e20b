"""Scaling: model build and step cost against elements, and modal truncation."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import time
from collections.abc import Iterator
from statistics import median

import numpy as np

from flexarm_ros.model import plant as plant_module
from flexarm_ros.model.config import ModelConfig, load_model_config
from flexarm_ros.model.paths import default_config
from flexarm_ros.model.plant import Plant, build_plant_model
from flexarm_ros.runs.closed_loop import run_closed_loop
from flexarm_ros.runs.scenarios import load_scenario

STEPS = 5000


def _cfg(elements: int | None = None, modes: int | str = "all") -> ModelConfig:
    cfg = load_model_config(default_config())
    beam = cfg.beam if elements is None else dataclasses.replace(cfg.beam, elements=elements)
    return dataclasses.replace(cfg, beam=beam, plant=dataclasses.replace(cfg.plant,
                                                                         modes=modes))


def _pd_slew(plant: Plant, steps: int) -> tuple[np.ndarray, np.ndarray, float]:
    """A PD slew; returns hub angle, sensor voltage and the wall time per step."""
    theta, volts = np.zeros(steps), np.zeros(steps)
    t0 = time.perf_counter()
    for k in range(steps):
        s = plant.sample()
        theta[k], volts[k] = s.hub_angle, s.sensor_voltage
        plant.step(55 * (0.5 - s.hub_angle) - 45 * s.hub_rate, 0.0)
    return theta, volts, (time.perf_counter() - t0) / steps


@contextlib.contextmanager
def _dense() -> Iterator[None]:
    """Within the block, every new plant steps ``Ad`` as a dense matrix (as before
    2026-12-25), whatever its zeros."""
    original = plant_module.plant_matrices
    plant_module.plant_matrices = functools.partial(original, sparse=False)
    try:
        yield
    finally:
        plant_module.plant_matrices = original


def _loop_s(n: int, duration: float) -> float:
    """Wall time of the ROS-free loop's ``pd`` run of ``duration`` on the all-modes
    model of ``n`` elements [s], its model's build included."""
    cfg = load_scenario("pd").config(default_config(), {"plant": {"modes": "all"},
                                                        "beam": {"elements": n}})
    t0 = time.perf_counter()
    run_closed_loop(cfg, duration, False)
    return time.perf_counter() - t0


def _loop_step_us(n: int, duration: float) -> float:
    """The loop's time per sample [us]: a run of ``duration`` less one of 0.01 s (the
    build of the model, its ZOH's exponential of the whole state, is in both)."""
    return (_loop_s(n, duration) - _loop_s(n, 0.01)) / (duration * 1000.0 - 10.0) * 1e6


def elements(counts: tuple[int, ...] = (20, 50, 100, 200), repeats: int = 3,
             loop_s: float = 5.0) -> list[str]:
    """Build time (assembly, eigensolution, ZOH) and step cost of the full model, with
    ``Ad`` stepped through its nonzero entries and as a dense matrix, taking turns."""
    rows = []
    for n in counts:
        cfg = _cfg(n)
        builds = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            pm = build_plant_model(cfg)
            builds.append(time.perf_counter() - t0)
        nonzero = int(np.count_nonzero(pm.ad))
        steps: dict[bool, list[float]] = {True: [], False: []}
        loops: dict[bool, list[float]] = {True: [], False: []}
        _loop_s(n, 0.01)                           # the kernels compiled
        with _dense():
            _loop_s(n, 0.01)
        for _ in range(repeats):
            for sparse in (True, False):
                with contextlib.nullcontext() if sparse else _dense():
                    steps[sparse].append(_pd_slew(Plant(pm), 2000)[2])
                    loops[sparse].append(_loop_step_us(n, loop_s))
        rows.append(f"| {n} | {2 * n} | {nonzero} of {pm.ad.size} | "
                    f"{median(builds) * 1000:.1f} | {median(steps[True]) * 1e6:.1f} | "
                    f"{median(steps[False]) * 1e6:.1f} | {median(loops[True]):.1f} | "
                    f"{median(loops[False]):.1f} |")
    return ["## Scaling with the number of elements (full model, all modes)", "",
            "| elements | flexible modes | nonzero in Ad | build [ms] | step [us] | "
            "step, Ad dense [us] | loop step [us] | loop step, Ad dense [us] |",
            "|---|---|---|---|---|---|---|---|", *rows, "",
            f"Median of {repeats}, the two forms taking turns. A step is one sample and one "
            "exact ZOH update through `Plant` (Python calls included); a loop step is a "
            f"sample of the ROS-free `pd` run (`run_closed_loop`, compiled), from runs of "
            f"{loop_s:g} s and 0.01 s (the model's build taken out). The ideal "
            "beam's `Ad` is block diagonal, and the kernel steps it through its nonzero "
            "entries (`flexarm_ros.model.plant_kernels.propagate`, bit for bit the dense "
            "product's result); \"Ad dense\" is the kernel as it was before.", ""]


def truncation(modes: tuple[int | str, ...] = (2, 5, 10, "all"), repeats: int = 3
               ) -> list[str]:
    """Step cost and error against the full model for a 5 s PD slew."""
    full_theta, full_v, _ = _pd_slew(Plant(build_plant_model(_cfg())), STEPS)
    rows = []
    for m in modes:
        pm = build_plant_model(_cfg(modes=m))
        runs = [_pd_slew(Plant(pm), STEPS) for _ in range(repeats)]
        theta, volts, _ = runs[0]
        step = median(r[2] for r in runs)
        rows.append(f"| {m} | {step * 1e6:.1f} | {np.abs(theta - full_theta).max():.2e} | "
                    f"{np.abs(volts - full_v).max():.2e} |")
    return ["## Modal truncation (20 elements, 5 s PD slew)", "",
            "| flexible modes kept | step [us] | max hub-angle error [rad] "
            "| max sensor-voltage error [V] |", "|---|---|---|---|", *rows, "",
            "Errors against the full 40-mode model over the same slew.", ""]
