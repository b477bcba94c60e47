"""The multirotor's mission navigator: jerk-limited legs between waypoints (ruckig) and corner speeds.

:func:`mission_step` advances a :class:`sim.rotor_state.RotorState` along a compiled
:class:`sim.kinematics.Route`; each leg is planned once, when it begins (``_leg_for`` ->
``_plan_leg``), with its end speed from the corner-speed rules below (``corner_speed``,
``max_speed_over_distance``, ``turn_speed``).  When not executing it falls back to
:func:`sim.rotor_state.hold_step`.  Parameters: :class:`sim.rotor_state.MultirotorParams`
(table in :mod:`sim.multirotor`).

**Mission navigator** (:func:`mission_step`, PX4 AUTO.MISSION / ArduPilot AUTO).  Each leg
towards a waypoint is planned once, when it begins, from the vehicle's current position,
velocity and acceleration, with ``ruckig`` (time-optimal jerk-limited trajectories;
offline ``Ruckig.calculate``, then ``Trajectory.at_time``, so a step is exact and
deterministic for any step length).  The leg has its own frame: the horizontal line from
the vehicle to the waypoint (unit ``u``) and the normal ``n``.  Three 1-dof trajectories:
*along* ``u`` from (0, v.u, a.u) to (leg length, corner speed, 0), *cross* from
(0, v.n, a.n) to rest on the line, and *vertical* to the waypoint's altitude.  Like
PX4's PositionSmoothing, the Euclidean limits MPC_XY_CRUISE (or the DO_CHANGE_SPEED
speed), MPC_ACC_HOR and MPC_JERK_AUTO are split between the two horizontal axes by the
direction cosines of the motion, so the horizontal velocity, acceleration and jerk
*vectors* stay within them: the cross share is the cross-track fraction of the entry
velocity (the sine of the turn after a fly-through corner) and at least what a
cross-track acceleration already under way needs; the shares ``(1, x) / |(1, x)|`` make a
box inscribed in the circle.  A leg flown from rest, or straight on, is an exact straight
line at the full limits (the idle cross axis keeps 1 %, which can add at most 5e-5 to the
norm).  The vertical axis has its own limits (MPC_Z_V_AUTO_UP/DN,
MPC_ACC_UP_MAX/DOWN_MAX, MPC_JERK_AUTO).  A fly-through waypoint is reached when the
along-track trajectory reaches the plane through it (exact time); any cross-track
residual carries into the next leg.  A stop is reached at rest on it.

Corner speed (PX4 FlightTaskAutoLineSmoothVel, ``computeMaxSpeedInWaypoint``): the speed
at a fly-through waypoint is

    v_c = min( sqrt(MPC_XY_TRAJ_P * MPC_ACC_HOR * R * tan(alpha / 2)),   # the turn
               cruise speed of this leg and of the next,
               the speed from which the vehicle can slow, within the next leg, to
                   the next waypoint's corner speed (0 at a stop),
               the entry velocity inside the next leg's per-axis velocity box )

with ``alpha`` the angle at the waypoint between the two legs (pi = straight on, 0 = a
reversal) and ``R`` the waypoint's acceptance radius (its param2, else NAV_ACC_RAD).
"Stop within the next leg" is PX4 1.14's assumption (its look-ahead ends at the next
waypoint); here it is a backward pass over :data:`LOOKAHEAD_WAYPOINTS` waypoints (the
speed from which the vehicle can slow to the next corner's speed within the next leg), so a
straight line split into many short timed legs is flown at speed where PX4 would crawl.
PX4's geometry is a circular turn of radius ``R tan(alpha / 2)`` tangent to both legs at
``R`` from the waypoint.  Here the vehicle reaches the waypoint's plane at ``v_c`` along
the incoming leg and turns just after it (a swing out of the corner of about
``(v_c sin theta)^2 / (2 a_cross)``, rather than PX4's cut inside the acceptance radius).
The corner speed is finally clamped to what the leg can reach from its entry state (up:
accelerating; down: braking -- arriving a little fast beats looping back).  The vehicle
stops (``v_c = 0``) at the last waypoint, before a hold (NAV_WAYPOINT param1 or
LOITER_TIME), at a landing and before a zero-length leg.  A landing (NAV_LAND, RTL) is an
approach at the current altitude (a stop) and then a vertical descent at most
min(MPC_Z_V_AUTO_DN, MPC_LAND_SPEED) (:mod:`sim.kinematics`, ``Action.approach``).
DO_CHANGE_SPEED sets the cruise speed of the following legs (clamped to MPC_XY_VEL_MAX).
"""

from __future__ import annotations

import math

from ruckig import InputParameter, Trajectory

from .kinematics import GOTO, SPEED, Reached, Route
from .rotor_state import _AXIS_FLOOR, _EPS, MultirotorParams, RotorState, _calculate, _Leg, _unit2, hold_step, replace

__all__ = ["mission_step", "corner_speed", "turn_speed", "max_speed_over_distance", "min_speed_over_distance",
           "LOOKAHEAD_WAYPOINTS"]

LOOKAHEAD_WAYPOINTS = 50  # mission navigator: corner speeds are planned over this many waypoints ahead


# ------------------------------------------------------------------------------------ speed rules
def _speed_change_distance(v0: float, v1: float, acc: float, jerk: float) -> float:
    """Distance to change speed v0 -> v1 along a line with a jerk-limited profile, acceleration 0 at both ends."""
    dv = abs(v1 - v0)
    if dv <= 0.0:
        return 0.0
    t = dv / acc + acc / jerk if dv >= acc * acc / jerk else 2.0 * math.sqrt(dv / jerk)
    return 0.5 * (v0 + v1) * t


def max_speed_over_distance(distance_m: float, v_other_mps: float, acc_mps2: float, jerk_mps3: float,
                            v_cap_mps: float) -> float:
    """The highest speed v <= v_cap with a jerk-limited speed change between v and ``v_other`` within ``distance_m``.

    Both directions (accelerate from ``v_other`` to v, or brake from v to ``v_other``) take
    the same distance, so this is both "how fast can it get" and "how fast may it arrive and
    still stop".  Exact (bisection on the closed-form distance).
    """
    if v_cap_mps <= v_other_mps or _speed_change_distance(v_other_mps, v_cap_mps, acc_mps2, jerk_mps3) <= distance_m:
        return max(v_cap_mps, 0.0)
    lo, hi = v_other_mps, v_cap_mps
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _speed_change_distance(v_other_mps, mid, acc_mps2, jerk_mps3) <= distance_m:
            lo = mid
        else:
            hi = mid
    return lo


def min_speed_over_distance(distance_m: float, v_from_mps: float, acc_mps2: float, jerk_mps3: float) -> float:
    """The lowest speed v >= 0 a jerk-limited brake from ``v_from`` reaches within ``distance_m`` (from a = 0)."""
    if v_from_mps <= 0.0 or _speed_change_distance(v_from_mps, 0.0, acc_mps2, jerk_mps3) <= distance_m:
        return 0.0
    lo, hi = 0.0, v_from_mps
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _speed_change_distance(v_from_mps, mid, acc_mps2, jerk_mps3) <= distance_m:
            hi = mid
        else:
            lo = mid
    return hi


def turn_speed(alpha_rad: float, acc_mps2: float, radius_m: float) -> float:
    """PX4's computeMaxSpeedInWaypoint: sqrt(acc * R * tan(alpha / 2)); alpha = pi (straight on) -> inf."""
    if alpha_rad >= math.pi - 1e-9:
        return math.inf
    return math.sqrt(max(acc_mps2 * radius_m * math.tan(max(alpha_rad, 0.0) / 2.0), 0.0))



def _leg_shares(cross_fraction: float) -> tuple[float, float]:
    """(along, cross) shares of a Euclidean limit in a leg's frame: (1, x) / |(1, x)|, the cross share >= 1 %.

    With no cross-track motion (x = 0) the along-track share is exactly 1: a straight leg
    flies at the full limits (the 1 % of the idle cross axis can only add 5e-5 to the norm).
    """
    x = min(abs(cross_fraction), 1.0)
    n = math.hypot(1.0, x)
    return 1.0 / n, max(x / n, _AXIS_FLOOR)


def corner_speed(p_prev, p_wp, p_next, radius_m: float, v_cur_mps: float, v_next_mps: float,
                 params: MultirotorParams, v_exit_next_mps: float = 0.0) -> float:
    """Speed at the fly-through waypoint ``p_wp`` between legs p_prev -> p_wp -> p_next (module docstring).

    ``v_exit_next_mps``: the speed the vehicle must be down to at ``p_next`` (0: it stops
    there, PX4's conservative assumption).
    """
    u = _unit2(p_wp[0] - p_prev[0], p_wp[1] - p_prev[1])
    un = _unit2(p_next[0] - p_wp[0], p_next[1] - p_wp[1])
    next_len = math.hypot(p_next[0] - p_wp[0], p_next[1] - p_wp[1])
    if next_len <= 1e-6 or un == (0.0, 0.0) or u == (0.0, 0.0):
        return 0.0
    cos_t = u[0] * un[0] + u[1] * un[1]  # turn angle theta between the legs; alpha = pi - theta
    sin_t = abs(u[0] * un[1] - u[1] * un[0])
    alpha = math.pi - math.acos(max(-1.0, min(1.0, cos_t)))  # pi: straight on; 0: reversal
    v = min(turn_speed(alpha, params.xy_traj_p * params.acc_hor_mps2, radius_m), v_cur_mps, v_next_mps)
    c_al, c_cr = _leg_shares(sin_t)
    if sin_t > _EPS:  # the entry velocity must lie inside the next leg's velocity box
        v = min(v, v_next_mps * c_cr / sin_t)
    if cos_t > _EPS:
        v = min(v, v_next_mps * c_al / cos_t)
        v_al = max_speed_over_distance(next_len, min(v_exit_next_mps, v * cos_t), params.acc_hor_mps2 * c_al,
                                       params.jerk_auto_mps3 * c_al, v * cos_t)
        v = min(v, v_al / cos_t)
    return max(v, 0.0)


def _traj1(p0, v0, a0, p1, v1, vmax, vmin, amax, amin, jmax) -> Trajectory:
    """One 1-dof time-optimal trajectory (ruckig) from (p0, v0, a0) to (p1, v1, 0)."""
    inp = InputParameter(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [p0], [v0], [a0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [p1], [v1], [0.0]
    inp.max_velocity, inp.min_velocity = [max(vmax, 1e-6)], [min(vmin, -1e-6)]
    inp.max_acceleration, inp.min_acceleration, inp.max_jerk = [max(amax, 1e-6)], [min(amin, -1e-6)], [max(jmax, 1e-6)]
    traj = _calculate(inp)
    if traj is None and v1 != 0.0:  # cannot arrive at that speed: stop there instead
        inp.target_velocity = [0.0]
        traj = _calculate(inp)
    if traj is None:
        raise RuntimeError(f"ruckig found no trajectory from {(p0, v0, a0)} to {(p1, v1)}")
    return traj


def _plan_leg(t_s: float, p, v, a, target, end_speed: float, cruise: float, params: MultirotorParams,
              land: bool = False) -> _Leg:
    """One mission leg from (p, v, a) to ``target``, arriving at ``end_speed`` along the leg (0: a stop).

    ``land``: a landing leg, descending at most min(MPC_Z_V_AUTO_DN, MPC_LAND_SPEED).
    """
    dx, dy = target[0] - p[0], target[1] - p[1]
    length = math.hypot(dx, dy)
    vxy = math.hypot(v[0], v[1])
    u = _unit2(dx, dy) if length > 1e-9 else (_unit2(v[0], v[1]) if vxy > _EPS else (1.0, 0.0))
    nx, ny = -u[1], u[0]
    v_al, v_cr = v[0] * u[0] + v[1] * u[1], v[0] * nx + v[1] * ny
    a_al, a_cr = a[0] * u[0] + a[1] * u[1], a[0] * nx + a[1] * ny
    c_al, c_cr = _leg_shares(abs(v_cr) / vxy if vxy > _EPS else 0.0)
    need = min(abs(a_cr) / params.acc_hor_mps2, 1.0)  # a cross-track acceleration already under way keeps its share
    if need > c_cr:
        c_cr, c_al = need, math.sqrt(max(1.0 - need * need, _AXIS_FLOOR ** 2))
    acc, jerk = params.acc_hor_mps2 * c_al, params.jerk_auto_mps3 * c_al
    vmax = max(cruise, 1e-3) * c_al
    if end_speed > 0.0:  # arrive at a speed this leg can reach: not above what it can speed up to ...
        end_speed = min(end_speed, vmax, max_speed_over_distance(length, max(v_al, 0.0), acc, jerk, max(vmax, v_al)))
        # ... nor below what it can brake to (better late in the turn than a loop back)
        end_speed = max(end_speed, min(min_speed_over_distance(length, v_al, acc, jerk), vmax))
    stop = end_speed <= 0.0
    along = _traj1(0.0, v_al, a_al, length, end_speed, vmax, -vmax, acc, -acc, jerk)
    vc = max(cruise, 1e-3) * c_cr
    cross = _traj1(0.0, v_cr, a_cr, 0.0, 0.0, vc, -vc, params.acc_hor_mps2 * c_cr, -params.acc_hor_mps2 * c_cr,
                   params.jerk_auto_mps3 * c_cr)
    v_down = min(params.z_v_auto_dn_mps, params.land_speed_mps) if land else params.z_v_auto_dn_mps
    vert = _traj1(p[2], v[2], a[2], target[2], 0.0, params.z_v_auto_up_mps, -v_down,
                  params.acc_up_max_mps2, -params.acc_down_max_mps2, params.jerk_auto_mps3)
    dur = along.duration if not stop else max(along.duration, cross.duration, vert.duration)
    return _Leg(t_s, t_s + dur, tuple(float(c) for c in target), stop, (p[0], p[1]), u, along, cross, vert)


# ------------------------------------------------------------------------------------ mission
def _advance_through_non_goto(state: RotorState, route: Route) -> RotorState:
    i, speed = state.index, state.speed_mps
    while i < len(route.actions) and route.actions[i].kind != GOTO:
        act = route.actions[i]
        if act.kind == SPEED and not (act.speed_mps is not None and act.speed_mps < 0):  # -1 = no change
            speed = act.speed_mps
        i += 1
    done = i >= len(route.actions)
    if i == state.index and speed == state.speed_mps and not done:
        return state
    return replace(state, index=i, speed_mps=speed, active=not done, finished=done or state.finished,
                   hold_left_s=None if i != state.index else state.hold_left_s)


def _next_goto(route: Route, index: int, speed):
    """The goto after action ``index``, its index and the speed in effect on the leg towards it."""
    for i in range(index + 1, len(route.actions)):
        act = route.actions[i]
        if act.kind == GOTO:
            return act, i, speed
        if act.kind == SPEED and not (act.speed_mps is not None and act.speed_mps < 0):
            speed = act.speed_mps
    return None, len(route.actions), speed


def _is_stop(act, nxt) -> bool:
    return act.hold_s > 0 or act.land or act.approach or nxt is None


def _leg_for(state: RotorState, route: Route, params: MultirotorParams) -> _Leg:
    """The trajectory of the current leg; its end speed from a backward pass over the look-ahead (module docstring)."""
    act = route.actions[state.index]
    cruise = params.cruise(state.speed_mps)
    # the chain of waypoints ahead: (position, acceptance radius, cruise speed of the leg towards it, stop there)
    chain = [(tuple(state.pos_m), 0.0, cruise, False)]
    a, i, speed = act, state.index, state.speed_mps
    for _ in range(LOOKAHEAD_WAYPOINTS):
        nxt, j, nspeed = _next_goto(route, i, speed)
        chain.append((a.pos_m, a.radius_m if a.radius_m > 0 else params.acc_rad_m, params.cruise(speed), _is_stop(a, nxt)))
        if _is_stop(a, nxt):
            break
        a, i, speed = nxt, j, nspeed
    v_exit = 0.0  # at the last waypoint of the look-ahead (a stop, or assumed one)
    for k in range(len(chain) - 2, 0, -1):  # waypoint k joins leg k (towards it) and leg k + 1
        if chain[k][3]:
            v_exit = 0.0
            continue
        v_exit = corner_speed(chain[k - 1][0], chain[k][0], chain[k + 1][0], chain[k][1], chain[k][2], chain[k + 1][2],
                              params, v_exit)
    end_speed = 0.0 if chain[1][3] else v_exit
    target = tuple(float(c) for c in act.target(state.pos_m))
    return _plan_leg(state.t_s, state.pos_m, state.vel_mps, state.acc_mps2, target, end_speed, cruise, params,
                     act.land)


def mission_step(state: RotorState, dt_s: float, route: Route,
                 params: MultirotorParams) -> tuple[RotorState, tuple[Reached, ...]]:
    """Advance the mission navigator by ``dt_s``; returns the new state and the waypoints reached (exact times).

    Not executing (``active`` False, e.g. after the last waypoint): :func:`hold_step`.
    """
    if dt_s < 0:
        raise ValueError(f"dt_s: got {dt_s}; allowed: >= 0")
    t_end = state.t_s + dt_s
    events: list[Reached] = []
    st = state
    for _ in range(100_000):  # bounded: each pass completes an action or uses up the step
        st = _advance_through_non_goto(st, route)
        if not st.active:
            return hold_step(st, t_end - st.t_s, params), tuple(events)
        act = route.actions[st.index]
        if st.hold_left_s is not None:  # at rest on the waypoint
            use = min(max(t_end - st.t_s, 0.0), st.hold_left_s)
            st = replace(st, t_s=st.t_s + use)
            if st.hold_left_s - use > 1e-12:
                return replace(st, hold_left_s=st.hold_left_s - use), tuple(events)
            st = replace(st, index=st.index + 1, hold_left_s=None)
            continue
        if params.cruise(st.speed_mps) <= 0.0:  # commanded speed 0: wait here (braking), as the ideal model does
            return hold_step(st, t_end - st.t_s, params), tuple(events)
        leg = st.leg
        if leg is None or leg.brake:
            leg = _leg_for(st, route, params)
            st = replace(st, leg=leg)
        if leg.t_end_s > t_end:
            p, v, a = leg.at(t_end)
            return replace(st, t_s=t_end, pos_m=p, vel_mps=v, acc_mps2=a), tuple(events)
        t_arr = max(leg.t_end_s, st.t_s)
        if not act.approach:
            events.append(Reached(act.seq, t_arr))
        if leg.stop:
            st = replace(st, t_s=t_arr, pos_m=leg.target_m, vel_mps=(0.0, 0.0, 0.0), acc_mps2=(0.0, 0.0, 0.0), leg=None)
        else:
            p, v, a = leg.at(t_arr)
            st = replace(st, t_s=t_arr, pos_m=p, vel_mps=v, acc_mps2=a, leg=None)
        if act.hold_s > 0:
            st = replace(st, hold_left_s=act.hold_s, vel_mps=(0.0, 0.0, 0.0))
        else:
            st = replace(st, index=st.index + 1)
    return st, tuple(events)
