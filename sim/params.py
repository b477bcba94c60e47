"""The emulated vehicle's parameters and the vehicle side of the MAVLink parameter protocol (sans-IO).

Names follow PX4 (the heartbeat claims a generic/PX4 autopilot), except GUID_TIMEOUT
(ArduPilot's, used by the ArduPilot convention only) and the geofence's FENCE_ENABLE,
FENCE_ACTION (ArduPilot's numbering), FENCE_ALT_MAX and FENCE_ALT_MIN (ArduPilot's names;
PX4's GF_* differ); ``SIM_*`` parameters are this emulator's own.  A parameter with
``values`` accepts only those (FENCE_ACTION: the actions implemented).  Defaults are PX4
v1.14's for the multirotor parameters and MIS_DIST_1WP / MPC_LAND_SPEED
(:mod:`sim.multirotor` lists them with their sources and ArduPilot equivalents); three
keep this emulator's earlier values so the ideal model is unchanged: MPC_XY_VEL_MAX 20 m/s
(PX4 12), NAV_ACC_RAD 2 m (PX4 10), MPC_ACC_HOR_MAX 0 (PX4 5; 0 = "no limit" for the
ideal model, PX4's 5 m/s^2 on the multirotor).  :class:`ParamServer` answers PARAM_REQUEST_LIST (every
parameter as PARAM_VALUE with its index and the count), PARAM_REQUEST_READ (by name, or
by index when ``param_index >= 0``) and PARAM_SET (the new value, or the unchanged
current value when the set is refused: unknown name, wrong type, read-only, or out of
range, the way PX4 answers).  Values are float32 on the wire; integer parameters are
sent as MAV_PARAM_TYPE_INT32 with their bits in the float ("bytewise" encoding, PX4 and
QGroundControl's convention).
"""

from __future__ import annotations

import logging
import math
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["ParamDef", "PARAMS", "ParamServer", "param_name", "render_markdown"]

log = logging.getLogger(__name__)

REAL32, INT32 = mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT32


@dataclass(frozen=True)
class ParamDef:
    name: str
    default: float
    lo: float
    hi: float
    unit: str
    doc: str
    type: int = REAL32
    read_only: bool = False
    values: tuple = ()  # if given, the only values allowed (within lo..hi)


PARAMS: tuple[ParamDef, ...] = (
    ParamDef("SIM_DYNAMICS", 0, 0, 2, "", "flight model: 0 = ideal point mass (sim.kinematics, the paper's model), "
             "1 = multirotor (sim.multirotor: jerk-limited navigator, cascaded position controller), 2 = the "
             "ArduPilot profile: offboard/GUIDED flight through ArduCopter's position controller and airframe as "
             "planner.tracking.ARDUCOPTER_SITL models them (calibrated on ArduCopter SITL), else as 1", INT32),
    ParamDef("MPC_XY_VEL_MAX", 20.0, 0.5, 100.0, "m/s", "speed limit: commanded speeds are clamped to it; offboard "
             "velocity demand limit (PX4 default 12)"),
    ParamDef("MPC_XY_CRUISE", 5.0, 0.5, 100.0, "m/s", "ground speed before any DO_CHANGE_SPEED, and after speed -2"),
    ParamDef("MPC_ACC_HOR_MAX", 0.0, 0.0, 100.0, "m/s^2", "ideal model: acceleration limit, 0 = none (the ideal point "
             "mass); multirotor: the offboard controller's horizontal acceleration limit, 0 = PX4's default 5"),
    ParamDef("MPC_ACC_HOR", 3.0, 0.1, 100.0, "m/s^2", "multirotor: mission (auto) horizontal acceleration"),
    ParamDef("MPC_JERK_AUTO", 4.0, 0.1, 500.0, "m/s^3", "multirotor: mission (auto) jerk limit"),
    ParamDef("MPC_JERK_MAX", 8.0, 0.1, 500.0, "m/s^3", "multirotor: offboard jerk limit"),
    ParamDef("MPC_XY_TRAJ_P", 0.5, 0.1, 1.0, "", "multirotor: share of MPC_ACC_HOR used for the corner speed"),
    ParamDef("MPC_XY_P", 0.95, 0.0, 10.0, "1/s", "multirotor: horizontal position gain"),
    ParamDef("MPC_XY_VEL_P_ACC", 1.8, 0.1, 20.0, "1/s", "multirotor: horizontal velocity gain"),
    ParamDef("MPC_Z_P", 1.0, 0.0, 10.0, "1/s", "multirotor: vertical position gain"),
    ParamDef("MPC_Z_VEL_P_ACC", 4.0, 0.1, 40.0, "1/s", "multirotor: vertical velocity gain"),
    ParamDef("MPC_Z_VEL_MAX_UP", 3.0, 0.1, 20.0, "m/s", "multirotor: offboard climb rate limit"),
    ParamDef("MPC_Z_VEL_MAX_DN", 1.0, 0.1, 20.0, "m/s", "multirotor: offboard descent rate limit"),
    ParamDef("MPC_Z_V_AUTO_UP", 3.0, 0.1, 20.0, "m/s", "multirotor: mission climb rate"),
    ParamDef("MPC_Z_V_AUTO_DN", 1.5, 0.1, 20.0, "m/s", "multirotor: mission descent rate"),
    ParamDef("MPC_ACC_UP_MAX", 4.0, 0.1, 50.0, "m/s^2", "multirotor: upward acceleration limit"),
    ParamDef("MPC_ACC_DOWN_MAX", 3.0, 0.1, 50.0, "m/s^2", "multirotor: downward acceleration limit"),
    ParamDef("NAV_ACC_RAD", 2.0, 0.01, 200.0, "m", "acceptance radius of waypoints whose param2 is 0 (PX4 default 10)"),
    ParamDef("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "s", "PX4 OFFBOARD: setpoint silence (simulated time) that triggers "
             "the offboard-loss failsafe"),
    ParamDef("COM_OBL_RC_ACT", 5, 5, 5, "", "offboard-loss failsafe action; only 5 = Hold (AUTO.LOITER) is "
             "implemented", INT32),
    ParamDef("GUID_TIMEOUT", 3.0, 0.1, 60.0, "s", "ArduPilot GUIDED: after this silence (simulated time) velocity "
             "and acceleration targets are dropped (a position target is held, a velocity target stops)"),
    ParamDef("SIM_START_T", 0.0, 0.0, 1.0e7, "s", "simulated time (since boot) at which MISSION_START takes "
             "effect; 0 or a time already past = at once.  Also t0 of the beam-slot clock in OFFBOARD/GUIDED"),
    ParamDef("SIM_TLM_HZ", 10.0, 0.1, 200.0, "Hz", "rate of the position streams in simulated time "
             "(GLOBAL_POSITION_INT, LOCAL_POSITION_NED; SET_MESSAGE_INTERVAL overrides per message); served at most "
             "at 50 Hz of wall time per stream (every k-th instant, see Rate limits)"),
    ParamDef("MPC_LAND_SPEED", 0.7, 0.1, 10.0, "m/s", "descent speed of a landing (NAV_LAND, NAV_RETURN_TO_LAUNCH): "
             "the ideal model slows its straight leg so the descent is at most this, the multirotor descends at "
             "min(this, MPC_Z_V_AUTO_DN); PX4 default"),
    ParamDef("MIS_DIST_1WP", 900.0, -1.0, 1.0e7, "m", "mission start (MISSION_START, the mission mode, arming in it) "
             "is refused when the first waypoint is horizontally farther than this from the vehicle; <= 0 disables "
             "(PX4 default)"),
    ParamDef("SIM_CRASH_VZ", 2.5, 0.1, 100.0, "m/s", "ground contact (altitude above home reaching 0) while armed "
             "and descending faster than this is a crash: disarmed, stays on the ground, arming refused"),
    ParamDef("SIM_CRASH_VXY", 2.0, 0.1, 100.0, "m/s", "armed on the ground (altitude 0) and moving horizontally "
             "faster than this (flown into the ground, or dragged along it) is a crash too"),
    ParamDef("FENCE_ENABLE", 1, 0, 1, "", "geofence: 1 = enforce the stored fence (mission_type 1) and the altitude "
             "limits while armed and airborne, and check missions against it at start; 0 = off", INT32),
    ParamDef("FENCE_ACTION", 4, 0, 4, "", "geofence breach action (ArduPilot numbering): 0 = report only "
             "(STATUSTEXT, FENCE_STATUS, log), 4 = brake to a stop and hold there (PX4 AUTO.LOITER / ArduPilot "
             "BRAKE; PX4's GF_ACTION 2)", INT32, values=(0, 4)),
    ParamDef("FENCE_TYPE", 5, 0, 15, "", "geofence kinds enabled (ArduPilot bitmask: 1 ceiling, 4 the stored fence "
             "items, 8 floor; 2, ArduPilot's home circle FENCE_RADIUS, is not emulated); recorded as sent, the checks "
             "follow FENCE_ENABLE and the limits themselves", INT32),
    ParamDef("FENCE_ALT_MAX", 0.0, 0.0, 10000.0, "m", "geofence ceiling, metres above home; 0 = none"),
    ParamDef("FENCE_ALT_MIN", 0.0, 0.0, 10000.0, "m", "geofence floor, metres above home, enforced once the vehicle "
             "has been above it since arming; 0 = none"),
    ParamDef("MAV_SYS_ID", 1, 1, 254, "", "this vehicle's MAVLink system id (from --sysid)", INT32, True),
)


def _to_wire(value: float, ptype: int) -> float:
    if ptype == INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def _from_wire(value: float, ptype: int) -> float:
    if ptype == INT32:
        return float(struct.unpack("<i", struct.pack("<f", value))[0])
    return float(value)


class ParamServer:
    """Parameter values plus the vehicle side of the parameter protocol.

    ``handle(msg)`` returns the PARAM_VALUE messages to send (possibly none: a message
    for another system, or a read of an unknown name, which PX4 also leaves unanswered).
    """

    def __init__(self, overrides: dict[str, float] | None = None, defs: tuple[ParamDef, ...] = PARAMS):
        self._defs = {d.name: d for d in defs}
        self._order = [d.name for d in defs]
        self._values = {d.name: float(d.default) for d in defs}
        for k, v in (overrides or {}).items():
            if k not in self._defs:
                raise KeyError(k)
            self._values[k] = float(v)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def names(self) -> list[str]:
        return list(self._order)

    def definition(self, name: str) -> ParamDef:
        return self._defs[name]

    def set(self, name: str, value: float) -> bool:
        """Set a value locally (validated); True if accepted."""
        d = self._defs.get(name)
        if d is None or d.read_only or not math.isfinite(value) or not d.lo <= value <= d.hi:
            return False
        if d.type == INT32 and value != int(value):
            return False
        if d.values and value not in d.values:
            return False
        self._values[name] = float(value)
        return True

    def _value_msg(self, name: str):
        d = self._defs[name]
        return mavlink.MAVLink_param_value_message(name.encode("ascii"), _to_wire(self._values[name], d.type), d.type,
                                                   len(self._order), self._order.index(name))

    def handle(self, msg) -> list:
        t = msg.get_type()
        if t == "PARAM_REQUEST_LIST":
            return [self._value_msg(n) for n in self._order]
        if t == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:
                if msg.param_index < len(self._order):
                    return [self._value_msg(self._order[msg.param_index])]
                return []
            name = param_name(msg.param_id)
            return [self._value_msg(name)] if name in self._defs else []
        if t == "PARAM_SET":
            name = param_name(msg.param_id)
            d = self._defs.get(name)
            if d is None:
                log.info("PARAM_SET of unknown parameter %r ignored", name)
                return []
            ptype = msg.param_type if msg.param_type in (REAL32, INT32) else d.type
            value = _from_wire(msg.param_value, ptype)
            if not self.set(name, value):
                log.info("PARAM_SET %s = %r refused (allowed: %g..%g%s)", name, value, d.lo, d.hi,
                         ", read-only" if d.read_only else "")
            return [self._value_msg(name)]
        return []


def param_name(pid) -> str:
    """A PARAM_* message's param_id as text (bytes or str, NUL-padded)."""
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return str(pid).split("\x00", 1)[0].strip()


def render_markdown() -> str:
    """The parameter table of docs/sim.md, generated from :data:`PARAMS` (a test keeps the doc current)."""
    rows = ["  | name | default | range | meaning |", "  | --- | --- | --- | --- |"]
    for d in PARAMS:
        unit = f" {d.unit}" if d.unit else ""
        default = "--sysid" if d.name == "MAV_SYS_ID" else f"{d.default:g}{unit}"
        if d.read_only:
            rng = "read-only"
        else:
            rng = ", ".join(f"{v:g}" for v in d.values) if d.values else f"{d.lo:g} .. {d.hi:g}"
        rows.append(f"  | {d.name} | {default} | {rng} | {d.doc} |")
    return "\n".join(rows)

