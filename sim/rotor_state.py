"""The multirotor's parameters, state and trajectory legs, and the hold (brake to rest).

The pieces shared by the mission navigator (:mod:`sim.navigator`) and the offboard
position controller (:mod:`sim.position_control`); :mod:`sim.multirotor` re-exports all
three and documents the model and its parameters.  Pure functions, no clock, no I/O.

:class:`MultirotorParams` holds the limits and gains (PX4 names, table in
:mod:`sim.multirotor`); :class:`RotorState` the kinematics plus the navigator's progress;
``_Leg`` one planned motion (a mission leg as three 1-dof ruckig trajectories in the leg's
frame, or a brake as one 3-dof trajectory); ``_calculate`` runs ruckig offline.

**Hold** (:func:`hold_step`, used by the vehicle in hold modes and failsafes, and by both
controllers when they have nothing to fly): brake to rest under MPC_ACC_HOR / MPC_JERK_AUTO (one ruckig
velocity-interface trajectory) and stay exactly where it stopped (AUTO.LOITER, failsafe).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from dataclasses import replace as _dc_replace

from ruckig import ControlInterface, InputParameter, Result, Ruckig, Synchronization, Trajectory

from .kinematics import FlightState, Route, fast_replace

__all__ = ["MultirotorParams", "RotorState", "hold_step", "replace", "PX4_ACC_HOR_MAX_DEFAULT"]

PX4_ACC_HOR_MAX_DEFAULT = 5.0  # PX4 v1.14 MPC_ACC_HOR_MAX; used when the parameter is 0 (ideal-model "no limit")
_AXIS_FLOOR = 0.01  # least share of a Euclidean limit an axis keeps (a leg along one axis)
_EPS = 1e-9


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
    land_speed_mps: float = 0.7

    @classmethod
    def from_params(cls, p) -> "MultirotorParams":
        """From a name -> value mapping (``sim.params.ParamServer``); MPC_ACC_HOR_MAX 0 means PX4's default."""
        acc_max = p["MPC_ACC_HOR_MAX"]
        return cls(p["MPC_XY_VEL_MAX"], p["MPC_XY_CRUISE"], p["MPC_ACC_HOR"],
                   acc_max if acc_max > 0 else PX4_ACC_HOR_MAX_DEFAULT, p["MPC_JERK_AUTO"], p["MPC_JERK_MAX"],
                   p["MPC_XY_TRAJ_P"], p["NAV_ACC_RAD"], p["MPC_XY_P"], p["MPC_XY_VEL_P_ACC"], p["MPC_Z_P"],
                   p["MPC_Z_VEL_P_ACC"], p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"], p["MPC_Z_V_AUTO_UP"],
                   p["MPC_Z_V_AUTO_DN"], p["MPC_ACC_UP_MAX"], p["MPC_ACC_DOWN_MAX"], p["MPC_LAND_SPEED"])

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
    flown (a mission leg or a brake).  ``touchdown_mps``: set by the offboard controller when
    it met the ground inside its last step (the vehicle reads and clears it).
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
    touchdown_mps: float | None = None  # offboard: descent speed at a ground contact inside the last step
    loop: object = None  # SIM_DYNAMICS 2: the ArduPilot profile's loop state (planner.tracking.LoopState)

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


def _unit2(dx: float, dy: float):
    n = math.hypot(dx, dy)
    return (dx / n, dy / n) if n > _EPS else (0.0, 0.0)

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
