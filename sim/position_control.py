"""The multirotor's offboard / guided position controller, the setpoint it tracks, and the ideal counterpart.

:func:`offboard_step` advances a :class:`sim.rotor_state.RotorState` towards a
:class:`Setpoint` (the vehicle's offboard handling, :mod:`sim.vehicle_offboard`, builds the
setpoints); with no setpoint it holds (:func:`sim.rotor_state.hold_step`).
:func:`ideal_offboard_step` is the same for the ideal point mass of :mod:`sim.kinematics`.
Parameters: :class:`sim.rotor_state.MultirotorParams` (table in :mod:`sim.multirotor`).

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
The vehicle never goes below the ground (z >= 0); a contact inside a step is reported in
``RotorState.touchdown_mps`` (the descent speed then), since the state at the step's end
may already have left the ground again.

The ideal point mass of :mod:`sim.kinematics` stays the model for reproducing the paper;
:func:`ideal_offboard_step` is its offboard counterpart (the point is exactly where the
setpoint's own kinematics put it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .kinematics import FlightState
from .rotor_state import MultirotorParams, RotorState, hold_step, replace

__all__ = ["Setpoint", "offboard_step", "ideal_offboard_step", "SUBSTEP_S"]

SUBSTEP_S = 0.005  # offboard controller: longest sub-step (piecewise-constant jerk)
_NAN = float("nan")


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
    touch = None  # descent speed at a ground contact inside this step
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
            touch = max(touch or 0.0, -vz)
            pz, vz, az = 0.0, max(vz, 0.0), max(az, 0.0)
        t = state.t_s + (k + 1) * h
    return replace(state, t_s=state.t_s + dt_s, pos_m=(px, py, pz), vel_mps=(vx, vy, vz), acc_mps2=(ax, ay, az),
                   leg=None, touchdown_mps=touch)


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


def arducopter_offboard_step(state, dt_s: float, setpoint: Setpoint | None, airframe, params):
    """SIM_DYNAMICS 2 (the ArduPilot profile): advance ``dt_s`` tracking ``setpoint`` with ArduCopter's
    horizontal position controller and airframe as :mod:`planner.tracking` models them (the calibrated
    :class:`planner.tracking.Airframe`; :func:`planner.tracking.step` in sub-steps of its 400 Hz), the
    target advanced with its own velocity and acceleration between messages as GUIDED does; vertically the
    multirotor's own controller.  The loop's state rides in ``state.loop``."""
    from dataclasses import replace as _replace

    from planner.tracking import STEP_S, LoopState, step

    if setpoint is None:
        return hold_step(_replace(state, loop=None), dt_s, params)
    if dt_s <= 0:
        return state
    vertical = offboard_step(state, dt_s, setpoint, params)  # z from the PX4-like cascade
    loop = state.loop if state.loop is not None else LoopState.steady(airframe, state.pos_m[:2], state.vel_mps[:2])
    n = max(1, math.ceil(dt_s / STEP_S - 1e-9))
    h = dt_s / n
    t = state.t_s
    for _ in range(n):
        p, v, a = setpoint.at(t)
        pc = tuple(c if math.isfinite(c) else loop.pos[i] for i, c in enumerate(p[:2]))
        vc = tuple(c if math.isfinite(c) else 0.0 for c in v[:2])
        ac = tuple(c if math.isfinite(c) else 0.0 for c in a[:2])
        loop = step(airframe, loop, pc, vc, ac, h)
        t += h
    return _replace(vertical, pos_m=(loop.pos[0], loop.pos[1], vertical.pos_m[2]),
                    vel_mps=(loop.vel[0], loop.vel[1], vertical.vel_mps[2]),
                    acc_mps2=(loop.thrust[0], loop.thrust[1], vertical.acc_mps2[2]), loop=loop)
