"""The vehicle's state machine: arming, flight modes, the reference each mode flies, failsafe.

Modes use the ArduPilot Blimp numbering that pymavlink, MAVProxy and QGroundControl already
name for MAV_TYPE_AIRSHIP (docs/ground-stations.md): 0 LAND, 1 MANUAL, 2 VELOCITY, 3 LOITER,
4 RTL, 5 AUTO, 6 HOLD. Three are flown here:

- **MANUAL**: the actuators follow MANUAL_CONTROL (z thrust 0..1000, x elevators, r rudders,
  -1000..1000), held until the next message; no closed loop.
- **HOLD**: keep station circling: a circle of MIS_HOLD_RADIUS through the present position
  along the present course, at the present height and MIS_SPEED (an airship has no control
  authority at rest).
- **AUTO**: fly the mission (:func:`autopilot.control.modes.auto_reference`) from the
  position where AUTO began, then keep station circling where it ends (the last loiter's
  circle, or a circle through the last waypoint); or, when the autopilot was started with
  ``--reference helix``, the paper's analytic helix of eq. (66) on the simulation clock (the
  in-process loop's reference).

The intended mode is the one last commanded from the ground: the ground-station failsafe's HOLD
and AUTO's fall back to HOLD (nothing left to fly) leave it as it was, so a station can tell the
mode flown from the mode asked for (MAVLink's CURRENT_MODE.intended_custom_mode).

Disarmed, every actuator rests (no thrust, no tilt, surfaces centred) and the controller does
not run. Arming runs the pre-arm checks ArduPilot's ARMING_CHECK asks for (a bitmask: 1 all,
0 none, else the checks whose bits are set): AUTO needs a mission (the Mission bit). Sensor
data are needed whatever it says, as ArduPilot's mandatory checks (the attitude, position and
altitude estimates) run with every check off; arming with ARMING_CHECK 0 says "Warning:
Arming Checks Disabled", ArduPilot's words. The mode may be chosen before arming. The
controller starts afresh at the first armed tick, and the reference of the mode is built at
the first tick in it, from the measured position and velocity: a flight armed at t = 0 in AUTO
is the in-process loop's flight exactly.

The process talks to the vehicle through return values: every command returns an
:class:`Outcome` with what the vehicle has to say, every tick a :class:`Tick` with the command,
what it said and the mission items reached. Time is an argument; no clock is read here.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import numpy as np

from airship.mission.items import MissionItem, is_home_row
from airship.mission.trajectory import Helix
from airship.physics import frames
from airship.physics.dynamics import A_EL, A_ER, A_RB, A_RU, A_TP, A_TS, N_ACT
from airship.physics.vehicle import VehicleProfile
from autopilot.control import modes
from autopilot.control.core import AutopilotCore, Measurement, TickLog
from params import table

MODES = {0: "LAND", 1: "MANUAL", 2: "VELOCITY", 3: "LOITER", 4: "RTL", 5: "AUTO", 6: "HOLD"}
MODE_NUMBERS = {name: num for num, name in MODES.items()}
MANUAL, AUTO, HOLD = MODE_NUMBERS["MANUAL"], MODE_NUMBERS["AUTO"], MODE_NUMBERS["HOLD"]
FLOWN = (MANUAL, AUTO, HOLD)
FS_GCS_OFF, FS_GCS_HOLD, FS_GCS_CONTINUE, FS_GCS_DISARM = range(4)  # FS_GCS_ENABLE
ARMING_CHECK_ALL = 1 << 0
ARMING_CHECK_MISSION = 1 << 14
"""The bits of ARMING_CHECK the airship reads, ArduPilot's (``AP_Arming::Check``): ALL, and
MISSION for AUTO's mission. The other bits name checks of what the airship does not have
(barometer, compass, RC, battery, ...): they are taken and check nothing."""
CHECKS_DISABLED = "Warning: Arming Checks Disabled"
"""What arming says with ARMING_CHECK 0 (ArduPilot's ``AP_Arming::arm``)."""
SITL_LINK_DOWN = "PreArm: no data from the SITL (failsafe)"
"""Why arming is refused while the SITL link is in failsafe, whatever ARMING_CHECK says: the
last sensor data are stale (ArduPilot refuses arming in a failsafe likewise)."""
REFERENCES = ("mission", "helix")


class Severity(enum.IntEnum):
    """How serious a message is (the values of MAVLink's MAV_SEVERITY)."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class Say(NamedTuple):
    """Something the vehicle tells every ground station (a STATUSTEXT)."""

    severity: Severity
    text: str


class Outcome(NamedTuple):
    """What a command did: accepted or not, why, and what the vehicle says about it."""

    ok: bool
    text: str
    said: tuple[Say, ...] = ()


class Tick(NamedTuple):
    """One scheduler step: the actuator command (7,), what the vehicle said and the mission
    items it reached during it, in order."""

    cmd: np.ndarray
    said: tuple[Say, ...] = ()
    reached: tuple[int, ...] = ()


class Vehicle:
    """Modes, arming and references around one :class:`AutopilotCore`.

    Parameters
    ----------
    profile : VehicleProfile
    params : dict
        A full parameter set (validated).
    reference : {"mission", "helix"}
        What AUTO flies.
    mission : list of MissionItem
        The mission in force at start.
    arm_at_first_data : bool
        Arm at the first sensor data (``python -m autopilot --arm``).
    """

    def __init__(self, profile: VehicleProfile, params: dict, reference: str = "mission",
                 mission: list[MissionItem] | None = None, arm_at_first_data: bool = False):
        if reference not in REFERENCES:
            raise ValueError(f"reference must be one of {', '.join(REFERENCES)}")
        self.profile = profile
        self.params = table.validated(params)
        self.reference_kind = reference
        self.mission: list[MissionItem] = list(mission or [])
        self.mission_current = 0
        self.mode = HOLD
        self.intended_mode = HOLD  # the mode last commanded (CURRENT_MODE)
        self.armed = False
        self.failsafe = False
        self.gcs_lost = False  # the ground-station-loss failsafe (gcs_quiet)
        self.gcs_lost_at: float | None = None  # s of simulated time it was last entered
        self.manual = np.zeros(N_ACT)
        self.cmd = np.zeros(N_ACT)
        self.arm_at_first_data = arm_at_first_data
        self.measurement: Measurement | None = None
        self.reference = None
        self._core: AutopilotCore | None = None
        self._fresh_reference = True
        self._passed = 0

    # -- commands from the ground ------------------------------------------------------------
    def arm_check(self) -> str:
        """Why :meth:`arm` would be refused now ("PreArm: ..."), or "" when it would be
        accepted (also when already armed: the pre-arm state ground stations show, SYS_STATUS's
        PREARM_CHECK bit, is "always healthy when armed").

        Sensor data, and a SITL link that is not in failsafe, are checked always (ArduPilot's
        mandatory checks), the mission as ARMING_CHECK says (:meth:`check_enabled`)."""
        if self.armed:
            return ""
        if self.measurement is None:
            return "PreArm: no sensor data from the SITL"
        if self.failsafe:  # the data there are stale: the SITL link is down
            return SITL_LINK_DOWN
        if (self.check_enabled(ARMING_CHECK_MISSION) and self.mode == AUTO
                and not self._auto_ready()):
            return "PreArm: AUTO needs a mission"
        return ""

    def check_enabled(self, check: int) -> bool:
        """Whether ARMING_CHECK asks for the pre-arm check of bit ``check``: every check when
        it has ARMING_CHECK_ALL, else those whose bits it has (``AP_Arming::check_enabled``)."""
        mask = int(self.params["ARMING_CHECK"])
        return bool(mask & (ARMING_CHECK_ALL | check))

    def arm(self) -> Outcome:
        if self.armed:
            return Outcome(True, "already armed")
        refusal = self.arm_check()
        if refusal:
            return Outcome(False, refusal)
        self.armed = True
        self._core = None  # a fresh controller at the first armed tick
        self._fresh_reference = True
        said = (Say(Severity.INFO, f"Armed in {MODES[self.mode]}"),)
        if int(self.params["ARMING_CHECK"]) == 0:  # ArduPilot says it before "Arming motors"
            said = (Say(Severity.WARNING, CHECKS_DISABLED),) + said
        return Outcome(True, "armed", said)

    def disarm(self) -> Outcome:
        if not self.armed:
            return Outcome(True, "disarmed")
        self.armed = False
        self._core = None
        return Outcome(True, "disarmed", (Say(Severity.INFO, "Disarmed"),))

    def set_mode(self, mode: int) -> Outcome:
        """A mode commanded from the ground; when accepted it is also the intended mode."""
        out = self._switch(mode)
        if out.ok:
            self.intended_mode = mode
        return out

    def _switch(self, mode: int) -> Outcome:
        """Into ``mode`` if it can be flown now; the intended mode stays (a failsafe's HOLD)."""
        if mode not in MODES:
            return Outcome(False, f"Mode {mode} does not exist")
        if mode not in FLOWN:
            return Outcome(False, f"Mode {MODES[mode]} is not supported (MANUAL, HOLD, AUTO are)")
        if mode == AUTO and not self._auto_ready():
            return Outcome(False, "AUTO refused: no mission loaded")
        if mode == self.mode:
            return Outcome(True, MODES[mode])
        if self.mode == MANUAL:
            self._core = None  # the loop did not run in MANUAL: start it afresh
        self.mode = mode
        self._fresh_reference = True
        return Outcome(True, MODES[mode], (Say(Severity.INFO, f"Mode {MODES[mode]}"),))

    def set_params(self, values: dict) -> None:
        """Validated new values (ValueError saying why), effective at the next tick."""
        p = table.validated(values)
        if self._core is not None:
            self._core.set_params(p)
        self.params = p

    def set_mission(self, items: list[MissionItem], current: int = 0) -> None:
        """A new mission in force; AUTO flies it from the present position at once (from
        item 1 when item 0 is a home row, :func:`airship.mission.items.is_home_row`)."""
        self.mission = list(items)
        self.mission_current = self._flown_from(current)
        if self.mode == AUTO and self.reference_kind == "mission":
            self._fresh_reference = True

    def _flown_from(self, seq: int) -> int:
        """``seq``, or 1 for 0 when item 0 is a home row: home is kept, not flown to."""
        if seq == 0 and is_home_row(self.mission, modes.home_of(self.params)):
            return 1
        return seq

    def set_current(self, seq: int) -> bool:
        if not 0 <= seq < max(1, len(self.mission)):
            return False
        self.mission_current = self._flown_from(seq)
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

    # -- what the process reports ------------------------------------------------------------
    def set_failsafe(self, on: bool, text: str) -> tuple[Say, ...]:
        """Enter or leave the failsafe (the SITL link's health), saying ``text`` on a change."""
        if on == self.failsafe:
            return ()
        self.failsafe = on
        return (Say(Severity.CRITICAL if on else Severity.NOTICE, text),)

    def gcs_quiet(self, quiet_s: float) -> tuple[Say, ...]:
        """No ground station heard for ``quiet_s`` s: enter the ground-station-loss failsafe
        when armed and it is beyond FS_GCS_TIMEOUT (FS_GCS_ENABLE's action, once), leave it
        when a station is heard again (the mode stays, as ArduPilot's does)."""
        p = self.params
        lost = quiet_s > p["FS_GCS_TIMEOUT"]
        if not lost and self.gcs_lost:
            self.gcs_lost = False
            return (Say(Severity.NOTICE, "Ground station back: GCS failsafe cleared"),)
        if not lost or self.gcs_lost or not self.armed or p["FS_GCS_ENABLE"] == FS_GCS_OFF:
            return ()
        self.gcs_lost = True
        self.gcs_lost_at = self.measurement.t if self.measurement is not None else 0.0
        action = int(p["FS_GCS_ENABLE"])
        said = (Say(Severity.CRITICAL, f"Failsafe: no ground station for {quiet_s:.1f} s"),)
        if action == FS_GCS_DISARM:
            return said + self.disarm().said
        if action == FS_GCS_CONTINUE and self.mode == AUTO:
            return said + (Say(Severity.WARNING, "GCS failsafe: continuing the mission"),)
        return said + self._switch(HOLD).said

    def resume(self, state: dict, m: Measurement) -> tuple[Say, ...]:
        """The autopilot restarted while the SITL flies (``m`` is past the start): armed again
        in the stored ``state``'s mode (HOLD if that cannot be flown now) at its mission item,
        with a fresh controller and reference from the present position."""
        mode, current = state["mode"], state["mission_current"]
        self.measurement = m
        self.intended_mode = mode if mode in FLOWN else HOLD
        if mode not in FLOWN or (mode == AUTO and not self._auto_ready()):
            mode = HOLD
        self.mode = mode
        self.mission_current = current if 0 <= current < max(1, len(self.mission)) else 0
        self.armed = True
        self._core = None
        self._fresh_reference = True
        return (Say(Severity.WARNING,
                    f"Resumed in flight at t = {m.t:.1f} s: armed in {MODES[mode]}, mission "
                    f"item {self.mission_current} (the autopilot restarted)"),)

    def flight_state(self) -> tuple[bool, int, int]:
        """What a restart needs to resume: armed, mode, mission item."""
        return self.armed, self.mode, self.mission_current

    def new_simulation(self, t: float) -> tuple[Say, ...]:
        """The simulation started again (its time went back to ``t``): a new flight, which
        starts disarmed with a fresh controller."""
        said = self.disarm().said
        self._core = None
        return said + (Say(Severity.WARNING,
                           f"SITL time went back to {t:.2f} s: a new simulation, disarmed"),)

    def observe(self, m: Measurement) -> None:
        """A measurement between control ticks (the command is held)."""
        self.measurement = m

    # -- one tick ----------------------------------------------------------------------------
    def step(self, m: Measurement) -> Tick:
        """The control tick for the measurement ``m``."""
        self.measurement = m
        said: list[Say] = []
        if self.arm_at_first_data and not self.armed:
            self.arm_at_first_data = False
            out = self.arm()
            said += out.said if out.ok else [Say(Severity.WARNING, out.text)]
        reached: list[int] = []
        if not self.armed:
            self.cmd = np.zeros(N_ACT)
        elif self.mode == MANUAL:
            self.cmd = self.manual.copy()
        else:
            self.cmd = self._fly(m, said, reached)
        return Tick(self.cmd, tuple(said), tuple(reached))

    @property
    def log(self) -> TickLog | None:
        """The controller's last tick: None while disarmed or before the first armed tick; in
        MANUAL the last tick flown before it (the loop does not run in MANUAL)."""
        return None if self._core is None else self._core.last

    # -- internals ---------------------------------------------------------------------------
    def _fly(self, m: Measurement, said: list, reached: list) -> np.ndarray:
        if self._core is None:
            self._core = AutopilotCore(self.profile, self.params, None)
            self._fresh_reference = True
        if self._fresh_reference:
            self.reference = self._build_reference(m, said)
            self._core.reference = self.reference
            self._fresh_reference = False
            self._passed = 0
        cmd = self._core.step(m)
        self._progress(m.t, reached)
        return cmd

    def _auto_ready(self) -> bool:
        return self.reference_kind == "helix" or any(it.is_nav for it in self.mission)

    def _build_reference(self, m: Measurement, said: list):
        p = self.params
        v_n = frames.rotation_matrix(m.q) @ m.v_b
        if self.mode == AUTO and self.reference_kind == "helix":
            return Helix()
        if self.mode == AUTO:
            try:
                out = modes.auto_reference(p, self.mission, self.mission_current, m.t, m.p_n,
                                           v_n)
            except ValueError as exc:
                self.mode = HOLD
                said.append(Say(Severity.ERROR, f"AUTO: mission cannot be flown ({exc}); HOLD"))
            else:
                if out is not None:
                    return out
                self.mode = HOLD
                said.append(Say(Severity.WARNING, "AUTO: no position item left to fly; HOLD"))
        return modes.hold_reference(p, m.t, m.p_n, v_n, frames.euler_from_quat(m.q)[2])

    def _progress(self, t: float, reached: list) -> None:
        """Mission items the reference has reached by ``t``, in order."""
        passages = getattr(self.reference, "passages", None)
        if not passages or self.mode != AUTO:
            return
        n = len(self.mission)  # items from n on are the end orbit, not the mission's
        while self._passed < len(passages) and passages[self._passed][0] <= t:
            seq = passages[self._passed][1]
            if seq < n:
                reached.append(seq)
            self._passed += 1
        cur = min(self.reference.current(t), n - 1)
        if cur != self.mission_current and cur >= 0:
            self.mission_current = cur
