"""The vehicle's state machine: arming, flight modes, the reference each mode flies, failsafe.

Modes use the ArduPilot Blimp numbering that pymavlink, MAVProxy and QGroundControl already
name for MAV_TYPE_AIRSHIP (interop.md): 0 LAND, 1 MANUAL, 2 VELOCITY, 3 LOITER, 4 RTL,
5 AUTO, 6 HOLD. Three are flown here:

- **MANUAL**: the actuators follow MANUAL_CONTROL (z thrust 0..1000, x elevators, r rudders,
  -1000..1000), held until the next message; no closed loop.
- **HOLD**: keep station circling: a circle of MIS_HOLD_RADIUS through the present position
  along the present course, at the present height and MIS_SPEED (an airship has no control
  authority at rest).
- **AUTO**: fly the mission (``autopilot.control.reference``) from the position where AUTO
  began, then keep station circling where it ends (the last loiter's circle, or a circle
  through the last waypoint); or, when the autopilot was started with ``--reference helix``,
  the paper's analytic helix of eq. (66) on the simulation clock (the in-process harness's
  reference).

Disarmed, every actuator rests (no thrust, no tilt, surfaces centred) and the controller does
not run. Arming needs sensor data (a pre-arm check); the mode may be chosen before arming. The
controller starts afresh at the first armed tick, and the reference of the mode is built at
the first tick in it, from the measured position and velocity: a flight armed at t = 0 in AUTO
is the in-process harness's flight exactly.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from airship.physics import frames
from airship.io import mavlink as mav
from airship.mission import geodesy as geo
from airship.physics.dynamics import A_EL, A_ER, A_RB, A_RU, A_TP, A_TS, N_ACT
from airship.mission.items import NAV_LOITER_TURNS, MissionItem, item_at
from airship.mission.trajectory import Helix
from airship.physics.vehicle import VehicleProfile
from autopilot.control.core import AutopilotCore, Measurement
from autopilot.control.reference import MissionReference
from params import table

MODES = {0: "LAND", 1: "MANUAL", 2: "VELOCITY", 3: "LOITER", 4: "RTL", 5: "AUTO", 6: "HOLD"}
MODE_NUMBERS = {name: num for num, name in MODES.items()}
MANUAL, AUTO, HOLD = 1, 5, 6
FLOWN = (MANUAL, AUTO, HOLD)
REFERENCES = ("mission", "helix")


def home_of(params: dict) -> geo.Home:
    return geo.Home(params["HOME_LAT"], params["HOME_LON"], params["HOME_ALT"])


class Vehicle:
    """Modes, arming and references around one :class:`AutopilotCore`.

    ``events`` collects (severity, text) for STATUSTEXT and ``reached`` the mission items
    reached, for the ground-station link to send and clear.
    """

    def __init__(self, profile: VehicleProfile, params: dict, reference: str = "mission",
                 mission: list[MissionItem] | None = None):
        if reference not in REFERENCES:
            raise ValueError(f"reference must be one of {', '.join(REFERENCES)}")
        self.profile = profile
        self.params = table.validated(params)
        self.reference_kind = reference
        self.mission: list[MissionItem] = list(mission or [])
        self.mission_current = 0
        self.mode = HOLD
        self.armed = False
        self.failsafe = False
        self.core: AutopilotCore | None = None
        self.reference = None
        self._fresh_reference = True
        self.manual = np.zeros(N_ACT)
        self.cmd = np.zeros(N_ACT)
        self.arm_at_first_data = False
        self.last_m: Measurement | None = None
        self.events: list[tuple[int, str]] = []
        self.notes: list[tuple[int, str]] = []  # boot messages, told to every new station
        self.reached: list[int] = []
        self._passed = 0

    # -- commands from the ground ------------------------------------------------------------
    def arm(self) -> tuple[bool, str]:
        if self.armed:
            return True, "already armed"
        if self.last_m is None:
            return False, "PreArm: no sensor data from the SITL"
        if self.mode == AUTO and not self._auto_ready():
            return False, "PreArm: AUTO needs a mission"
        self.armed = True
        self.core = None  # a fresh controller at the first armed tick
        self._fresh_reference = True
        self._say(mav.MAV_SEVERITY_INFO, f"Armed in {MODES[self.mode]}")
        return True, "armed"

    def disarm(self) -> tuple[bool, str]:
        if self.armed:
            self.armed = False
            self.core = None
            self._say(mav.MAV_SEVERITY_INFO, "Disarmed")
        return True, "disarmed"

    def set_mode(self, mode: int) -> tuple[bool, str]:
        if mode not in MODES:
            return False, f"Mode {mode} does not exist"
        if mode not in FLOWN:
            return False, f"Mode {MODES[mode]} is not supported (MANUAL, HOLD, AUTO are)"
        if mode == AUTO and not self._auto_ready():
            return False, "AUTO refused: no mission loaded"
        if mode != self.mode:
            if self.mode == MANUAL:
                self.core = None  # the loop did not run in MANUAL: start it afresh
            self.mode = mode
            self._fresh_reference = True
            self._say(mav.MAV_SEVERITY_INFO, f"Mode {MODES[mode]}")
        return True, MODES[mode]

    def set_params(self, values: dict) -> None:
        """Validated new values (ValueError saying why), effective at the next tick."""
        p = table.validated(values)
        if self.core is not None:
            self.core.set_params(p)
        self.params = p

    def set_mission(self, items: list[MissionItem], current: int = 0) -> None:
        """A new mission in force; AUTO flies it from the present position at once."""
        self.mission = list(items)
        self.mission_current = current
        if self.mode == AUTO and self.reference_kind == "mission":
            self._fresh_reference = True

    def set_current(self, seq: int) -> bool:
        if not 0 <= seq < max(1, len(self.mission)):
            return False
        self.mission_current = seq
        if self.mode == AUTO and self.reference_kind == "mission":
            self._fresh_reference = True
        return True

    def set_manual(self, x: float, z: float, r: float) -> None:
        """MANUAL_CONTROL axes (x, r in -1000..1000, z in 0..1000) to actuator commands."""
        prof = self.profile
        thrust = min(1.0, max(0.0, z / 1000.0)) * prof.thrust_max
        elev = -min(1.0, max(-1.0, x / 1000.0)) * prof.surf_max
        rud = min(1.0, max(-1.0, r / 1000.0)) * prof.surf_max
        cmd = np.zeros(N_ACT)
        cmd[A_TP] = cmd[A_TS] = thrust
        cmd[A_EL] = cmd[A_ER] = elev
        cmd[A_RU] = cmd[A_RB] = rud
        self.manual = cmd

    def set_failsafe(self, on: bool, text: str) -> None:
        if on != self.failsafe:
            self.failsafe = on
            self._say(mav.MAV_SEVERITY_CRITICAL if on else mav.MAV_SEVERITY_NOTICE, text)

    # -- one tick ----------------------------------------------------------------------------
    def step(self, m: Measurement) -> np.ndarray:
        """The actuator command for the measurement ``m``."""
        self.last_m = m
        if self.arm_at_first_data and not self.armed:
            self.arm_at_first_data = False
            ok, why = self.arm()
            if not ok:
                self._say(mav.MAV_SEVERITY_WARNING, why)
        if not self.armed:
            self.cmd = np.zeros(N_ACT)
        elif self.mode == MANUAL:
            self.cmd = self.manual.copy()
        else:
            self.cmd = self._fly(m)
        return self.cmd

    def _fly(self, m: Measurement) -> np.ndarray:
        if self.core is None:
            self.core = AutopilotCore(self.profile, self.params, None)
            self._fresh_reference = True
        if self._fresh_reference:
            self.reference = self._build_reference(m)
            self.core.reference = self.reference
            self._fresh_reference = False
            self._passed = 0
        cmd = self.core.step(m)
        self._progress(m.t)
        return cmd

    @property
    def last(self):
        """The controller's last tick (``TickLog``), or None."""
        return None if self.core is None else self.core.last

    # -- internals ---------------------------------------------------------------------------
    def _auto_ready(self) -> bool:
        return self.reference_kind == "helix" or any(it.is_nav for it in self.mission)

    def _build_reference(self, m: Measurement):
        p = self.params
        v_n = frames.rotation_matrix(m.q) @ m.v_b
        if self.mode == AUTO and self.reference_kind == "helix":
            return Helix()
        if self.mode == AUTO:
            home = home_of(p)
            p0 = np.array(m.p_n, dtype=float)
            nav = [it for it in self.mission[self.mission_current:] if it.is_nav]
            first = nav[0] if nav else None
            if first is None:  # cleared, or current past the last position item
                self.mode = HOLD
                self._say(mav.MAV_SEVERITY_WARNING, "AUTO: no position item left to fly; HOLD")
                return self._hold_reference(m, v_n)
            if np.linalg.norm(first.ned(home) - p0) < p["MIS_JOIN_DIST"]:
                # Close to the first item: the reference starts on it at the mission speed and
                # the vehicle joins it, as the paper's helix starts 64 m from the airship at
                # V_h; an approach leg that short would force the reference through a corner
                # far slower than the hull can fly.
                p0 = first.ned(home)
                v_n = np.array([p["MIS_SPEED"], 0.0, 0.0])  # only its magnitude is used
            try:
                return self._reference(self.mission + self._end_orbit(home, nav, p0), m.t, p0,
                                       v_n, start_seq=self.mission_current)
            except ValueError as exc:
                self.mode = HOLD
                self._say(mav.MAV_SEVERITY_ERROR, f"AUTO: mission cannot be flown ({exc}); HOLD")
        return self._hold_reference(m, v_n)

    # Station keeping. An airship this size has no control authority at rest (the surfaces
    # need airspeed; the in-process check braked to rest, stalled at 2 m/s and drifted off
    # at 15 m/s), so it keeps station as a fixed-wing aircraft does: circling at speed, on
    # a circle of MIS_HOLD_RADIUS (the helix's 955 m by default, which it flies well).
    ORBIT_TURNS = 1000.0  # about 80 h at 20 m/s: for ever, for a flight

    def _orbit(self, home: geo.Home, p_on, course: float, alt_ned: float) -> MissionItem:
        """A loiter item whose circle passes through ``p_on`` (NED) tangent to ``course``
        (rad), turning right, at the height ``alt_ned`` (NED down)."""
        r = self.params["MIS_HOLD_RADIUS"]
        centre = [p_on[0] - r * math.sin(course), p_on[1] + r * math.cos(course), alt_ned]
        return item_at(centre, home, command=NAV_LOITER_TURNS, param1=self.ORBIT_TURNS,
                       param3=r)

    def _end_orbit(self, home: geo.Home, nav: list[MissionItem], p0) -> list[MissionItem]:
        """Where the mission's position items ``nav`` end: the last loiter's circle again, or
        a circle through the last waypoint along the course that arrives there."""
        last = nav[-1]
        if last.command == NAV_LOITER_TURNS:
            return [replace(last, param1=self.ORBIT_TURNS)]
        before = nav[-2].ned(home) if len(nav) > 1 else np.asarray(p0, dtype=float)
        end = last.ned(home)
        d = end - before
        course = math.atan2(d[1], d[0]) if math.hypot(d[0], d[1]) > 1.0 else 0.0
        return [self._orbit(home, end, course, end[2])]

    def _hold_reference(self, m: Measurement, v_n):
        """HOLD: circle through the present position along the present course."""
        course = math.atan2(v_n[1], v_n[0]) if math.hypot(v_n[0], v_n[1]) > 0.5 else \
            frames.euler_from_quat(m.q)[2]
        orbit = self._orbit(home_of(self.params), m.p_n, course, float(m.p_n[2]))
        return self._reference([orbit], m.t, m.p_n, v_n)

    def _reference(self, items, t0: float, p0, v0, start_seq: int = 0) -> MissionReference:
        """The reference through ``items`` with the MIS_* speed and acceleration bounds."""
        p = self.params
        return MissionReference(items, home_of(p), t0, p0, v0, speed=p["MIS_SPEED"],
                                accel_lat=p["MIS_ACC_LAT"], accel_lon=p["MIS_ACC_LON"],
                                climb_max=p["MIS_CLIMB_MAX"], start_seq=start_seq)

    def _progress(self, t: float) -> None:
        """Mission items the reference has reached by ``t``, in order."""
        ref = self.reference
        passages = getattr(ref, "passages", None)
        if not passages:
            return
        if self.mode != AUTO:
            return
        n = len(self.mission)  # items from n on are the end orbit, not the mission's
        while self._passed < len(passages) and passages[self._passed][0] <= t:
            seq = passages[self._passed][1]
            if seq < n:
                self.reached.append(seq)
            self._passed += 1
        cur = min(ref.current(t), n - 1)
        if cur != self.mission_current and cur >= 0:
            self.mission_current = cur

    def _say(self, severity: int, text: str) -> None:
        self.events.append((severity, text))
