"""The mission reference's pieces in time, and their evaluation compiled.

An :class:`Atom` is a constant-acceleration phase of the mission reference
(:class:`autopilot.control.reference.MissionReference`): from time ``ta`` to ``tb``, the path
length ``sa`` and speed ``v0`` at ``ta`` and the acceleration; the horizontal piece (a line
from (x0, y0) along (tx, ty), or an arc of radius ``rho`` with inward normal (nx, ny))
starting at path length ``s0``; and the altitude blend (``s_ref``, ``d_ref``, ``slope``,
``q``). A reference keeps its atoms as the rows of a float table (``arc`` as 1.0 or 0.0) for
:func:`sample_atoms`, called on every control tick; :func:`eval_atom` is the one copy of the
formulas.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit


class Atom(NamedTuple):
    """One constant-acceleration phase (see the module doc)."""

    ta: float
    tb: float
    sa: float
    v0: float
    acc: float
    arc: bool
    x0: float
    y0: float
    tx: float
    ty: float
    nx: float
    ny: float
    rho: float
    s0: float
    s_ref: float
    d_ref: float
    slope: float
    q: float


(TA, TB, SA, V0, ACC, ARC, X0, Y0, TX, TY, NX, NY, RHO, S0, S_REF, D_REF, SLOPE,
 Q) = range(len(Atom._fields))


def table(atoms) -> np.ndarray:
    """The atoms as rows of a float64 table, in :class:`Atom`'s field order."""
    rows = [tuple(map(float, a)) for a in atoms]
    return np.array(rows, dtype=np.float64).reshape(-1, len(Atom._fields))


@njit(cache=True)
def eval_atom(a, tau):
    """(3, 3) position, velocity, acceleration (rows; NED m, m/s, m/s^2) a time ``tau`` into
    the atom ``a`` (a table row)."""
    acc, rho, tx, ty, nx, ny = a[ACC], a[RHO], a[TX], a[TY], a[NX], a[NY]
    x0, y0, q, k = a[X0], a[Y0], a[Q], a[SLOPE]
    v = a[V0] + acc * tau
    s = a[SA] + tau * (a[V0] + 0.5 * acc * tau)
    u = s - a[S0]
    out = np.empty((3, 3))
    if a[ARC] != 0.0:
        phi = u / rho
        c, sn = math.cos(phi), math.sin(phi)
        h = math.sin(0.5 * phi)
        om = 2.0 * h * h
        out[0, 0], out[0, 1] = x0 + rho * (sn * tx + om * nx), y0 + rho * (sn * ty + om * ny)
        cx, cy = c * tx + sn * nx, c * ty + sn * ny          # unit tangent
        kx, ky = c * nx - sn * tx, c * ny - sn * ty          # unit normal (inward)
        cen = v * v / rho
        out[1, 0], out[1, 1] = v * cx, v * cy
        out[2, 0], out[2, 1] = acc * cx + cen * kx, acc * cy + cen * ky
    else:
        out[0, 0], out[0, 1] = x0 + u * tx, y0 + u * ty
        out[1, 0], out[1, 1] = v * tx, v * ty
        out[2, 0], out[2, 1] = acc * tx, acc * ty
    w = s - a[S_REF]
    slope = k + 2.0 * q * w
    out[0, 2] = a[D_REF] + w * (k + q * w)
    out[1, 2] = slope * v
    out[2, 2] = 2.0 * q * v * v + slope * acc
    return out


@njit(cache=True)
def sample_atoms(rows, ta, t):
    """(3, 3) at time ``t`` (at or after ``ta[0]``) of the atoms ``rows`` starting at times
    ``ta``: the last atom started by ``t``, held at its end."""
    a = rows[np.searchsorted(ta, t, side="right") - 1]
    return eval_atom(a, (t if t < a[TB] else a[TB]) - a[TA])
