"""The robust estimator (SRIVC) and the flag's safety, on the ROS-free loop, against the
model's own frequencies: unbiased under noise where the paper's RLS is not, honest
uncertainty, never a wrong flag, late starts that wait, and re-adaptation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import PAPER_YAML, REPO

from controllers.config import load_config
from controllers.rls_filters import (
    companion,
    polynomial_hold,
    polynomial_hold_block,
    zoh_and_polynomial_hold,
)
from controllers.validation import validate, with_frequency
from flexarm_ros.model.modal import modes_of
from flexarm_ros.model.plant import with_payload
from flexarm_ros.runs.closed_loop import run_closed_loop
from flexarm_ros.runs.scenarios import load_scenario
from flexarm_ros.runs.sweep.store import read_results
from flexarm_ros.runs.trials import Trial, run_trial

BASE = load_config(PAPER_YAML)
RIG = load_config(REPO / "config" / "rig.yaml")


def _errors(results: list) -> np.ndarray:
    return np.array([r.error for r in results])


@pytest.mark.timeout(300)
def test_srivc_is_unbiased_at_20_mv_where_the_papers_rls_is_not() -> None:
    """Paper plant, 20 mV RMS and a 12-bit ADC, 20 seeds: SRIVC within 0.5 % and its flag
    within 15 s in each; the paper's RLS on the same data is tens of percent off."""
    trials = [Trial("srivc", "paper", 0.02, 12, seed=s) for s in range(20)]
    robust = [run_trial(BASE, t) for t in trials]
    assert all(r.flag_s is not None and r.flag_s <= 15.0 for r in robust)
    assert _errors(robust).max() < 5e-3
    paper = [run_trial(BASE, dataclasses.replace(t, method="paper")) for t in trials[:3]]
    assert all(r.flag_s is None for r in paper)          # it fails safe, but is lost:
    assert all(r.error > 0.1 for r in paper)             # the second mode +60 %


@pytest.mark.timeout(300)
@pytest.mark.parametrize("plant, tolerance", [("full", 1e-2)])
def test_srivc_on_the_full_fe_plant_at_20_mv(plant: str, tolerance: float) -> None:
    results = [run_trial(BASE, Trial("srivc", plant, 0.02, 12, seed=s)) for s in range(6)]
    assert all(r.flag_s is not None for r in results)
    assert _errors(results).max() < tolerance


@pytest.mark.timeout(300)
@pytest.mark.parametrize("plant, tolerance", [("paper", 5e-3), ("full", 1e-2)])
def test_srivc_on_the_rig_profile(plant: str, tolerance: float) -> None:
    """The rig profile (config/rig.yaml: noise, converters, encoder, delay, amplifier,
    friction) on both plants, several seeds."""
    for seed in range(4):
        cfg = dataclasses.replace(
            RIG, rig=dataclasses.replace(RIG.rig, seed=seed),
            plant=dataclasses.replace(RIG.plant, modes=2 if plant == "paper" else "all"))
        h = run_closed_loop(cfg, 15.0, adaptive=True)
        truth = modes_of(cfg.model).frequencies_hz[:2]
        assert h.flag_time_s is not None, seed
        np.testing.assert_allclose(h.final_estimates_hz, truth, rtol=tolerance)


@pytest.mark.timeout(300)
def test_the_uncertainty_the_flag_uses_is_honest() -> None:
    """Across 12 seeds the errors of the second mode are of the size of the standard
    deviation the estimator reports for it (none beyond 4 of them)."""
    from controllers.srivc import SrivcEstimator

    ratios = []
    for seed in range(12):
        cfg = dataclasses.replace(
            BASE, rls=dataclasses.replace(BASE.rls, method="srivc"),
            rig=dataclasses.replace(BASE.rig, sensor_noise_v=0.02, adc_bits=12, seed=seed))
        h = run_closed_loop(cfg, 3.0, adaptive=False)
        est = SrivcEstimator(cfg.rls, 1e-3)
        for tau, v, rate in zip(h.applied_torque, h.sensor_voltage, h.hub_rate, strict=True):
            est.update(tau, v, hub_rate=rate)
        truth = modes_of(cfg.model).frequencies_hz[1]
        last = est.checks[-1]
        ratios.append((last.frequencies_hz[1] / truth - 1) / last.relative_sigma[1])
    ratios = np.abs(np.array(ratios))
    assert ratios.max() < 4.0
    assert np.sqrt(np.mean(ratios**2)) > 0.2              # the sigma is not inflated either


@pytest.mark.timeout(900)
@pytest.mark.parametrize("method, count, noise, least", [("srivc", 600, 0.05, 75),
                                                         ("paper", 250, 0.005, 10)])
def test_never_a_wrong_flag(tmp_path, method: str, count: int, noise: float,
                            least: int) -> None:
    """The flag_safety sweep on a LocalCluster: random runs over noise 0-50 mV, tip masses
    0-0.5 kg, friction, delays 0-2 samples, both plants and estimator starts 0-10 s. No
    flag with an estimate more than 1 % off the model's own frequencies, recomputed here
    from each run's tip mass. Not vacuous: a quarter of the SRIVC runs flag (the paper's
    RLS, biased by noise, flags only in the quietest few)."""
    import json
    import subprocess
    import sys

    text = (REPO / "config" / "sweeps" / "flag_safety.yaml").read_text()
    spec_file = tmp_path / "flags.yaml"
    spec_file.write_text(text.replace("samples: 600", f"samples: {count}").replace(
        "rls.method: {values: [srivc]}", f"rls.method: {{values: [{method}]}}").replace(
        "uniform: [0.0, 0.05]", f"uniform: [0.0, {noise}]"))
    # the whole command, in a process of its own: the LocalCluster forks its workers,
    # and a fork of this test process (ROS and executor threads left by earlier tests)
    # once hung for 900 s
    res = subprocess.run([sys.executable, "-m", "flexarm_ros", "sweep", str(spec_file),
                          "--out", str(tmp_path / "out"), "--workers", "2", "--json"],
                         capture_output=True, text=True, timeout=840, cwd=REPO)
    assert res.returncode == 0, res.stderr[-2000:]
    summary = json.loads(res.stdout)
    rows = read_results(tmp_path / "out").to_pylist()
    assert summary["failed"] == 0 and sorted(r["index"] for r in rows) == list(range(count))
    assert {r["rls.method"] for r in rows} == {method}
    assert {r["plant.modes"] for r in rows} == {"2", "all"}      # mixed kinds: as text
    flagged = [r for r in rows if r["flagged"]]
    wrong = []
    for r in flagged:
        tip = dataclasses.replace(BASE.tip, mass=r["tip.mass"])
        truth = modes_of(dataclasses.replace(
            BASE, tip=tip, plant=dataclasses.replace(
                BASE.plant, modes=2 if r["plant.modes"] == "2" else "all")
        ).model).frequencies_hz[:2]
        error = np.max(np.abs(np.array([r["est_1_hz"], r["est_2_hz"]]) / truth - 1.0))
        assert error == pytest.approx(r["est_error"], rel=1e-9, abs=1e-12)
        if not error <= 0.01:
            wrong.append((r["index"], error))
    print(f"{method}: {len(flagged)} flags of {count}, {len(wrong)} wrong")
    assert wrong == []
    assert len(flagged) >= least


@pytest.mark.timeout(300)
@pytest.mark.parametrize("method", ["srivc", "paper"])
def test_an_estimator_started_late_converges_right_or_waits(method: str) -> None:
    """Started 0.3-6 s into a PD slew at 5 mV: a flag, if any, is right."""
    for start in (0.3, 0.8, 1.5, 3.0, 6.0):
        r = run_trial(BASE, Trial(method, "paper", 0.005, 12, start_s=start, seed=1))
        assert not r.wrong_flag, (start, r.estimates_hz, r.truth_hz)


@pytest.mark.timeout(300)
def test_srivc_started_at_rest_before_a_slew_flags_on_it_whatever_its_start(
        tmp_path) -> None:
    """config/rig.yaml at 500 Hz (as tests/test_late_start.py runs the graph), the slew
    at 6 s, the estimator started at 40 times from 1.0 to 2.96 s (every 50.3 ms: on no
    grid of the sample period or the 0.25 s checks). Its record begins with the plant at
    rest and noise alone; the slew must bring the flag with both modes within 1 %.
    Before the fix in SrivcEstimator.solve, 10 of these 40 starts never flagged: a stable
    model of the noise, from which every refinement after the slew was unstable."""
    config = tmp_path / "late.yaml"
    config.write_text(f"base: {REPO / 'config' / 'rig.yaml'}\n"
                      "reference: {start_s: 6.0}\nplant: {rate_hz: 500.0}\n")
    cfg = load_scenario("pd_appf").config(config)
    truth = modes_of(cfg.model).frequencies_hz[:2]
    waited = []
    for start in 1.0 + 0.0503 * np.arange(40):
        h = run_closed_loop(cfg, 9.0, True, estimator_start_s=float(start))
        if h.flag_time_s is None:
            waited.append((round(float(start), 4), h.final_estimates_hz.round(2).tolist()))
            continue
        assert h.flag_time_s > 6.0, (start, h.flag_time_s)
        np.testing.assert_allclose(h.final_estimates_hz, truth, rtol=1e-2,
                                   err_msg=f"started at {start:.4f} s")
    assert not waited, f"no flag (start [s], estimates [Hz]): {waited}"


@pytest.mark.timeout(300)
def test_srivc_flags_right_whatever_the_phase_of_its_record_restarts(tmp_path) -> None:
    """config/rig.yaml at 200 Hz (the external-driver test's rate), the slew at 6 s, the
    estimator started at each of 201 consecutive samples (every phase of the record's
    restarts in the rest before the slew: one per ``2 rest_s`` and a sample), and at
    sample 238. Each run must flag, with both modes within 1 %.

    Before the fixes of this test's commit, of the starts at samples 0-401: 2 flagged
    10.657 Hz for 10.434 (2.1 % off; samples 197 and 398), because the record restarted
    on the last quiet sample, so its first torque was the slew's first, which
    zoh_states dropped (at rest at its first sample, not before it); and the start at
    238 never flagged: it kept a model of the rest and the slew's first 10 samples
    (fit >= WARM_START_FIT) while every refinement from it was unstable."""
    config = tmp_path / "phase.yaml"
    config.write_text(f"base: {REPO / 'config' / 'rig.yaml'}\n"
                      "reference: {start_s: 6.0}\nplant: {rate_hz: 200.0}\n")
    cfg = load_scenario("pd_appf").config(config)
    truth = modes_of(cfg.model).frequencies_hz[:2]
    cycle = 2 * round(cfg.rls.rest_s * 200.0) + 1
    assert cycle == 201
    wrong, waited = [], []
    for start in [*range(cycle), 238]:
        h = run_closed_loop(cfg, 16.0, True, estimator_start_s=start / 200.0)
        if h.flag_time_s is None:
            waited.append(start)
        elif np.max(np.abs(h.final_estimates_hz / truth - 1.0)) > 1e-2:
            wrong.append((start, h.final_estimates_hz.round(4).tolist()))
    assert not wrong, f"wrong flags (start sample, estimates [Hz]; truth {truth}): {wrong}"
    assert not waited, f"no flag for the starts at samples {waited}"


def test_the_one_exponential_hold_equals_the_quadrature() -> None:
    a, b = companion(4, 2.0)
    w = 2 * math.pi * 4
    for order in (1, 2, 3):
        ad1, g1 = polynomial_hold(w * a, w * b, 1e-3, order)
        ad2, g2 = polynomial_hold_block(w * a, w * b, 1e-3, order)
        np.testing.assert_allclose(ad2, ad1, rtol=0, atol=1e-15)
        for x, y in zip(g1, g2, strict=True):
            np.testing.assert_allclose(y, x, rtol=1e-12, atol=1e-18)


@pytest.mark.parametrize("order", [0, 1, 2, 3])
def test_the_prefilters_one_exponential_gives_zoh_too(order: int) -> None:
    """SRIVC's prefilter takes the torque path's ZOH from the hold's exponential: it must
    be scipy's ``cont2discrete`` ZOH of the same filter, and the hold the quadrature's."""
    from scipy import signal

    w = 2 * math.pi * 4
    for poles in ((2.0,), (0.3, 1.7)):           # repeated poles, and two pairs apart
        a = np.zeros((4, 4))
        a[:-1, 1:] = np.eye(3)
        a[-1, :] = -np.poly(np.repeat(-np.array(poles), 4 // len(poles)))[1:][::-1]
        b = np.zeros((4, 1))
        b[-1, 0] = 1.0
        ad, bd, g = zoh_and_polynomial_hold(w * a, w * b, 1e-3, order)
        ad_ref, bd_ref, *_ = signal.cont2discrete((w * a, w * b, np.eye(4), 0), 1e-3,
                                                  method="zoh")
        np.testing.assert_allclose(ad, ad_ref, rtol=0, atol=1e-14)
        np.testing.assert_allclose(bd, bd_ref, rtol=1e-12, atol=1e-20)
        ad1, g1 = polynomial_hold(w * a, w * b, 1e-3, order)
        np.testing.assert_allclose(ad, ad1, rtol=0, atol=1e-14)
        for x, y in zip(g1, g, strict=True):
            np.testing.assert_allclose(y, x, rtol=1e-11, atol=1e-18)


def _simulate(u: np.ndarray, b: np.ndarray, a: np.ndarray, omega_r: float, dt: float
              ) -> np.ndarray:
    """``B/A u`` sampled exactly (ZOH), by scipy: independent of the estimator's kernels."""
    from scipy import signal

    num = np.r_[np.zeros(a.size + 1 - b.size), b] * omega_r ** np.arange(0, a.size + 1)
    den = np.r_[1.0, a] * omega_r ** np.arange(0, a.size + 1)
    dnum, dden, _ = signal.cont2discrete((num, den), dt, method="zoh")
    # the torque sample u_k is held over the interval that ends at sample k, from rest
    # before u_0: y_k = C x_k with x_k = Ad x_{k-1} + Bd u_k (dnum's leading 0 dropped)
    return signal.lfilter(np.ravel(dnum)[1:], dden, u)


@pytest.mark.filterwarnings("ignore:Badly conditioned filter coefficients")
def test_validation_refuses_a_mode_the_data_do_not_contain() -> None:
    """The case of an estimator started late: the record carries a ringing the model
    cannot explain (the plant's motion before the start) and a torque that barely
    excites the second mode. The fit is still 0.99 or more, but the second mode fits
    about as well 1 % off: the data do not determine it. From rest, with a rich torque,
    the same model is determined many times over."""
    omega_r, dt = 2 * math.pi * 4, 1e-3
    a = np.real(np.poly([-0.01 + 0.43j, -0.01 - 0.43j, -0.05 + 2.6j, -0.05 - 2.6j]))[1:]
    b = np.array([-0.2, 0.0, 1.0])
    t = np.arange(6000) * dt
    rng = np.random.default_rng(0)
    rich = np.sign(np.sin(2 * math.pi * 1.5 * t) + np.sin(2 * math.pi * 9.0 * t))
    y = _simulate(rich, b, a, omega_r, dt)
    check = validate(rich, y + rng.normal(0.0, 1e-3 * y.std(), y.size), b, a, omega_r, dt,
                     modes=2)
    assert check.fit > 0.999 and check.determined > 10.0, check
    slow = 0.05 * np.sin(2 * math.pi * 0.2 * t)
    y = _simulate(slow, b, a, omega_r, dt)
    ringing = 0.1 * y.std() * np.exp(-0.05 * t) * np.sin(2 * math.pi * 1.71 * t)
    check = validate(slow, y + ringing, b, a, omega_r, dt, modes=2)
    assert check.fit > 0.99, check
    assert check.determined < 2.0, check


@pytest.mark.timeout(300)
def test_a_srivc_record_begun_in_a_slew_never_flags_wrong() -> None:
    """config/rig.yaml (1 kHz), the PD slew at 0 s: the estimator started at each of its
    first 20 samples, and, on the run without it, one sample lost at each of samples
    1-20 (the filters restart after it). A record that began with the plant moving must
    not flag a frequency more than 1 % off; a start at rest flags right.

    Before the rule that only a record begun at rest may flag, starts at samples 10 and
    18 flagged 10.876 and 11.746 Hz for 10.434 (4.2 and 12.6 % off), and a sample lost
    at 5-8 or 17 flagged 1.6-12.5 % off; before zoh_states applied a record's first
    torque, starts at samples 4-8 flagged 1.2-3.4 % off."""
    from controllers.srivc import SrivcEstimator

    cfg = load_scenario("pd_appf").config(REPO / "config" / "rig.yaml")
    truth = modes_of(cfg.model).frequencies_hz[:2]
    dt = 1.0 / cfg.plant.rate_hz
    wrong = []
    for start in range(20):
        h = run_closed_loop(cfg, 12.0, True, estimator_start_s=start * dt)
        if start == 0:
            assert h.flag_time_s is not None           # from rest: the flag comes
        if h.flag_time_s is not None and np.max(np.abs(h.final_estimates_hz / truth - 1)) > 1e-2:
            wrong.append(("started at", start, h.final_estimates_hz.round(4).tolist()))
    run = run_closed_loop(cfg, 12.0, False)
    for lost in range(1, 21):
        est = SrivcEstimator(cfg.rls, dt)
        for k in range(run.applied_torque.size):
            if k != lost:
                est.update(run.applied_torque[k], run.sensor_voltage[k], int(k == lost + 1),
                           hub_rate=run.hub_rate[k])
            if est.converged:
                break
        if est.converged and np.max(np.abs(est.frequencies_hz / truth - 1)) > 1e-2:
            wrong.append(("lost", lost, est.frequencies_hz.round(4).tolist()))
    assert not wrong, f"wrong flags (truth {truth.round(4).tolist()} Hz): {wrong}"


@pytest.mark.filterwarnings("ignore:Badly conditioned filter coefficients")
def test_validation_solves_for_the_torques_a_gap_lost() -> None:
    """40 torques of a rich record lost (NaN, as RlsEstimator records a gap): the
    validation fits them, so the true model explains the record as well as without the
    gap, and its modes stay determined. Before zoh_states applied a record's first
    torque, the response to one held sample it fitted them with was zero: fit 0.9959,
    determined 1.02, and the paper's estimator refused every candidate after a gap."""
    omega_r, dt = 2 * math.pi * 4, 1e-3
    a = np.real(np.poly([-0.01 + 0.43j, -0.01 - 0.43j, -0.05 + 2.6j, -0.05 - 2.6j]))[1:]
    b = np.array([-0.2, 0.0, 1.0])
    t = np.arange(6000) * dt
    rich = np.sign(np.sin(2 * math.pi * 1.5 * t) + np.sin(2 * math.pi * 9.0 * t))
    y = _simulate(rich, b, a, omega_r, dt)
    y = y + np.random.default_rng(0).normal(0.0, 1e-3 * y.std(), y.size)
    whole = validate(rich, y, b, a, omega_r, dt, modes=2)
    lost = rich.copy()
    lost[2000:2040] = np.nan
    gap = validate(lost, y, b, a, omega_r, dt, modes=2)
    assert gap.fit > 0.99999 and gap.fit == pytest.approx(whole.fit, abs=1e-6), (gap, whole)
    assert gap.determined > 100.0, gap


def test_with_frequency_moves_one_mode_and_keeps_its_damping() -> None:
    roots = [-0.01 + 0.43j, -0.01 - 0.43j, -0.05 + 2.6j, -0.05 - 2.6j]
    a = np.real(np.poly(roots))[1:]
    moved = np.roots(np.r_[1.0, with_frequency(a, 1, 1.01)])
    upper = sorted((r for r in moved if r.imag > 0), key=abs)
    assert abs(upper[0]) == pytest.approx(abs(roots[0]), rel=1e-9)
    assert abs(upper[1]) == pytest.approx(1.01 * abs(roots[2]), rel=1e-9)
    assert -upper[1].real / abs(upper[1]) == pytest.approx(-roots[2].real / abs(roots[2]),
                                                           rel=1e-9)


@pytest.mark.timeout(300)
def test_pick_and_place_re_adapts_to_the_payload() -> None:
    """Rig profile: after the 0.3 kg pick-up the slew test fails on the second slew, the
    flag goes down, the estimates come back within 1 % of the heavy beam's model within
    10 s, and the residual after it is 10 times below the PPF kept on its old tuning,
    and below PD alone."""
    sc = load_scenario("pick_place_zvd_appf")
    cfg = sc.config(REPO / "config" / "rig.yaml")
    assert cfg.rls.method == "srivc" and cfg.rls.readapt
    heavy = modes_of(with_payload(cfg.model, cfg.rig.payload[0])).frequencies_hz[:2]
    h = run_closed_loop(cfg, sc.duration_s, adaptive=True)
    changes = np.flatnonzero(np.diff(h.converged.astype(int)))
    times = h.t[changes + 1]
    assert len(times) == 3 and 16.0 < times[1] < 17.0            # up, down at the slew, up
    assert times[2] < 16.0 + 10.0
    np.testing.assert_allclose(h.estimates_hz[changes[2] + 1], heavy, rtol=1e-2)
    old = run_closed_loop(sc.config(REPO / "config" / "rig.yaml",
                                    {"rls": {"readapt": False}}), sc.duration_s, True)
    pd = run_closed_loop(cfg, sc.duration_s, adaptive=False)

    def residual(run: object) -> float:
        return float(np.sqrt(np.mean(run.sensor_voltage_true[-5000:] ** 2)))  # type: ignore[attr-defined]

    print("residual last 5 s [V]: re-adapted", residual(h), "old tuning", residual(old),
          "PD", residual(pd))
    assert residual(h) * 10 <= residual(old)
    assert residual(h) < residual(pd)
