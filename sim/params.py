"""The emulated vehicle's parameters and the vehicle side of the MAVLink parameter protocol (sans-IO).

Names follow PX4 (the heartbeat claims a generic/PX4 autopilot); ``SIM_*`` parameters
are this emulator's own.  :class:`ParamServer` answers PARAM_REQUEST_LIST (every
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

__all__ = ["ParamDef", "PARAMS", "ParamServer"]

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


PARAMS: tuple[ParamDef, ...] = (
    ParamDef("MPC_XY_VEL_MAX", 20.0, 0.5, 100.0, "m/s", "speed limit: commanded speeds are clamped to it"),
    ParamDef("MPC_XY_CRUISE", 5.0, 0.5, 100.0, "m/s", "ground speed before any DO_CHANGE_SPEED, and after speed -2"),
    ParamDef("MPC_ACC_HOR_MAX", 0.0, 0.0, 100.0, "m/s^2", "acceleration limit; 0 = ideal point mass (no limit)"),
    ParamDef("NAV_ACC_RAD", 2.0, 0.01, 200.0, "m", "acceptance radius of waypoints whose param2 is 0"),
    ParamDef("SIM_START_T", 0.0, 0.0, 1.0e7, "s", "simulated time (since boot) at which MISSION_START takes "
             "effect; 0 or a time already past = at once"),
    ParamDef("SIM_TLM_HZ", 10.0, 0.1, 200.0, "Hz", "rate of the position streams in simulated time "
             "(GLOBAL_POSITION_INT, LOCAL_POSITION_NED; SET_MESSAGE_INTERVAL overrides per message)"),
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
            name = _name(msg.param_id)
            return [self._value_msg(name)] if name in self._defs else []
        if t == "PARAM_SET":
            name = _name(msg.param_id)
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


def _name(pid) -> str:
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return str(pid).split("\x00", 1)[0].strip()
