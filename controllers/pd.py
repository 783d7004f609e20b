"""The PD law of the hub, eq. 48: tau = Kp (theta_d - theta) + Kd (theta_d' - theta')."""

from __future__ import annotations

from collections.abc import Callable

from controllers.pd_params import PdGains, PdParams
from flexarm_ros.model.kernels import bind, kernel

__all__ = ["PdGains", "PdParams", "bound_law", "pd_law", "pd_torque"]


@kernel
def pd_law(gains: PdGains, theta_d: float, theta_d_rate: float, theta: float,
           theta_rate: float) -> float:
    """Eq. 48, saturated at +-``gains.limit`` [N m]."""
    tau = gains.kp * (theta_d - theta) + gains.kd * (theta_d_rate - theta_rate)
    return min(max(tau, -gains.limit), gains.limit)


def bound_law(params: PdParams) -> Callable[[float, float, float, float], float]:
    """Eq. 48 with ``params``' gains: ``law(theta_d, theta_d_rate, theta, theta_rate)`` is
    :func:`pd_law` bound to them (the torque [N m])."""
    return bind(pd_law, params.gains(), floats=4)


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
