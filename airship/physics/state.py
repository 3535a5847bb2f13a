"""The plant state and the sensor layout, declared once (docs/spec/frames.md §1.2).

``x`` (float64, 14): position p_n (NED, m), attitude quaternion q (scalar first, body to NED),
body velocity nu = [u, v, w, p, q, r] (m/s, rad/s, of the CV in body axes) and the distance
flown through the air since the gust started (m, docs/spec/scenarios.md §6.3). The hot path
uses the array with the slices below (compiled code too); names are for logs and tests.

The ``S_*`` layout is what the vehicle's sensors report at one instant: the sample the plant
writes, the HIL link carries and the autopilot reads; :class:`Measurement` is its named view.
"""

from __future__ import annotations

import operator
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



# One sensor sample, float64 (17): what the vehicle's sensors report at one instant (SI).
S_T = 0                   # s, simulated time of the sample
S_PN = slice(1, 4)        # m, NED position of the centre of volume
S_Q = slice(4, 8)         # body to NED, scalar first
S_VB = slice(8, 11)       # m/s, inertial velocity in body axes
S_WB = slice(11, 14)      # rad/s, body rates
S_NU = slice(8, 14)       # nu = [v_b, w_b]
S_AIRSPEED = 14           # m/s, true airspeed
S_ALPHA = 15              # rad, angle of attack
S_BETA = 16               # rad, sideslip
N_SENSORS = 17
SENSOR_FIELDS = {"t": S_T, "p_n": S_PN, "q": S_Q, "v_b": S_VB, "w_b": S_WB,
                 "airspeed": S_AIRSPEED, "alpha": S_ALPHA, "beta": S_BETA}


class Measurement(tuple):
    """What the autopilot sees at one tick: a named, immutable view of one sensor sample.

    ``Measurement(t, p_n, q, v_b, w_b, airspeed, alpha, beta)`` fills a new sample;
    :meth:`of` wraps an existing one (``values``, float64 (17,), the ``S_*`` layout) without
    copying, as the in-process loop does with the sample the plant writes. The array fields
    are views of :attr:`values`, which compiled code reads through the ``S_*`` slices.
    """

    __slots__ = ()

    def __new__(cls, t: float, p_n, q, v_b, w_b, airspeed: float, alpha: float, beta: float):
        v = np.empty(N_SENSORS)
        v[S_T], v[S_PN], v[S_Q], v[S_VB], v[S_WB] = t, p_n, q, v_b, w_b
        v[S_AIRSPEED], v[S_ALPHA], v[S_BETA] = airspeed, alpha, beta
        return cls.of(v)

    @classmethod
    def of(cls, values: np.ndarray) -> "Measurement":
        """The measurement held in ``values`` (float64, shape (17,)), not copied."""
        v = values
        if v.dtype is not _F8 or v.shape != (N_SENSORS,):
            raise ValueError(f"a sensor sample is {N_SENSORS} float64 values")
        x = v.tolist()
        return tuple.__new__(cls, (v, x[S_T], v[S_PN], v[S_Q], v[S_VB], v[S_WB],
                                   x[S_AIRSPEED], x[S_ALPHA], x[S_BETA]))

    values = property(operator.itemgetter(0), doc="(17,) the sample, the S_* layout")
    t = property(operator.itemgetter(1), doc="s")
    p_n = property(operator.itemgetter(2), doc="(3,) m, NED")
    q = property(operator.itemgetter(3), doc="(4,) body to NED, scalar first")
    v_b = property(operator.itemgetter(4), doc="(3,) m/s, body axes")
    w_b = property(operator.itemgetter(5), doc="(3,) rad/s")
    airspeed = property(operator.itemgetter(6), doc="m/s")
    alpha = property(operator.itemgetter(7), doc="rad")
    beta = property(operator.itemgetter(8), doc="rad")

    def as_dict(self) -> dict:
        """The fields by name (arrays are views of :attr:`values`)."""
        return {name: getattr(self, name) for name in SENSOR_FIELDS}

    def __repr__(self) -> str:
        return f"Measurement({', '.join(f'{k}={v!r}' for k, v in self.as_dict().items())})"

    __eq__ = object.__eq__    # no elementwise comparison of the arrays
    __hash__ = object.__hash__


_F8 = np.dtype(np.float64)
