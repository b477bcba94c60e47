"""Offboard / guided flight of the emulated vehicle: setpoints, the PX4 stream rule and the loss failsafes.

:class:`OffboardMixin` is mixed into :class:`sim.vehicle.Vehicle` and works on its
attributes (``setpoint``, ``_sp_last_t``, ``_sp_stream_start_t``, ``_guided_timed_out``,
``failsafes``, ``_failsafe_hold``, set up in ``Vehicle.__init__``); the vehicle calls
``_on_setpoint`` from its dispatch, ``_offboard_deadline`` / ``_offboard_timeout`` from its
simulated-time loop and ``offboard_stream_ok`` when asked to enter OFFBOARD.  The flight
itself (tracking the setpoint) is :func:`sim.multirotor.offboard_step` /
:func:`sim.multirotor.ideal_offboard_step`.

**Offboard** (mode behaviour ``offboard``: PX4 OFFBOARD = main mode 6, ArduPilot GUIDED = 4).
Setpoints are SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED: origin home, x north, y
east, z down; converted to ENU) or SET_POSITION_TARGET_GLOBAL_INT (frames GLOBAL_INT: alt
above mean sea level = the home altitude's datum, GLOBAL_RELATIVE_ALT_INT: alt above home;
converted to the vehicle's local-level frame, :mod:`sim.local_frame`: the altitude above
home is the local z; velocities/accelerations NED), addressed to
this system and component (0 = broadcast).  ``type_mask`` bits (POSITION_TARGET_TYPEMASK_*,
a set bit means "ignore") select components one by one; an axis with nothing set keeps
the position it had when the setpoint arrived; FORCE_SET accelerations and yaw are
ignored.  A used component that is not finite, another frame, or a setpoint with
nothing usable is dropped and counted (``stats["setpoints_rejected"]``).  Setpoints are
used the moment they arrive and, PX4-style, *held* unchanged until the next one (no
extrapolation: a GCS streaming a moving reference at rate f sees a lag of about v / (2 f)
unless it leads the reference by half a period); with the ArduPilot convention the target
advances with its own velocity and acceleration between messages (ArduPilot's
``input_pos_vel_accel``).  Rules:

* PX4 (``generic``/``px4``): setpoints are accepted in every mode.  Switching to OFFBOARD
  (DO_SET_MODE or SET_MODE) is DENIED, with a STATUSTEXT, unless an unbroken stream (gaps
  < :data:`OFFBOARD_STREAM_MAX_GAP_S`, i.e. > 2 Hz) has lasted at least
  :data:`OFFBOARD_STREAM_MIN_S` and its last setpoint is recent.  In OFFBOARD, no setpoint
  for COM_OF_LOSS_T (simulated time) triggers the offboard-loss failsafe (COM_OBL_RC_ACT =
  5, Hold): AUTO.LOITER, braking to a hover, STATUSTEXT "Offboard lost: failsafe hold",
  a HEARTBEAT at once, an entry in :attr:`sim.vehicle.Vehicle.failsafes`, and log mode code 3.
* ArduPilot (``ardupilot``): GUIDED may be entered at any time (it holds position until a
  target arrives); setpoints outside GUIDED are ignored.  After GUID_TIMEOUT without a
  setpoint the velocity and acceleration targets are dropped: a position target is held
  where it had got to, a velocity-only target brakes to a stop (the mode stays GUIDED;
  recorded in :attr:`sim.vehicle.Vehicle.failsafes` as ``guided_timeout``).
"""

from __future__ import annotations

import math

from . import multirotor as mr
from .modes import OFFBOARD

__all__ = ["OffboardMixin", "OFFBOARD_STREAM_MIN_S", "OFFBOARD_STREAM_MAX_GAP_S"]

OFFBOARD_STREAM_MIN_S = 0.95  # PX4: "about 1 s" of setpoints before OFFBOARD is allowed (first to last of the stream)
OFFBOARD_STREAM_MAX_GAP_S = 0.5  # a longer gap breaks the stream (PX4 wants > 2 Hz)


class OffboardMixin:
    """Setpoint handling and offboard/guided failsafes of :class:`sim.vehicle.Vehicle` (module docstring)."""

    @property
    def offboard_stream_ok(self) -> bool:
        """PX4's condition for entering OFFBOARD: a recent, unbroken setpoint stream of about a second."""
        if self._sp_last_t is None or self._sp_stream_start_t is None:
            return False
        return (self._sim_now - self._sp_last_t < OFFBOARD_STREAM_MAX_GAP_S
                and self._sp_last_t - self._sp_stream_start_t >= OFFBOARD_STREAM_MIN_S - 1e-9)

    def _offboard_deadline(self) -> float:
        """When the setpoint stream times out in the current mode (inf: nothing to time out)."""
        if self.mode.behaviour != OFFBOARD or self._sp_last_t is None:
            return math.inf
        if self.conv.name == "ardupilot":
            if self.setpoint is None or self._guided_timed_out:
                return math.inf
            return self._sp_last_t + self.params["GUID_TIMEOUT"]
        return self._sp_last_t + self.params["COM_OF_LOSS_T"]

    def _offboard_timeout(self, t: float, out: list) -> None:
        m = self.m
        if self.conv.name == "ardupilot":  # GUIDED: drop velocity/acceleration targets
            self._guided_timed_out = True
            sp = self.setpoint
            if sp is not None and sp.has_position:
                pos, _, _ = sp.at(t)
                self.setpoint = mr.Setpoint(t, tuple(p if math.isfinite(p) else c for p, c in zip(pos, self.flight.pos_m)))
            else:
                self.setpoint = None
            self.failsafes.append((t, "guided_timeout"))
            out.append(self._statustext(m.MAV_SEVERITY_WARNING, "Guided: setpoint timeout, stopping"))
            return
        self.mode = self.conv.by_name("AUTO.LOITER")
        self._failsafe_hold = True
        self.failsafes.append((t, "offboard_loss"))
        out.append(self._statustext(m.MAV_SEVERITY_CRITICAL, "Offboard lost: failsafe hold"))
        out.append(self._heartbeat())

    def _on_setpoint(self, msg) -> list:
        """SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT (module docstring)."""
        self.stats["setpoints"] += 1
        if self.conv.name == "ardupilot" and self.mode.behaviour != OFFBOARD:
            self.stats["ignored"] += 1  # ArduPilot only takes targets in GUIDED
            return []
        sp = self._parse_setpoint(msg)
        if sp is None:
            self.stats["setpoints_rejected"] += 1
            return []
        now = self._sim_now
        if self._sp_last_t is None or now - self._sp_last_t >= OFFBOARD_STREAM_MAX_GAP_S:
            self._sp_stream_start_t = now
        self._sp_last_t = now
        self._guided_timed_out = False
        self.setpoint = sp
        return []

    def _parse_setpoint(self, msg) -> "mr.Setpoint | None":
        m = self.m
        mask, frame = int(msg.type_mask), int(msg.coordinate_frame)
        use = [not mask & bit for bit in (m.POSITION_TARGET_TYPEMASK_X_IGNORE, m.POSITION_TARGET_TYPEMASK_Y_IGNORE,
                                          m.POSITION_TARGET_TYPEMASK_Z_IGNORE, m.POSITION_TARGET_TYPEMASK_VX_IGNORE,
                                          m.POSITION_TARGET_TYPEMASK_VY_IGNORE, m.POSITION_TARGET_TYPEMASK_VZ_IGNORE,
                                          m.POSITION_TARGET_TYPEMASK_AX_IGNORE, m.POSITION_TARGET_TYPEMASK_AY_IGNORE,
                                          m.POSITION_TARGET_TYPEMASK_AZ_IGNORE)]
        if mask & m.POSITION_TARGET_TYPEMASK_FORCE_SET:
            use[6:9] = [False, False, False]
        nan = math.nan
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            if frame != m.MAV_FRAME_LOCAL_NED:
                return None
            ned = [float(msg.x), float(msg.y), float(msg.z)]
        else:
            if frame not in (m.MAV_FRAME_GLOBAL_INT, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) or use[0] != use[1]:
                return None
            alt = float(msg.alt)
            if use[2] and not math.isfinite(alt):
                return None
            alt_rel = alt - self.origin.alt_m if frame == m.MAV_FRAME_GLOBAL_INT else alt
            if use[0]:
                e, n = self.frame.to_local(msg.lat_int / 1e7, msg.lon_int / 1e7)
            else:
                e = n = nan
            u = alt_rel
            ned = [n, e, -u]
        vals = ned + [float(msg.vx), float(msg.vy), float(msg.vz), float(msg.afx), float(msg.afy), float(msg.afz)]
        if any(u_ and not math.isfinite(v) for u_, v in zip(use, vals)):
            return None
        if not any(use):
            return None
        vals = [v if u_ else nan for u_, v in zip(use, vals)]

        def enu(i):  # NED triple at i -> ENU
            return (vals[i + 1], vals[i], -vals[i + 2] if math.isfinite(vals[i + 2]) else nan)

        pos, vel, acc = list(enu(0)), enu(3), enu(6)
        for k in range(3):  # an axis with nothing to track keeps where it is
            if not (math.isfinite(pos[k]) or math.isfinite(vel[k]) or math.isfinite(acc[k])):
                pos[k] = float(self.flight.pos_m[k])
        return mr.Setpoint(self._sim_now, tuple(pos), vel, acc, extrapolate=self.conv.name == "ardupilot" or self._dynamics == 2)
