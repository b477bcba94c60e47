"""Multirotor flight dynamics the way a real autopilot produces them: pure functions, no clock, no I/O.

Positions are local ENU metres relative to home (``z`` up = altitude above home), speeds
m/s, accelerations m/s^2, jerks m/s^3, times seconds of simulated time.  Three pieces:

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
LOITER_TIME), at a landing and before a zero-length leg.
DO_CHANGE_SPEED sets the cruise speed of the following legs (clamped to MPC_XY_VEL_MAX).

**Offboard / guided position controller** (:func:`offboard_step`, PX4 OFFBOARD /
ArduPilot GUIDED).  PX4's cascaded controller without the integrator::

    v_sp  = v_ff + MPC_XY_P (p_sp - p)          (horizontal saturation at MPC_XY_VEL_MAX,
                                                 the position correction has priority,
                                                 as PX4's ControlMath::constrainXY)
    a_cmd = a_ff + MPC_XY_VEL_P_ACC (v_sp - v)  (saturated at MPC_ACC_HOR_MAX)

vertically the same with MPC_Z_P, MPC_Z_VEL_P_ACC, MPC_Z_VEL_MAX_UP/DN and
MPC_ACC_UP_MAX/DOWN_MAX.  Any subset of position/velocity/acceleration may be given per
axis (an ignored component is NaN in :class:`Setpoint`): with a position the velocity is
feed-forward; velocity alone is tracked; acceleration alone is applied.  The actual
acceleration follows ``a_cmd`` with the jerk limit MPC_JERK_MAX (horizontal: Euclidean),
piecewise-constant jerk over sub-steps of at most :data:`SUBSTEP_S`, integrated exactly.
The vehicle never goes below the ground (z >= 0).

**Hold** (:func:`hold_step`): brake to rest under MPC_ACC_HOR / MPC_JERK_AUTO (one ruckig
velocity-interface trajectory) and stay exactly where it stopped (AUTO.LOITER, failsafe).

The ideal point mass of :mod:`sim.kinematics` stays the model for reproducing the paper;
:func:`ideal_offboard_step` is its offboard counterpart (the point is exactly where the
setpoint's own kinematics put it).

Parameters (:class:`MultirotorParams`, names as PX4 names them; PX4 v1.14 defaults unless
noted; ArduPilot Copter equivalents):

=================  ==========  ============================  =========================
PX4 name           default     meaning                       ArduPilot
=================  ==========  ============================  =========================
MPC_XY_VEL_MAX     12 m/s      horizontal speed limit        WPNAV_SPEED (GUIDED's limit too)
MPC_XY_CRUISE      5 m/s       mission cruise speed          WPNAV_SPEED (10 m/s)
MPC_ACC_HOR        3 m/s^2     mission (auto) acceleration   WPNAV_ACCEL (2.5 m/s^2)
MPC_ACC_HOR_MAX    5 m/s^2     offboard acceleration limit   PSC_ACCEL_XY / ANGLE_MAX
MPC_JERK_AUTO      4 m/s^3     mission jerk                  WPNAV_JERK (1 m/s^3)
MPC_JERK_MAX       8 m/s^3     offboard jerk limit           PSC_JERK_XY (5 m/s^3)
MPC_XY_TRAJ_P      0.5         share of MPC_ACC_HOR in turns (S-curve corner radius)
NAV_ACC_RAD        10 m (PX4)  acceptance radius             WPNAV_RADIUS (2 m)
MPC_XY_P           0.95 1/s    position gain                 PSC_POSXY_P (1.0)
MPC_XY_VEL_P_ACC   1.8 1/s     velocity gain                 PSC_VELXY_P (2.0)
MPC_Z_P            1.0 1/s     vertical position gain        PSC_POSZ_P (1.0)
MPC_Z_VEL_P_ACC    4.0 1/s     vertical velocity gain        PSC_VELZ_P (5.0)
MPC_Z_VEL_MAX_UP   3 m/s       climb limit (offboard)        PILOT_SPEED_UP (2.5)
MPC_Z_VEL_MAX_DN   1 m/s       descent limit (offboard)      PILOT_SPEED_DN
MPC_Z_V_AUTO_UP    3 m/s       mission climb speed           WPNAV_SPEED_UP (2.5)
MPC_Z_V_AUTO_DN    1.5 m/s     mission descent speed         WPNAV_SPEED_DN (1.5)
MPC_ACC_UP_MAX     4 m/s^2     upward acceleration           WPNAV_ACCEL_Z (1)
MPC_ACC_DOWN_MAX   3 m/s^2     downward acceleration         WPNAV_ACCEL_Z
=================  ==========  ============================  =========================

(Sources: PX4-Autopilot v1.14 ``mc_pos_control_params.c`` / ``multicopter_*_params.c``,
FlightTaskAutoLineSmoothVel, TrajMath.hpp; ArduPilot Copter 4.x parameter list.)  This
emulator's own defaults differ for two of them (``sim/params.py``): MPC_XY_VEL_MAX 20 m/s
and NAV_ACC_RAD 2 m, as before the multirotor existed; MPC_ACC_HOR_MAX = 0 there means
"no limit" for the ideal model and PX4's 5 m/s^2 on the multirotor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from dataclasses import replace as _dc_replace

from ruckig import ControlInterface, InputParameter, Result, Ruckig, Synchronization, Trajectory

from .kinematics import GOTO, SPEED, FlightState, Reached, Route, fast_replace

__all__ = ["MultirotorParams", "RotorState", "Setpoint", "mission_step", "hold_step", "offboard_step",
           "ideal_offboard_step", "corner_speed", "turn_speed", "max_speed_over_distance", "SUBSTEP_S",
           "PX4_ACC_HOR_MAX_DEFAULT"]

SUBSTEP_S = 0.005  # offboard controller: longest sub-step (piecewise-constant jerk)
PX4_ACC_HOR_MAX_DEFAULT = 5.0  # PX4 v1.14 MPC_ACC_HOR_MAX; used when the parameter is 0 (ideal-model "no limit")
LOOKAHEAD_WAYPOINTS = 50  # mission navigator: corner speeds are planned over this many waypoints ahead
_AXIS_FLOOR = 0.01  # least share of a Euclidean limit an axis keeps (a leg along one axis)
_EPS = 1e-9
_NAN = float("nan")


def replace(obj, **changes):
    """``dataclasses.replace``; :class:`RotorState` and ``FlightState`` (plain frozen data) are copied without __init__."""
    if type(obj) is RotorState or type(obj) is FlightState:
        return fast_replace(obj, **changes)
    return _dc_replace(obj, **changes)


@dataclass(frozen=True)
class MultirotorParams:
    """The limits and gains of the model (module docstring); build from vehicle parameters with :meth:`from_params`."""

    xy_vel_max_mps: float = 12.0
    xy_cruise_mps: float = 5.0
    acc_hor_mps2: float = 3.0
    acc_hor_max_mps2: float = 5.0
    jerk_auto_mps3: float = 4.0
    jerk_max_mps3: float = 8.0
    xy_traj_p: float = 0.5
    acc_rad_m: float = 2.0
    xy_p: float = 0.95
    xy_vel_p_acc: float = 1.8
    z_p: float = 1.0
    z_vel_p_acc: float = 4.0
    z_vel_max_up_mps: float = 3.0
    z_vel_max_dn_mps: float = 1.0
    z_v_auto_up_mps: float = 3.0
    z_v_auto_dn_mps: float = 1.5
    acc_up_max_mps2: float = 4.0
    acc_down_max_mps2: float = 3.0

    @classmethod
    def from_params(cls, p) -> "MultirotorParams":
        """From a name -> value mapping (``sim.params.ParamServer``); MPC_ACC_HOR_MAX 0 means PX4's default."""
        acc_max = p["MPC_ACC_HOR_MAX"]
        return cls(p["MPC_XY_VEL_MAX"], p["MPC_XY_CRUISE"], p["MPC_ACC_HOR"],
                   acc_max if acc_max > 0 else PX4_ACC_HOR_MAX_DEFAULT, p["MPC_JERK_AUTO"], p["MPC_JERK_MAX"],
                   p["MPC_XY_TRAJ_P"], p["NAV_ACC_RAD"], p["MPC_XY_P"], p["MPC_XY_VEL_P_ACC"], p["MPC_Z_P"],
                   p["MPC_Z_VEL_P_ACC"], p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"], p["MPC_Z_V_AUTO_UP"],
                   p["MPC_Z_V_AUTO_DN"], p["MPC_ACC_UP_MAX"], p["MPC_ACC_DOWN_MAX"])

    def cruise(self, speed_mps: float | None) -> float:
        """The commanded mission speed (None: MPC_XY_CRUISE), clamped to [0, MPC_XY_VEL_MAX]."""
        v = self.xy_cruise_mps if speed_mps is None else speed_mps
        return float(min(max(v, 0.0), self.xy_vel_max_mps))


def _eval1(traj: Trajectory | None, tau: float):
    """A 1-dof ruckig trajectory at ``tau`` (clamped to [0, duration]); (p, v, a)."""
    if traj is None:
        return 0.0, 0.0, 0.0
    p, v, a = traj.at_time(min(max(tau, 0.0), traj.duration))
    return p[0], v[0], a[0]


@dataclass(frozen=True)
class _Leg:
    """One motion: a mission leg in its own frame, or a brake to rest (``brake=True``, one 3-dof trajectory).

    A mission leg is three 1-dof ruckig trajectories from ``t0_s``: ``along`` the
    horizontal line from the start towards the waypoint (unit vector ``u``), ``cross`` the
    offset across it (unit ``n``, brought back to 0) and ``vert`` (altitude).  ``t_end_s``:
    when the leg is flown (fly-through: the along-track trajectory reaches the waypoint's
    plane; stop: everything at rest on the waypoint).
    """

    t0_s: float
    t_end_s: float
    target_m: tuple
    stop: bool
    origin_m: tuple = (0.0, 0.0)
    u: tuple = (1.0, 0.0)
    along: Trajectory | None = None
    cross: Trajectory | None = None
    vert: Trajectory | None = None
    brake_traj: Trajectory | None = None

    @property
    def brake(self) -> bool:
        return self.brake_traj is not None

    def at(self, t_s: float):
        tau = t_s - self.t0_s
        if self.brake_traj is not None:
            p, v, a = self.brake_traj.at_time(min(max(tau, 0.0), self.brake_traj.duration))
            return tuple(p), tuple(v), tuple(a)
        s, vs, as_ = _eval1(self.along, tau)
        c, vc, ac = _eval1(self.cross, tau)
        z, vz, az = _eval1(self.vert, tau)
        ux, uy = self.u
        nx, ny = -uy, ux
        x0, y0 = self.origin_m
        return ((x0 + s * ux + c * nx, y0 + s * uy + c * ny, z), (vs * ux + vc * nx, vs * uy + vc * ny, vz),
                (as_ * ux + ac * nx, as_ * uy + ac * ny, az))


@dataclass(frozen=True)
class RotorState:
    """The multirotor's state: kinematics plus the mission navigator's progress.

    ``pos_m``/``vel_mps``/``acc_mps2``: ENU (3,) tuples.  ``active``/``index``/``speed_mps``/
    ``hold_left_s``/``finished`` mean what they mean in :class:`sim.kinematics.FlightState`
    (same names, so the vehicle treats both models alike); ``leg`` is the trajectory being
    flown (a mission leg or a brake).
    """

    t_s: float
    pos_m: tuple
    vel_mps: tuple = (0.0, 0.0, 0.0)
    acc_mps2: tuple = (0.0, 0.0, 0.0)
    active: bool = False
    index: int = 0
    speed_mps: float | None = None
    hold_left_s: float | None = None
    finished: bool = False
    leg: _Leg | None = None

    @classmethod
    def from_flight(cls, fl) -> "RotorState":
        """A multirotor at the position and velocity of another model's state (zero acceleration)."""
        return cls(fl.t_s, tuple(float(c) for c in fl.pos_m), tuple(float(c) for c in fl.vel_mps), (0.0, 0.0, 0.0),
                   False, fl.index, fl.speed_mps, None, fl.finished)

    def start(self, route: Route, index: int = 0) -> "RotorState":
        """Begin executing ``route`` at action ``index`` (MISSION_START / mode AUTO): the leg is planned on the next step."""
        index = max(0, min(index, len(route.actions)))
        return replace(self, active=index < len(route.actions), index=index, hold_left_s=None,
                       finished=index >= len(route.actions), leg=None)

    def pause(self) -> "RotorState":
        """Stop executing the mission (the next :func:`hold_step` brakes)."""
        return replace(self, active=False)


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


def _unit2(dx: float, dy: float):
    n = math.hypot(dx, dy)
    return (dx / n, dy / n) if n > _EPS else (0.0, 0.0)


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


# ------------------------------------------------------------------------------------ ruckig
_OTG1 = Ruckig(1)
_OTG3 = Ruckig(3)


def _calculate(inp: InputParameter) -> Trajectory | None:
    traj = Trajectory(inp.degrees_of_freedom)
    otg = _OTG1 if inp.degrees_of_freedom == 1 else _OTG3
    try:
        res = otg.calculate(inp, traj)
    except RuntimeError:
        return None
    return traj if res in (Result.Working, Result.Finished) else None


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


def _plan_leg(t_s: float, p, v, a, target, end_speed: float, cruise: float, params: MultirotorParams) -> _Leg:
    """One mission leg from (p, v, a) to ``target``, arriving at ``end_speed`` along the leg (0: a stop)."""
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
    vert = _traj1(p[2], v[2], a[2], target[2], 0.0, params.z_v_auto_up_mps, -params.z_v_auto_dn_mps,
                  params.acc_up_max_mps2, -params.acc_down_max_mps2, params.jerk_auto_mps3)
    dur = along.duration if not stop else max(along.duration, cross.duration, vert.duration)
    return _Leg(t_s, t_s + dur, tuple(float(c) for c in target), stop, (p[0], p[1]), u, along, cross, vert)


def _limits(inp: InputParameter, shares, v_xy: float, a_xy: float, j_xy: float, params: MultirotorParams):
    """3-dof auto limits: horizontal Euclidean limits split by ``shares``, vertical its own."""
    inp.max_velocity = [v_xy * shares[0], v_xy * shares[1], params.z_v_auto_up_mps]
    inp.min_velocity = [-v_xy * shares[0], -v_xy * shares[1], -params.z_v_auto_dn_mps]
    inp.max_acceleration = [a_xy * shares[0], a_xy * shares[1], params.acc_up_max_mps2]
    inp.min_acceleration = [-a_xy * shares[0], -a_xy * shares[1], -params.acc_down_max_mps2]
    inp.max_jerk = [j_xy * shares[0], j_xy * shares[1], params.jerk_auto_mps3]


def _plan_brake(t_s: float, p, v, a, params: MultirotorParams) -> _Leg:
    """Brake to rest from (p, v, a) under the auto limits (ruckig velocity interface)."""
    w = _unit2(v[0], v[1])
    if w == (0.0, 0.0):
        w = _unit2(a[0], a[1])
    # direction cosines of the motion (a straight-line brake); an idle axis keeps 1 %
    shares = (max(abs(w[0]), _AXIS_FLOOR), max(abs(w[1]), _AXIS_FLOOR)) if w != (0.0, 0.0) else (0.7071, 0.7071)
    inp = InputParameter(3)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position, inp.current_velocity, inp.current_acceleration = list(p), list(v), list(a)
    inp.target_position, inp.target_velocity, inp.target_acceleration = list(p), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    vmax = max(params.xy_vel_max_mps, math.hypot(v[0], v[1]))
    _limits(inp, shares, vmax, params.acc_hor_mps2, params.jerk_auto_mps3, params)
    inp.synchronization = Synchronization.Phase
    traj = _calculate(inp)
    if traj is None:
        inp.synchronization = Synchronization.Time
        traj = _calculate(inp)
    if traj is None:
        raise RuntimeError(f"ruckig found no braking trajectory from v = {v}")
    end_p, _, _ = traj.at_time(traj.duration)
    return _Leg(t_s, t_s + traj.duration, tuple(end_p), True, brake_traj=traj)


def _at_rest(state: RotorState) -> bool:
    return not any(state.vel_mps) and not any(state.acc_mps2)


def _ground(p, v, a):
    if p[2] >= 0.0:
        return p, v, a
    return (p[0], p[1], 0.0), (v[0], v[1], max(v[2], 0.0)), (a[0], a[1], max(a[2], 0.0))


# ------------------------------------------------------------------------------------ hold
def hold_step(state: RotorState, dt_s: float, params: MultirotorParams) -> RotorState:
    """Advance ``dt_s`` in hold: brake to rest (once), then stay exactly where the vehicle stopped."""
    if dt_s < 0:
        raise ValueError(f"dt_s: got {dt_s}; allowed: >= 0")
    t_end = state.t_s + dt_s
    leg = state.leg
    if leg is None or not leg.brake:
        if _at_rest(state):
            return replace(state, t_s=t_end, leg=None)
        leg = _plan_brake(state.t_s, state.pos_m, state.vel_mps, state.acc_mps2, params)
    if t_end >= leg.t_end_s:
        return replace(state, t_s=t_end, pos_m=leg.target_m, vel_mps=(0.0, 0.0, 0.0), acc_mps2=(0.0, 0.0, 0.0), leg=None)
    p, v, a = _ground(*leg.at(t_end))
    return replace(state, t_s=t_end, pos_m=p, vel_mps=v, acc_mps2=a, leg=leg)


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
    return act.hold_s > 0 or act.land or nxt is None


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
    return _plan_leg(state.t_s, state.pos_m, state.vel_mps, state.acc_mps2, act.pos_m, end_speed, cruise, params)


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


# ------------------------------------------------------------------------------------ offboard
@dataclass(frozen=True)
class Setpoint:
    """One position/velocity/acceleration target (ENU), NaN in the components to ignore.

    ``t_s``: when it arrived (simulated time).  ``extrapolate``: between messages, advance
    the target with its own velocity and acceleration (ArduPilot GUIDED's
    ``input_pos_vel_accel``); otherwise it is held unchanged until the next one (PX4).
    """

    t_s: float
    pos_m: tuple = (_NAN, _NAN, _NAN)
    vel_mps: tuple = (_NAN, _NAN, _NAN)
    acc_mps2: tuple = (_NAN, _NAN, _NAN)
    extrapolate: bool = False

    @property
    def has_position(self) -> bool:
        return any(math.isfinite(c) for c in self.pos_m)

    @property
    def has_velocity(self) -> bool:
        return any(math.isfinite(c) for c in self.vel_mps)

    def at(self, t_s: float):
        """(pos, vel, acc) targets at ``t_s`` (3-tuples, NaN = not controlled)."""
        if not self.extrapolate:
            return self.pos_m, self.vel_mps, self.acc_mps2
        tau = max(t_s - self.t_s, 0.0)
        p, v, a = list(self.pos_m), list(self.vel_mps), self.acc_mps2
        for i in range(3):
            ai = a[i] if math.isfinite(a[i]) else 0.0
            if math.isfinite(v[i]):
                if math.isfinite(p[i]):
                    p[i] += v[i] * tau + 0.5 * ai * tau * tau
                v[i] += ai * tau
        return tuple(p), tuple(v), a


def _constrain_xy(v0x, v0y, v1x, v1y, vmax):
    """PX4 ControlMath::constrainXY: |v0 + v1| <= vmax, v0 (the position correction) first."""
    sx, sy = v0x + v1x, v0y + v1y
    if math.hypot(sx, sy) <= vmax:
        return sx, sy
    n0 = math.hypot(v0x, v0y)
    if n0 >= vmax:
        return v0x * vmax / n0, v0y * vmax / n0
    # |v0 + s v1| = vmax, s in [0, 1]
    a = v1x * v1x + v1y * v1y
    b = 2.0 * (v0x * v1x + v0y * v1y)
    c = n0 * n0 - vmax * vmax
    s = (-b + math.sqrt(max(b * b - 4.0 * a * c, 0.0))) / (2.0 * a) if a > 0 else 0.0
    return v0x + s * v1x, v0y + s * v1y


def _acc_command(p, v, sp_p, sp_v, sp_a, params: MultirotorParams):
    """a_cmd of the cascaded controller (module docstring) for one instant; returns (ax, ay, az)."""
    vel_loop = []
    vpos, vff = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    for i in range(3):
        gain = params.xy_p if i < 2 else params.z_p
        has_p, has_v = math.isfinite(sp_p[i]), math.isfinite(sp_v[i])
        vel_loop.append(has_p or has_v)
        if has_p:
            vpos[i] = gain * (sp_p[i] - p[i])
        if has_v:
            vff[i] = sp_v[i]
    vmax = params.xy_vel_max_mps
    if vel_loop[0] and vel_loop[1]:
        vx, vy = _constrain_xy(vpos[0], vpos[1], vff[0], vff[1], vmax)
    else:
        vx = min(max(vpos[0] + vff[0], -vmax), vmax)
        vy = min(max(vpos[1] + vff[1], -vmax), vmax)
    vz = min(max(vpos[2] + vff[2], -params.z_vel_max_dn_mps), params.z_vel_max_up_mps)
    vsp = (vx, vy, vz)
    acc = []
    for i in range(3):
        ff = sp_a[i] if math.isfinite(sp_a[i]) else 0.0
        if vel_loop[i]:
            k = params.xy_vel_p_acc if i < 2 else params.z_vel_p_acc
            acc.append(ff + k * (vsp[i] - v[i]))
        else:
            acc.append(ff)
    amax = params.acc_hor_max_mps2
    n = math.hypot(acc[0], acc[1])
    if n > amax:
        acc[0], acc[1] = acc[0] * amax / n, acc[1] * amax / n
    acc[2] = min(max(acc[2], -params.acc_down_max_mps2), params.acc_up_max_mps2)
    return acc


def offboard_step(state: RotorState, dt_s: float, setpoint: Setpoint | None, params: MultirotorParams) -> RotorState:
    """Advance ``dt_s`` under the offboard position controller tracking ``setpoint`` (None: :func:`hold_step`).

    Sub-steps of at most :data:`SUBSTEP_S` (equal lengths ending exactly at ``t + dt``);
    in each, the jerk is constant: ``(a_cmd - a) / h`` limited to MPC_JERK_MAX
    (horizontal Euclidean, vertical separately), and position, velocity and acceleration
    are integrated exactly.
    """
    if dt_s < 0:
        raise ValueError(f"dt_s: got {dt_s}; allowed: >= 0")
    if setpoint is None:
        return hold_step(state, dt_s, params)
    if dt_s == 0:
        return state
    n = max(1, math.ceil(dt_s / SUBSTEP_S - 1e-9))
    h = dt_s / n
    px, py, pz = state.pos_m
    vx, vy, vz = state.vel_mps
    ax, ay, az = state.acc_mps2
    jmax = params.jerk_max_mps3
    t = state.t_s
    for k in range(n):
        sp_p, sp_v, sp_a = setpoint.at(t)
        cx, cy, cz = _acc_command((px, py, pz), (vx, vy, vz), sp_p, sp_v, sp_a, params)
        jx, jy, jz = (cx - ax) / h, (cy - ay) / h, (cz - az) / h
        jn = math.hypot(jx, jy)
        if jn > jmax:
            jx, jy = jx * jmax / jn, jy * jmax / jn
        jz = min(max(jz, -jmax), jmax)
        h2, h3 = h * h / 2.0, h * h * h / 6.0
        px += vx * h + ax * h2 + jx * h3
        py += vy * h + ay * h2 + jy * h3
        pz += vz * h + az * h2 + jz * h3
        vx += ax * h + jx * h2
        vy += ay * h + jy * h2
        vz += az * h + jz * h2
        ax += jx * h
        ay += jy * h
        az += jz * h
        if pz < 0.0:  # never below the ground
            pz, vz, az = 0.0, max(vz, 0.0), max(az, 0.0)
        t = state.t_s + (k + 1) * h
    return replace(state, t_s=state.t_s + dt_s, pos_m=(px, py, pz), vel_mps=(vx, vy, vz), acc_mps2=(ax, ay, az), leg=None)


def ideal_offboard_step(state: FlightState, dt_s: float, setpoint: Setpoint | None) -> FlightState:
    """The ideal point mass in offboard: exactly where the setpoint's kinematics put it (no limits, no lag).

    Per axis: with a position, ``p_sp + v_sp tau + a_sp tau^2 / 2`` (tau = time since the
    setpoint arrived; velocity/acceleration 0 if not given); with a velocity only,
    integrates ``v_sp + a_sp tau``; with an acceleration only, integrates it.  Never below
    the ground.  ``None``: hover (stop at once, as the ideal model does).
    """
    if dt_s < 0:
        raise ValueError(f"dt_s: got {dt_s}; allowed: >= 0")
    t_end = state.t_s + dt_s
    if setpoint is None:
        return replace(state, t_s=t_end, vel_mps=(0.0, 0.0, 0.0))
    t0, t1 = state.t_s - setpoint.t_s, t_end - setpoint.t_s
    p, v = list(state.pos_m), list(state.vel_mps)
    for i in range(3):
        sp, sv, sa = setpoint.pos_m[i], setpoint.vel_mps[i], setpoint.acc_mps2[i]
        sv0 = sv if math.isfinite(sv) else 0.0
        sa0 = sa if math.isfinite(sa) else 0.0
        if math.isfinite(sp):
            p[i] = sp + sv0 * t1 + 0.5 * sa0 * t1 * t1
            v[i] = sv0 + sa0 * t1
        elif math.isfinite(sv):
            p[i] += sv0 * (t1 - t0) + 0.5 * sa0 * (t1 * t1 - t0 * t0)
            v[i] = sv0 + sa0 * t1
        elif math.isfinite(sa):
            p[i] += v[i] * (t1 - t0) + 0.5 * sa0 * (t1 - t0) ** 2
            v[i] += sa0 * (t1 - t0)
        else:
            v[i] = 0.0
    if p[2] < 0.0:
        p[2], v[2] = 0.0, max(v[2], 0.0)
    return replace(state, t_s=t_end, pos_m=tuple(p), vel_mps=tuple(v))
