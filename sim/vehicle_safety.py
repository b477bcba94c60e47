"""Safety of the emulated vehicle: mission feasibility at start, the ground and crashes, the geofence.

:class:`SafetyMixin` is mixed into :class:`sim.vehicle.Vehicle` and works on its attributes
(``_init_safety`` sets up its own).  The vehicle calls ``_mission_refusal`` before a mission
starts, ``_ground_contact`` and ``_check_fence`` after every flight step, ``store_fence``
when the mission server stores or clears a fence.

**Mission feasibility** (PX4's MissionFeasibilityChecker), when a mission is about to start
(MISSION_START, entering the mission mode while armed, arming in the mission mode):

* MIS_DIST_1WP (> 0): the first waypoint the vehicle would fly to (a positional item at or
  after the start item) must lie within that horizontal distance of the vehicle.
  "Mission rejected: first waypoint too far away: 16000.3 km > 900 m".
* Geofence (enabled and present): every waypoint of the mission must be inside it.
  "Mission rejected: waypoint 3 outside geofence: polygon (items 0-3), 12.3 m outside".

A refusal is a COMMAND_ACK DENIED plus that STATUSTEXT (MAV_SEVERITY_CRITICAL); nothing
changes (mode, mission, arming).  A waypoint below home (z < 0) only draws "Warning:
waypoint 3 below home", as PX4 does by default: the vehicle would then meet the ground.

**The ground** is z = 0 (home's altitude, flat: the local frame of :mod:`sim.local_frame`);
no flight model goes below it (the state is clamped after every step).  While armed, ground
contact is judged with the velocity just before it:

* arriving at z = 0 descending faster than SIM_CRASH_VZ, or moving horizontally faster
  than SIM_CRASH_VXY (flown into the ground), or on the ground moving horizontally faster
  than SIM_CRASH_VXY (dragged along it), is a **crash**: the vehicle stops where it hit,
  disarms, stops the mission, sends "Crash detected: ..." (MAV_SEVERITY_EMERGENCY), records
  ``(t, "crash")`` in ``failsafes`` and sets the crashed flag of the onboard log from then on;
  arming is refused ever after ("Arming denied: crashed");
* otherwise it is a touchdown ("Landing detected"): the vehicle stays on the ground (z = 0).
  NAV_LAND / RTL descend at MPC_LAND_SPEED (0.7 m/s), well inside the limit.

**Geofence**: the fence is the stored fence items (:mod:`sim.geofence`; polygons and circles,
inclusion and exclusion) plus FENCE_ALT_MAX / FENCE_ALT_MIN (metres above home, 0 = none);
FENCE_ENABLE 1 enforces it.  It is checked after every flight step (so at least on the
onboard log's 50 Hz grid) while the vehicle is armed and airborne (z > 5 cm); the floor only
once the vehicle has been above it since arming.  A **breach** is the step at which the
vehicle goes from inside to outside: STATUSTEXT "Geofence breached: polygon (items 0-3),
0.4 m outside" (MAV_SEVERITY_CRITICAL), FENCE_STATUS at once (and at 1 Hz with the heartbeat
while a fence is present), ``(t, "geofence")`` in ``failsafes``, the log's fence flag while
outside, and the FENCE_ACTION: 0 = nothing more; 4 = **brake to a stop and hold there** (the
convention's brake mode, PX4 AUTO.LOITER / ArduPilot BRAKE, log mode code 4; the stop point
is outside by the braking distance -- the vehicle does not fly back in) until the next mode
change.  Going back inside re-arms the breach detection (a new or changed fence does not:
a vehicle already outside is not breached again).  SYS_STATUS reports the geofence
present (a fence stored or an altitude limit set), enabled (FENCE_ENABLE) and healthy (no
invalid fence item, not outside).
"""

from __future__ import annotations

import math

import numpy as np

from .geofence import BREACH_MINALT, Fence, fence_from_items, format_distance
from .kinematics import GOTO

__all__ = ["SafetyMixin", "AIRBORNE_M"]

AIRBORNE_M = 0.05  # above this height (m) an armed vehicle is airborne for the geofence


class SafetyMixin:
    """Mission feasibility, ground contact and the geofence of :class:`sim.vehicle.Vehicle` (module docstring)."""

    def _init_safety(self) -> None:
        self.crashed = False
        self.crash: tuple[float, str] | None = None  # (simulated time, what happened)
        self.fence_items: tuple = ()
        self.fence = Fence()
        self._fence_out = False  # outside the fence at the last check
        self._fence_breaches = 0
        self._fence_last: tuple | None = None  # (simulated time, Breach) of the latest breach
        self._fence_hold = False  # in the brake mode a breach switched to (log mode code 4)
        self._fence_floor = False  # the floor is enforced (the vehicle has been above it since arming)
        self._fence_clear: tuple | None = None  # ((x, y), clearance m): inside the zones until moved that far
        self._statustext_id = 0
        self._rebuild_fence()

    # ------------------------------------------------------------------ geofence state
    def store_fence(self, items) -> None:
        """The mission server stored (or cleared: ``()``) the fence items (mission_type 1)."""
        self.fence_items = tuple(items)
        self._rebuild_fence()

    def _rebuild_fence(self) -> None:
        p = self.params
        self.fence = fence_from_items(self.fence_items, self.frame.to_local,
                                      p["FENCE_ALT_MAX"] if p["FENCE_ALT_MAX"] > 0 else None,
                                      p["FENCE_ALT_MIN"] if p["FENCE_ALT_MIN"] > 0 else None)
        self._fence_clear = None

    @property
    def fence_enabled(self) -> bool:
        return self.params["FENCE_ENABLE"] == 1 and self.fence.present

    @property
    def fence_healthy(self) -> bool:
        return not self.fence.errors and not self._fence_out

    def _fence_status(self):
        m = self.m
        t, b = self._fence_last if self._fence_last is not None else (0.0, None)
        mitigation = m.FENCE_MITIGATE_NONE if self.params["FENCE_ACTION"] == 0 else m.FENCE_MITIGATE_UNKNOWN
        return m.MAVLink_fence_status_message(1 if self._fence_out else 0, min(self._fence_breaches, 65535),
                                              b.breach_type if b is not None else m.FENCE_BREACH_NONE,
                                              int(round(t * 1000)) & 0xFFFFFFFF, mitigation)

    # ------------------------------------------------------------------ mission feasibility
    def _mission_refusal(self, first_seq: int) -> str | None:
        """Why the stored mission may not start at ``first_seq`` (module docstring), or None."""
        gotos = [a for a in self.route.actions if a.kind == GOTO and a.pos_m is not None]
        first = next((a for a in gotos if a.seq >= first_seq), None)
        limit = self.params["MIS_DIST_1WP"]
        if limit > 0 and first is not None:
            d = math.hypot(first.pos_m[0] - self.flight.pos_m[0], first.pos_m[1] - self.flight.pos_m[1])
            if d > limit:
                return f"Mission rejected: first waypoint too far away: {format_distance(d)} > {limit:g} m"
        if self.fence_enabled and gotos:
            pos = np.array([a.pos_m for a in gotos], dtype=float)
            floor = np.array([not (a.land or a.approach) for a in gotos])
            bad = self.fence.violations(pos)
            for a, b, f in zip(gotos, bad, floor):
                if b is not None and (f or b.breach_type != BREACH_MINALT):  # a landing may go below the floor
                    return f"Mission rejected: waypoint {a.seq} outside geofence: {b.text}"
        return None

    def _mission_warnings(self, out: list) -> None:
        below = sorted({a.seq for a in self.route.actions if a.kind == GOTO and a.pos_m is not None and a.pos_m[2] < 0})
        if below:
            self._status(out, self.m.MAV_SEVERITY_WARNING, f"Warning: waypoint {below[0]} below home")

    def _refuse_start(self, first_seq: int, extra: list) -> bool:
        """True (and the STATUSTEXT in ``extra``) if the mission may not start at ``first_seq``."""
        why = self._mission_refusal(first_seq)
        if why is None:
            self._mission_warnings(extra)
            return False
        self._status(extra, self.m.MAV_SEVERITY_CRITICAL, why)
        return True

    # ------------------------------------------------------------------ the ground
    def _ground_contact(self, prev, fl, out: list):
        """``fl`` clamped to the ground (z >= 0), after judging any contact while armed (module docstring)."""
        touch = getattr(fl, "touchdown_mps", None)  # a contact inside the step (the offboard controller)
        if touch is not None:
            fl = _replace(fl, touchdown_mps=None)
        z = fl.pos_m[2]
        if z > 0.0 and touch is None:
            return fl
        raw = fl
        if z < 0.0 or (z == 0.0 and fl.vel_mps[2] < 0.0):
            fl = _clamped(fl)
        if not self.armed or self.crashed:
            return fl
        p0, v0 = prev.pos_m, prev.vel_mps
        v_xy = max(math.hypot(v0[0], v0[1]), math.hypot(raw.vel_mps[0], raw.vel_mps[1]))
        lim_z, lim_xy = self.params["SIM_CRASH_VZ"], self.params["SIM_CRASH_VXY"]
        if p0[2] > 0.0:  # arriving at the ground in this step
            dt = fl.t_s - prev.t_s
            frac = p0[2] / (p0[2] - z) if z < 0.0 else 1.0
            t_c = prev.t_s + frac * dt
            xy = (p0[0] + frac * (raw.pos_m[0] - p0[0]), p0[1] + frac * (raw.pos_m[1] - p0[1]))
            v_down = max(-v0[2], (p0[2] - z) / dt if dt > 0 else 0.0, touch or 0.0, 0.0)
            if v_down > lim_z:
                return self._crash(fl, t_c, xy, f"Crash detected: hit the ground descending at {v_down:.1f} m/s "
                                   f"(limit {lim_z:g})", out)
            if v_xy > lim_xy:
                return self._crash(fl, t_c, xy, f"Crash detected: flew into the ground at {v_xy:.1f} m/s "
                                   f"(limit {lim_xy:g})", out)
            self._status(out, self.m.MAV_SEVERITY_INFO, f"Landing detected ({v_down:.1f} m/s down)")
            return fl
        if v_xy > lim_xy:
            return self._crash(fl, fl.t_s, (p0[0], p0[1]), f"Crash detected: dragged along the ground at {v_xy:.1f} "
                               f"m/s (limit {lim_xy:g})", out)
        return fl

    def _crash(self, fl, t_s: float, xy, text: str, out: list):
        """The vehicle crashed at ``t_s`` at ``xy`` (on the ground): stop there, disarm, stop the mission."""
        self.crashed, self.crash = True, (t_s, text)
        self.armed, self.started, self.start_at = False, False, None
        self.failsafes.append((t_s, "crash"))
        self._status(out, self.m.MAV_SEVERITY_EMERGENCY, f"{text} at t={t_s:.2f} s")
        out.append(self._heartbeat())
        rest = {"pos_m": (float(xy[0]), float(xy[1]), 0.0), "vel_mps": (0.0, 0.0, 0.0), "active": False}
        if hasattr(fl, "acc_mps2"):
            rest.update(acc_mps2=(0.0, 0.0, 0.0), leg=None)
        else:
            rest.update(leg_start_m=None)
        return _replace(fl, **rest)

    # ------------------------------------------------------------------ geofence checks
    def _check_fence(self, t: float, out: list) -> None:
        """After a flight step at ``t``: detect a breach and act on it (module docstring)."""
        z = self.flight.pos_m[2]
        if not (self.armed and self.fence_enabled and z > AIRBORNE_M):
            self._fence_out = False
            return
        fence, pos = self.fence, self.flight.pos_m
        if fence.alt_min_m is not None and z >= fence.alt_min_m:
            self._fence_floor = True
        alt_ok = (fence.alt_max_m is None or z <= fence.alt_max_m) and \
            (fence.alt_min_m is None or not self._fence_floor or z >= fence.alt_min_m)
        if alt_ok and self._fence_clear is not None:  # still well inside the zones: nothing to compute
            (x0, y0), clear = self._fence_clear
            if math.hypot(pos[0] - x0, pos[1] - y0) < clear:
                self._fence_out = False
                return
        b = fence.breach(pos, check_alt_min=self._fence_floor)
        if b is None:
            self._fence_out = False
            self._fence_clear = ((float(pos[0]), float(pos[1])), fence.clearance_m(pos[:2]))
            return
        self._fence_clear = None
        if self._fence_out:
            return
        self._fence_out = True
        self._fence_breaches += 1
        self._fence_last = (t, b)
        self.failsafes.append((t, "geofence"))
        self._status(out, self.m.MAV_SEVERITY_CRITICAL, f"Geofence breached: {b.text} at t={t:.2f} s")
        if self.params["FENCE_ACTION"] == 4:
            brake = self.conv.by_name(self.conv.brake)
            if self.mode != brake or not self._fence_hold:
                self.mode = brake
                self._fence_hold, self._failsafe_hold = True, False
                self.start_at = None
                self._status(out, self.m.MAV_SEVERITY_CRITICAL, "Geofence action: hold")
                out.append(self._heartbeat())
        out.append(self._fence_status())


def _clamped(fl):
    """``fl`` on the ground: z = 0, no downward velocity (or acceleration, for the multirotor)."""
    p, v = fl.pos_m, fl.vel_mps
    changes = {"pos_m": (p[0], p[1], max(p[2], 0.0)), "vel_mps": (v[0], v[1], max(v[2], 0.0))}
    acc = getattr(fl, "acc_mps2", None)
    if acc is not None:
        changes["acc_mps2"] = (acc[0], acc[1], max(acc[2], 0.0))
    return _replace(fl, **changes)


def _replace(fl, **changes):
    from .kinematics import fast_replace

    return fast_replace(fl, **changes)
