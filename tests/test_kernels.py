"""The compiled loop runs the cores' own kernels: it equals the classes the nodes use,
sample for sample, and the kernels give the same numbers run as plain Python."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import PAPER_YAML, REPO

from controllers.config import Config, load_config
from controllers.pd import pd_torque
from controllers.ppf import PpfController, build_ppf
from controllers.reference import ShapedReference
from controllers.rls import RlsEstimator
from controllers.shapers import build_shaper
from flexarm_ros.model.plant import Plant, build_plant_model
from flexarm_ros.runs.closed_loop import Histories, run_closed_loop

DURATION = 3.0          # the flag rises at ~1.2 s: the PPF runs for the rest


def _cfg(modes: int | str, shaper: str) -> Config:
    cfg = load_config(PAPER_YAML)
    return dataclasses.replace(
        cfg, plant=dataclasses.replace(cfg.plant, modes=modes),
        shaper=dataclasses.replace(cfg.shaper, name=shaper, design_error=0.1))


def _class_loop(cfg: Config) -> dict[str, np.ndarray]:
    """The loop of flexarm_ros.runs.closed_loop written with the classes, one call a sample."""
    pm = build_plant_model(cfg.model)
    plant = Plant(pm)
    ref = ShapedReference(build_shaper(cfg.shaper, pm.modes))
    ref.command(cfg.reference)
    rls = RlsEstimator(cfg.rls, pm.dt)
    ppf = PpfController(build_ppf(cfg.ppf, pm.modes), pm.dt)
    angle, volts, v_in, est = [], [], [], []
    applied = 0.0
    for k in range(round(DURATION / pm.dt)):
        s = plant.sample()
        theta_d, rate_d = ref.at(k * pm.dt)
        tau = pd_torque(cfg.pd, theta_d, rate_d, s.hub_angle, s.hub_rate)
        if rls.converged and not ppf.active:
            ppf.activate(rls.frequencies_hz, s.sensor_voltage)
        u = ppf.step(s.sensor_voltage)
        rls.update(applied, s.sensor_voltage)
        angle.append(s.hub_angle)
        volts.append(s.sensor_voltage)
        v_in.append(u)
        est.append(rls.frequencies_hz[:2])
        applied, _ = plant.step(tau, u)
    return {"hub_angle": np.array(angle), "sensor_voltage": np.array(volts),
            "actuator_voltage": np.array(v_in), "estimates_hz": np.array(est),
            "flag_time_s": np.array(rls.converged_at_s)}


def _fields(h: Histories) -> dict[str, np.ndarray]:
    return {"hub_angle": h.hub_angle, "sensor_voltage": h.sensor_voltage,
            "actuator_voltage": h.actuator_voltage, "estimates_hz": h.estimates_hz,
            "flag_time_s": np.array(h.flag_time_s)}


@pytest.mark.timeout(300)
@pytest.mark.parametrize("modes, shaper", [(2, "zvd"), ("all", "zv"), (2, "none")],
                         ids=["paper-zvd", "full-zv", "paper-unshaped"])
def test_compiled_loop_equals_the_classes_bit_for_bit(modes: int | str, shaper: str) -> None:
    cfg = _cfg(modes, shaper)
    compiled = _fields(run_closed_loop(cfg, DURATION, adaptive=True))
    classes = _class_loop(cfg)
    assert 1.0 < float(classes["flag_time_s"]) < DURATION        # the PPF did switch on
    assert np.abs(classes["actuator_voltage"]).max() > 1.0
    for name, value in classes.items():
        np.testing.assert_array_equal(compiled[name], value, err_msg=name)


@pytest.mark.timeout(600)
def test_kernels_as_plain_python_give_the_same_run() -> None:
    """FLEXARM_JIT=0 (the debugging switch) runs the same source uncompiled."""
    script = (
        "import json, dataclasses, sys; sys.path.insert(0, 'tests');"
        "import test_kernels as t; from flexarm_ros.model import kernels as jit;"
        "from flexarm_ros.runs.closed_loop import run_closed_loop;"
        "assert not jit.ENABLED;"
        f"h = run_closed_loop(t._cfg(2, 'zvd'), {DURATION}, adaptive=True);"
        "print(json.dumps({k: v.tolist() for k, v in t._fields(h).items()}))")
    env = {**os.environ, "FLEXARM_JIT": "0"}
    out = subprocess.run([sys.executable, "-c", script], cwd=REPO, env=env, check=True,
                         capture_output=True, text=True, timeout=500)
    plain = json.loads(out.stdout)
    compiled = _fields(run_closed_loop(_cfg(2, "zvd"), DURATION, adaptive=True))
    assert plain["flag_time_s"] == pytest.approx(float(compiled["flag_time_s"]), abs=1e-12)
    for name in ("hub_angle", "sensor_voltage", "actuator_voltage", "estimates_hz"):
        np.testing.assert_allclose(np.array(plain[name]), compiled[name], rtol=1e-9,
                                   atol=1e-12, err_msg=name)


@pytest.mark.timeout(120)
def test_warm_up_leaves_every_core_as_it_was() -> None:
    """The nodes call warm_up() at start-up: it must not touch the state of the run."""
    cfg = _cfg(2, "zvd")
    pm = build_plant_model(cfg.model)
    plant, ref = Plant(pm), ShapedReference(build_shaper(cfg.shaper, pm.modes))
    ref.set_target(0.0, 0.5)
    rls = RlsEstimator(cfg.rls, pm.dt)
    ppf = PpfController(build_ppf(cfg.ppf, pm.modes), pm.dt)
    plant.x[:] = 0.01                                  # a state that a step would change
    before = (plant.x.copy(), ref.steps.head.copy(), rls.theta.copy(), rls.p.copy(),
              rls.k, ppf.active, ppf.filters.eta.copy())
    for core in (plant, ref, rls, ppf):
        core.warm_up()
    after = (plant.x, ref.steps.head, rls.theta, rls.p, rls.k, ppf.active, ppf.filters.eta)
    for a, b in zip(before, after, strict=True):
        np.testing.assert_array_equal(a, b)
    assert plant.k == 0 and plant.rejected == 0


@pytest.mark.timeout(120)
def test_a_bound_plant_steps_as_its_kernels_do_through_a_payload_event() -> None:
    """After warm_up the plant calls its compiled kernels bound to its state
    (kernels.bind). The same plant stepped through numba's dispatcher gives the same
    outputs bit for bit, also after a payload event re-assembles the model in place."""
    from flexarm_ros.model.config import PayloadEvent, RigParams
    from flexarm_ros.model.plant_kernels import advance, outputs

    base = _cfg(2, "zvd").model
    cfg = dataclasses.replace(base, rig=RigParams(payload=(PayloadEvent(0.3, 0.3, 0.0),)))
    bound, through = Plant(build_plant_model(cfg)), Plant(build_plant_model(cfg))
    bound.warm_up()
    assert "Dispatcher" not in type(bound._advance.func).__name__  # bound, not dispatched
    rng = np.random.default_rng(5)
    for tau, v in rng.normal(0.0, [2.0, 3.0], size=(600, 2)):
        a = bound.sample()
        outputs(through.matrices, through.limits, through.rig, through.state)
        assert a == through.sample()
        assert bound.step(tau, v) == advance(through.matrices, through.limits, through.rig,
                                             through.state, float(tau), float(v))[:2]
        through.service()
    assert bound.model.cfg.tip != base.tip            # the event happened on both
    np.testing.assert_array_equal(bound.x, through.x)


def test_a_reference_whose_queue_grows_reads_the_new_queue() -> None:
    """ShapedReference binds its kernel to the step queue; a queue that outgrows its
    four places is replaced, and the reference must follow it (every step counts)."""
    from controllers.reference import reference_at

    cfg = _cfg(2, "zvd")
    shaper = build_shaper(cfg.shaper, build_plant_model(cfg.model).modes)
    ref, twin = ShapedReference(shaper), ShapedReference(shaper)
    for i in range(1, 11):                            # ten steps: the queue grows twice
        ref.set_target(0.5 * i, 0.1 * i)
        twin.set_target(0.5 * i, 0.1 * i)
    for t in np.arange(0.0, 7.0, 0.01):               # the twin through the dispatcher
        assert ref.at(t)[0] == reference_at(twin.table, twin.steps, float(t))
    assert ref.at(6.9)[0] == pytest.approx(1.0, abs=1e-12)   # all ten steps reached


@pytest.mark.timeout(300)
def test_srivc_warm_up_leaves_nothing_to_compile_when_the_actuator_acts() -> None:
    """An RLS node calls warm_up() at its start; a kernel compiled later, in the run,
    stalls the node for a second or more (a realtime run misses its samples). A record
    in which the PPF's actuator acted has wider regressor rows, another compiled
    version: after warm_up, refining on such a record loads or compiles no kernel."""
    script = (
        "import dataclasses, json, math, sys\n"
        "from pathlib import Path\n"
        "from controllers import srivc, srivc_kernels\n"
        "from controllers.config import load_config\n"
        "cfg = load_config(Path('config/rig.yaml'))\n"
        "assert cfg.rls.method == 'srivc' and cfg.rls.friction\n"
        "est = srivc.SrivcEstimator(cfg.rls, 1.0 / cfg.plant.rate_hz)\n"
        "est.warm_up()\n"
        "kernels = [f for m in (srivc, srivc_kernels) for f in vars(m).values()\n"
        "           if hasattr(f, 'signatures')]\n"
        "count = lambda: {f.__name__: len(f.signatures) for f in kernels}\n"
        "before = count()\n"
        "for k in range(4 * est.check_every):      # other signals than warm_up's\n"
        "    est.update(0.2 * math.sin(0.004 * k), 0.05 * math.sin(0.013 * k + 1.0),\n"
        "               hub_rate=0.1 * math.cos(0.004 * k), actuator=0.3 * math.sin(0.021 * k))\n"
        "est.solve()\n"
        "print(json.dumps({'before': before, 'after': count(), 'inputs': est.inputs}))\n")
    out = subprocess.run([sys.executable, "-c", script], cwd=REPO, check=True,
                         capture_output=True, text=True, timeout=280)
    got = json.loads(out.stdout)
    assert got["inputs"] == 3                  # torque, friction and the actuator
    assert got["before"]["regressors"] >= 1
    assert got["after"] == got["before"]


_HOOK = """
import sys
{before}
from flexarm_ros.model.plant_kernels import quantize

assert quantize(0.26, 0.1, 8) == 0.30000000000000004      # a compiled kernel ran
import numba.misc.coverage_support as hook
import coverage                     # importable again once numba is in
print(hook.coverage_available, getattr(hook, "coverage", None) is coverage)
"""


@pytest.mark.parametrize("before, expected", [("", "False False"),
                                              ("import coverage", "True True")],
                         ids=["no coverage running", "coverage imported first"])
def test_numba_skips_its_coverage_hook_unless_coverage_runs(before: str,
                                                             expected: str) -> None:
    """numba imports ``coverage`` when it is installed (90 ms of each process's start);
    a kernel module hides it from numba's import unless coverage was imported first (a
    coverage run), and ``coverage`` stays importable either way."""
    pytest.importorskip("coverage")
    res = subprocess.run([sys.executable, "-c", _HOOK.format(before=before)],
                         capture_output=True, text=True, timeout=120, cwd=REPO)
    assert res.returncode == 0, res.stderr[-2000:]
    assert " ".join(res.stdout.split()[-2:]) == expected


_SCIPY_START = """
import sys
{before}
import numpy
from flexarm_ros.model.modal import modes_of
from flexarm_ros.model.paths import default_config
from flexarm_ros.model.config import load_model_config
from flexarm_ros.model.plant_kernels import quantize

modes = modes_of(load_model_config(default_config()))  # scipy.linalg.eigh ran
assert quantize(0.26, 0.1, 8) == 0.30000000000000004      # a kernel: numba's BLAS check
loaded = [m for m in ("numpy.f2py", "numpy.testing") if m in sys.modules]
import scipy._lib.array_api_compat.numpy as namespace
handed = namespace.testing is numpy.testing and namespace.f2py is numpy.f2py
kept = {{"testing", "f2py"}} <= set(numpy.__all__) & set(dir(numpy))
print(",".join(loaded) or "-", handed, kept, repr(float(modes.frequencies_hz[0])))
"""


@pytest.mark.parametrize("before, loaded", [("", "-"),
                                            ("import numpy.testing", "numpy.testing")],
                         ids=["a run's process", "numpy.testing imported first"])
def test_scipy_starts_without_numpy_f2py_and_testing(before: str, loaded: str) -> None:
    """scipy's copy of numpy's namespace imported numpy.f2py and numpy.testing (130 ms of
    a process's imports here); the model's modes and a compiled kernel need neither,
    scipy's namespace still hands both out on first use, numpy's own listing is whole
    again, and the modes are the same."""
    out = []
    for code in (_SCIPY_START.format(before=before),
                 _SCIPY_START.format(before="import numpy.f2py, numpy.testing")):
        res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             timeout=120, cwd=REPO)
        assert res.returncode == 0, res.stderr[-2000:]
        out.append(res.stdout.split())
    assert out[0][:3] == [loaded, "True", "True"]
    assert out[1][0] == "numpy.f2py,numpy.testing" and out[1][3] == out[0][3]
