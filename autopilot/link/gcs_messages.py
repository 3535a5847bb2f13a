"""The messages the ground link sends about the vehicle: streams and answers to requests.

Streams on the wall clock, stamped with the simulation's time (``time_boot_ms``): HEARTBEAT,
SYS_STATUS, CURRENT_MODE, HOME_POSITION, GPS_RAW_INT and EXTENDED_SYS_STATE at 1 Hz, ATTITUDE,
LOCAL_POSITION_NED, GLOBAL_POSITION_INT (geodetic from the HOME_* parameters), VFR_HUD,
NAV_CONTROLLER_OUTPUT and SERVO_OUTPUT_RAW at SCHED_GCS_HZ, MISSION_CURRENT at 1 Hz;
AUTOPILOT_VERSION and AVAILABLE_MODES on request (docs/ground-stations.md); COMPONENT_METADATA
and COMPONENT_INFORMATION, on request too, are the MAVFTP mixin's (:mod:`autopilot.link.gcs_ftp`).

- **Changes at once.** :meth:`VehicleMessages._changes`, which the link calls at every look
  at its streams (every 10 ms of wall time at most), finds a new mode, arming or health state
  and a new home, and gives HEARTBEAT and CURRENT_MODE, or HOME_POSITION, to send at once
  when one has changed, whatever changed it (a command, a failsafe, a PARAM_SET of HOME_*).
- **Standard modes** (MAVLink's standard modes protocol, ``development.xml``): the flown modes
  as AVAILABLE_MODES, AUTO as MAV_STANDARD_MODE_MISSION when it flies the mission, MANUAL and
  HOLD as modes of their own (the standard manual and hold modes are defined for multicopters
  and fixed wings only). No AVAILABLE_MODES_MONITOR is streamed: the protocol sends it only
  when the set of modes changes at run time, and this set never does.
- **GPS_RAW_INT** is the simulated position with the values of a simulated receiver
  (:data:`GNSS_SATELLITES`, :data:`GNSS_DOP`, :data:`GNSS_ACCURACY_MM`); no battery is
  reported (SYS_STATUS's battery fields say "not sent").

A mixin of :class:`autopilot.link.gcs.GcsLink`: it uses the link's ``vehicle``, ``missions``,
``load``, ``_send`` and ``_link_errors`` (its SYS_STATUS error counters).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from airship.physics import frames
from airship.io import mavlink as mav
from airship.mission import geodesy as geo
from autopilot.control.modes import home_of
from autopilot.flight.vehicle import AUTO, HOLD, MANUAL, MODES
from autopilot.link.gcs_params import CAPABILITIES

HEARTBEAT_PERIOD = 1.0  # s, wall clock
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 0  # 0.1.0, FIRMWARE_VERSION_TYPE_DEV

d = mav.dialect
SENSORS = (d.MAV_SYS_STATUS_SENSOR_3D_GYRO | d.MAV_SYS_STATUS_SENSOR_GPS
           | d.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
           | d.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | d.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | d.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
           | d.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | d.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
"""What the airship has and uses, present and enabled; healthy while the SITL's data come."""
PREARM = d.MAV_SYS_STATUS_PREARM_CHECK
"""Present and enabled; healthy when the vehicle would arm (``Vehicle.arm_check``), as
common.xml says "always healthy when armed". MAVSDK's ``health.is_armable`` reads it."""
NO_BREACH = d.MAV_SYS_STATUS_GEOFENCE
"""Healthy only: there is no fence (neither present nor enabled), so none is breached.
MAVProxy's fence module starts healthy and says "fence breach" when this bit is clear, and
ArduPilot sets it for a vehicle without a fence (``AC_Fence::sys_status_failed``)."""
NOT_SENT_U16, NOT_SENT_I8, NOT_SENT_I16 = 65535, -1, -1  # SYS_STATUS: no battery

GNSS_SATELLITES = 10
"""GPS_RAW_INT.satellites_visible of the simulated receiver (there are no satellites)."""
GNSS_DOP = 100
"""eph and epv: HDOP = VDOP = 1.0 (x 100), an ideal geometry, simulated."""
GNSS_ACCURACY_MM = 10
"""h_acc, v_acc (mm) and vel_acc (mm/s): the simulated position is the plant's own, exact to
the wire's resolution (degE7 is 1.1 cm of latitude; vel is in cm/s)."""

# Streams: message id -> default period in s (None: SCHED_GCS_HZ).
DEFAULT_STREAMS = {
    d.MAVLINK_MSG_ID_HEARTBEAT: HEARTBEAT_PERIOD,
    d.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    d.MAVLINK_MSG_ID_CURRENT_MODE: 1.0,
    d.MAVLINK_MSG_ID_HOME_POSITION: 1.0,
    d.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    d.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    d.MAVLINK_MSG_ID_ATTITUDE: None,
    d.MAVLINK_MSG_ID_LOCAL_POSITION_NED: None,
    d.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: None,
    d.MAVLINK_MSG_ID_VFR_HUD: None,
    d.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: None,
    d.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: None,
    d.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
}
OFFERED = set(DEFAULT_STREAMS) | {d.MAVLINK_MSG_ID_AUTOPILOT_VERSION}
"""Messages the link sends on request (REQUEST_MESSAGE) and at a set interval; AVAILABLE_MODES,
COMPONENT_METADATA and COMPONENT_INFORMATION are answered on request only
(:mod:`autopilot.link.gcs_commands`)."""


class FlownMode(NamedTuple):
    """One AVAILABLE_MODES entry: a mode the airship flies."""

    custom_mode: int
    standard_mode: int
    properties: int
    name: str


def flown_modes(reference_kind: str) -> tuple[FlownMode, ...]:
    """The modes the airship flies, in AVAILABLE_MODES order (index 1 first).

    AUTO is MAV_STANDARD_MODE_MISSION ("executes MAVLink missions ... from the current
    waypoint") when it flies the mission, a mode of its own with ``--reference helix``. MANUAL
    drives the actuators with no closed loop: MAV_MODE_PROPERTY_ADVANCED. HOLD circles where it
    is (an airship has no authority at rest): no standard mode says that for an airship.
    """
    auto = (d.MAV_STANDARD_MODE_MISSION if reference_kind == "mission"
            else d.MAV_STANDARD_MODE_NON_STANDARD)
    return (FlownMode(MANUAL, d.MAV_STANDARD_MODE_NON_STANDARD, d.MAV_MODE_PROPERTY_ADVANCED,
                      MODES[MANUAL]),
            FlownMode(AUTO, auto, 0, MODES[AUTO]),
            FlownMode(HOLD, d.MAV_STANDARD_MODE_NON_STANDARD, 0, MODES[HOLD]))


def standard_mode_of(custom_mode: int, reference_kind: str) -> int:
    for mode in flown_modes(reference_kind):
        if mode.custom_mode == custom_mode:
            return mode.standard_mode
    return d.MAV_STANDARD_MODE_NON_STANDARD


def _int16(x: float) -> int:
    return geo.clip_int(round(x), -32768, 32767)


class VehicleMessages:
    """:meth:`_build`: the message of an id, describing the vehicle now."""

    _told_beat = _told_mode = _told_home = None  # what the stations were last told at once

    def _build(self, mid: int):
        """The message ``mid`` describing the vehicle now, or None when it is not offered."""
        status = self._status_message(mid)
        if status is not None:
            return status
        return self._motion_message(mid)

    def _changes(self) -> list:
        """HEARTBEAT and CURRENT_MODE when the mode, arming or state changed, HOME_POSITION when
        home did, since the stations were last told (the first call tells them all)."""
        v = self.vehicle
        out = []
        beat = (v.mode, v.armed, self._system_status())
        if beat != self._told_beat:
            self._told_beat = beat
            out.append(self._build(d.MAVLINK_MSG_ID_HEARTBEAT))
        mode = (v.mode, v.intended_mode)
        if mode != self._told_mode:
            self._told_mode = mode
            out.append(self._build(d.MAVLINK_MSG_ID_CURRENT_MODE))
        home = home_of(v.params)
        if home != self._told_home:
            self._told_home = home
            out.append(self._build(d.MAVLINK_MSG_ID_HOME_POSITION))
        return out

    def _system_status(self) -> int:
        v = self.vehicle
        return (d.MAV_STATE_CRITICAL if v.failsafe or v.gcs_lost else
                d.MAV_STATE_ACTIVE if v.armed else d.MAV_STATE_STANDBY)

    def _status_message(self, mid: int):
        """The vehicle's identity, state, home and mission messages (None for the others)."""
        v = self.vehicle
        if mid == d.MAVLINK_MSG_ID_HEARTBEAT:
            return mav.heartbeat(v.mode, v.armed, self._system_status())
        if mid == d.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return d.MAVLink_autopilot_version_message(
                CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1)
        if mid == d.MAVLINK_MSG_ID_SYS_STATUS:
            return self._sys_status()
        if mid == d.MAVLINK_MSG_ID_CURRENT_MODE:
            return d.MAVLink_current_mode_message(
                standard_mode_of(v.mode, v.reference_kind), v.mode, v.intended_mode)
        if mid == d.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            # Buoyant, with no ground in the model: aloft armed or not, once it is measured.
            landed = (d.MAV_LANDED_STATE_UNDEFINED if v.measurement is None
                      else d.MAV_LANDED_STATE_IN_AIR)
            return d.MAVLink_extended_sys_state_message(d.MAV_VTOL_STATE_UNDEFINED, landed)
        if mid == d.MAVLINK_MSG_ID_MISSION_CURRENT:
            return self._mission_current()
        if mid == d.MAVLINK_MSG_ID_HOME_POSITION:
            # Home is the origin of the local NED frame: x, y, z are 0 there.
            home = home_of(v.params)
            t_us = 0 if v.measurement is None else mav.usec(v.measurement.t)
            return d.MAVLink_home_position_message(
                int(round(home.lat_deg * 1e7)), int(round(home.lon_deg * 1e7)),
                int(round(home.alt_m * 1e3)), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                0.0, 0.0, 0.0, t_us)
        if mid == d.MAVLINK_MSG_ID_GPS_RAW_INT:
            return self._gps_raw_int()
        return None

    def _sys_status(self):
        """In the SITL link's failsafe nothing is healthy, the fence and pre-arm bits included:
        the vehicle knows nothing of its state then (MAVProxy says "fence breach" until the
        link is back, and "fence OK" then)."""
        v = self.vehicle
        if v.failsafe:
            health = 0
        else:
            health = ((0 if v.measurement is None else SENSORS) | NO_BREACH
                      | (0 if v.arm_check() else PREARM))
        errors_comm, errors_count1 = self._link_errors()
        return d.MAVLink_sys_status_message(
            SENSORS | PREARM, SENSORS | PREARM, health, min(1000, int(self.load * 1000)),
            NOT_SENT_U16, NOT_SENT_I16, NOT_SENT_I8, 0, errors_comm, errors_count1, 0, 0, 0)

    def _mission_current(self):
        v = self.vehicle
        if self.missions is not None:
            if not self.missions.items:
                return self.missions.mission_current_msg()
            active = v.armed and v.mode == AUTO
            return self.missions.mission_current_msg(
                mission_state=(d.MISSION_STATE_ACTIVE if active
                               else d.MISSION_STATE_NOT_STARTED),
                mission_mode=1 if active else 0)
        return d.MAVLink_mission_current_message(v.mission_current, len(v.mission), 0, 0)

    def _gps_raw_int(self):
        """The simulated receiver: a 3D fix at the measured position while the SITL's data
        come; no fix (the last position, no satellites) in the SITL link's failsafe."""
        v = self.vehicle
        m = v.measurement
        if m is None:
            return None
        lat, lon, alt = geo.global_from_local(m.p_n, home_of(v.params))
        v_n = frames.ned_from_body(m.q, m.v_b)
        ground = math.hypot(v_n[0], v_n[1])
        cog = int(round(math.degrees(math.atan2(v_n[1], v_n[0])) % 360.0 * 100)) % 36000
        vel = geo.clip_int(round(ground * 100), 0, NOT_SENT_U16 - 1)
        if v.failsafe:
            return d.MAVLink_gps_raw_int_message(
                mav.usec(m.t), d.GPS_FIX_TYPE_NO_FIX, lat, lon, alt, NOT_SENT_U16,
                NOT_SENT_U16, NOT_SENT_U16, NOT_SENT_U16, 0, alt, 0, 0, 0, 0, 0)
        # alt_ellipsoid = alt: the flat earth of the simulation has no geoid; yaw 0: none given.
        return d.MAVLink_gps_raw_int_message(
            mav.usec(m.t), d.GPS_FIX_TYPE_3D_FIX, lat, lon, alt, GNSS_DOP, GNSS_DOP, vel, cog,
            GNSS_SATELLITES, alt, GNSS_ACCURACY_MM, GNSS_ACCURACY_MM, GNSS_ACCURACY_MM, 0, 0)

    def _motion_message(self, mid: int):
        """The streams of the measured motion and the controller (None before any data)."""
        v = self.vehicle
        m, log = v.measurement, v.log
        streams = (d.MAVLINK_MSG_ID_ATTITUDE, d.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                   d.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, d.MAVLINK_MSG_ID_VFR_HUD,
                   d.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT, d.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW)
        if mid not in streams:
            return None
        if m is None:
            return None  # nothing measured yet: offered, but nothing to say
        tb = int(m.t * 1000.0) & 0xFFFFFFFF  # uint32 ms: wraps after 49.7 days
        roll, pitch, yaw = frames.euler_from_quat(m.q)
        v_n = frames.ned_from_body(m.q, m.v_b)
        if mid == d.MAVLINK_MSG_ID_ATTITUDE:
            return d.MAVLink_attitude_message(tb, roll, pitch, yaw, *map(float, m.w_b))
        if mid == d.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return d.MAVLink_local_position_ned_message(tb, *map(float, m.p_n),
                                                        *map(float, v_n))
        hdg = math.degrees(yaw) % 360.0
        home = home_of(v.params)
        if mid == d.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt = geo.global_from_local(m.p_n, home)
            rel = geo.clip_int(round(-m.p_n[2] * 1e3), geo.INT32_MIN, geo.INT32_MAX)
            return d.MAVLink_global_position_int_message(
                tb, lat, lon, alt, rel, _int16(v_n[0] * 100), _int16(v_n[1] * 100),
                _int16(v_n[2] * 100), int(round(hdg * 100)) % 36000)
        if mid == d.MAVLINK_MSG_ID_VFR_HUD:
            cmd = v.cmd
            throttle = 100.0 * max(abs(cmd[0]), abs(cmd[1])) / max(abs(v.profile.thrust_max),
                                                                    1e-9)
            return d.MAVLink_vfr_hud_message(
                float(m.airspeed), float(math.hypot(v_n[0], v_n[1])), int(round(hdg)) % 360,
                int(min(100, round(throttle))), float(home.alt_m - m.p_n[2]), float(-v_n[2]))
        if mid == d.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT:
            if log is None:
                return d.MAVLink_nav_controller_output_message(0, 0, 0, 0, 0, 0, 0, 0)
            err = log.p_r - m.p_n
            bearing = math.degrees(math.atan2(err[1], err[0])) % 360.0
            return d.MAVLink_nav_controller_output_message(
                math.degrees(log.eta_d[0]), math.degrees(log.eta_d[1]),
                _int16(math.degrees(log.eta_d[2]) % 360.0), _int16(bearing),
                int(min(65535, math.hypot(err[0], err[1]))), float(-err[2]), 0.0,
                float(math.hypot(err[0], err[1])))
        # SERVO_OUTPUT_RAW: the normalised actuator commands as 1000..2000 us.
        norm, _ = mav.normalise_actuators(v.cmd, v.profile)
        pwm = [int(round(1500 + 500 * max(-1.0, min(1.0, float(u))))) for u in norm[:8]]
        pwm += [0] * (16 - len(pwm))
        return d.MAVLink_servo_output_raw_message(int(m.t * 1e6) & 0xFFFFFFFF, 0, *pwm)
