"""The identification experiment's excitation: a chirp on the PZT actuator.

``flexarm identify`` needs both paths of the collocated pair excited: the actuator to the
sensor (G_22), by a logarithmic chirp that sweeps every mode of interest while the PD
holds the hub moving slowly (a hub that sticks in friction would clamp the beam, a
different beam), and the torque to the sensor (G_21), by a slew. This module is the
chirp; the scenario ``identify`` adds the hub's motion through ``reference.steps``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flexarm_ros.model.schema import ConfigError, spec_default


@dataclass(frozen=True)
class ExcitationParams:
    """The chirp (``scipy.signal.chirp``, logarithmic) the actuator plays."""

    amplitude_v: float = spec_default(9.0, "V", "chirp amplitude (within the actuator "
                                      "limit)", low=0.0, high=1000.0)
    f0_hz: float = spec_default(0.5, "Hz", "frequency at the start", low=0.0, low_open=True)
    f1_hz: float = spec_default(20.0, "Hz", "frequency at the end", low=0.0, low_open=True)
    start_s: float = spec_default(0.0, "s", "when the chirp starts", low=0.0)
    duration_s: float = spec_default(20.0, "s", "how long it sweeps", low=0.0,
                                     low_open=True, high=86400.0)

    def validate(self, where: str) -> None:
        """A rising sweep."""
        if not self.f1_hz > self.f0_hz:
            raise ConfigError(f"{where or 'excitation'}.f1_hz = {self.f1_hz:g}; allowed: "
                              f"above f0_hz = {self.f0_hz:g}")


def chirp_v(p: ExcitationParams, t: float) -> float:
    """The actuator command at ``t`` [s]: the chirp within its window, else 0 [V]."""
    tau = t - p.start_s
    if tau < 0.0 or tau >= p.duration_s:
        return 0.0
    from scipy.signal import chirp  # here: every controller node imports this module

    import flexarm_ros.model.scipy_start  # noqa: F401  before scipy: see it

    value = float(chirp(tau, p.f0_hz, p.duration_s, p.f1_hz, method="logarithmic",
                        phi=-90.0))         # a sine: starts at 0 V
    return p.amplitude_v * value if math.isfinite(value) else 0.0
