"""Offboard (PX4) / GUIDED (ArduPilot) trajectory streaming, GCS side.

Builders (pure): :func:`setpoint_local_ned` and :func:`setpoint_global_int` turn one
reference state -- position, velocity, acceleration in the scenario's ENU frame (x east,
y north, z = altitude above home; metres, m/s, m/s^2) -- into
SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED: x north = ENU y, y east = ENU x,
z down = -ENU z, origin = home) or SET_POSITION_TARGET_GLOBAL_INT
(MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: lat/lon degE7, altitude above home, NED velocity and
acceleration).  The ``type_mask`` selects position + velocity + acceleration and ignores
yaw and yaw rate (:data:`TYPE_MASK_PVA`), or uses the yaw when one is given
(:data:`TYPE_MASK_PVA_YAW`).  :func:`decode_setpoint` is the inverse (vehicle side, tests).
"""

from __future__ import annotations

import math

import numpy as np

from . import dialect
from .geodesy import Origin, enu_to_global, global_to_enu

__all__ = ["POSITION_IGNORE", "VELOCITY_IGNORE", "ACCELERATION_IGNORE", "FORCE_SET", "YAW_IGNORE", "YAW_RATE_IGNORE",
           "TYPE_MASK_PVA", "TYPE_MASK_PVA_YAW", "enu_to_ned", "ned_to_enu", "setpoint_local_ned",
           "setpoint_global_int", "decode_setpoint", "Setpoint"]

_m = dialect.load()

# POSITION_TARGET_TYPEMASK bits (common.xml): a set bit means "ignore this field"
POSITION_IGNORE = (_m.POSITION_TARGET_TYPEMASK_X_IGNORE | _m.POSITION_TARGET_TYPEMASK_Y_IGNORE
                   | _m.POSITION_TARGET_TYPEMASK_Z_IGNORE)  # 7
VELOCITY_IGNORE = (_m.POSITION_TARGET_TYPEMASK_VX_IGNORE | _m.POSITION_TARGET_TYPEMASK_VY_IGNORE
                   | _m.POSITION_TARGET_TYPEMASK_VZ_IGNORE)  # 56
ACCELERATION_IGNORE = (_m.POSITION_TARGET_TYPEMASK_AX_IGNORE | _m.POSITION_TARGET_TYPEMASK_AY_IGNORE
                       | _m.POSITION_TARGET_TYPEMASK_AZ_IGNORE)  # 448
FORCE_SET = _m.POSITION_TARGET_TYPEMASK_FORCE_SET  # 512: afx..afz are a force, not an acceleration (never set here)
YAW_IGNORE = _m.POSITION_TARGET_TYPEMASK_YAW_IGNORE  # 1024
YAW_RATE_IGNORE = _m.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE  # 2048

#: position + velocity + acceleration (feed-forward), yaw and yaw rate ignored: 3072
TYPE_MASK_PVA = YAW_IGNORE | YAW_RATE_IGNORE
#: position + velocity + acceleration + yaw, yaw rate ignored: 2048
TYPE_MASK_PVA_YAW = YAW_RATE_IGNORE


def enu_to_ned(v) -> np.ndarray:
    """ENU (east, north, up) -> NED (north, east, down); vectorised over the last axis."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def ned_to_enu(v) -> np.ndarray:
    """NED -> ENU (the same swap and sign flip; its own inverse)."""
    return enu_to_ned(v)


def _triple(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: got {x!r}; allowed: three finite numbers (ENU)")
    return a


def _mask_and_yaw(yaw):
    if yaw is None:
        return TYPE_MASK_PVA, 0.0
    if not math.isfinite(float(yaw)):
        raise ValueError(f"yaw: got {yaw!r}; allowed: a finite angle in rad or None")
    return TYPE_MASK_PVA_YAW, float(yaw)


def setpoint_local_ned(mav, target, time_boot_ms: int, pos_enu, vel_enu, acc_enu, *, yaw: float | None = None):
    """SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED (origin = home) for one ENU state.

    ``mav``: the dialect module (``dialect.load()``), or None for it.  ``target``:
    (system, component).  ``time_boot_ms``: the sender's time stamp (the streamer puts the
    vehicle-clock time the setpoint is meant for).  ``pos_enu`` [m, z = altitude above
    home], ``vel_enu`` [m/s], ``acc_enu`` [m/s^2]: 3 numbers each.  ``yaw``: heading in
    rad, NED convention (0 = north, clockwise positive); None leaves it to the vehicle.
    """
    mav = mav or _m
    p, v, a = (enu_to_ned(_triple(x, n)) for x, n in ((pos_enu, "pos_enu"), (vel_enu, "vel_enu"), (acc_enu, "acc_enu")))
    mask, yaw_rad = _mask_and_yaw(yaw)
    return mav.MAVLink_set_position_target_local_ned_message(
        int(time_boot_ms) & 0xFFFFFFFF, int(target[0]), int(target[1]), mav.MAV_FRAME_LOCAL_NED, mask,
        *map(float, p), *map(float, v), *map(float, a), yaw_rad, 0.0)


def setpoint_global_int(mav, target, time_boot_ms: int, pos_enu, vel_enu, acc_enu, origin: Origin, *,
                        yaw: float | None = None):
    """SET_POSITION_TARGET_GLOBAL_INT in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT for one ENU state.

    As :func:`setpoint_local_ned`; the position is converted around ``origin`` (home, the
    scenario's geodetic origin) with :mod:`mavlink_bridge.geodesy` to lat/lon degE7 and the
    altitude above home [m]; velocity and acceleration are NED (the message's convention).
    """
    mav = mav or _m
    p = _triple(pos_enu, "pos_enu")
    v, a = enu_to_ned(_triple(vel_enu, "vel_enu")), enu_to_ned(_triple(acc_enu, "acc_enu"))
    lat_e7, lon_e7, alt_rel = enu_to_global(p[0], p[1], p[2], origin)
    mask, yaw_rad = _mask_and_yaw(yaw)
    return mav.MAVLink_set_position_target_global_int_message(
        int(time_boot_ms) & 0xFFFFFFFF, int(target[0]), int(target[1]), mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask,
        int(lat_e7), int(lon_e7), float(alt_rel), *map(float, v), *map(float, a), yaw_rad, 0.0)


class Setpoint:
    """A decoded setpoint in ENU: ``pos``/``vel``/``acc`` (3,) or None where the type_mask ignores it."""

    __slots__ = ("time_boot_ms", "pos", "vel", "acc", "yaw", "type_mask", "frame")

    def __init__(self, time_boot_ms, pos, vel, acc, yaw, type_mask, frame):
        self.time_boot_ms, self.pos, self.vel, self.acc = time_boot_ms, pos, vel, acc
        self.yaw, self.type_mask, self.frame = yaw, type_mask, frame

    def __repr__(self) -> str:
        return (f"Setpoint(t={self.time_boot_ms} ms, pos={self.pos}, vel={self.vel}, acc={self.acc}, "
                f"mask={self.type_mask})")


def decode_setpoint(msg, origin: Origin | None = None) -> Setpoint:
    """SET_POSITION_TARGET_LOCAL_NED (frame LOCAL_NED) or _GLOBAL_INT (frames 5, 6) -> ENU :class:`Setpoint`.

    ``origin``: home, needed for the global message.  Fields the type_mask ignores come
    back as None; a FORCE_SET acceleration is returned as None (we never send one).
    Raises ValueError for another message or frame.
    """
    mask = int(msg.type_mask)
    kind = msg.get_type()
    if kind == "SET_POSITION_TARGET_LOCAL_NED":
        if int(msg.coordinate_frame) != _m.MAV_FRAME_LOCAL_NED:
            raise ValueError(f"coordinate_frame: got {msg.coordinate_frame}; allowed: {_m.MAV_FRAME_LOCAL_NED} (LOCAL_NED)")
        pos = ned_to_enu([msg.x, msg.y, msg.z])
    elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
        if int(msg.coordinate_frame) not in (_m.MAV_FRAME_GLOBAL_INT, _m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            raise ValueError(f"coordinate_frame: got {msg.coordinate_frame}; allowed: 5 (GLOBAL_INT), "
                             "6 (GLOBAL_RELATIVE_ALT_INT)")
        if origin is None:
            raise ValueError("a global setpoint needs the origin (home)")
        alt_rel = float(msg.alt) - (origin.alt_m if int(msg.coordinate_frame) == _m.MAV_FRAME_GLOBAL_INT else 0.0)
        e, n, u = global_to_enu(msg.lat_int, msg.lon_int, alt_rel, origin)
        pos = np.array([float(e), float(n), float(u)])
    else:
        raise ValueError(f"message: got {kind}; allowed: SET_POSITION_TARGET_LOCAL_NED, SET_POSITION_TARGET_GLOBAL_INT")
    vel = ned_to_enu([msg.vx, msg.vy, msg.vz])
    acc = ned_to_enu([msg.afx, msg.afy, msg.afz])
    return Setpoint(int(msg.time_boot_ms), None if mask & POSITION_IGNORE else pos,
                    None if mask & VELOCITY_IGNORE else vel,
                    None if mask & (ACCELERATION_IGNORE | FORCE_SET) else acc,
                    None if mask & YAW_IGNORE else float(msg.yaw), mask, int(msg.coordinate_frame))
