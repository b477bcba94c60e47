"""Point-mass flight model executing a stored mission: a pure ``step(state, dt, route, limits)``.

No clock and no I/O: the caller (the vehicle's loop, or a test in lockstep) owns time
and passes the step length.  Positions are local ENU metres relative to home
(``z`` up, i.e. altitude above home); speeds m/s; times s.

The mission is first compiled into a :class:`Route` (:func:`compile_route`): one
:class:`Action` per mission item, in seq order.  ``step`` then flies it:

* ``goto`` (NAV_WAYPOINT, NAV_TAKEOFF, NAV_LOITER_TIME, NAV_LAND, NAV_RETURN_TO_LAUNCH):
  fly to ``pos_m`` at the current speed, then hold ``hold_s`` seconds.  A landing (NAV_LAND,
  NAV_RETURN_TO_LAUNCH) is two gotos with the item's seq, as PX4 flies it: an *approach*
  to the landing point at the altitude the vehicle has (a stop; no MISSION_ITEM_REACHED),
  then the descent to the ground (z = 0) at most ``Limits.land_speed_mps``;
* ``speed`` (DO_CHANGE_SPEED): set the ground speed used from here on (clamped to the
  speed limit); executed the moment it becomes current, as PX4 and ArduPilot do for a
  DO item that follows the previous NAV item;
* ``skip``: an item this vehicle does not execute (accepted, skipped at run time as
  ArduPilot does).

Two flight models:

* **ideal** (``accel_max_mps2 = 0``): the point moves on the straight segment towards
  the waypoint at exactly the commanded speed and passes *through* the waypoint; the
  time left over in a step after reaching it is spent on the next leg.  The flown track
  is therefore the piecewise-linear path, exact for any step size, and a leg of length
  ``L`` flown at ``L / dt`` takes exactly ``dt``.
* **acceleration-limited** (``accel_max_mps2 > 0``): the commanded velocity points at the
  waypoint with the commanded speed (slowing down to stop at the last waypoint and
  before holds), the actual velocity follows it with ``|dv/dt| <= accel_max``; a waypoint
  counts as reached inside its acceptance radius (for a stop: and slower than
  :data:`STOP_SPEED_MPS`) or once the vehicle has crossed the
  plane through the waypoint perpendicular to its leg (a fly-through waypoint, as fixed
  wing autopilots do; a copter would instead turn back and lose more time).  Sub-steps
  are at most :data:`ACCEL_SUBSTEP_S` long.

Events (:class:`Reached`) carry the exact simulated time of arrival at a waypoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

__all__ = ["Action", "Route", "Limits", "FlightState", "Reached", "compile_route", "step", "ACCEL_SUBSTEP_S",
           "GOTO", "SPEED", "SKIP", "fast_replace"]

GOTO, SPEED, SKIP = "goto", "speed", "skip"
ACCEL_SUBSTEP_S = 0.005
STOP_SPEED_MPS = 0.2  # acceleration-limited model: a stop (hold, land, last waypoint) is reached below this speed
_EPS_M = 1e-9


def fast_replace(obj, **changes):
    """``dataclasses.replace`` without re-running ``__init__`` (for plain frozen state dataclasses on hot paths)."""
    new = object.__new__(type(obj))
    new.__dict__.update(obj.__dict__)
    new.__dict__.update(changes)
    return new


@dataclass(frozen=True)
class Action:
    """One executable mission step (see the module docstring).

    ``seq`` is the mission item's sequence number; ``pos_m`` the ENU target (3,) of a
    goto; ``hold_s`` the hold time after arriving; ``radius_m`` its acceptance radius;
    ``speed_mps`` the new ground speed of a ``speed`` action (``None``: back to cruise).
    ``land`` marks the descent of a landing, ``approach`` the horizontal flight before it
    (to ``pos_m``'s x, y at the current altitude; a stop that reports no arrival).
    """

    kind: str
    seq: int
    pos_m: tuple[float, float, float] | None = None
    hold_s: float = 0.0
    radius_m: float = 0.0
    speed_mps: float | None = None
    land: bool = False
    approach: bool = False

    def target(self, here) -> np.ndarray:
        """Where this goto flies from position ``here``: ``pos_m``, or for an approach its x, y at here's altitude."""
        t = np.array(self.pos_m, dtype=float)
        if self.approach:
            t[2] = float(here[2])
        return t


@dataclass(frozen=True)
class Route:
    """The compiled mission: actions in seq order (``actions[i].seq`` need not equal i)."""

    actions: tuple[Action, ...] = ()

    def index_of_seq(self, seq: int) -> int | None:
        for i, a in enumerate(self.actions):
            if a.seq == seq:
                return i
        return None

    @property
    def last_goto_index(self) -> int | None:
        idx = [i for i, a in enumerate(self.actions) if a.kind == GOTO]
        return idx[-1] if idx else None


@dataclass(frozen=True)
class Limits:
    """Vehicle limits: speed limit, cruise speed (used before any DO_CHANGE_SPEED), acceleration limit (0 = ideal).

    ``land_speed_mps``: the most a landing leg (``Action.land``) may descend; its speed along
    the straight leg is reduced to keep the vertical component within it (inf: no limit).
    """

    speed_max_mps: float = 20.0
    cruise_mps: float = 5.0
    accel_max_mps2: float = 0.0
    land_speed_mps: float = math.inf

    def clamp_speed(self, v: float | None) -> float:
        v = self.cruise_mps if v is None else v
        return float(min(max(v, 0.0), self.speed_max_mps))

    def leg_speed(self, v: float | None, action: "Action", off) -> float:
        """The speed along the leg towards ``action`` (offset ``off`` from here): clamped, and landing-limited."""
        speed = self.clamp_speed(v)
        if action.land and off[2] < 0.0 and math.isfinite(self.land_speed_mps):
            speed = min(speed, self.land_speed_mps * float(np.linalg.norm(off)) / -float(off[2]))
        return speed


@dataclass(frozen=True)
class FlightState:
    """Everything that changes during a flight.  ``active`` is False before start and after the end.

    ``index``: the current action (index into the route); ``speed_mps``: commanded ground
    speed; ``hold_left_s``: time still to hold at the current goto's waypoint (``None`` while
    flying towards it).  ``finished``: the last action has completed.
    """

    t_s: float
    pos_m: tuple[float, float, float]
    vel_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    active: bool = False
    index: int = 0
    speed_mps: float | None = None
    hold_left_s: float | None = None
    finished: bool = False
    leg_start_m: tuple[float, float, float] | None = None

    @property
    def position(self) -> np.ndarray:
        return np.array(self.pos_m)

    @property
    def velocity(self) -> np.ndarray:
        return np.array(self.vel_mps)

    def start(self, route: Route, index: int = 0) -> "FlightState":
        """Begin executing ``route`` at action ``index`` (MISSION_START / mode AUTO)."""
        index = max(0, min(index, len(route.actions)))
        return replace(self, active=index < len(route.actions), index=index, hold_left_s=None,
                       finished=index >= len(route.actions), leg_start_m=self.pos_m)

    def pause(self) -> "FlightState":
        """Stop executing (mode change away from mission): hover where we are."""
        return replace(self, active=False, vel_mps=(0.0, 0.0, 0.0))


@dataclass(frozen=True)
class Reached:
    """The vehicle reached the waypoint of mission item ``seq`` at simulated time ``t_s``."""

    seq: int
    t_s: float


def compile_route(items, home_enu_m=(0.0, 0.0, 0.0), default_radius_m: float = 2.0, skip_seq0: bool = False) -> Route:
    """Mission items -> :class:`Route`.

    ``items`` is a sequence of objects with ``seq, command, param1..param4`` and an ENU
    position ``pos_m`` (x east, y north, z up, metres from home) already converted from the
    item's frame (``None`` for items without a position).  ``skip_seq0``: seq 0 is the home
    position (ArduPilot convention) and is not flown.
    """
    from pymavlink.dialects.v20 import common as m

    out = []
    for it in items:
        cmd = int(it.command)
        if skip_seq0 and it.seq == 0:
            continue
        pos = None if getattr(it, "pos_m", None) is None else tuple(float(c) for c in it.pos_m)
        radius = float(it.param2) if cmd == m.MAV_CMD_NAV_WAYPOINT and _finite(it.param2) and it.param2 > 0 else default_radius_m
        if cmd == m.MAV_CMD_NAV_WAYPOINT and pos is not None:
            hold = float(it.param1) if _finite(it.param1) and it.param1 > 0 else 0.0
            out.append(Action(GOTO, it.seq, pos, hold, radius))
        elif cmd == m.MAV_CMD_NAV_LOITER_TIME and pos is not None:
            out.append(Action(GOTO, it.seq, pos, max(float(it.param1), 0.0) if _finite(it.param1) else 0.0, default_radius_m))
        elif cmd == m.MAV_CMD_NAV_TAKEOFF and pos is not None:
            out.append(Action(GOTO, it.seq, pos, 0.0, default_radius_m))  # climb to (x, y, alt); vertical if x, y = here
        elif (cmd == m.MAV_CMD_NAV_LAND and pos is not None) or cmd == m.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            spot = (pos[0], pos[1], float(home_enu_m[2])) if cmd == m.MAV_CMD_NAV_LAND else \
                tuple(float(c) for c in home_enu_m)
            out.append(Action(GOTO, it.seq, spot, 0.0, default_radius_m, approach=True))
            out.append(Action(GOTO, it.seq, spot, 0.0, default_radius_m, land=True))
        elif cmd == m.MAV_CMD_DO_CHANGE_SPEED and _finite(it.param1) and int(it.param1) in (2, 3):
            out.append(Action(SKIP, it.seq))  # climb/descent speed: the point mass flies straight 3-D legs
        elif cmd == m.MAV_CMD_DO_CHANGE_SPEED:
            v = float(it.param2)
            out.append(Action(SPEED, it.seq, speed_mps=None if (not _finite(v) or v == -2) else (v if v >= 0 else -1.0)))
        else:
            out.append(Action(SKIP, it.seq))
    return Route(tuple(out))


def _finite(x) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def step(state: FlightState, dt_s: float, route: Route, limits: Limits) -> tuple[FlightState, tuple[Reached, ...]]:
    """Advance ``state`` by ``dt_s`` seconds; returns the new state and the waypoints reached on the way."""
    if dt_s < 0:
        raise ValueError(f"dt_s: got {dt_s}; allowed: >= 0")
    if not state.active and not (state.finished and limits.accel_max_mps2 > 0):
        return _coast(state, dt_s, limits), ()
    if limits.accel_max_mps2 > 0:
        events: list[Reached] = []
        left = dt_s
        while left > 1e-12:
            h = min(ACCEL_SUBSTEP_S, left)
            state, ev = _step_accel(state, h, route, limits)
            events += ev
            left -= h
        return state, tuple(events)
    return _step_ideal(state, dt_s, route, limits)


def _coast(state: FlightState, dt_s: float, limits: Limits) -> FlightState:
    """Not executing a mission: hover (brake to zero velocity within the acceleration limit)."""
    v = state.velocity
    if not np.any(v):
        return replace(state, t_s=state.t_s + dt_s)
    if limits.accel_max_mps2 <= 0:
        return replace(state, t_s=state.t_s + dt_s, vel_mps=(0.0, 0.0, 0.0))
    p = state.position
    left = dt_s
    while left > 1e-12 and np.any(v):
        h = min(ACCEL_SUBSTEP_S, left)
        sp = float(np.linalg.norm(v))
        nsp = max(sp - limits.accel_max_mps2 * h, 0.0)
        v_new = v * (nsp / sp)
        p = p + 0.5 * (v + v_new) * h
        v, left = v_new, left - h
    return replace(state, t_s=state.t_s + dt_s, pos_m=tuple(p), vel_mps=tuple(v))


def _advance_through_non_goto(state: FlightState, route: Route, limits: Limits) -> FlightState:
    """Execute speed/skip actions at the current index until a goto (or the end) is current."""
    i, speed = state.index, state.speed_mps
    while i < len(route.actions) and route.actions[i].kind != GOTO:
        a = route.actions[i]
        if a.kind == SPEED and not (a.speed_mps is not None and a.speed_mps < 0):  # -1 = no change
            speed = a.speed_mps
        i += 1
    done = i >= len(route.actions)
    return replace(state, index=i, speed_mps=speed, active=not done, finished=done or state.finished,
                   hold_left_s=None if i != state.index else state.hold_left_s)


def _step_ideal(state: FlightState, dt_s: float, route: Route, limits: Limits):
    events: list[Reached] = []
    t_end = state.t_s + dt_s
    t, p = state.t_s, state.position
    vel = np.zeros(3)
    st = state
    for _ in range(100_000):  # bounded: every pass completes an action or uses up the step
        st = _advance_through_non_goto(st, route, limits)
        if not st.active:
            vel = np.zeros(3)
            break
        a = route.actions[st.index]
        left = t_end - t
        if st.hold_left_s is not None:  # holding at the waypoint
            use = min(max(left, 0.0), st.hold_left_s)
            t += use
            vel = np.zeros(3)
            if st.hold_left_s - use > 1e-12:
                st = replace(st, hold_left_s=st.hold_left_s - use)
                break
            st = replace(st, index=st.index + 1, hold_left_s=None, leg_start_m=tuple(p))
            continue
        target = a.target(p)
        off = target - p
        dist = float(np.linalg.norm(off))
        speed = limits.leg_speed(st.speed_mps, a, off)
        if dist > _EPS_M and speed <= 0:
            vel = np.zeros(3)
            break  # commanded speed 0: wait here (a GCS can change the speed or the mode)
        need = dist / speed if dist > _EPS_M else 0.0
        if need > left:  # the waypoint is beyond this step
            p = p + off * (max(left, 0.0) * speed / dist)
            vel = off / dist * speed
            t = t_end
            break
        p, t = target.copy(), t + need
        if dist > _EPS_M:
            vel = off / dist * speed
        if not a.approach:
            events.append(Reached(a.seq, t))
        if a.hold_s > 0:
            st = replace(st, hold_left_s=a.hold_s)
        else:
            st = replace(st, index=st.index + 1, leg_start_m=tuple(p))
    return replace(st, t_s=t_end, pos_m=tuple(p), vel_mps=tuple(vel)), tuple(events)


def _track(p, v, target, speed, h, limits: Limits, stop: bool):
    """Acceleration-limited velocity tracking towards ``target`` (stopping there if ``stop``)."""
    off = target - p
    dist = float(np.linalg.norm(off))
    if stop:  # arrive with zero speed: v <= sqrt(2 a d)
        speed = min(speed, math.sqrt(2.0 * limits.accel_max_mps2 * dist))
    v_cmd = off / dist * speed if dist > _EPS_M else np.zeros(3)
    dv = v_cmd - v
    ndv = float(np.linalg.norm(dv))
    amax = limits.accel_max_mps2 * h
    v_new = v + (dv if ndv <= amax else dv * (amax / ndv))
    sp = float(np.linalg.norm(v_new))
    if sp > limits.speed_max_mps:
        v_new = v_new * (limits.speed_max_mps / sp)
    return p + 0.5 * (v + v_new) * h, v_new


def _step_accel(state: FlightState, h: float, route: Route, limits: Limits):
    """One sub-step of the acceleration-limited model."""
    state = _advance_through_non_goto(state, route, limits)
    p, v = state.position, state.velocity
    if not state.active:
        if state.finished and state.leg_start_m is not None:  # station-keep at the last waypoint
            p, v = _track(p, v, np.array(state.leg_start_m), limits.speed_max_mps, h, limits, True)
            return replace(state, t_s=state.t_s + h, pos_m=tuple(p), vel_mps=tuple(v)), ()
        return _coast(state, h, limits), ()
    a = route.actions[state.index]
    target = a.target(p)
    speed = limits.leg_speed(state.speed_mps, a, target - p)
    if state.hold_left_s is not None:  # hold position at the waypoint
        p, v = _track(p, v, target, speed, h, limits, True)
        st = replace(state, t_s=state.t_s + h, pos_m=tuple(p), vel_mps=tuple(v))
        hold = state.hold_left_s - h
        if hold > 1e-12:
            return replace(st, hold_left_s=hold), ()
        st = replace(st, index=state.index + 1, hold_left_s=None, leg_start_m=tuple(float(c) for c in target))
        return _finish_if_done(st, route, limits), ()
    stop_here = a.hold_s > 0 or a.land or a.approach or state.index == route.last_goto_index
    p_new, v_new = _track(p, v, target, speed, h, limits, stop_here)
    st = replace(state, t_s=state.t_s + h, pos_m=tuple(p_new), vel_mps=tuple(v_new))
    leg0 = np.array(state.leg_start_m if state.leg_start_m is not None else state.pos_m)
    leg = target - leg0
    crossed = np.linalg.norm(leg) > _EPS_M and float(np.dot(p_new - target, leg)) >= 0.0
    d_new = float(np.linalg.norm(target - p_new))
    if stop_here:  # a stop: inside the acceptance radius and (nearly) at rest
        arrived = d_new <= max(a.radius_m, _EPS_M) and float(np.linalg.norm(v_new)) <= STOP_SPEED_MPS
    else:  # fly-through: inside the acceptance radius, or past the plane through the waypoint
        arrived = d_new <= max(a.radius_m, _EPS_M) or crossed
    if arrived:
        ev = () if a.approach else (Reached(a.seq, st.t_s),)
        if a.hold_s > 0:
            return replace(st, hold_left_s=a.hold_s), ev
        st = replace(st, index=state.index + 1, leg_start_m=tuple(float(c) for c in target))
        return _finish_if_done(st, route, limits), ev
    return st, ()


def _finish_if_done(state: FlightState, route: Route, limits: Limits) -> FlightState:
    return _advance_through_non_goto(state, route, limits)
