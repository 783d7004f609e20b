"""The sampled plant: exact ZOH stepping of the modal model, with its limits and rig.

Model, then discretise, then simulate: :func:`~flexarm_ros.model.modal.state_space`
gives ``(A, B, C)`` (with the rig's linear parts, :func:`~flexarm_ros.model.rig.augment`),
:func:`~flexarm_ros.model.discretize.zoh` gives ``(Ad, Bd)``, and :class:`Plant` is the
recurrence ``x[k+1] = Ad x[k] + Bd u[k]``, stepped by the compiled kernels of
:mod:`flexarm_ros.model.plant_kernels` (the ROS-free loop calls the same ones).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flexarm_ros.model.config import PayloadEvent
from flexarm_ros.model.kernels import bind, record
from flexarm_ros.model.plant_kernels import (
    RIG_SCALARS,
    PlantLimits,
    PlantMatrices,
    PlantState,
    advance,
    limit_inputs,
    nonzeros,
    outputs,
)
from flexarm_ros.model.plant_model import (
    PlantModel,
    build_plant_model,
    check_rate,
    with_payload,
)
from flexarm_ros.model.rig import (
    NOISE_BLOCK,
    RigConstants,
    RigNoise,
    rig_constants,
    transfer_state,
)

__all__ = ["NEVER", "Plant", "PlantModel", "Sample", "Truth", "build_plant_model",
           "check_rate", "plant_matrices", "with_payload"]

Array = NDArray[np.float64]
NEVER = 2**62
"""A sample that never comes."""


@dataclass(frozen=True)
class Sample:
    """Plant outputs at one sample time, as measured (the rig's sensors)."""

    hub_angle: float
    """theta [rad]."""
    hub_rate: float
    """theta' [rad/s]."""
    sensor_voltage: float
    """PZT sensor voltage V_s after the +-limit saturation [V]."""
    tip_deflection: float
    """Elastic tip deflection w(L) in the hub frame [m]."""
    tip_rate: float
    """Elastic tip velocity w'(L) [m/s]."""


@dataclass(frozen=True)
class Truth:
    """What the rig's sensors measure, as it is."""

    hub_angle: float
    """theta [rad]."""
    hub_rate: float
    """theta' [rad/s]."""
    sensor_voltage: float
    """The noise-free, unquantised sensor voltage (saturated) [V]."""


def plant_matrices(model: PlantModel, sparse: bool = True) -> PlantMatrices:
    """The kernels' form of ``model`` (``sparse`` False: ``Ad`` stepped as a dense
    matrix whatever its zeros, for comparison): copies, never views of the model's
    arrays, since a payload event overwrites them in place (:meth:`Plant._apply`)."""
    def own(a: Array) -> Array:
        return np.array(a, dtype=np.float64, order="C", copy=True)

    ad_t = own(model.ad.T)
    return PlantMatrices(ad_t, own(model.bd[:, 0]), own(model.bd[:, 1]), own(model.ss.c),
                         *nonzeros(ad_t, sparse))


class Plant:
    """Stateful plant: outputs at ``t_k``, then a ZOH step over ``[t_k, t_k + dt)``.

    Inputs are protected here, whatever a controller sends: a non-finite value
    is replaced by zero and counted, and finite values are clipped to the torque
    limit and the actuator saturation. The rig's imperfections and payload events
    (``rig:``) apply here too, so the node and the ROS-free loop share them.
    """

    def __init__(self, model: PlantModel) -> None:
        self.model = model
        rig = model.cfg.rig
        self.matrices = plant_matrices(model)
        self.limits = PlantLimits(model.sensor_limit, model.torque_limit,
                                  model.actuator_limit)
        self.rig: RigConstants = rig_constants(rig, model.sensor_limit, model.actuator_limit,
                                               model.dt)
        self._noise = RigNoise(rig)
        n, delay = model.ad.shape[0], max(rig.delay_samples, 1)
        self.state = PlantState(np.zeros(n), np.zeros(n), np.zeros(model.ss.c.shape[0]),
                                np.zeros(3), np.zeros(delay), np.zeros(delay),
                                self._noise.sensor, self._noise.torque, record(RIG_SCALARS))
        self._k = self.state.rig.view(np.ndarray)["k"]
        """A plain view of the record's ``k`` (reading it through the record costs
        about 2.7 us, through this view 0.06 us; :attr:`k` is read several times a
        sample)."""
        self._events = list(rig.payload)
        self._bind(direct=False)
        self._drawn = False
        self.rejected = 0
        self.service()

    @property
    def k(self) -> int:
        """The current sample's index."""
        return self._k.item(0)

    @property
    def x(self) -> Array:
        """The modal state (displacements, then velocities, then any amplifier state)."""
        return self.state.x

    @property
    def time(self) -> float:
        """Sample time t_k [s]."""
        return self.k * self.model.dt

    def next_stop(self) -> int:
        """The next sample at which the compiled loop must hand back to :meth:`service`:
        a payload event, or the end of the noise block."""
        stop = self._event_sample(self._events[0]) if self._events else NEVER
        if self.rig.noisy:
            stop = min(stop, int(self.state.rig[0].block_start) + NOISE_BLOCK)
        return stop

    def _event_sample(self, event: PayloadEvent) -> int:
        """The first sample at or after the event's time."""
        return math.ceil(event.at_s / self.model.dt - 1e-9)

    def service(self) -> None:
        """Apply the payload events due by the current sample, and draw the next noise
        block once the current one is used up (both at sample boundaries)."""
        if self.rig.noisy:                  # (a record's row costs ~3 us to index)
            sc = self.state.rig[0]
            if not self._drawn or self.k >= sc.block_start + NOISE_BLOCK:
                if self._drawn:
                    sc.block_start += NOISE_BLOCK
                self._noise.draw()
                self._drawn = True
        while self._events and self._event_sample(self._events[0]) <= self.k:
            self._apply(self._events.pop(0))

    def _apply(self, event: PayloadEvent) -> None:
        """Re-assemble the model with the event's tip mass, and carry the state over."""
        cfg = with_payload(self.model.cfg, event)
        new = build_plant_model(cfg)
        self.state.x[:] = transfer_state(self.state.x, self.model.modes, new.modes,
                                         new.ss.kept)
        self.model = new
        m = plant_matrices(new)
        for old, fresh in zip(self.matrices, m, strict=True):
            old[...] = fresh            # in place: kernels' arguments stay valid

    def warm_up(self) -> None:
        """Load the compiled kernels (a first call costs tens of milliseconds) on
        throwaway state, so that the first sample of a run does not pay for it."""
        s = self.state
        spare = PlantState(s.x.copy(), s.scratch.copy(), s.y.copy(), s.truth.copy(),
                           s.tau_line.copy(), s.v_line.copy(), s.sensor_noise,
                           s.torque_noise, s.rig.copy())
        outputs(self.matrices, self.limits, self.rig, spare)
        advance(self.matrices, self.limits, self.rig, spare, 0.0, 0.0)
        self._bind(direct=True)

    def _bind(self, direct: bool) -> None:
        """The kernels on this plant's state: through numba's dispatcher, or with
        ``direct`` bound to their compiled versions (:func:`~flexarm_ros.model.kernels.bind`;
        the state's arrays are only ever written in place, payload events included)."""
        args = (self.matrices, self.limits, self.rig, self.state)
        if direct:
            self._outputs = bind(outputs, *args, floats=0)
            self._advance = bind(advance, *args, floats=2)
        else:
            self._outputs = functools.partial(outputs, *args)
            self._advance = functools.partial(advance, *args)

    def sample(self) -> Sample:
        """Outputs at the current sample, as measured."""
        self._outputs()
        y = self.state.y
        return Sample(float(y[0]), float(y[1]), float(y[2]), float(y[3]), float(y[4]))

    def truth(self) -> Truth:
        """The true hub angle, rate and sensor voltage at the current sample (after
        :meth:`sample`; on the ideal plant they are what :meth:`sample` gives)."""
        if not self.rig.active:
            y = self.state.y
            return Truth(float(y[0]), float(y[1]), float(y[2]))
        t = self.state.truth
        return Truth(float(t[0]), float(t[1]), float(t[2]))

    def limit_inputs(self, torque: float, voltage: float) -> tuple[float, float]:
        """Apply the safety limits; non-finite inputs become 0 and are counted."""
        tau, v, rejected = limit_inputs(self.limits, float(torque), float(voltage))
        self.rejected += rejected
        return tau, v

    def step(self, torque: float, voltage: float) -> tuple[float, float]:
        """Hold ``(torque [N m], voltage [V])`` for one period and advance.

        Returns the inputs the drive applied (after the limits; on a rig, after the DAC
        and the delay).
        """
        tau, v, rejected = self._advance(float(torque), float(voltage))
        self.rejected += rejected
        self.service()
        return tau, v
