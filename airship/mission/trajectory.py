"""Reference trajectories the guidance follows (paper eq. 66).

A reference is anything with ``sample(t) -> (3, 3)`` array: the rows position (m), velocity
(m/s) and acceleration (m/s^2), NED, at time t (s): this helix, or the mission reference of
:mod:`autopilot.control.reference`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class Helix:
    """The paper's helix, eq. (66), NED.

    xi_r_dot = [V_h cos(2 pi t / T), V_h sin(2 pi t / T), -V_z], xi_r(0) = ``start``; a
    negative ``period`` turns left. Radius V_h T / (2 pi).
    """

    start: tuple[float, float, float] = (40.0, -50.0, -19960.0)
    v_h: float = 20.0
    v_z: float = 1.0
    period: float = 300.0

    def __post_init__(self):
        for name in ("v_h", "v_z", "period"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"helix {name} must be finite")
        if self.v_h <= 0.0 or self.period == 0.0:
            raise ValueError("helix needs V_h > 0 and a non-zero period")

    @property
    def omega(self) -> float:
        """Turn rate 2 pi / T, rad/s."""
        return 2.0 * math.pi / self.period

    @property
    def radius(self) -> float:
        """Turn radius V_h T / (2 pi), m."""
        return self.v_h / abs(self.omega)

    def sample(self, t: float) -> np.ndarray:
        """(3, 3): the rows position (m), velocity (m/s) and acceleration (m/s^2) in NED at
        time t (``p, v, a = helix.sample(t)``)."""
        x0, y0, z0 = self.start
        return _helix(float(x0), float(y0), float(z0), self.v_h, self.v_z, self.omega,
                      float(t))


@njit(cache=True)
def _helix(x0, y0, z0, vh, vz, w, t):
    """Eq. (66) and its derivatives at time t, compiled (the reference is sampled every tick)."""
    c, s = math.cos(w * t), math.sin(w * t)
    out = np.empty((3, 3))
    out[0, 0], out[0, 1], out[0, 2] = x0 + vh * s / w, y0 + vh * (1.0 - c) / w, z0 - vz * t
    out[1, 0], out[1, 1], out[1, 2] = vh * c, vh * s, -vz
    out[2, 0], out[2, 1], out[2, 2] = -vh * w * s, vh * w * c, 0.0
    return out

