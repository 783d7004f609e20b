"""The PD law of the hub, eq. 48: tau = Kp (theta_d - theta) + Kd (theta_d' - theta')."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

from flexarm_ros.model.kernels import bind, kernel
from flexarm_ros.model.schema import spec


@dataclass(frozen=True)
class PdParams:
    """Hub PD law, eq. 48 (Table 1)."""

    kp: float = spec("N m/rad", "proportional gain Kp", low=0.0)
    kd: float = spec("N m s/rad", "derivative gain Kd", low=0.0)
    torque_limit_nm: float = spec("N m", "limit on the PD output torque",
                                  low=0.0, low_open=True)

    def gains(self) -> PdGains:
        """The kernel's form of these parameters."""
        return PdGains(self.kp, self.kd, self.torque_limit_nm)

    def law(self) -> Callable[[float, float, float, float], float]:
        """Eq. 48 with these gains: ``law(theta_d, theta_d_rate, theta, theta_rate)`` is
        :func:`pd_law` bound to them (the torque [N m])."""
        return bind(pd_law, self.gains(), floats=4)


class PdGains(NamedTuple):
    """Eq. 48's constants, as the kernel takes them."""

    kp: float
    """Kp [N m/rad]."""
    kd: float
    """Kd [N m s/rad]."""
    limit: float
    """Output saturation [N m]."""


@kernel
def pd_law(gains: PdGains, theta_d: float, theta_d_rate: float, theta: float,
           theta_rate: float) -> float:
    """Eq. 48, saturated at +-``gains.limit`` [N m]."""
    tau = gains.kp * (theta_d - theta) + gains.kd * (theta_d_rate - theta_rate)
    return min(max(tau, -gains.limit), gains.limit)


def pd_torque(params: PdParams, theta_d: float, theta_d_rate: float, theta: float,
              theta_rate: float) -> float:
    """Hub torque [N m] of eq. 48, saturated at +-``params.torque_limit_nm``.

    Parameters
    ----------
    params
        Kp [N m/rad], Kd [N m s/rad] (Table 1: 55 and 45) and the torque limit.
    theta_d, theta_d_rate
        Reference angle [rad] and rate [rad/s] from the shaper.
    theta, theta_rate
        Measured hub angle [rad] and rate [rad/s].
    """
    return pd_law(params.gains(), float(theta_d), float(theta_d_rate), float(theta),
                  float(theta_rate))
