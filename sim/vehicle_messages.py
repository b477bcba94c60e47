"""Messages the emulated vehicle builds: HEARTBEAT, SYS_STATUS, telemetry, MISSION_CURRENT, ...

:class:`MessagesMixin` is mixed into :class:`sim.vehicle.Vehicle` and reads its state
(mode, armed, flight, items, origin, clocks); it never changes it.  ``STREAMABLE`` and
``_Stream`` describe the simulated-time position streams (SET_MESSAGE_INTERVAL), and
``_REQUESTABLE`` the messages REQUEST_MESSAGE can produce; :func:`clamp_interval` and
:class:`TelemetryBudget` keep every stream within its wall-clock limits (below).  ``position_global`` converts
the local-level position to degE7 and altitudes with :class:`sim.local_frame.LocalFrame`
(scalar pure math, the telemetry hot path).  ``_status`` sends a STATUSTEXT, in MAVLink 2
chunks (``id``/``chunk_seq``) when the text is longer than one message's 50 characters.

**Rate limits, in wall-clock terms** (a stream's simulated rate x the speedup is what the
machine and the link carry; docs/sim.md "Rate limits"):

* each stream at most :data:`STREAM_MAX_WALL_HZ` (50 Hz, ArduPilot's SRn_POSITION range)
  and never faster than 1 ms of simulated time: whatever asks for a rate (SET_MESSAGE_INTERVAL,
  REQUEST_DATA_STREAM, SIM_TLM_HZ) gets the smallest whole multiple of the interval it asked
  for that meets both (:func:`clamp_interval`; a stream on slot times stays on them);
* all streams together at most :data:`TLM_BUDGET_WALL_HZ` (200) messages per wall second, a
  token bucket with :data:`TLM_BURST` tokens (:class:`TelemetryBudget`): a stream instant
  without a token is shed (counted), heartbeats and replies never wait for one;
* instants more than :data:`TLM_CATCHUP_WALL_S` of wall time behind (a stalled machine, a
  clock jump) are dropped, not sent late (``_drop_missed_telemetry``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .modes import MISSION

__all__ = ["MessagesMixin", "STREAMABLE", "STREAM_MAX_WALL_HZ", "TLM_BUDGET_WALL_HZ", "TLM_BURST",
           "TLM_CATCHUP_WALL_S", "MIN_INTERVAL_SIM_S", "clamp_interval", "TelemetryBudget"]

# messages whose interval SET_MESSAGE_INTERVAL may change (simulated-time streams)
STREAMABLE = {"GLOBAL_POSITION_INT": 33, "LOCAL_POSITION_NED": 32}
# messages REQUEST_MESSAGE can produce
_REQUESTABLE = {0: "HEARTBEAT", 1: "SYS_STATUS", 32: "LOCAL_POSITION_NED", 33: "GLOBAL_POSITION_INT",
                42: "MISSION_CURRENT", 49: "GPS_GLOBAL_ORIGIN", 148: "AUTOPILOT_VERSION", 162: "FENCE_STATUS",
                242: "HOME_POSITION",
                245: "EXTENDED_SYS_STATE"}
STATUSTEXT_LEN = 50  # characters in one STATUSTEXT
STREAM_MAX_WALL_HZ = 50.0  # per stream, messages per wall second
MIN_INTERVAL_SIM_S = 1e-3  # per stream, simulated time (time_boot_ms resolution)
TLM_BUDGET_WALL_HZ = 200.0  # all streams together, messages per wall second
TLM_CATCHUP_WALL_S = 0.25  # stream instants further behind than this (wall time) are dropped
TLM_BURST = TLM_BUDGET_WALL_HZ * TLM_CATCHUP_WALL_S  # token-bucket depth (messages)


def clamp_interval(interval_s: float, speedup: float) -> float:
    """The stream interval in effect [s, simulated] for a requested ``interval_s`` at ``speedup``.

    The smallest whole multiple of ``interval_s`` that is at least ``speedup /
    STREAM_MAX_WALL_HZ`` (50 Hz of wall time) and :data:`MIN_INTERVAL_SIM_S`; ``interval_s``
    itself when it already is.  A multiple, so samples on a slot-time grid stay on it.
    """
    floor = max(MIN_INTERVAL_SIM_S, float(speedup) / STREAM_MAX_WALL_HZ)
    if interval_s >= floor * (1.0 - 1e-9):
        return float(interval_s)
    return interval_s * math.ceil(floor / interval_s - 1e-9)


@dataclass
class TelemetryBudget:
    """A token bucket over wall time: :data:`TLM_BUDGET_WALL_HZ` tokens per second, at most :data:`TLM_BURST`.

    ``take(wall_now)`` spends one token (True) or sheds (False, counted in ``shed``).  Wall
    time running backwards (made-up clocks) adds nothing.
    """

    rate_hz: float = TLM_BUDGET_WALL_HZ
    burst: float = TLM_BURST
    tokens: float = TLM_BURST
    wall_s: float | None = None
    shed: int = 0

    def take(self, wall_now: float) -> bool:
        if self.wall_s is None or wall_now > self.wall_s:
            if self.wall_s is not None:
                self.tokens = min(self.burst, self.tokens + (wall_now - self.wall_s) * self.rate_hz)
            self.wall_s = wall_now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        self.shed += 1
        return False


@dataclass
class _Stream:
    """A simulated-time stream: emitted at k * interval_s (a grid, so samples fall on slot times)."""

    interval_s: float | None  # None: disabled
    k: int = 0
    custom: bool = False  # set by SET_MESSAGE_INTERVAL (SIM_TLM_HZ no longer applies)

    @classmethod
    def starting_at(cls, t: float, interval_s: float | None, custom: bool = False) -> "_Stream":
        if interval_s is None:
            return cls(None, 0, custom)
        return cls(interval_s, math.ceil(t / interval_s - 1e-9), custom)

    @property
    def next_t(self) -> float:
        return math.inf if self.interval_s is None else self.k * self.interval_s



class MessagesMixin:
    """The message builders of :class:`sim.vehicle.Vehicle` (module docstring)."""

    def _drop_missed_telemetry(self, sim_now: float) -> None:
        """Skip stream instants more than TLM_CATCHUP_WALL_S of wall time behind ``sim_now`` (never sent late)."""
        horizon = sim_now - TLM_CATCHUP_WALL_S * self.cfg.speedup
        for s in self.streams.values():
            if s.interval_s is not None and s.next_t < horizon:
                k = math.ceil(horizon / s.interval_s - 1e-9)
                self.stats["telemetry_dropped"] += k - s.k
                s.k = k

    def position_global(self):
        """(lat_e7, lon_e7, alt_msl_m, alt_rel_m) of the current position.

        The local-level frame's inverse (:meth:`sim.local_frame.LocalFrame.to_global`) for
        latitude/longitude; the altitude above home is the local ``z`` itself, the AMSL
        altitude home's plus that (the ground is flat at home's altitude).
        """
        e, n, u = self.flight.pos_m
        lat, lon = self.frame.to_global(e, n)
        return round(lat * 1e7), round(lon * 1e7), self.origin.alt_m + u, float(u)

    def _build(self, name: str):
        return {"HEARTBEAT": self._heartbeat, "SYS_STATUS": self._sys_status, "HOME_POSITION": self._home_position,
                "GLOBAL_POSITION_INT": lambda: self._telemetry("GLOBAL_POSITION_INT"),
                "LOCAL_POSITION_NED": lambda: self._telemetry("LOCAL_POSITION_NED"),
                "MISSION_CURRENT": self._mission_current, "AUTOPILOT_VERSION": self._autopilot_version,
                "EXTENDED_SYS_STATE": self._extended_sys_state, "FENCE_STATUS": self._fence_status,
                "GPS_GLOBAL_ORIGIN": self._gps_global_origin}[name]()

    def _gps_global_origin(self):
        """The origin of the local frame (LOCAL_NED setpoints and telemetry): home, as an EKF origin."""
        o = self.origin
        return self.m.MAVLink_gps_global_origin_message(o.lat_e7, o.lon_e7, int(round(o.alt_m * 1000)),
                                                        int(self._sim_now * 1e6))

    def _heartbeat(self):
        m = self.m
        base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | self.mode.base_flags | (m.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        status = m.MAV_STATE_ACTIVE if self.armed else m.MAV_STATE_STANDBY
        return m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, self.conv.autopilot, base, self.mode.custom_mode, status, 3)

    def _sys_status(self):
        m = self.m
        sensors = (m.MAV_SYS_STATUS_SENSOR_3D_GYRO | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL | m.MAV_SYS_STATUS_SENSOR_3D_MAG
                   | m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | m.MAV_SYS_STATUS_SENSOR_GPS)
        present, enabled, health = sensors, sensors, sensors
        fence = m.MAV_SYS_STATUS_GEOFENCE
        if self.fence.present or self.fence.errors:  # the geofence bits say what is there (sim.vehicle_safety)
            present |= fence
            enabled |= fence if self.fence_enabled else 0
            health |= fence if self.fence_healthy else 0
        return m.MAVLink_sys_status_message(present, enabled, health, 100, 16800, 500, 100, 0, 0, 0, 0, 0, 0)

    def _extended_sys_state(self):
        m = self.m
        if self.landed:
            landed = m.MAV_LANDED_STATE_ON_GROUND
        else:
            landed = m.MAV_LANDED_STATE_IN_AIR
        return m.MAVLink_extended_sys_state_message(m.MAV_VTOL_STATE_MC, landed)

    def _home_position(self):
        o = self.origin
        return self.m.MAVLink_home_position_message(o.lat_e7, o.lon_e7, int(round(o.alt_m * 1000)), 0.0, 0.0, 0.0,
                                                    [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(self._sim_now * 1e6))

    def _autopilot_version(self):
        m = self.m
        caps = (m.MAV_PROTOCOL_CAPABILITY_MISSION_INT | m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE | m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | m.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT * 0)
        return m.MAVLink_autopilot_version_message(caps, 1 << 24, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                                   self.cfg.sysid)

    def _mission_current(self):
        m = self.m
        if not self.items:
            state = m.MISSION_STATE_NO_MISSION
        elif self.flight.finished and not self.flight.active:
            state = m.MISSION_STATE_COMPLETE
        elif self.started and self.executing:
            state = m.MISSION_STATE_ACTIVE
        elif self.started:
            state = m.MISSION_STATE_PAUSED
        else:
            state = m.MISSION_STATE_NOT_STARTED
        in_mission = 1 if self.mode.behaviour == MISSION else 2
        # pymavlink 2.4.50's common.xml has no mission_id/opaque_id extensions yet
        return m.MAVLink_mission_current_message(self.current_seq, len(self.items), state, in_mission)

    def _telemetry(self, name: str):
        m = self.m
        e, n, u = self.flight.pos_m
        ve, vn, vu = self.flight.vel_mps
        t_ms = int(round(self._sim_now * 1000))
        if name == "LOCAL_POSITION_NED":
            return m.MAVLink_local_position_ned_message(t_ms, n, e, -u, vn, ve, -vu)
        lat, lon, alt_msl, alt_rel = self.position_global()
        hdg = int(round(math.degrees(math.atan2(ve, vn)) % 360 * 100)) if (ve or vn) else 65535
        return m.MAVLink_global_position_int_message(t_ms, lat, lon, int(round(alt_msl * 1000)), int(round(alt_rel * 1000)),
                                                     int(round(vn * 100)), int(round(ve * 100)), int(round(-vu * 100)), hdg)

    def _statustext(self, severity: int, text: str):
        """One STATUSTEXT (``text`` cut at 50 characters; :meth:`_status` sends longer ones in chunks)."""
        return self.m.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:STATUSTEXT_LEN])

    def _status(self, out: list, severity: int, text: str) -> None:
        """Append STATUSTEXT for ``text`` to ``out``: one message, or MAVLink 2 chunks sharing a non-zero ``id``.

        Chunks are ``chunk_seq`` 0, 1, ...; the last one is shorter than 50 characters (its
        NUL ends the text; an empty chunk follows a text of an exact multiple of 50).
        """
        raw = text.encode("ascii", "replace")
        if len(raw) <= STATUSTEXT_LEN:
            out.append(self.m.MAVLink_statustext_message(severity, raw))
            return
        self._statustext_id = self._statustext_id % 65535 + 1
        parts = [raw[i:i + STATUSTEXT_LEN] for i in range(0, len(raw), STATUSTEXT_LEN)]
        if len(parts[-1]) == STATUSTEXT_LEN:
            parts.append(b"")
        out += [self.m.MAVLink_statustext_message(severity, part, self._statustext_id, k)
                for k, part in enumerate(parts)]
