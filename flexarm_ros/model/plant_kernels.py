"""The plant's compiled kernels: outputs at a sample, and one step of the inputs.

:func:`outputs` and :func:`advance` are the plain recurrence ``y = C x``,
``x[k+1] = Ad x[k] + Bd u[k]`` with the plant's limits, plus, when the rig is not the
ideal one (:class:`~flexarm_ros.model.rig.RigConstants`), what a lab rig adds:

* measurement: sensor noise, then the +-limit saturation, then the ADC's quantiser;
  the encoder's angle (floor to a count) and its differenced, low-pass filtered rate;
* actuation: the DAC's quantiser, the transport delay, torque ripple and stick-slip
  Coulomb friction at the hub.

The ideal path does exactly the arithmetic of the paper's plant. The ROS-free loop
and :class:`~flexarm_ros.model.plant.Plant` (and so the plant node) call these same
kernels.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from flexarm_ros.model.kernels import kernel
from flexarm_ros.model.rig import MOVING_RAD_S, RigConstants

Array = NDArray[np.float64]


class PlantMatrices(NamedTuple):
    """The sampled plant (kernel constants): ``x <- Ad x + b_tau tau + b_v V``, ``y = C x``."""

    ad_t: Array
    """Ad transposed (rows contiguous for the kernel's axpy)."""
    b_tau: Array
    """Column of Bd for the hub torque [per N m]."""
    b_v: Array
    """Column of Bd for the actuator voltage [per V]."""
    c: Array
    """C, rows :data:`~flexarm_ros.model.modal.OUTPUTS`."""
    col_start: NDArray[np.int64]
    """``Ad``'s nonzero entries by column j (rows of ``ad_t``): ``col_rows`` and
    ``col_vals`` from ``col_start[j]`` to ``col_start[j + 1]`` (:func:`nonzeros`)."""
    col_rows: NDArray[np.int64]
    """The row i of each nonzero entry, ascending within a column."""
    col_vals: Array
    """``Ad[i, j]`` of each nonzero entry."""


SPARSE_BELOW = 0.25
"""``Ad`` is stepped through its nonzero entries when they are fewer than this share of
all: the all-modes model of an ideal beam is block diagonal (a mode's two states and the
hub's), 163 nonzero of 6724 entries at 20 elements, so a step costs some 2 % of the
dense product. A rig's hub damping couples every mode, and that ``Ad`` is dense."""


def nonzeros(ad_t: Array, sparse: bool = True) -> tuple[NDArray[np.int64],
                                                         NDArray[np.int64], Array]:
    """``(col_start, col_rows, col_vals)`` of :class:`PlantMatrices` for ``ad_t``: its
    nonzero entries, or with ``sparse`` False every entry (the dense product then).

    The two lists have room for every entry, whatever the count: a payload event
    copies a new model's matrices into the kernels' own arrays, in place."""
    n = ad_t.shape[0]
    keep = ad_t != 0.0 if sparse else np.ones(ad_t.shape, dtype=bool)
    col_start = np.zeros(n + 1, dtype=np.int64)
    col_start[1:] = np.cumsum(keep.sum(axis=1))
    rows = np.nonzero(keep)                    # row-major: by j, then i ascending
    col_rows = np.zeros(n * n, dtype=np.int64)
    col_vals = np.zeros(n * n)
    col_rows[:rows[1].size] = rows[1]
    col_vals[:rows[1].size] = ad_t[rows]
    return col_start, col_rows, col_vals


class PlantLimits(NamedTuple):
    """Saturations and the input protection (kernel constants)."""

    sensor: float
    """PZT sensor output saturation [V]."""
    torque: float
    """Hub torque input limit [N m]."""
    actuator: float
    """Actuator input saturation [V]."""


RIG_SCALARS = np.dtype([("k", np.int64), ("block_start", np.int64), ("line_head", np.int64),
                        ("angle_q", np.float64), ("rate_f", np.float64)])
"""The rig's scalar state: the sample index k, the first sample of the noise block, the
head of the delay lines, the encoder's angle [rad] and filtered rate [rad/s] at k."""


class PlantState(NamedTuple):
    """The plant's state and its scratch (kernel state, updated in place)."""

    x: Array
    """Modal displacements, then modal velocities (then the amplifier's output)."""
    scratch: Array
    """Scratch of the length of x."""
    y: Array
    """The measured outputs at the current sample (:data:`~flexarm_ros.model.modal.OUTPUTS`)."""
    truth: Array
    """The true hub angle [rad], rate [rad/s] and noise-free sensor voltage [V] (rig)."""
    tau_line: Array
    """Torque commands still in transit (the delay line) [N m]."""
    v_line: Array
    """Actuator commands in transit [V]."""
    sensor_noise: Array
    """Sensor noise of the current block [V]."""
    torque_noise: Array
    """Torque ripple of the current block [N m]."""
    rig: np.recarray
    """One record of :data:`RIG_SCALARS`."""


@kernel
def quantize(value: float, step: float, half: int) -> float:
    """The nearest of the codes ``-half .. half - 1`` times ``step`` (a bipolar converter)."""
    code = min(max(math.floor(value / step + 0.5), -half), half - 1)
    return code * step


@kernel
def outputs(m: PlantMatrices, limits: PlantLimits, rig: RigConstants, s: PlantState
            ) -> None:
    """The outputs at the current sample into ``s.y`` (and ``s.truth`` on a rig):
    ``C x`` (theta, theta', V_s, w_tip, w_tip'), the sensor saturated at +-limit."""
    c, x, y = m.c, s.x, s.y
    y[:] = 0.0
    for j in range(x.size):          # column order: the inner loop is contiguous in c.T
        xj = x[j]
        for i in range(y.size):
            y[i] += c[i, j] * xj
    if rig.active:
        sc = s.rig[0]
        s.truth[0], s.truth[1] = y[0], y[1]
        s.truth[2] = min(max(y[2], -limits.sensor), limits.sensor)
        if rig.noisy:
            y[2] += s.sensor_noise[sc.k - sc.block_start]
        if rig.encoder_step > 0.0:
            y[0], y[1] = sc.angle_q, sc.rate_f
    y[2] = min(max(y[2], -limits.sensor), limits.sensor)
    if rig.adc_step > 0.0:
        y[2] = quantize(y[2], rig.adc_step, rig.adc_half)


@kernel
def limit_inputs(limits: PlantLimits, torque: float, voltage: float
                 ) -> tuple[float, float, int]:
    """The plant's input protection: non-finite values become 0 (and are counted),
    finite ones are clipped to the torque limit [N m] and the actuator saturation [V].

    Returns ``(torque, voltage, number rejected)``.
    """
    rejected = 0
    if not math.isfinite(torque):
        rejected += 1
        torque = 0.0
    if not math.isfinite(voltage):
        rejected += 1
        voltage = 0.0
    return (min(max(torque, -limits.torque), limits.torque),
            min(max(voltage, -limits.actuator), limits.actuator), rejected)


@kernel
def propagate(m: PlantMatrices, s: PlantState, torque: float, voltage: float) -> None:
    """``scratch = Ad x + Bd [tau, V]``, summed over the columns of ``Ad`` (rows of
    ``ad_t``, contiguous): an axpy the compiler vectorises without reordering any sum.

    A sparse ``Ad`` (:data:`SPARSE_BELOW`) is summed over its nonzero entries, in the
    same order, with the same result to the bit: a skipped term is a zero product
    (``0 x_j``), and adding a zero leaves a nonzero partial sum as it is. Only a sum
    that comes out zero could differ, in its sign, and such a row is summed again over
    every column (all of them at rest); so is every row of a state that is not finite.
    """
    ad_t, x, scratch = m.ad_t, s.x, s.scratch
    n = x.size
    for i in range(n):
        scratch[i] = m.b_tau[i] * torque + m.b_v[i] * voltage
    dense = m.col_start[n] >= SPARSE_BELOW * n * n
    if not dense:
        for j in range(n):
            if not math.isfinite(x[j]):
                dense = True
                break
    if dense:
        for j in range(n):
            xj = x[j]
            for i in range(n):
                scratch[i] += ad_t[j, i] * xj
        return
    start, rows, vals = m.col_start, m.col_rows, m.col_vals
    for j in range(n):
        xj = x[j]
        for p in range(start[j], start[j + 1]):
            scratch[rows[p]] += vals[p] * xj
    for i in range(n):
        if scratch[i] == 0.0:
            acc = m.b_tau[i] * torque + m.b_v[i] * voltage
            for j in range(n):
                acc += ad_t[j, i] * x[j]
            scratch[i] = acc


@kernel
def with_coulomb(m: PlantMatrices, rig: RigConstants, s: PlantState, torque: float) -> float:
    """The net torque on the hub [N m]: the drive's ``torque`` and the Coulomb friction,
    over the step ``scratch`` holds without the hub's torque.

    Sliding, the friction opposes the rate: ``torque - F_c sign(theta')``, while the
    rate at the next sample keeps its sign. Otherwise the hub sticks (or stops within
    the step): the net torque is the one that makes the next sample's rate zero, as long
    as the friction that takes is within +-F_c; beyond that the hub breaks away against
    the full F_c. The holding torque is computed as such (not as the drive's torque less
    a friction that cancels it), so a hub at rest stays exactly at rest: the
    cancellation left creep (6e-21 rad in 3 s) with some BLAS kernels' matrices.
    """
    c, x, scratch = m.c, s.x, s.scratch
    rate = 0.0
    free = 0.0
    gain = 0.0
    for i in range(x.size):
        rate += c[1, i] * x[i]
        free += c[1, i] * scratch[i]
        gain += c[1, i] * m.b_tau[i]
    if abs(rate) > MOVING_RAD_S:
        sliding = torque - rig.coulomb if rate > 0.0 else torque + rig.coulomb
        if (free + gain * sliding) * rate > 0.0:
            return sliding
    holding = -free / gain
    if holding > torque + rig.coulomb:
        return torque + rig.coulomb
    if holding < torque - rig.coulomb:
        return torque - rig.coulomb
    return holding


@kernel
def advance(m: PlantMatrices, limits: PlantLimits, rig: RigConstants, s: PlantState,
            torque: float, voltage: float) -> tuple[float, float, int]:
    """Hold the commands over one period and step to the next sample.

    Returns the torque [N m] and voltage [V] the drive applied (after the limits, and on
    a rig the DAC and the delay; the hub state reports this torque, not the ripple or the
    friction) and the number of non-finite commands refused.
    """
    tau, v, rejected = limit_inputs(limits, torque, voltage)
    sc = s.rig[0]
    if not rig.active:
        propagate(m, s, tau, v)
        s.x[:] = s.scratch
        sc.k += 1
        return tau, v, rejected
    if rig.dac_step > 0.0:
        v = quantize(v, rig.dac_step, rig.dac_half)
    if rig.delay > 0:
        head = sc.line_head
        s.tau_line[head], tau = tau, s.tau_line[head]
        s.v_line[head], v = v, s.v_line[head]
        sc.line_head = (head + 1) % rig.delay
    hub = tau + s.torque_noise[sc.k - sc.block_start] if rig.noisy else tau
    if rig.coulomb > 0.0:
        propagate(m, s, 0.0, v)
        net = with_coulomb(m, rig, s, hub)
        for i in range(s.x.size):
            s.scratch[i] += m.b_tau[i] * net
    else:
        propagate(m, s, hub, v)
    s.x[:] = s.scratch
    if rig.encoder_step > 0.0:
        angle = 0.0
        for i in range(s.x.size):
            angle += m.c[0, i] * s.x[i]
        counted = math.floor(angle / rig.encoder_step) * rig.encoder_step
        raw = (counted - sc.angle_q) / rig.dt
        sc.rate_f = rig.rate_alpha * sc.rate_f + (1.0 - rig.rate_alpha) * raw
        sc.angle_q = counted
    sc.k += 1
    return tau, v, rejected
