"""Reference trajectories the guidance follows (paper eq. 66)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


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

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (m), velocity (m/s) and acceleration (m/s^2) in NED at time t."""
        w, vh = self.omega, self.v_h
        c, s = math.cos(w * t), math.sin(w * t)
        p = np.array([self.start[0] + vh * s / w, self.start[1] + vh * (1.0 - c) / w,
                      self.start[2] - self.v_z * t])
        v = np.array([vh * c, vh * s, -self.v_z])
        a = np.array([-vh * w * s, vh * w * c, 0.0])
        return p, v, a


class Stop:
    """Come to rest along the present course and hold the point: the HOLD mode's reference.

    From ``p0`` with NED velocity ``v0`` at time ``t0`` the reference brakes at ``decel``
    (m/s^2) along the horizontal velocity, keeping the altitude of ``p0``, and holds the point
    where it comes to rest (station keeping) forever.
    """

    def __init__(self, t0: float, p0, v0, decel: float = 0.05):
        if not (math.isfinite(decel) and decel > 0.0):
            raise ValueError(f"braking deceleration must be > 0, got {decel!r}")
        self.t0 = float(t0)
        self.p0 = np.array(p0, dtype=float)
        vh = np.array([v0[0], v0[1], 0.0], dtype=float)
        speed = float(np.hypot(vh[0], vh[1]))
        self.speed = speed
        self.u = vh / speed if speed > 0.0 else np.zeros(3)
        self.decel = float(decel)
        self.t_stop = speed / decel
        self.p_rest = self.p0 + self.u * (0.5 * speed * self.t_stop)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tau = t - self.t0
        if tau >= self.t_stop:
            return self.p_rest.copy(), np.zeros(3), np.zeros(3)
        tau = max(tau, 0.0)
        s = self.speed * tau - 0.5 * self.decel * tau * tau
        return (self.p0 + self.u * s, self.u * (self.speed - self.decel * tau),
                -self.u * self.decel)
