"""The autopilot's parameter table: every gain, declared once.

Each entry: name (at most 16 characters, the MAVLink limit, with a group prefix), type, unit,
range, default and description. Defaults are the paper's gains for DO-BSMC2 (eqs. 63b, 64);
``params/*.parm`` hold the ready sets of the other controllers in MAVProxy's ``NAME VALUE``
format. Validation, documentation and (later) the MAVLink parameter protocol all come from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

CONTROLLERS = ("bs", "smc", "bsmc1", "bsmc2")
"""Values of CTRL_LAW, in order."""


@dataclass(frozen=True)
class Param:
    """One parameter."""

    name: str
    kind: type
    unit: str
    lo: float
    hi: float
    default: float
    text: str

    def check(self, value) -> float | int:
        """``value`` as this parameter's type; ValueError saying why when refused."""
        try:
            num = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{self.name}: {value!r} is not a number") from None
        except OverflowError:
            raise ValueError(f"{self.name}: {value!r} is beyond a float") from None
        if math.isnan(num) or math.isinf(num):
            raise ValueError(f"{self.name}: {value!r} is not finite")
        if self.kind is int and num != int(num):
            raise ValueError(f"{self.name}: {value!r} is not an integer")
        if not (self.lo <= num <= self.hi):
            raise ValueError(f"{self.name}: {num:g} is outside [{self.lo:g}, {self.hi:g}]")
        return int(num) if self.kind is int else num


def _p(name, kind, unit, lo, hi, default, text) -> Param:
    if len(name) > 16:
        raise ValueError(f"parameter name {name!r} is longer than 16 characters")
    return Param(name, kind, unit, lo, hi, default, text)


TABLE: tuple[Param, ...] = (
    # Controller choice.
    _p("CTRL_LAW", int, "", 0, 3, 3, "attitude law: 0 BS, 1 SMC, 2 BSMC1, 3 BSMC2"),
    _p("CTRL_DO", int, "", 0, 1, 1, "disturbance-observer compensation u_f of eq. (16) on"),
    _p("CTRL_LIMIT", int, "", 0, 1, 1,
       "command limits bound 0: the law's acceleration, 1: its share beyond the model"),
    _p("CTRL_AW", int, "", 0, 1, 0,
       "anti-windup: 0 off (the paper's laws as written), 1 the observer's u_f inside the "
       "command limits and BSMC2's adaptive estimate bounded and held while the allocation "
       "falls short"),
    # Trajectory guider (docs/spec/guidance.md §7).
    _p("GUID_SIGMA1", float, "1/s", 1e-3, 10.0, 0.1, "position spring sigma1 (eq. 64)"),
    _p("GUID_SIGMA2", float, "1/s", 1e-3, 10.0, 0.2, "velocity damper sigma2 (eq. 64)"),
    _p("GUID_C_PSI", float, "deg s/m", 0.0, 90.0, 2.0,
       "heading per m/s of cross-course velocity error (eq. 64 has 12; see docs/results.md)"),
    _p("GUID_C_PHI", float, "deg s/m", 0.0, 30.0, 0.0,
       "roll per m/s of cross-course velocity error (BSMC1: 1, eq. 65)"),
    _p("GUID_PHI_FF", int, "", 0, 1, 1,
       "bank feed-forward atan(V chi_dot / g): the roll the pendulum hangs at in the turn"),
    _p("GUID_PITCH_REF", int, "", 0, 1, 1,
       "pitch on the reference's path angle, height corrected by thrust (0: on v_c's)"),
    _p("GUID_VMAX", float, "m/s", 1.0, 60.0, 30.0, "largest commanded speed |v_c|"),
    _p("GUID_JOIN", int, "", 0, 1, 0,
       "1: the reference starts at the airship and joins the path within GUID_JOIN_ACC and "
       "GUID_JOIN_VEL; 0: the path as given from its start (the paper's experiment)"),
    _p("GUID_JOIN_ACC", float, "m/s^2", 1e-3, 1.0, 0.05,
       "largest acceleration of the joining's offset, per axis"),
    _p("GUID_JOIN_VEL", float, "m/s", 0.1, 20.0, 2.0,
       "largest speed of the joining's offset, per axis"),
    _p("GUID_BANK_FREE", int, "", 0, 1, 0,
       "1: the bank floats on the pendulum, carrying the roll moment of the tilted "
       "differential thrust and of the estimated disturbance; 0: the surfaces hold it"),
    _p("GUID_BANK_TAU", float, "s", 0.0, 120.0, 10.0, "time constant of the floating bank"),
    _p("GUID_BANK_MAX", float, "deg", 0.0, 45.0, 15.0, "largest floating bank"),
    _p("GUID_PSI_MAX", float, "deg", 0.0, 90.0, 30.0,
       "largest heading correction c_psi e_perp"),
    _p("GUID_BETA_TAU", float, "s", 0.0, 60.0, 5.0, "time constant of the sideslip filter"),
    _p("GUID_DD_TAU", float, "s", 0.01, 60.0, 1.0,
       "time constant of the filter that differentiates the attitude command rate"),
    # Attitude laws (section 3.2).
    _p("ATT_K1", float, "1/s", 0.0, 20.0, 0.5, "backstepping gain K1 (eq. 20)"),
    _p("ATT_K2", float, "1/s", 0.0, 20.0, 6.0,
       "pure backstepping second gain K2 (the paper gives none; tuned here)"),
    _p("ATT_LAMBDA1", float, "1/s", 0.0, 20.0, 0.5, "BSMC1 surface lambda1 (eq. 29)"),
    _p("ATT_H1", float, "1/s", 0.0, 20.0, 1.0, "reaching gain h_B1 / h_B21 (eqs. 34, 64)"),
    _p("ATT_H2", float, "1/s", 0.0, 20.0, 1.0, "reaching gain h_B22 (eqs. 34, 64)"),
    _p("ATT_ZETA", float, "rad/s^2", 0.0, 10.0, 1.0, "switching gain zeta_B (eqs. 34, 64)"),
    _p("ATT_ZETA0", float, "rad/s^2", 0.0, 10.0, 0.4,
       "BSMC2 switching margin zeta_0 (eq. 46; the paper's zeta = 0.4)"),
    _p("ATT_GAMMA_D", float, "-", 0.0, 10.0, 0.2, "adaptive estimate gain gamma_d (eq. 51)"),
    _p("ATT_ADAPT", int, "", 0, 1, 1, "BSMC2 adaptive estimate of eq. (51) on"),
    _p("ATT_BLAYER", float, "rad/s", 0.0, 10.0, 0.05,
       "boundary layer of the switching term (0: pure sign)"),
    _p("SMC_LAMBDA", float, "1/s", 0.0, 20.0, 0.5, "SMC surface slope"),
    _p("SMC_K", float, "1/s", 0.0, 20.0, 1.0, "SMC reaching gain"),
    _p("ATT_ACC_MAX_R", float, "rad/s^2", 1e-5, 100.0, 0.005,
       "largest roll acceleration demanded (command limit, not in the paper)"),
    _p("ATT_ACC_MAX_P", float, "rad/s^2", 1e-5, 100.0, 0.003,
       "largest pitch acceleration demanded (command limit, not in the paper)"),
    _p("ATT_ACC_MAX_Y", float, "rad/s^2", 1e-5, 100.0, 0.05,
       "largest yaw acceleration demanded (command limit, not in the paper)"),
    # Velocity loop (section 3.3).
    _p("VEL_K3", float, "1/s", 0.0, 50.0, 4.0, "CLF velocity gain K3 (eq. 55)"),
    _p("VEL_ACC_MAX", float, "m/s^2", 1e-3, 100.0, 0.3,
       "largest body acceleration demanded per axis (command limit, not in the paper)"),
    # Disturbance observer (section 3.1), eq. (63b) defaults.
    _p("NDO_L1", float, "1/s", 0.0, 50.0, 7.8, "observer gain, u axis"),
    _p("NDO_L2", float, "1/s", 0.0, 50.0, 0.008, "observer gain, v axis"),
    _p("NDO_L3", float, "1/s", 0.0, 50.0, 2.4, "observer gain, w axis"),
    _p("NDO_L4", float, "1/s", 0.0, 50.0, 1.8, "observer gain, p axis"),
    _p("NDO_L5", float, "1/s", 0.0, 50.0, 0.275, "observer gain, q axis"),
    _p("NDO_L6", float, "1/s", 0.0, 50.0, 0.45, "observer gain, r axis"),
    # Wind observer (eqs. 70-71).
    _p("WOBS_ENABLE", int, "", 0, 1, 1, "wind observer on (its estimate feeds the model)"),
    _p("WOBS_L_XI", float, "1/s", 0.0, 20.0, 1.0, "position gain L_xi"),
    _p("WOBS_L_W", float, "1/s^2", 0.0, 20.0, 0.75, "wind gain L_w"),
    # Allocation (section 3.3, docs/spec/allocation.md §9).
    _p("ALLOC_GAMMA", float, "-", 1.0, 1e9, 1e4, "WLS weight of the demand error"),
    _p("ALLOC_ITER", int, "", 1, 500, 50, "active-set iteration bound"),
    _p("ALLOC_MU_STEP", float, "rad", 1e-5, 1.0, 0.005,
       "largest tilt change per tick (trust region of the linearised thrust)"),
    _p("ALLOC_TILT_MAX", float, "deg", 0.0, 90.0, 45.0,
       "tilt range the allocator uses (keeps the thrust able to push along x)"),
    _p("ALLOC_W_X", float, "N", 1.0, 1e9, 1e5, "typical X demand: W_v = 1 / this"),
    _p("ALLOC_W_Z", float, "N", 1.0, 1e9, 1e5, "typical Z demand: W_v = 1 / this"),
    _p("ALLOC_W_L", float, "N m", 1.0, 1e10, 1e6, "typical roll demand: W_v = 1 / this"),
    _p("ALLOC_W_M", float, "N m", 1.0, 1e10, 1e6, "typical pitch demand: W_v = 1 / this"),
    _p("ALLOC_W_N", float, "N m", 1.0, 1e10, 1e6, "typical yaw demand: W_v = 1 / this"),
    # Scheduler (docs/architecture.md): rates in simulated time, Hz.
    _p("SCHED_CTRL_HZ", float, "Hz", 1.0, 100.0, 100.0,
       "guidance, observers, control and allocation (at most the SITL's sensor rate)"),
    _p("SCHED_TELEM_HZ", float, "Hz", 0.1, 100.0, 10.0,
       "Zenoh telemetry of the topics other than timing and status (read at start)"),
    _p("SCHED_GCS_HZ", float, "Hz", 0.1, 50.0, 4.0,
       "default rate of the ground-station streams, per simulated second in lockstep and per "
       "wall second in real time (SET_MESSAGE_INTERVAL overrides)"),
    # Home: the geodetic origin of the local NED frame (missions, GLOBAL_POSITION_INT).
    _p("HOME_LAT", float, "deg", -89.0, 89.0, 0.0, "home latitude (WGS-84)"),
    _p("HOME_LON", float, "deg", -180.0, 180.0, 0.0, "home longitude (WGS-84)"),
    _p("HOME_ALT", float, "m", -1000.0, 50000.0, 0.0, "home altitude above mean sea level"),
    # Missions (docs/missions.md).
    _p("MIS_SPEED", float, "m/s", 1.0, 60.0, 20.0,
       "horizontal ground speed until a DO_CHANGE_SPEED says otherwise"),
    _p("MIS_ACC_LAT", float, "m/s^2", 0.01, 5.0, 0.5,
       "largest lateral acceleration of the mission reference (sets corner radii)"),
    _p("MIS_ACC_LON", float, "m/s^2", 0.001, 2.0, 0.05,
       "largest along-path acceleration of the mission reference (speed ramps)"),
    _p("MIS_CLIMB_MAX", float, "m/s", 0.1, 10.0, 2.0, "largest climb or descent rate"),
    _p("MIS_HOLD_RADIUS", float, "m", 100.0, 20000.0, 955.0,
       "HOLD and the end of a mission keep station on a circle of this radius"),
    _p("MIS_JOIN_DIST", float, "m", 0.0, 10000.0, 200.0,
       "first item (a loiter's circle) this close at AUTO: the reference starts on it (no "
       "approach leg)"),
    # Arming: ArduPilot's ARMING_CHECK (docs/ground-stations.md, "Arming checks").
    _p("ARMING_CHECK", int, "", 0, 2**25 - 1, 1,
       "pre-arm checks, ArduPilot's bitmask (bits 0-24, MAVProxy's `arm check`): 1 all, 0 "
       "none (arming then warns), else bit 14 (16384) the mission check (AUTO needs a "
       "mission); sensor data are needed whatever it says"),
    # Failsafe.
    _p("FS_TIMEOUT", float, "s", 0.1, 60.0, 2.0,
       "SITL link quiet this long (wall clock): failsafe, STATUSTEXT, recovery when back"),
    _p("FS_GCS_ENABLE", int, "", 0, 3, 0,
       "ground-station loss, while armed: 0 nothing, 1 HOLD, 2 continue AUTO (else HOLD), "
       "3 disarm (the airship drifts)"),
    _p("FS_GCS_TIMEOUT", float, "s", 1.0, 120.0, 5.0,
       "no ground station heard this long (wall clock): the FS_GCS_ENABLE action"),
    # MAVLink 2 signing on the ground link (docs/signing.md).
    _p("SIGN_REQUIRE", int, "", 0, 1, 0,
       "1: only MAVLink 2 frames signed with the vehicle's key are acted on (unsigned: "
       "HEARTBEAT, RADIO_STATUS, RADIO; no key set: commands refused); 0: unsigned taken too"),
    # Identity and ground stations (docs/ground-stations.md, "Stations").
    _p("SYSID_THISMAV", int, "", 1, 255, 1,
       "MAVLink system id of this vehicle and its Zenoh keys airship/<id>/; instance N starts "
       "from 1 + N unless set; takes effect at the next start"),
    _p("GCS_STATIONS_MAX", int, "", 2, 64, 8,
       "most ground stations streamed to at once, the default peer included; a live (or "
       "signed) station keeps its place, newcomers take the places of quiet ones"),
)

BY_NAME: dict[str, Param] = {p.name: p for p in TABLE}
INDEX: dict[str, int] = {p.name: i for i, p in enumerate(TABLE)}
"""Each parameter's position in the table: its MAVLink param_index."""
if len(BY_NAME) != len(TABLE):
    raise RuntimeError("duplicate parameter name in the table")


def defaults() -> dict[str, float | int]:
    """Every parameter at its default."""
    return {p.name: p.kind(p.default) for p in TABLE}


def validated(values: dict) -> dict[str, float | int]:
    """Defaults overlaid with ``values``, each checked; ValueError naming the first bad one."""
    out = defaults()
    for name, val in values.items():
        if name not in BY_NAME:
            raise ValueError(f"unknown parameter {name!r}")
        out[name] = BY_NAME[name].check(val)
    return out


def parse_parm(text: str) -> dict[str, float]:
    """Read MAVProxy's ``NAME VALUE`` format (``#`` comments, blank lines, commas allowed)."""
    out = {}
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].replace(",", " ").strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 2:
            raise ValueError(f"line {lineno}: expected 'NAME VALUE', got {raw.strip()!r}")
        name, val = parts
        if name not in BY_NAME:
            raise ValueError(f"line {lineno}: unknown parameter {name!r}")
        out[name] = BY_NAME[name].check(val)
    return out


def load_set(name: str) -> dict[str, float | int]:
    """The ready set ``params/<name>.parm`` over the defaults (controller names of compare)."""
    import pathlib

    path = pathlib.Path(__file__).resolve().parent / f"{name}.parm"
    if not path.exists():
        raise ValueError(f"no parameter set {name!r} (no {path.name})")
    return validated(parse_parm(path.read_text()))
