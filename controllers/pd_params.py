"""The PD law's parameters, eq. 48 (Table 1), apart from its kernel (:mod:`controllers.pd`):
the configuration (:mod:`controllers.config`) reads them, and what only validates a
configuration (``flexarm run`` before it starts the nodes) then loads no numba."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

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


class PdGains(NamedTuple):
    """Eq. 48's constants, as the kernel takes them."""

    kp: float
    """Kp [N m/rad]."""
    kd: float
    """Kd [N m s/rad]."""
    limit: float
    """Output saturation [N m]."""
