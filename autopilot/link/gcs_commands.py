"""Commands of the ground link: COMMAND_LONG and COMMAND_INT, and SET_MODE.

Each command is answered by a COMMAND_ACK to the sender: COMPONENT_ARM_DISARM,
RUN_PREARM_CHECKS (ArduPilot's: the failing check said to every station), DO_SET_MODE
(and the SET_MODE message), DO_SET_STANDARD_MODE, REQUEST_MESSAGE (AVAILABLE_MODES by index,
COMPONENT_METADATA and COMPONENT_INFORMATION), REQUEST_AUTOPILOT_CAPABILITIES,
GET_HOME_POSITION (MAVProxy still asks), SET/GET_MESSAGE_INTERVAL, DO_SET_MISSION_CURRENT,
DO_CHANGE_SPEED (refused: see :meth:`CommandProtocol._change_speed`). A refusal is DENIED
(or TEMPORARILY_REJECTED, or FAILED for a standard mode the airship does not fly, as the
standard modes protocol asks) with a STATUSTEXT saying why; an unknown command is UNSUPPORTED.

**DO_SET_MODE** carries a custom mode in param2. Two numberings arrive here:

- ArduPilot Blimp's (MAVProxy, QGroundControl, pymavlink): param2 the mode, param3 0;
- PX4's, which MAVSDK sends to every autopilot that is not ArduPilot
  (``SystemImpl::make_command_px4_mode``, MAVSDK ``cpp/src/mavsdk/core/system_impl.cpp``):
  param2 the PX4 main mode, param3 the sub mode. Its AUTO modes have a sub mode, which no
  Blimp request has: main 4 (AUTO) with sub 3 (LOITER: ``action.hold``,
  ``mission_raw.pause_mission``) is HOLD, sub 4 (MISSION: ``mission_raw.start_mission``) is
  AUTO; sub 5 (RTL: ``action.return_to_launch``) and the others are refused with the reason.
  PX4 modes without a sub mode (MANUAL 1 ... STABILIZED 7) cannot be told from Blimp numbers:
  they are taken as Blimp's (PX4 MANUAL 1 is Blimp MANUAL 1; docs/ground-stations.md).

Every answer goes to the station that asked only: the COMMAND_ACK, a refusal's STATUSTEXT,
the messages requested, and the HEARTBEAT that follows a mode or arming command when nothing
changed; a change itself (HEARTBEAT, CURRENT_MODE) and what the vehicle says about it go to
every station. SET_MESSAGE_INTERVAL and GET_MESSAGE_INTERVAL set and read the streams of the
station that asks (:class:`autopilot.link.gcs_stations.Station`); one the full station table
turned away is TEMPORARILY_REJECTED.

**REQUEST_MESSAGE** (and REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION) is answered
ACCEPTED and then the message, to the asker: the streams and AUTOPILOT_VERSION as the link
builds them (:data:`autopilot.link.gcs_messages.OFFERED`; TEMPORARILY_REJECTED while there is
nothing to say yet), AVAILABLE_MODES by index, and COMPONENT_METADATA (397) and
COMPONENT_INFORMATION (395), which name the general metadata file the MAVFTP mixin serves;
DENIED for any other message. Every request is told first to the parameter protocol: the
messages a station asks for show the integer encoding it reads (:mod:`autopilot.link.gcs_params`).

A mixin of :class:`autopilot.link.gcs.GcsLink`: it uses the link's ``vehicle``, ``missions``,
``stations``, ``codec``, ``_send``, ``statustext``, ``say``, ``_build`` and ``_changes``, the
parameter protocol's ``_request_shows`` and the MAVFTP mixin's ``_metadata_message``.
"""

from __future__ import annotations

import math

from airship.io import mavlink as mav
from autopilot.flight.vehicle import AUTO, HOLD, Say, Severity
from autopilot.link.gcs_messages import DEFAULT_STREAMS, OFFERED, flown_modes

d = mav.dialect

PX4_MAIN_AUTO = 4
"""PX4's main mode AUTO (``px4_custom_mode.hpp``), the only one with sub modes."""
PX4_AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND",
                7: "RTGS", 8: "FOLLOW_TARGET"}
PX4_AUTO_FLOWN = {3: HOLD, 4: AUTO}
"""PX4 AUTO sub modes with an airship meaning: LOITER is HOLD (keep station circling), MISSION
is AUTO."""
RETURN_REFUSED = ("Return refused: no RTL here; HOLD circles where the airship is, and a "
                  "mission to home flies there in AUTO")
_TABLE_FULL = "station table full (GCS_STATIONS_MAX): no streams to set for this station"
_PER_STATION = (d.MAV_CMD_SET_MESSAGE_INTERVAL, d.MAV_CMD_GET_MESSAGE_INTERVAL,
                d.MAV_CMD_REQUEST_MESSAGE, d.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                d.MAV_CMD_GET_HOME_POSITION)
"""Commands whose handler takes the asking station's address too."""
_NAMED_REQUESTS = {d.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: d.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                   d.MAV_CMD_GET_HOME_POSITION: d.MAVLINK_MSG_ID_HOME_POSITION}
"""Requests whose command names the message (REQUEST_MESSAGE's param1 does for the others)."""
METADATA_MESSAGES = (mav.MSG_ID_COMPONENT_METADATA, mav.MSG_ID_COMPONENT_INFORMATION)
SPEED_REFUSED = ("DO_CHANGE_SPEED refused: the reference's speed is fixed when it is built "
                 "(MIS_SPEED, or a DO_CHANGE_SPEED item of the mission)")


def _integer(x: float) -> int | None:
    """``x`` as an int when it is a finite whole number, else None."""
    return int(x) if math.isfinite(x) and x == int(x) else None


class CommandProtocol:
    """COMMAND_LONG / COMMAND_INT and SET_MODE of the ground link."""

    def _set_mode_message(self, msg, addr) -> None:
        out = self.vehicle.set_mode(int(msg.custom_mode))
        if not out.ok:
            self.statustext(d.MAV_SEVERITY_WARNING, out.text, to=addr)
        self._tell_state(addr)
        self.say(out.said)

    def _tell_state(self, addr) -> None:
        """The new state at once to every station (HEARTBEAT, and CURRENT_MODE when the mode
        changed); when nothing changed, the HEARTBEAT to the station that asked only."""
        changes = self._changes()
        if changes:
            self._send(changes)
        else:
            self._send([self._build(d.MAVLINK_MSG_ID_HEARTBEAT)], to=addr)

    def _command(self, msg, addr) -> None:
        cmd = msg.command
        handler = self._HANDLERS.get(cmd)
        if handler is None:
            self._ack(cmd, d.MAV_RESULT_UNSUPPORTED, addr, msg)  # stations probe: no text
            return
        result, why, said, replies = (handler(self, msg, addr) if cmd in _PER_STATION
                                      else handler(self, msg))
        if result != d.MAV_RESULT_ACCEPTED and why:
            self.statustext(d.MAV_SEVERITY_WARNING, why, to=addr)
        self._ack(cmd, result, addr, msg)
        if replies:
            self._send(replies, to=addr)
        if cmd in (d.MAV_CMD_COMPONENT_ARM_DISARM, d.MAV_CMD_DO_SET_MODE,
                   d.MAV_CMD_DO_SET_STANDARD_MODE):
            self._tell_state(addr)
        self.say(said)  # what the vehicle says about it, after the answer

    # Each handler returns (result, why, what the vehicle says, replies to the sender).
    def _arm_disarm(self, msg):
        v = self.vehicle
        if msg.param1 == 1.0:
            ok, why, said = v.arm()
        elif msg.param1 == 0.0:
            ok, why, said = v.disarm()
        else:
            ok, why, said = False, f"ARM_DISARM: param1 must be 0 or 1, got {msg.param1:g}", ()
        result = d.MAV_RESULT_ACCEPTED if ok else (
            d.MAV_RESULT_TEMPORARILY_REJECTED if why.startswith("PreArm")
            else d.MAV_RESULT_DENIED)
        return result, why, said, ()

    def _run_prearm_checks(self, msg):
        """MAV_CMD_RUN_PREARM_CHECKS, as ArduPilot answers it (``handle_command_run_prearm_checks``
        of ``GCS_Common.cpp``): TEMPORARILY_REJECTED while armed; else the checks run now and
        a failing one is said to every station ("PreArm: ...", CRITICAL, as
        ``AP_Arming::check_failed`` reports it), and the answer is ACCEPTED either way (the
        command runs the checks; whether the vehicle would arm is what they say)."""
        v = self.vehicle
        if v.armed:
            return (d.MAV_RESULT_TEMPORARILY_REJECTED,
                    "RUN_PREARM_CHECKS: armed, the checks are for arming", (), ())
        refusal = v.arm_check()
        said = (Say(Severity.CRITICAL, refusal),) if refusal else ()
        return d.MAV_RESULT_ACCEPTED, "", said, ()

    def _do_set_mode(self, msg):
        base = int(msg.param1) if math.isfinite(msg.param1) else 0
        # An unused param3 may come as NaN: no sub mode.
        custom = _integer(msg.param2)
        sub = _integer(msg.param3) if math.isfinite(msg.param3) else 0
        if not base & d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return d.MAV_RESULT_DENIED, "DO_SET_MODE: only custom modes are used", (), ()
        if custom is None or sub is None:
            return (d.MAV_RESULT_DENIED,
                    f"DO_SET_MODE: mode {msg.param2:g}/{msg.param3:g} not a number", (), ())
        if sub != 0:
            return self._px4_mode(custom, sub)
        return self._outcome(self.vehicle.set_mode(custom))

    def _px4_mode(self, main: int, sub: int):
        """A PX4 main and sub mode (MAVSDK's requests) in the airship's modes."""
        if main != PX4_MAIN_AUTO or sub not in PX4_AUTO_SUB:
            return (d.MAV_RESULT_DENIED,
                    f"DO_SET_MODE: mode {main} has no sub mode {sub}", (), ())
        if sub == 5:
            return d.MAV_RESULT_DENIED, RETURN_REFUSED, (), ()
        if sub not in PX4_AUTO_FLOWN:
            return (d.MAV_RESULT_DENIED, f"DO_SET_MODE: {PX4_AUTO_SUB[sub]} is not flown "
                    "(MANUAL, HOLD, AUTO are)", (), ())
        return self._outcome(self.vehicle.set_mode(PX4_AUTO_FLOWN[sub]))

    def _standard_mode(self, msg):
        """MAV_CMD_DO_SET_STANDARD_MODE: FAILED for a standard mode not flown here (the
        protocol's answer), DENIED for a flown one that cannot be entered now."""
        want = _integer(msg.param1)
        if want is None or not 0 < want < d.MAV_STANDARD_MODE_ENUM_END:
            return (d.MAV_RESULT_DENIED,
                    f"DO_SET_STANDARD_MODE: {msg.param1:g} is no standard mode", (), ())
        for mode in flown_modes(self.vehicle.reference_kind):
            if mode.standard_mode == want:
                return self._outcome(self.vehicle.set_mode(mode.custom_mode))
        name = mav.enum_name("MAV_STANDARD_MODE", want)
        return (d.MAV_RESULT_FAILED,
                f"DO_SET_STANDARD_MODE: {name} is not flown (MANUAL, HOLD, AUTO are)", (), ())

    @staticmethod
    def _outcome(out):
        return (d.MAV_RESULT_ACCEPTED if out.ok else d.MAV_RESULT_DENIED, out.text, out.said,
                ())

    def _request_message(self, msg, addr):
        """A message asked for: REQUEST_MESSAGE's param1, or the one its command names."""
        cmd = msg.command
        if cmd in _NAMED_REQUESTS:
            mid = asked = _NAMED_REQUESTS[cmd]
        else:
            mid = _integer(msg.param1)
            # The parameter protocol's note and the metadata messages take param1's whole
            # part (397.5 asks for 397); the other messages need a whole number.
            asked = int(msg.param1) if math.isfinite(msg.param1) else None
        self._request_shows(asked, addr)
        if asked in METADATA_MESSAGES:
            return d.MAV_RESULT_ACCEPTED, "", (), (self._metadata_message(asked),)
        if mid == d.MAVLINK_MSG_ID_AVAILABLE_MODES:
            return self._available_modes(msg.param2)
        if mid not in OFFERED:
            return (d.MAV_RESULT_DENIED, f"REQUEST_MESSAGE: message {msg.param1:g} not offered",
                    (), ())
        reply = self._build(mid)
        if reply is None:
            return (d.MAV_RESULT_TEMPORARILY_REJECTED,
                    f"REQUEST_MESSAGE: no data for message {mid} yet", (), ())
        return d.MAV_RESULT_ACCEPTED, "", (), (reply,)

    def _available_modes(self, param2: float):
        """AVAILABLE_MODES: param2 0 for every mode, or the index (1..n) of one."""
        modes = flown_modes(self.vehicle.reference_kind)
        index = _integer(param2)
        if index is None or not 0 <= index <= len(modes):
            return (d.MAV_RESULT_DENIED,
                    f"REQUEST_MESSAGE: no mode index {param2:g} (0 all, 1..{len(modes)})",
                    (), ())
        chosen = range(1, len(modes) + 1) if index == 0 else (index,)
        return d.MAV_RESULT_ACCEPTED, "", (), tuple(
            d.MAVLink_available_modes_message(len(modes), i, modes[i - 1].standard_mode,
                                              modes[i - 1].custom_mode,
                                              modes[i - 1].properties,
                                              modes[i - 1].name.encode())
            for i in chosen)

    def _set_message_interval(self, msg, addr):
        """The interval of one stream of the station that asks (param1 the message id,
        param2 the interval in us: -1 stops it, 0 restores the default)."""
        st = self.stations.get(addr)
        if st is None:
            return d.MAV_RESULT_TEMPORARILY_REJECTED, _TABLE_FULL, (), ()
        mid = int(msg.param1) if math.isfinite(msg.param1) else -1
        result, why = self._set_interval(st, mid, msg.param2)
        return result, why, (), ()

    def _get_message_interval(self, msg, addr):
        """MESSAGE_INTERVAL of one stream of the station that asks."""
        st = self.stations.get(addr)
        if st is None:
            return d.MAV_RESULT_TEMPORARILY_REJECTED, _TABLE_FULL, (), ()
        mid = int(msg.param1) if math.isfinite(msg.param1) else -1
        if mid not in OFFERED:
            return d.MAV_RESULT_DENIED, f"GET_MESSAGE_INTERVAL: {mid} not offered", (), ()
        period = st.intervals.get(mid, -1.0)
        if period is None:
            period = 1.0 / self.vehicle.params["SCHED_GCS_HZ"]
        us = -1 if period < 0 else int(round(period * 1e6))
        return d.MAV_RESULT_ACCEPTED, "", (), (d.MAVLink_message_interval_message(mid, us),)

    def _set_mission_current(self, msg):
        seq = int(msg.param1) if math.isfinite(msg.param1) else -1
        ok = self.missions.set_current(seq) if self.missions is not None else True
        # The vehicle flies from that item afresh, also when it is the one being flown
        # (the server tells it only of a change).
        ok = ok and self.vehicle.set_current(seq)
        if not ok:
            return d.MAV_RESULT_DENIED, f"DO_SET_MISSION_CURRENT: no item {seq}", (), ()
        self._send([self._build(d.MAVLINK_MSG_ID_MISSION_CURRENT)])
        return d.MAV_RESULT_ACCEPTED, "", (), ()

    def _change_speed(self, msg):
        """Refused: the references are time-parameterised routes whose speed profile is fixed
        when the mode's reference is built (MIS_SPEED and the mission's own DO_CHANGE_SPEED
        items), so a new speed now has no place to go but a new reference."""
        return d.MAV_RESULT_DENIED, SPEED_REFUSED, (), ()

    _HANDLERS = {
        d.MAV_CMD_COMPONENT_ARM_DISARM: _arm_disarm,
        d.MAV_CMD_RUN_PREARM_CHECKS: _run_prearm_checks,
        d.MAV_CMD_DO_SET_MODE: _do_set_mode,
        d.MAV_CMD_DO_SET_STANDARD_MODE: _standard_mode,
        d.MAV_CMD_REQUEST_MESSAGE: _request_message,
        d.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _request_message,
        d.MAV_CMD_GET_HOME_POSITION: _request_message,
        d.MAV_CMD_SET_MESSAGE_INTERVAL: _set_message_interval,
        d.MAV_CMD_GET_MESSAGE_INTERVAL: _get_message_interval,
        d.MAV_CMD_DO_SET_MISSION_CURRENT: _set_mission_current,
        d.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
    }

    def _ack(self, cmd, result, addr, msg) -> None:
        h = msg.get_header()
        self._send([d.MAVLink_command_ack_message(cmd, result, 0, 0, h.srcSystem,
                                                  h.srcComponent)], to=addr)

    @staticmethod
    def _set_interval(st, mid: int, interval_us: float) -> tuple[int, str]:
        if mid not in OFFERED:
            return d.MAV_RESULT_DENIED, f"SET_MESSAGE_INTERVAL: message {mid} not offered"
        if interval_us == 0:
            st.intervals[mid] = DEFAULT_STREAMS.get(mid, -1.0)
        elif interval_us < 0:
            st.intervals[mid] = -1.0
        elif not math.isfinite(interval_us) or interval_us < 1e4:
            return d.MAV_RESULT_DENIED, "SET_MESSAGE_INTERVAL: at most 100 Hz"
        else:
            st.intervals[mid] = interval_us * 1e-6
        st.due_wall.pop(mid, None)
        st.due_sim.pop(mid, None)
        return d.MAV_RESULT_ACCEPTED, ""

