"""The plant state layout, declared once (spec section 1).

``x`` (float64, 14): position p_n (NED, m), attitude quaternion q (scalar first, body to NED),
body velocity nu = [u, v, w, p, q, r] (m/s, rad/s, of the CV in body axes) and the distance
flown through the air since the gust started (m, spec section 6). The hot path uses the array;
names are for logs and tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from airship.physics import frames
PN = slice(0, 3)
QUAT = slice(3, 7)
VB = slice(7, 10)
WB = slice(10, 13)
NU = slice(7, 13)
X_AIR = 13
N_STATE = 14

STATE_NAMES = (
    "north_m", "east_m", "down_m", "q0", "q1", "q2", "q3",
    "u_m_s", "v_m_s", "w_m_s", "p_rad_s", "q_rad_s", "r_rad_s", "air_distance_m",
)


@dataclass(frozen=True)
class State:
    """Named view of one plant state, Euler angles (rad, ZYX) at the edge."""

    p_n: tuple[float, float, float]
    euler: tuple[float, float, float]
    v_b: tuple[float, float, float]
    w_b: tuple[float, float, float]
    air_distance: float = 0.0

    def pack(self) -> np.ndarray:
        x = np.zeros(N_STATE)
        x[PN] = self.p_n
        x[QUAT] = frames.quat_from_euler(*self.euler)
        x[VB] = self.v_b
        x[WB] = self.w_b
        x[X_AIR] = self.air_distance
        return x

    @classmethod
    def unpack(cls, x: np.ndarray) -> "State":
        x = np.asarray(x, dtype=float)
        if x.shape != (N_STATE,):
            raise ValueError(f"state must have shape ({N_STATE},), got {x.shape}")
        return cls(
            p_n=tuple(float(a) for a in x[PN]),
            euler=tuple(float(a) for a in frames.euler_from_quat(x[QUAT])),
            v_b=tuple(float(a) for a in x[VB]),
            w_b=tuple(float(a) for a in x[WB]),
            air_distance=float(x[X_AIR]),
        )
