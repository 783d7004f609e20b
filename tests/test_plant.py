"""The sampled plant: exactness of the ZOH stepping, invariants, limits."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.signal
from scipy.integrate import solve_ivp

from flexarm_ros.model.config import ModelConfig
from flexarm_ros.model.discretize import foh, zoh
from flexarm_ros.model.plant import Plant, build_plant_model
from flexarm_ros.model.schema import ConfigError


def _with(cfg: ModelConfig, **plant: object) -> ModelConfig:
    return dataclasses.replace(cfg, plant=dataclasses.replace(cfg.plant, **plant))


def test_zoh_matches_scipy_cont2discrete() -> None:
    rng = np.random.default_rng(3)
    a = rng.normal(size=(5, 5))
    b = rng.normal(size=(5, 2))
    ad, bd = zoh(a, b, 0.01)
    ref = scipy.signal.cont2discrete((a, b, np.eye(5), np.zeros((5, 2))), 0.01, method="zoh")
    np.testing.assert_allclose(ad, ref[0], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(bd, ref[1], rtol=1e-12, atol=1e-14)


def test_foh_is_exact_for_ramps() -> None:
    a = np.array([[0.0, 1.0], [-40.0, -0.7]])
    b = np.array([[0.0], [2.0]])
    dt, x0, u0, u1 = 0.02, np.array([0.3, -0.1]), 0.8, -1.1
    ad, b0, b1 = foh(a, b, dt)
    ref = solve_ivp(lambda t, x: a @ x + b[:, 0] * (u0 + (u1 - u0) * t / dt), (0, dt), x0,
                    rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ad @ x0 + b0[:, 0] * u0 + b1[:, 0] * u1, ref.y[:, -1],
                               rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("modes, steps", [(2, 200), ("all", 40)], ids=["paper-2-modes", "full-fe"])
def test_step_response_matches_solve_ivp(paper_model_config: ModelConfig,
                                         modes: int | str, steps: int) -> None:
    """Piecewise-constant torque and voltage: ZOH is exact at the samples.

    The reference integrates each hold interval with Radau (the full model's highest modes
    are overdamped and stiff) at rtol 1e-10.
    """
    cfg = _with(paper_model_config, modes=modes, rate_hz=200.0)
    pm = build_plant_model(cfg)
    plant = Plant(pm)
    u = np.zeros((steps, 2))
    u[: steps * 3 // 10] = [2.0, 3.0]
    u[steps * 3 // 10: steps * 13 // 20] = [-1.5, -6.0]
    outs = []
    for k in range(steps):
        outs.append(pm.ss.c @ plant.x)
        plant.step(*u[k])
    outs = np.array(outs)
    ss = pm.ss
    x = np.zeros(ss.a.shape[0])
    ref = [ss.c @ x]
    for k in range(steps - 1):
        sol = solve_ivp(lambda t, x, k=k: ss.a @ x + ss.b @ u[k], (0, pm.dt), x,
                        method="Radau", jac=ss.a, rtol=1e-10, atol=1e-14)
        x = sol.y[:, -1]
        ref.append(ss.c @ x)
    ref = np.array(ref)
    scale = np.abs(ref).max(axis=0)
    np.testing.assert_allclose(outs / scale, ref / scale, rtol=0, atol=1e-8)


def test_angular_momentum_equals_torque_impulse(paper_model_config: ModelConfig) -> None:
    """With alpha = 0 nothing but the hub torque changes the angular momentum about the
    hub axis (the PZT moments are internal): H(t_k) = sum of tau dt, exactly."""
    cfg = _with(paper_model_config, modes="all")
    pm = build_plant_model(cfg)
    plant = Plant(pm)
    rng = np.random.default_rng(1)
    m = pm.ss.kept + 1
    row = pm.modes.fe.mass[0] @ pm.modes.shapes[:, :m]
    impulse = 0.0
    for _ in range(500):
        tau, v = rng.uniform(-20, 20), rng.uniform(-10, 10)
        plant.step(tau, v)
        impulse += tau * pm.dt
        momentum = row @ plant.x[m:]
        assert momentum == pytest.approx(impulse, rel=1e-10, abs=1e-12)


def test_limits_hold_at_the_plant_input(paper_model_config: ModelConfig) -> None:
    pm = build_plant_model(paper_model_config)
    plant = Plant(pm)
    assert plant.step(1e6, -1e6) == (pm.torque_limit, -pm.actuator_limit)
    assert plant.step(float("nan"), float("inf")) == (0.0, 0.0)
    assert plant.rejected == 2
    assert np.all(np.isfinite(plant.x))


def test_sensor_output_saturates(paper_model_config: ModelConfig) -> None:
    pm = build_plant_model(paper_model_config)
    plant = Plant(pm)
    for _ in range(300):
        plant.step(100.0, 0.0)
    raw = float(pm.ss.c[2] @ plant.x)
    assert abs(raw) > pm.sensor_limit
    assert abs(plant.sample().sensor_voltage) == pm.sensor_limit


def test_rate_too_low_for_second_mode_is_rejected(paper_model_config: ModelConfig) -> None:
    with pytest.raises(ConfigError, match=r"plant.rate_hz = 50 is too low .* >= 104.3 Hz"):
        build_plant_model(_with(paper_model_config, rate_hz=50.0))


def test_too_many_modes_is_rejected(paper_model_config: ModelConfig) -> None:
    with pytest.raises(ConfigError, match=r"plant.modes = 41 exceeds the 40 flexible modes"):
        build_plant_model(_with(paper_model_config, modes=41))


def _slew(pm, sparse: bool, steps: int = 2500, rest: int = 40) -> np.ndarray:
    """States and outputs of a PD slew that starts after ``rest`` samples at rest, with
    ``Ad`` stepped through its nonzero entries or (``sparse`` False) as a dense matrix."""
    from flexarm_ros.model.plant import plant_matrices

    plant = Plant(pm)
    if not sparse:
        for old, fresh in zip(plant.matrices, plant_matrices(pm, sparse=False), strict=True):
            old[...] = fresh                       # in place, as a payload event does
    rows = []
    for k in range(steps):
        s = plant.sample()
        reference = 0.0 if k < rest else 0.5
        # -0.0 now and then: a zero's sign is what a sum over fewer terms could change
        plant.step(55 * (reference - s.hub_angle) - 45 * s.hub_rate, -0.0 if k % 3 else 0.0)
        rows.append(np.r_[s.hub_angle, s.hub_rate, s.sensor_voltage, plant.x])
    return np.array(rows)


@pytest.mark.parametrize("elements, payload", [(20, False), (50, False), (20, True)])
def test_a_block_diagonal_ad_steps_bit_for_bit_as_the_dense_product(
        paper_model_config: ModelConfig, elements: int, payload: bool) -> None:
    """The all-modes model of the ideal beam has a block-diagonal ``Ad``; the kernel sums
    its nonzero entries only. States and outputs must be the dense product's to the bit,
    zeros' signs included, from rest (every sum zero) through a slew and, with a payload
    event, across the model's change."""
    from flexarm_ros.model.config import PayloadEvent

    rig = dataclasses.replace(paper_model_config.rig, payload=(
        PayloadEvent(at_s=1.0, mass_kg=0.3),) if payload else ())
    cfg = dataclasses.replace(
        paper_model_config, rig=rig,
        beam=dataclasses.replace(paper_model_config.beam, elements=elements),
        plant=dataclasses.replace(paper_model_config.plant, modes="all"))
    pm = build_plant_model(cfg)
    assert np.count_nonzero(pm.ad) < 0.05 * pm.ad.size      # the sparse path is taken
    sparse, dense = _slew(pm, True), _slew(pm, False)
    assert np.all(np.isfinite(sparse)) and np.ptp(sparse[:, 0]) > 0.4
    assert np.array_equal(sparse.view(np.uint64), dense.view(np.uint64))


def test_the_sparse_product_keeps_zeros_signs_and_non_finite_states() -> None:
    """:func:`propagate` on random sparse matrices with +-0 entries, and states with +-0,
    inf and NaN: bit for bit the dense product."""
    from flexarm_ros.model.plant_kernels import PlantMatrices, PlantState, nonzeros, propagate

    rng = np.random.default_rng(7)
    n = 24
    for trial in range(300):
        ad_t = rng.standard_normal((n, n)) * (rng.random((n, n)) < 0.1)
        ad_t[rng.random((n, n)) < 0.3] = -0.0
        x = rng.standard_normal(n) * (rng.random(n) < 0.5)
        x[rng.random(n) < 0.3] = -0.0
        if trial % 10 == 0:
            x[rng.integers(n)] = [np.inf, -np.inf, np.nan][trial % 3]
        b_tau = rng.standard_normal(n) * (rng.random(n) < 0.5)
        b_v = np.where(rng.random(n) < 0.5, -0.0, 0.0)
        torque, voltage = [(0.0, -0.0), (-0.0, 0.0), (0.7, -0.0)][trial % 3]
        got = []
        for sparse in (True, False):
            m = PlantMatrices(ad_t, b_tau, b_v, np.zeros((3, n)), *nonzeros(ad_t, sparse))
            s = PlantState(x.copy(), np.zeros(n), np.zeros(3), np.zeros(3), np.zeros(1),
                           np.zeros(1), np.zeros(1), np.zeros(1), None)
            propagate(m, s, torque, voltage)
            got.append(s.scratch.copy())
        assert np.array_equal(got[0].view(np.uint64), got[1].view(np.uint64)), trial


def test_a_payload_event_leaves_the_model_the_plant_was_built_from_as_it_was(
        paper_model_config: ModelConfig) -> None:
    """The plant copies the new model's matrices into its kernels' arrays at a payload
    event; those arrays must be its own. ``C`` was the model's own array, so the event
    overwrote the old model's output matrix with the new one's (a second plant built
    from that model then began with the wrong ``C``)."""
    from flexarm_ros.model.config import PayloadEvent

    for modes in (2, "all"):
        cfg = dataclasses.replace(
            paper_model_config,
            rig=dataclasses.replace(paper_model_config.rig,
                                    payload=(PayloadEvent(at_s=0.01, mass_kg=0.3),)),
            plant=dataclasses.replace(paper_model_config.plant, modes=modes))
        pm = build_plant_model(cfg)
        before = [a.copy() for a in (pm.ad, pm.bd, pm.ss.a, pm.ss.b, pm.ss.c)]
        plant = Plant(pm)
        for _ in range(20):
            plant.sample()
            plant.step(0.1, 0.0)
        assert plant.model is not pm                       # the event took place
        for was, now in zip(before, (pm.ad, pm.bd, pm.ss.a, pm.ss.b, pm.ss.c), strict=True):
            assert np.array_equal(was, now), modes
