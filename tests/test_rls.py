"""The RLS estimator on systems whose answer is known from outside the code."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from controllers.config import Config, load_config
from controllers.rls import RlsEstimator
from controllers.rls_filters import companion, polynomial_hold, regressor_filters
from controllers.rls_params import RlsParams
from controllers.rls_roots import frequencies_from_denominator
from flexarm_ros.model.discretize import zoh

DT = 1e-3


@pytest.fixture(scope="module")
def rls_params() -> RlsParams:
    from conftest import PAPER_YAML

    return load_config(PAPER_YAML).rls


def two_mode_plant(freqs_hz: tuple[float, float], zetas: tuple[float, float],
                   residues: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """V/tau = sum r_i / (s^2 + 2 zeta_i w_i s + w_i^2), sampled by exact ZOH."""
    a = np.zeros((4, 4))
    b = np.zeros((4, 1))
    c = np.zeros(4)
    for i, (f, z, r) in enumerate(zip(freqs_hz, zetas, residues, strict=True)):
        w = 2 * math.pi * f
        a[2 * i, 2 * i + 1] = 1.0
        a[2 * i + 1, 2 * i] = -(w**2)
        a[2 * i + 1, 2 * i + 1] = -2 * z * w
        b[2 * i + 1, 0] = r
        c[2 * i] = 1.0
    ad, bd = zoh(a, b, DT)
    return ad, bd[:, 0], c


def simulate(torque: np.ndarray, plant: tuple[np.ndarray, np.ndarray, np.ndarray]
             ) -> np.ndarray:
    ad, bd, c = plant
    x = np.zeros(4)
    y = np.zeros(torque.size)
    for k, tau in enumerate(torque):
        y[k] = c @ x
        x = ad @ x + bd * tau
    return y


def run_estimator(params: RlsParams, torque: np.ndarray, voltage: np.ndarray
                  ) -> RlsEstimator:
    est = RlsEstimator(params, DT)
    prev = 0.0
    for tau, v in zip(torque, voltage, strict=True):
        est.update(prev, v)
        prev = tau
    return est


def excitation(seconds: float, seed: int = 4) -> np.ndarray:
    """Random torque held for 25 ms at a time [N m]."""
    rng = np.random.default_rng(seed)
    levels = rng.uniform(-10, 10, size=int(seconds / 0.025) + 1)
    return np.repeat(levels, 25)[: int(seconds / DT)]


@pytest.mark.parametrize("freqs, zetas", [((2.3, 13.1), (0.01, 0.02)),
                                          ((1.2, 6.0), (0.002, 0.05))],
                         ids=["2.3-13.1Hz", "1.2-6Hz"])
def test_recovers_a_known_two_mode_system(rls_params: RlsParams, freqs: tuple[float, float],
                                          zetas: tuple[float, float]) -> None:
    plant = two_mode_plant(freqs, zetas, (-40.0, 300.0))
    torque = excitation(4.0)
    est = run_estimator(rls_params, torque, simulate(torque, plant))
    np.testing.assert_allclose(est.frequencies_hz, freqs, rtol=1e-5)
    np.testing.assert_allclose(est.damping_ratios, zetas, rtol=1e-3)
    assert est.converged
    assert rls_params.hold_s <= est.converged_at_s < 3.0


def test_no_flag_without_excitation(rls_params: RlsParams) -> None:
    """Eq. 80 alone would pass at 1 s on a plant at rest (the error is zero)."""
    est = run_estimator(rls_params, np.zeros(5000), np.zeros(5000))
    assert abs(est.error) < rls_params.error_threshold
    assert not est.converged


def test_flag_rises_only_with_accurate_estimates(rls_params: RlsParams) -> None:
    freqs = (2.3, 13.1)
    plant = two_mode_plant(freqs, (0.01, 0.02), (-40.0, 300.0))
    torque = np.concatenate([np.zeros(2000), excitation(4.0)])   # 2 s at rest first
    voltage = simulate(torque, plant)
    est = RlsEstimator(rls_params, DT)
    prev = 0.0
    for tau, v in zip(torque, voltage, strict=True):
        if est.update(prev, v):
            np.testing.assert_allclose(est.frequencies_hz, freqs, rtol=1e-3)
            break
        prev = tau
    assert est.converged_at_s is not None and est.converged_at_s > 3.0


def test_adaptation_stops_at_the_flag(rls_params: RlsParams) -> None:
    plant = two_mode_plant((2.3, 13.1), (0.01, 0.02), (-40.0, 300.0))
    torque = excitation(4.0)
    est = run_estimator(rls_params, torque, simulate(torque, plant))
    frozen = est.theta.copy()
    est.update(5.0, 123.0)
    np.testing.assert_array_equal(est.theta, frozen)


def test_euler_integration_of_eq_77_diverges_where_the_exact_form_does_not(
        rls_params: RlsParams) -> None:
    """Why the recursion is the sampled minimiser of eq. 75: Euler steps of
    P' = beta P - P phi phi^T P / m^2 at 1 kHz lose positive definiteness at P0 = 1e12."""
    plant = two_mode_plant((2.3, 13.1), (0.01, 0.02), (-40.0, 300.0))
    torque = excitation(1.0)
    voltage = simulate(torque, plant)
    filters = regressor_filters(rls_params, DT)
    p = np.eye(7) * rls_params.p0
    broke = False
    prev = 0.0
    for tau, v in zip(torque, voltage, strict=True):
        phi, _ = filters.update(prev, v)
        prev = tau
        m2 = 1 + rls_params.alpha * phi @ phi
        p = p + DT * (rls_params.forgetting * p - p @ np.outer(phi, phi) @ p / m2)
        if not np.all(np.isfinite(p)) or np.linalg.eigvalsh(0.5 * (p + p.T)).min() < 0:
            broke = True
            break
    assert broke
    exact = run_estimator(rls_params, torque, voltage)
    assert np.linalg.eigvalsh(exact.p).min() > 0


def test_frequencies_from_denominator_roots() -> None:
    w1, z1, w2, z2 = 3.0, 0.1, 7.0, 0.02
    r = np.polymul([1, 2 * z1 * w1, w1**2], [1, 2 * z2 * w2, w2**2])
    f, z = frequencies_from_denominator(r[1:], scale=2.0)
    np.testing.assert_allclose(f, np.array([w1, w2]) * 2.0 / (2 * math.pi), rtol=1e-12)
    np.testing.assert_allclose(z, [z1, z2], rtol=1e-10)
    over = np.polymul([1, 5.0, 4.0], [1, 0.2, 9.0])         # roots -1, -4 and a pair at 3
    f, z = frequencies_from_denominator(over[1:], scale=2 * math.pi)
    np.testing.assert_allclose(f, [2.0, 3.0])
    np.testing.assert_allclose(z, [1.25, 0.2 / 6.0])


@pytest.mark.parametrize("order", [0, 1, 2, 3])
def test_polynomial_hold_is_exact_for_polynomials_of_its_order(order: int) -> None:
    a, b = companion(4, 2.0)
    a, b = 25.0 * a, 25.0 * b
    dt = 0.01
    coeffs = [0.3, -2.0, 5.0, -7.0][: order + 1]

    def u(t: float) -> float:
        return sum(cf * t**i for i, cf in enumerate(coeffs))

    ad, g = polynomial_hold(a, b, dt, order)
    x = np.zeros(4)
    t_end = 0.2
    steps = round(t_end / dt)
    for k in range(1, steps + 1):
        samples = [u((k - j) * dt) for j in range(len(g))]
        if order == 0:
            samples = [u(k * dt), u((k - 1) * dt)]
        x = ad @ x + sum(gj[:, 0] * sj for gj, sj in zip(g, samples, strict=True))
    ref = solve_ivp(lambda t, x: a @ x + b[:, 0] * (u(t) if order else u(dt * np.floor(
        t / dt + 1e-12))), (0, t_end), np.zeros(4), rtol=1e-12, atol=1e-14, max_step=dt / 4)
    np.testing.assert_allclose(x, ref.y[:, -1], rtol=1e-6, atol=1e-12)


def test_cubic_hold_removes_the_sensor_path_bias(rls_params: RlsParams) -> None:
    """A first-order hold on the sensor path biases the estimates; the cubic does not."""
    freqs = (2.3, 13.1)
    plant = two_mode_plant(freqs, (0.01, 0.02), (-40.0, 300.0))
    torque = excitation(3.0)
    voltage = simulate(torque, plant)
    errors = {}
    for order in (0, 1, 3):
        params = dataclasses.replace(rls_params, sensor_hold_order=order)
        est = run_estimator(params, torque, voltage)
        errors[order] = np.abs(est.frequencies_hz / np.array(freqs) - 1).max()
    assert errors[3] < 1e-5
    assert errors[0] > errors[1] > 10 * errors[3]


def test_paper_config_has_seven_parameters(paper_model_config: object) -> None:
    from conftest import PAPER_YAML

    cfg: Config = load_config(PAPER_YAML)
    assert cfg.rls.initial == (1.0,) * 7


def test_a_gap_in_the_samples_restarts_the_filters_instead_of_biasing(
        rls_params: RlsParams) -> None:
    """Realtime links lose samples. Fed across a 40-sample gap as if nothing were
    missing, the estimator is biased; told of the gap, it restarts its filters, holds
    its updates while they settle, and still finds the system."""
    freqs = (2.3, 13.1)
    plant = two_mode_plant(freqs, (0.01, 0.02), (-40.0, 300.0))
    torque = excitation(4.0)
    voltage = simulate(torque, plant)
    lost = set(range(300, 340))                    # before the flag (it rises at ~1.2 s)
    results = {}
    for told in (False, True):
        est = RlsEstimator(rls_params, DT)
        prev, skipped = 0.0, 0
        for k, (tau, v) in enumerate(zip(torque, voltage, strict=True)):
            if k in lost:
                skipped += 1
            else:
                est.update(prev, v, skipped if told else 0)
                skipped = 0
            prev = tau
        results[told] = est
    errors = {told: np.abs(est.frequencies_hz / np.array(freqs) - 1).max()
              for told, est in results.items()}
    print("relative errors, told / not told of the gap:", errors[True], errors[False])
    assert results[True].converged
    assert errors[True] < 1e-5
    assert errors[False] > 10 * errors[True]
