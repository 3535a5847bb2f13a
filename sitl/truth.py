"""The SITL's ground truth on Zenoh: true state, wind, disturbance and actuator positions.

:class:`SitlTruth` publishes, at 10 Hz of simulated time, what the autopilot cannot measure, so
that ground tools can score its estimates (``observer.f_hat`` against ``sitl/disturbance``,
``wind_estimate.v_w_hat`` against ``sitl/wind``). Keys are ``airship/<sysid>/sitl/v1/<topic>``;
encoding and rules are those of :mod:`airship.io.zenoh_link`. The disturbance is computed from the
plant's packed environment exactly as :func:`sitl.plant.derivatives_into` applies it.
"""

from __future__ import annotations

import math
import time

import numpy as np

from airship.physics import dynamics as D
from airship.physics import frames
from airship.physics import state as S
from airship.io import zenoh_link as Z
from airship.io.zenoh_link import Field, TopicSpec
from sitl import environment as E
from sitl.plant import aero_uncertainty, air_motion, gust_started


F = Field
TOPICS: dict[str, TopicSpec] = {s.name: s for s in (
    TopicSpec("state", 10.0, (
        F("p_n", "m", "NED", 3, "true position of the centre of volume"),
        F("v_n", "m/s", "NED", 3, "true inertial velocity"),
        F("v_b", "m/s", "body", 3, "true inertial velocity in body axes"),
        F("euler", "rad", "body to NED", 3, "true ZYX Euler angles (roll, pitch, yaw)"),
        F("q", "", "body to NED", 4, "true attitude quaternion, scalar first"),
        F("w_b", "rad/s", "body", 3, "true body rates"),
        F("airspeed", "m/s", "", 1, "true airspeed"),
        F("alpha", "rad", "body", 1, "true angle of attack"),
        F("beta", "rad", "body", 1, "true sideslip"),
        F("x_air", "m", "", 1, "air distance flown since the gust start (eq. 68's x_d)"),
    ), "the plant's state"),
    TopicSpec("wind", 10.0, (
        F("v_w", "m/s", "NED", 3, "true wind at the vehicle (steady + gust + turbulence)"),
        F("gust_on", "", "", 1, "whether the 1-cosine gust has started"),
    ), "true wind"),
    TopicSpec("disturbance", 10.0, (
        F("f", "m/s^2, rad/s^2", "body", 6,
          "s f of eq. (62), added to nu_dot (u, v, w, p, q, r)"),
        F("force", "N, N m", "body", 6, "the same as a generalised force, M_a s f"),
        F("uncertainty", "N, N m", "body", 6,
          "extra hull aerodynamic force of eq. (67) (zero without the uncertainty)"),
        F("f_lumped", "m/s^2, rad/s^2", "body", 6,
          "s f + M_a^-1 uncertainty: what observer.f_hat converges to when the "
          "controller's model is the plant's and the wind is known"),
    ), "the disturbance the plant applies"),
    TopicSpec("actuators", 10.0, tuple(
        F(n, n.rsplit("_", 1)[1], "actuator", 1, "actuator position after limits and lag")
        for n in D.ACT_NAMES), "actuator positions"),
)}
del F


def uncertainty_force(plant) -> np.ndarray:
    """The extra hull aerodynamic force (6,) the plant adds now (eq. 67; N, N m, body)."""
    if plant.E[E.E_UNCERTAIN] <= 0.0:
        return np.zeros(6)
    x, t = plant.x, plant.t
    vw, aw, _ = air_motion(t, x, plant.E, plant.turb, gust_started(t, plant.E))
    _, fa, _, alpha = D.body_forces(x, plant.act, vw, aw, plant.P)
    return np.array(aero_uncertainty(fa, alpha))


class SitlTruth(Z.RatePublisher):
    """Publisher of the SITL's ground truth; call :meth:`publish` after every plant step.

    Parameters as :class:`autopilot.link.telemetry.Telemetry`; without a session it opens one
    listening on ``endpoints(instance)["sitl"]``.
    """

    TOPICS = TOPICS
    KEY = Z.SITL_KEY
    ENDPOINT = "sitl"

    def publish(self, t: float, plant) -> None:
        """Publish the topics due at simulated time ``t`` from ``plant`` (a sitl Plant).

        Never raises for a failed topic: it is counted in ``stats``."""
        if self._t_last <= t < self._next_any or self.closed:
            return
        t0 = time.perf_counter()
        t = float(t)
        due = self._due(t) if math.isfinite(t) else []
        for name in due:
            try:
                fields = getattr(self, "_" + name)(plant)
            except Exception as exc:  # noqa: BLE001 - telemetry never stops the simulation
                self._error(name, exc)
                continue
            self._send(name, t, fields)
        self._account(t0)

    @staticmethod
    def _state(plant):
        x = plant.x
        va, alpha, beta = plant.air_data()
        q = x[S.QUAT]
        return {"p_n": Z.vec(x[S.PN]), "v_n": frames.ned_from_body(q, x[S.VB]),
                "v_b": Z.vec(x[S.VB]), "euler": list(frames.euler_from_quat(q)),
                "q": Z.vec(q), "w_b": Z.vec(x[S.WB]), "airspeed": float(va),
                "alpha": float(alpha), "beta": float(beta), "x_air": float(x[S.X_AIR])}

    @staticmethod
    def _wind(plant):
        return {"v_w": Z.vec(plant.wind()), "gust_on": bool(gust_started(plant.t, plant.E))}

    @staticmethod
    def _disturbance(plant):
        f = np.array(plant.E[E.E_F0:E.E_F5 + 1])
        unc = uncertainty_force(plant)
        return {"f": Z.vec(f), "force": Z.vec(plant.M @ f), "uncertainty": Z.vec(unc),
                "f_lumped": Z.vec(f + plant.Minv @ unc)}

    @staticmethod
    def _actuators(plant):
        return dict(zip(D.ACT_NAMES, Z.vec(plant.act), strict=True))
