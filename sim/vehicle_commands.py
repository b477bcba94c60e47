"""Commands of the emulated vehicle: COMMAND_LONG/INT handlers, mode changes, mission start and storage.

:class:`CommandsMixin` is mixed into :class:`sim.vehicle.Vehicle` and works on its
attributes.  ``_command`` answers every COMMAND_LONG/COMMAND_INT with exactly one
COMMAND_ACK (plus any STATUSTEXT or requested message): UNSUPPORTED for a command it does
not know, DENIED when a parameter the command uses is not finite or out of its range
(:data:`PARAM_RULES`), FAILED (logged, counted in ``stats["errors"]``) should a handler
raise; ``_set_mode`` is shared with SET_MODE; ``store_mission`` /
``store_tables`` are called when the bridge's mission and beam-table servers accept an
upload or a clear; ``_params_changed`` follows PARAM_SET (flight model, stream rates).
The messages it sends are built by :class:`sim.vehicle_messages.MessagesMixin`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from . import multirotor as mr
from .kinematics import FlightState, compile_route
from .modes import HOLD, MISSION, OFFBOARD
from .vehicle_messages import _REQUESTABLE, STREAMABLE, _Stream, clamp_interval

__all__ = ["CommandsMixin", "ARM_FORCE_MAGIC", "PARAM_RULES"]

log = logging.getLogger(__name__)

ARM_FORCE_MAGIC = 21196  # param2 of COMPONENT_ARM_DISARM that forces (PX4 and ArduPilot)
_U32 = 2.0 ** 32 - 1
# per command: (param index 0..3, lowest, highest, must be an integer, NaN means "default") of every
# parameter it uses; a used parameter that is NaN (unless that means the default), infinite or
# outside this is MAV_RESULT_DENIED
_MSG_ID = (0, 0, 2 ** 24 - 1, True, False)  # param1 = a message id
PARAM_RULES = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: ((0, 0, 1, True, False), (1, -_U32, _U32, False, True)),  # arm, force
    mavlink.MAV_CMD_DO_SET_MODE: ((0, 0, 255, True, False), (1, 0, _U32, True, False), (2, 0, _U32, True, False)),
    mavlink.MAV_CMD_MISSION_START: ((0, -1, 65535, False, True), (1, -1, 65535, False, True)),  # first, last item
    mavlink.MAV_CMD_REQUEST_MESSAGE: (_MSG_ID,),
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: (_MSG_ID, (1, -1, _U32, False, False)),  # id, interval us
    mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: (_MSG_ID,),
}


class CommandsMixin:
    """Command handlers, mode changes, mission start and mission/table storage of :class:`sim.vehicle.Vehicle`."""

    def _command(self, msg, src) -> list:
        m = self.m
        cmd = int(msg.command)
        p = [float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4)]
        extra: list = []
        handler = {
            m.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            m.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            m.MAV_CMD_MISSION_START: self._cmd_mission_start,
            m.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            m.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_interval,
            m.MAV_CMD_GET_MESSAGE_INTERVAL: self._cmd_get_interval,
            m.MAV_CMD_GET_HOME_POSITION: lambda p, extra: (extra.append(self._home_position()), m.MAV_RESULT_ACCEPTED)[1],
            m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda p, extra: (extra.append(self._autopilot_version()), m.MAV_RESULT_ACCEPTED)[1],
        }.get(cmd)
        if handler is None:
            result = m.MAV_RESULT_UNSUPPORTED
        elif not _params_ok(cmd, p):
            result = m.MAV_RESULT_DENIED
        else:
            try:
                result = handler(p, extra)
            except Exception:  # noqa: BLE001 - a command is always answered
                self.stats["errors"] += 1
                log.exception("command %d %r failed", cmd, p)
                result, extra = m.MAV_RESULT_FAILED, []
        ack = m.MAVLink_command_ack_message(cmd, result, 0, 0, src[0], src[1])
        return [ack] + extra

    def _cmd_arm(self, p, extra) -> int:
        m = self.m
        if p[0] == 1:
            if not self.armed:
                if self.crashed:
                    extra.append(self._statustext(m.MAV_SEVERITY_CRITICAL, "Arming denied: crashed"))
                    return m.MAV_RESULT_DENIED
                starts = self.mode.behaviour == MISSION and bool(self.items)
                if starts and self._refuse_start(max(self.current_seq, self._first_seq()), extra):
                    return m.MAV_RESULT_DENIED
                self._new_log()
                self.armed = True
                self._fence_floor = False
                extra.append(self._statustext(m.MAV_SEVERITY_INFO, "Armed"))
                if starts:
                    self._request_start(self.current_seq, extra)
            return m.MAV_RESULT_ACCEPTED
        if p[0] == 0:
            if self.armed and not self.landed and p[1] != ARM_FORCE_MAGIC:
                extra.append(self._statustext(m.MAV_SEVERITY_WARNING, "Disarm refused: not landed"))
                return m.MAV_RESULT_DENIED
            self.armed = False
            self.started = False
            self.start_at = None
            return m.MAV_RESULT_ACCEPTED
        return m.MAV_RESULT_DENIED

    def _cmd_set_mode(self, p, extra) -> int:
        if not int(p[0]) & self.m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return self.m.MAV_RESULT_DENIED
        mode = self.conv.from_do_set_mode(p[1], p[2])
        if mode is None:
            return self.m.MAV_RESULT_DENIED
        return self.m.MAV_RESULT_ACCEPTED if self._set_mode(mode, extra) else self.m.MAV_RESULT_DENIED

    def _set_mode(self, mode, extra) -> bool:
        """Change mode (DO_SET_MODE, SET_MODE); False if refused (PX4: OFFBOARD without a setpoint stream)."""
        changed = mode != self.mode
        if mode.behaviour == MISSION and self.armed and self.items and not self.started and \
                self._refuse_start(max(self.current_seq, self._first_seq()), extra):
            return False
        if changed and mode.behaviour == OFFBOARD:
            if self.conv.name != "ardupilot" and not self.offboard_stream_ok:
                extra.append(self._statustext(self.m.MAV_SEVERITY_CRITICAL, "Offboard denied: no setpoint stream"))
                return False
            if self.conv.name == "ardupilot":  # GUIDED holds where it is until a target arrives
                self.setpoint, self._guided_timed_out = None, False
            t_sched = self.params["SIM_START_T"]
            self._slot_t0 = t_sched if t_sched > 0 else self._sim_now
        self.mode = mode
        if changed:
            self._failsafe_hold = self._fence_hold = False
            extra.append(self._heartbeat())
        if mode.behaviour == MISSION and self.armed and self.items and not self.started:
            self._request_start(self.current_seq, extra)
        if mode.behaviour == HOLD:
            self.start_at = None
        return True

    def _cmd_mission_start(self, p, extra) -> int:
        m = self.m
        if not self.items:
            extra.append(self._statustext(m.MAV_SEVERITY_WARNING, "Mission start refused: no mission"))
            return m.MAV_RESULT_DENIED
        if not self.armed:
            extra.append(self._statustext(m.MAV_SEVERITY_WARNING, "Mission start refused: not armed"))
            return m.MAV_RESULT_DENIED
        first = int(p[0]) if p[0] > 0 else self._first_seq()
        if first >= len(self.items):
            return m.MAV_RESULT_DENIED
        if self._refuse_start(first, extra):
            return m.MAV_RESULT_DENIED
        self.mode = self._mission_mode()
        self._failsafe_hold = self._fence_hold = False
        self.current_seq = first
        self._request_start(first, extra)
        extra.append(self._heartbeat())
        return m.MAV_RESULT_ACCEPTED

    def _request_start(self, seq: int, extra) -> None:
        """Start at ``seq`` now, or at the scheduled time SIM_START_T if that is still ahead."""
        self.current_seq = max(seq, self._first_seq())
        t_sched = self.params["SIM_START_T"]
        if t_sched > self._sim_now + 1e-9:
            self.start_at = round(t_sched, 3)  # ms grid: time_boot_ms resolution
            extra.append(self._statustext(self.m.MAV_SEVERITY_INFO, f"Mission start scheduled at t={self.start_at:.3f} s"))
        else:
            self._begin_mission(extra)

    def _begin_mission(self, out) -> None:
        idx = self.route.index_of_seq(self.current_seq)
        if idx is None:  # current seq is not flown (home at seq 0): the next flown item
            idx = next((i for i, a in enumerate(self.route.actions) if a.seq > self.current_seq), len(self.route.actions))
        self.flight = self.flight.start(self.route, idx)
        self.started = True
        self._slot_t0 = self._sim_now
        out.append(self._statustext(self.m.MAV_SEVERITY_INFO, f"Mission started at item {self.current_seq}"))
        out.append(self._mission_current())

    def _cmd_request_message(self, p, extra) -> int:
        name = _REQUESTABLE.get(int(p[0]))
        if name is None:
            return self.m.MAV_RESULT_UNSUPPORTED
        extra.append(self._build(name))
        return self.m.MAV_RESULT_ACCEPTED

    def _cmd_set_interval(self, p, extra) -> int:
        """PX4's answer: any interval > 0 is ACCEPTED and served as fast as the limits allow
        (:func:`sim.vehicle_messages.clamp_interval`); a MESSAGE_INTERVAL after the ACK then says
        what is in effect.  -1 = off, 0 = SIM_TLM_HZ; any other negative value is DENIED."""
        msg_id, interval_us = int(p[0]), p[1]
        name = next((n for n, i in STREAMABLE.items() if i == msg_id), None)
        if name is None:
            return self.m.MAV_RESULT_UNSUPPORTED
        if interval_us == -1:
            self._set_interval(name, None)
        elif interval_us == 0:
            self._set_interval(name, 1.0 / self.params["SIM_TLM_HZ"], custom=False)
        elif interval_us > 0:
            got = self._set_interval(name, interval_us * 1e-6)
            if abs(got * 1e6 - interval_us) >= 0.5:  # clamped: say so
                extra.append(self.m.MAVLink_message_interval_message(msg_id, _interval_us(got)))
        else:
            return self.m.MAV_RESULT_DENIED
        return self.m.MAV_RESULT_ACCEPTED

    def _on_request_data_stream(self, msg) -> list:
        """REQUEST_DATA_STREAM (legacy, no reply): start_stop 1 turns both position streams on at
        ``req_message_rate`` Hz of simulated time, clamped like SET_MESSAGE_INTERVAL."""
        if msg.start_stop and msg.req_message_rate > 0:
            for name in STREAMABLE:
                self._set_interval(name, 1.0 / msg.req_message_rate)
        return []

    def _cmd_get_interval(self, p, extra) -> int:
        msg_id = int(p[0])
        name = next((n for n, i in STREAMABLE.items() if i == msg_id), None)
        if name is None:
            return self.m.MAV_RESULT_UNSUPPORTED
        s = self.streams[name]
        us = -1 if s.interval_s is None else _interval_us(s.interval_s)
        extra.append(self.m.MAVLink_message_interval_message(msg_id, us))
        return self.m.MAV_RESULT_ACCEPTED

    def _set_interval(self, name: str, interval_s: float | None, custom: bool = True) -> float | None:
        """Set a stream's interval (None = off), clamped to the rate limits; returns the interval in effect."""
        if interval_s is not None:
            interval_s = clamp_interval(interval_s, self.cfg.speedup)
        self.streams[name] = _Stream.starting_at(self._sim_now + 1e-9, interval_s, custom)
        return interval_s

    def set_speedup(self, speedup: float) -> None:
        """The clock runs at ``speedup`` (the endpoint's): re-apply the wall-clock stream limits."""
        self.cfg = replace(self.cfg, speedup=float(speedup))
        for name, s in list(self.streams.items()):
            if s.custom and s.interval_s is not None:
                self._set_interval(name, s.interval_s)
        self._params_changed()

    def _params_changed(self) -> None:
        self._mrp = mr.MultirotorParams.from_params(self.params)
        alt = (self.params["FENCE_ALT_MAX"] if self.params["FENCE_ALT_MAX"] > 0 else None,
               self.params["FENCE_ALT_MIN"] if self.params["FENCE_ALT_MIN"] > 0 else None)
        if alt != (self.fence.alt_max_m, self.fence.alt_min_m):
            self._rebuild_fence()
        dyn = int(self.params["SIM_DYNAMICS"])
        if dyn != self._dynamics:  # switch flight model, keeping position, velocity and mission progress
            fl = self.flight
            if dyn == 0:
                self.flight = FlightState(fl.t_s, fl.pos_m, fl.vel_mps, fl.active, fl.index, fl.speed_mps, fl.hold_left_s,
                                          fl.finished, fl.pos_m)
            else:
                self.flight = replace(mr.RotorState.from_flight(fl), active=fl.active, hold_left_s=fl.hold_left_s)
            self._dynamics = dyn
        interval_s = clamp_interval(1.0 / self.params["SIM_TLM_HZ"], self.cfg.speedup)
        for name, s in self.streams.items():
            if not s.custom and s.interval_s != interval_s:
                self._set_interval(name, interval_s, custom=False)

    # ------------------------------------------------------------------ mission storage (called by sim.services)
    def store_mission(self, items) -> None:
        """A mission upload (or clear) was accepted by the mission server: fly this from now on.

        Positions in the local-level frame (:mod:`sim.local_frame`): latitude/longitude
        projected around home, z = the altitude above home (frames 3/6: as given; the AMSL
        frames 0/5: minus home's altitude).  Items at lat = lon = 0 have no position.
        """
        from mavlink_bridge.items import GLOBAL_FRAMES, RELATIVE_ALT_FRAMES

        self.items = list(items)
        placed = [i for i, it in enumerate(self.items) if it.frame in GLOBAL_FRAMES and not (it.x == 0 and it.y == 0)]
        pos: list = [None] * len(self.items)
        if placed:
            its = [self.items[i] for i in placed]
            e, n = self.frame.to_local(np.array([it.x for it in its], dtype=np.int64) / 1e7,
                                       np.array([it.y for it in its], dtype=np.int64) / 1e7)
            z = np.array([it.z if it.frame in RELATIVE_ALT_FRAMES else it.z - self.origin.alt_m for it in its])
            for k, i in enumerate(placed):
                pos[i] = (float(e[k]), float(n[k]), float(z[k]))
        enu = [_Positioned(it, p) for it, p in zip(self.items, pos)]
        self.route = compile_route(enu, home_enu_m=(0.0, 0.0, 0.0), default_radius_m=self.params["NAV_ACC_RAD"],
                                   skip_seq0=self.cfg.home_at_seq0)
        self.started = False
        self.start_at = None
        self.flight = replace(self.flight, active=False, finished=False)
        self.current_seq = self._first_seq() if self.items else 0

    def store_tables(self, tables) -> None:
        """A beamformer table was stored (or cleared): a ``BeamTable`` (entries, n_slots, slot_s) or its entries."""
        entries = tuple(getattr(tables, "entries", tables))
        self.tables = entries
        n_slots = int(getattr(tables, "n_slots", 0)) or max((int(e.slot) for e in entries), default=0)
        self._table_slots = (n_slots, float(getattr(tables, "slot_s", 0.0)))

    def _first_seq(self) -> int:
        return 1 if self.cfg.home_at_seq0 and len(self.items) > 1 else 0

    def _seq_of_index(self, index: int) -> int:
        acts = self.route.actions
        if index < len(acts):
            return acts[index].seq
        return len(self.items) - 1 if self.items else 0

    def _mission_mode(self):
        return next(md for md in self.conv.modes if md.behaviour == MISSION)


@dataclass(frozen=True)
class _Positioned:
    """A stored mission item with its position converted to local ENU (what kinematics needs)."""

    item: object
    pos_m: tuple | None

    def __getattr__(self, name):
        return getattr(self.item, name)




def _interval_us(interval_s: float) -> int:
    """MESSAGE_INTERVAL's int32 microseconds (simulated time)."""
    return int(min(round(interval_s * 1e6), 2 ** 31 - 1))


def _params_ok(cmd: int, p) -> bool:
    """Every parameter ``cmd`` uses is finite, in range and (where it must be) an integer (:data:`PARAM_RULES`)."""
    for i, lo, hi, integral, nan_default in PARAM_RULES.get(cmd, ()):
        x = p[i]
        if math.isnan(x) and nan_default:
            continue
        if not (math.isfinite(x) and lo <= x <= hi) or (integral and x != int(x)):
            return False
    return True
