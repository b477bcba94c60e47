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

Streamer: :class:`OffboardStreamer` is a sans-IO operation (``start``/``receive``/``tick``,
``deadline``, ``outcome``, as :class:`~mavlink_bridge.command.CommandClient`) that
:class:`mavlink_bridge.link.GroundStation` runs next to other traffic, one per vehicle.
It follows PX4's offboard rules (and ArduPilot's GUIDED ones):

1. **pre-stream**: from the moment it starts, it streams the reference's start state
   (``reference.sample(t)`` for t < 0: the start point, hovering) for ``prestream_s``
   (default 1.5 s, vehicle time) -- PX4 denies the switch to OFFBOARD unless setpoints
   arrived at > 2 Hz for about a second;
2. **switch**: DO_SET_MODE to OFFBOARD (PX4 / generic: param1 =
   MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = 6) or GUIDED (ArduPilot: param2 = 4),
   streaming on; a DENIED ack ends the operation (DENIED);
3. **stream** the reference until the vehicle clock reaches ``t0 + duration + tail_s``
   (the reference continues as a hover at the end point after T);
4. **hold**: DO_SET_MODE to AUTO.LOITER (PX4: 4 / 3) or GUIDED (ArduPilot: 4, it holds the last setpoint), streaming
   the end state until the ack; then SUCCESS.

Every setpoint is computed when it is sent, for the vehicle time ``clock.vehicle_s(now)``
(a :class:`~mavlink_bridge.timesync.ClockMap` from TIMESYNC); nothing is queued, so a late
wake-up of the GCS never sends a stale setpoint.  ``time_boot_ms`` carries that vehicle
time; the state is the reference at that time plus ``lead_s`` (default half a period):
PX4 holds a setpoint until the next one, so a setpoint aimed at the middle of the period
it is held for has no mean lag (v / (2 f) = 0.5 m at 20 m/s and 20 Hz otherwise).  Sends
are scheduled on the grid t0 + k / rate of the vehicle's clock, so they line up with the
slot times.  **Rate**: ``rate_hz`` (default 20) in the vehicle's time, i.e. ``rate_hz x
clock.rate`` per wall second for a vehicle on a fast simulated clock, capped at
``max_wall_hz`` (default 250 Hz per vehicle; above the cap the vehicle-time rate drops to
``max_wall_hz / clock.rate`` -- at speedup 50 that is 5 Hz, still above PX4's 2 Hz
minimum but a coarse reference; fly offboard at 1x, which is what `a2g-isac run` does).
A late tick sends one setpoint and skips the missed grid points rather than bursting.

Test hooks: ``drop_fraction`` (seeded by ``seed``) drops that fraction of setpoint
datagrams before they reach the link; ``cut_at_s``/``cut_for_s`` (vehicle time since t0)
stop the stream for a while (``cut_for_s = inf``: for good), to exercise the vehicle's
offboard-loss failsafe.  What happened is in :attr:`OffboardStreamer.report`
(:class:`StreamReport`): setpoints sent/dropped/cut, the largest gap between sent
setpoints, when the switches were acknowledged, and whether the vehicle's heartbeat left
the offboard mode while streaming (a failsafe).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import dialect
from .command import CommandClient
from .geodesy import Origin, enu_to_global, global_to_enu
from .mission_protocol import NOTHING, Outcome, Output, Result, Timeouts
from .timesync import DriftTracker

__all__ = ["POSITION_IGNORE", "VELOCITY_IGNORE", "ACCELERATION_IGNORE", "FORCE_SET", "YAW_IGNORE", "YAW_RATE_IGNORE",
           "TYPE_MASK_PVA", "TYPE_MASK_PVA_YAW", "enu_to_ned", "ned_to_enu", "setpoint_local_ned",
           "setpoint_global_int", "decode_setpoint", "Setpoint", "OffboardStreamer", "StreamReport", "offboard_mode",
           "hold_mode", "PX4_OFFBOARD", "ARDUPILOT_GUIDED"]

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


# --- mode numbers (sim/modes.py and docs/sim.md follow the same conventions) -------------------
PX4_OFFBOARD = 6  # PX4 main mode OFFBOARD (DO_SET_MODE param2; custom_mode = 6 << 16)
PX4_AUTO, PX4_AUTO_LOITER = 4, 3
ARDUPILOT_GUIDED, ARDUPILOT_LOITER = 4, 5
_AUTOPILOTS = ("generic", "px4", "ardupilot")


def _check_autopilot(autopilot: str) -> str:
    if autopilot not in _AUTOPILOTS:
        raise ValueError(f"autopilot: got {autopilot!r}; allowed: {', '.join(_AUTOPILOTS)}")
    return autopilot


def offboard_mode(autopilot: str = "generic") -> tuple[tuple[float, float, float], int]:
    """(DO_SET_MODE params 1-3, heartbeat custom_mode) of OFFBOARD (PX4/generic) or GUIDED (ArduPilot)."""
    flag = float(_m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if _check_autopilot(autopilot) == "ardupilot":
        return (flag, float(ARDUPILOT_GUIDED), 0.0), ARDUPILOT_GUIDED
    return (flag, float(PX4_OFFBOARD), 0.0), PX4_OFFBOARD << 16


def hold_mode(autopilot: str = "generic") -> tuple[tuple[float, float, float], int]:
    """(DO_SET_MODE params 1-3, heartbeat custom_mode) of AUTO.LOITER (PX4/generic) or GUIDED (ArduPilot: it holds
    the last setpoint; LOITER would follow the RC sticks, and SITL's default RC input lands the copter)."""
    flag = float(_m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if _check_autopilot(autopilot) == "ardupilot":
        return (flag, float(ARDUPILOT_GUIDED), 0.0), ARDUPILOT_GUIDED
    return (flag, float(PX4_AUTO), float(PX4_AUTO_LOITER)), (PX4_AUTO << 16) | (PX4_AUTO_LOITER << 24)


@dataclass(frozen=True)
class StreamReport:
    """What one :class:`OffboardStreamer` did (times in the vehicle's clock, seconds, unless ``_wall``)."""

    vehicle: tuple
    phase: str
    sent: int
    dropped: int
    cut: int
    rate_hz: float  # vehicle time, as achieved by the schedule (after the wall cap)
    wall_hz: float
    first_sent_s: float
    last_sent_s: float
    max_gap_s: float  # largest gap between two setpoints that were sent, t0 .. t0 + T
    max_gap_wall_s: float  # largest gap between two send attempts (GCS scheduling)
    offboard_acked_s: float
    hold_acked_s: float
    left_offboard: tuple  # ((vehicle time, custom_mode), ...): heartbeats showing another mode while streaming
    clock_resyncs: int = 0  # TIMESYNC replies taken during the stream (resync_s)
    clock_max_step_s: float = 0.0  # largest correction they made to the vehicle time of "now"
    clock_rate: float = math.nan  # vehicle seconds per GCS second at the end

    @property
    def failsafe(self) -> bool:
        return bool(self.left_offboard)

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["vehicle"], d["left_offboard"] = list(self.vehicle), [list(x) for x in self.left_offboard]
        d["failsafe"] = self.failsafe
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


class OffboardStreamer:
    """Stream one UAV's reference to one vehicle (see the module docstring).

    ``reference``: anything with ``sample(t) -> (pos (k,3), vel (k,3), acc (k,3))`` in ENU
    (z = altitude above home), t in seconds since t0 (``planner.reference.Reference``).
    ``target``: (system, component).  ``t0_s``: the shared start on the vehicle's clock.
    ``duration_s``: T (default ``reference.duration_s``).  ``clock``: GCS time -> vehicle
    time.  ``frame``: "local_ned" (default) or "global_int" (needs ``origin``).
    """

    step_names = {"prestream": "pre-streaming the start state", "switch": "waiting for the OFFBOARD mode switch",
                  "stream": "streaming the reference", "hold": "waiting for the switch to hold", "done": "done"}

    def __init__(self, reference, target, t0_s: float, clock, *, duration_s: float | None = None,
                 rate_hz: float = 20.0, max_wall_hz: float = 250.0, prestream_s: float = 1.5, tail_s: float = 1.0,
                 autopilot: str = "generic", frame: str = "local_ned", origin: Origin | None = None,
                 drop_fraction: float = 0.0, seed: int = 0, cut_at_s: float | None = None,
                 cut_for_s: float = math.inf, timeouts: Timeouts = Timeouts(), yaw: float | None = None,
                 lead_s: float | None = None, to_local=None, resync_s: float | None = None):
        if not (rate_hz > 0 and max_wall_hz > 0):
            raise ValueError(f"rate_hz / max_wall_hz: got {rate_hz} / {max_wall_hz}; allowed: > 0")
        if not 0.0 <= drop_fraction < 1.0:
            raise ValueError(f"drop_fraction: got {drop_fraction}; allowed: 0 <= x < 1")
        if frame not in ("local_ned", "global_int") or (frame == "global_int" and origin is None):
            raise ValueError(f"frame: got {frame!r}; allowed: 'local_ned', or 'global_int' with an origin")
        if prestream_s < 0 or tail_s < 0:
            raise ValueError("prestream_s and tail_s must be >= 0")
        self.reference = reference
        self.to_local = to_local  # mission ENU -> the vehicle's local frame (its own origin), or None: the same
        self.target = (int(target[0]), int(target[1]))
        self.t0_s = float(t0_s)
        self.clock = clock
        # resync_s: keep the clock map current with TIMESYNC during the stream (a vehicle clock that drifts, a SITL
        # that runs slower than its speedup on a busy machine); None: the map TIMESYNC gave before the stream
        self.tracker = None if resync_s is None else DriftTracker(clock, interval_s=float(resync_s))
        self.duration_s = float(duration_s if duration_s is not None else reference.duration_s)
        self.autopilot = _check_autopilot(autopilot)
        self.frame, self.origin, self.yaw = frame, origin, yaw
        self.wall_hz = min(rate_hz * clock.rate, max_wall_hz)
        self.period_wall_s = 1.0 / self.wall_hz
        self.period_s = self.period_wall_s * clock.rate  # vehicle time
        # a vehicle holds each setpoint until the next (PX4): aim it at the middle of the period it is held for
        self.lead_s = 0.5 * self.period_s if lead_s is None else float(lead_s)
        self.prestream_s, self.tail_s = float(prestream_s), float(tail_s)
        self.drop_fraction, self.cut_at_s, self.cut_for_s = float(drop_fraction), cut_at_s, float(cut_for_s)
        self._rng = np.random.default_rng(seed)
        self.timeouts = timeouts
        self.label = "offboard stream"
        self.deadline: float | None = None
        self.heard = False
        self.outcome: Outcome | None = None
        self.phase = "prestream"
        self._m = _m
        self._offboard_params, self._offboard_custom = offboard_mode(autopilot)
        self._hold_params, _ = hold_mode(autopilot)
        self._cmd: CommandClient | None = None
        self._next_send = 0.0
        self._started = False
        self._stream_from_s = math.nan
        self._counts = {"sent": 0, "dropped": 0, "cut": 0}
        self._first_s = self._last_s = math.nan
        self._max_gap_s = 0.0
        self._last_attempt_wall = math.nan
        self._max_gap_wall_s = 0.0
        self._acked = {"offboard": math.nan, "hold": math.nan}
        self._left: list = []

    # --- sans-IO interface ----------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.outcome is not None

    def start(self, now: float) -> Output:
        if self._started:
            return NOTHING
        self._started = True
        tv = self.clock.vehicle_s(now)
        if tv >= self.t0_s:
            return self._finish(Result.INVALID_INPUT, f"t0 = {self.t0_s:.3f} s already passed on the vehicle clock "
                                                      f"(now {tv:.3f} s): choose t0 later")
        self._stream_from_s = tv
        self._next_send = now
        self._k = math.floor((tv - self.t0_s) / self.period_s)  # grid index of the first send
        return self.tick(now)

    def receive(self, msg, now: float) -> Output:
        if self.done or not self._started:
            return NOTHING
        if (msg.get_srcSystem(), msg.get_srcComponent()) != self.target:
            return NOTHING
        kind = msg.get_type()
        if kind == "TIMESYNC" and self.tracker is not None:
            if self.tracker.receive(msg, now):
                self.clock = self.tracker.clock
                self.heard = True
            return NOTHING
        if kind == "HEARTBEAT":
            self.heard = True
            if self.phase == "stream" and int(msg.custom_mode) != self._offboard_custom:
                if not self._left or self._left[-1][1] != int(msg.custom_mode):
                    self._left.append((self.clock.vehicle_s(now), int(msg.custom_mode)))
            return NOTHING
        if kind == "COMMAND_ACK" and self._cmd is not None:
            out = self._cmd.receive(msg, now)
            if out.done is not None:
                self.heard = True
                return self._command_done(out.done, now)
            return out
        return NOTHING

    def tick(self, now: float) -> Output:
        if not self._started:
            return self.start(now)
        if self.done:
            return NOTHING
        send: list = []
        if self._cmd is not None:
            out = self._cmd.tick(now)
            send += out.send
            if out.done is not None:
                res = self._command_done(out.done, now)
                return Output(send=tuple(send) + res.send, done=res.done, handled=True)
        if self.tracker is not None:
            req = self.tracker.request(now)
            if req is not None:
                send.append(req)
        tv = self.clock.vehicle_s(now)
        if self.phase == "prestream" and tv >= self._stream_from_s + self.prestream_s and self._counts["sent"] >= 3:
            self.phase = "switch"
            self._cmd = CommandClient(self._m.MAV_CMD_DO_SET_MODE, self._offboard_params, self.target,
                                      name="DO_SET_MODE offboard", timeouts=self.timeouts)
            send += self._cmd.start(now).send
        elif self.phase == "stream" and tv >= self.t0_s + self.duration_s + self.tail_s:
            self.phase = "hold"
            self._cmd = CommandClient(self._m.MAV_CMD_DO_SET_MODE, self._hold_params, self.target,
                                      name="DO_SET_MODE hold", timeouts=self.timeouts)
            send += self._cmd.start(now).send
        if now >= self._next_send:
            sp = self._setpoint(now, tv)
            if sp is not None:
                send.append(sp)
            # a fixed grid t0 + k period in vehicle time (so sends line up with the slot times); a late
            # tick skips the missed grid points instead of bursting
            self._k = max(self._k + 1, math.floor((tv - self.t0_s) / self.period_s + 1e-9) + 1)
            self._next_send = self.clock.gcs_s(self.t0_s + self._k * self.period_s)
        self._set_deadline()
        return Output(send=tuple(send), handled=bool(send))

    # --- internals ------------------------------------------------------------------------------
    def _set_deadline(self) -> None:
        d = [self._next_send]
        if self.tracker is not None:
            d.append(self.tracker.deadline)
        if self._cmd is not None and self._cmd.deadline is not None:
            d.append(self._cmd.deadline)
        self.deadline = min(d)

    def _setpoint(self, now: float, tv: float):
        if not math.isnan(self._last_attempt_wall):
            self._max_gap_wall_s = max(self._max_gap_wall_s, now - self._last_attempt_wall)
        self._last_attempt_wall = now
        t = tv - self.t0_s
        if self.cut_at_s is not None and self.cut_at_s <= t < self.cut_at_s + self.cut_for_s:
            self._counts["cut"] += 1
            return None
        if self.drop_fraction and self._rng.random() < self.drop_fraction:
            self._counts["dropped"] += 1
            return None
        pos, vel, acc = (x[0] for x in self.reference.sample(t + self.lead_s))
        ms = int(round(tv * 1000.0))
        if self.to_local is not None and self.frame == "local_ned":
            pos = self.to_local(pos)
        if self.frame == "global_int":
            msg = setpoint_global_int(self._m, self.target, ms, pos, vel, acc, self.origin, yaw=self.yaw)
        else:
            msg = setpoint_local_ned(self._m, self.target, ms, pos, vel, acc, yaw=self.yaw)
        if not math.isnan(self._last_s):
            lo, hi = max(self._last_s, self.t0_s), min(tv, self.t0_s + self.duration_s)
            if hi > lo:
                self._max_gap_s = max(self._max_gap_s, hi - lo)
        if math.isnan(self._first_s):
            self._first_s = tv
        self._last_s = tv
        self._counts["sent"] += 1
        return msg

    def _command_done(self, outcome: Outcome, now: float) -> Output:
        self._cmd = None
        if not outcome.ok:
            step = self.step_names[self.phase]
            return self._finish(outcome.result, f"{step}: {outcome.operation}: {outcome.result.value}"
                                + (f" ({outcome.detail})" if outcome.detail else ""))
        tv = self.clock.vehicle_s(now)
        if self.phase == "switch":
            self._acked["offboard"] = tv
            self.phase = "stream"
            if tv >= self.t0_s:
                return self._finish(Result.TIMEOUT, f"the OFFBOARD switch was acknowledged at {tv:.3f} s, after "
                                                    f"t0 = {self.t0_s:.3f} s: choose t0 later")
            self._set_deadline()
            return Output(handled=True)
        self._acked["hold"] = tv
        return self._finish(Result.SUCCESS, "")

    def _finish(self, result: Result, detail: str) -> Output:
        step = self.step_names[self.phase]
        self.phase = "done" if result is Result.SUCCESS else self.phase
        self.deadline = None
        s = self.report
        if result is Result.SUCCESS:
            detail = (f"{s.sent} setpoints at {s.rate_hz:g} Hz, {s.dropped} dropped, {s.cut} cut, max gap "
                      f"{1e3 * s.max_gap_s:.0f} ms" + ("; the vehicle LEFT OFFBOARD while streaming" if s.failsafe else ""))
        self.outcome = Outcome(self.label, result, step, detail, heard=self.heard, target=self.target)
        return Output(done=self.outcome, handled=True)

    @property
    def report(self) -> StreamReport:
        return StreamReport(self.target, self.phase, self._counts["sent"], self._counts["dropped"], self._counts["cut"],
                            self.wall_hz / self.clock.rate, self.wall_hz, self._first_s, self._last_s, self._max_gap_s,
                            self._max_gap_wall_s, self._acked["offboard"], self._acked["hold"], tuple(self._left),
                            0 if self.tracker is None else self.tracker.samples,
                            0.0 if self.tracker is None else self.tracker.max_step_s, self.clock.rate)
