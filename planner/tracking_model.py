"""ArduCopter's closed loop in GUIDED (position + velocity + acceleration stream) as the ground station models it.

One loop step of ``h`` (400 Hz, ArduCopter's main loop; see docs/tracking-model.md for the sources in
ArduPilot's code: AC_PosControl, AP_Math/control.cpp, AC_AttitudeControl, mode_guided.cpp, SITL's SIM_Frame):

1. the command (p_c, v_c, a_c) is integrated forward with its own velocity and acceleration between messages;
2. the shaped target (AC_PosControl::input_pos_vel_accel_xy) p_t, v_t, a_t advances by its own acceleration --
   not along the last step's limit vector while that grows the error -- and is pulled to the command by
   v_goal = v_c + sqrtc(p_c - p_t; J/2A, A/2), a_goal = a_c + clip_A(sqrtc(v_goal - v_t; J/A, J)),
   a_t += clip(a_goal - a_t, J h), with J = min(PSC_JERK_XY, 0.5 sqrt(A ATC_ACCEL_P_MAX g));
3. position loop v_tgt = v_t + sqrtc(p_t - p; PSC_POSXY_P, A);
4. velocity PID on the error low-passed at FLTE, D on its derivative low-passed at FLTD, I capped at IMAX and
   not growing along the limit vector;
5. a_cmd = a_t + PID, limited (limit_accel_xy, across-track first) to g tan(min(ANGLE_MAX, theta_lim)) with
   theta_lim = LPF_1s(acos(ThI / 0.8)), ThI the altitude loop's unboosted throttle; clipping sets the limit vector;
6. the tilt (angle vector) follows atan(|a_cmd|/g) along a_cmd through the attitude shaper: rate target
   sqrtc(error; 1/ATC_INPUT_TC, alpha) slewed at alpha = ATC_ACCEL_P_MAX;
7. thrust T/m = g (ThI/hover) / cos(tilt) - inflow v_in^2 (v_in the airspeed into the disc, SITL's motor
   model), ThI from the altitude loop (PSC_POSZ_P 1, VELZ_P 5, ACCZ_P 0.5, I 1, 20 Hz), so thrust losses
   nose-down and surpluses nose-up pass through it;
8. drag in body axes, nose along the velocity: k |v_b,i| v_b,i + c sqrt(T/W) v_b,i on x and z (SITL's frame).

Units: metres, seconds, radians inside; ENU (x east, y north, z up).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

__all__ = ["Airframe", "LoopState", "step", "track", "thrust_demand", "GRAVITY", "STEP_S"]

GRAVITY = 9.80665
STEP_S = 0.0025  # 400 Hz, ArduCopter's main loop rate
_LEAN_THROTTLE_MAX = 0.8  # AC_ATTITUDE_CONTROL_ANGLE_LIMIT_THROTTLE_MAX
_LEAN_FLOOR = math.radians(10.0)  # get_althold_lean_angle_max_cd's floor
# altitude loop (copter.parm defaults): PSC_POSZ_P, PSC_VELZ_P, PSC_ACCZ_P / I (throttle per m/s^2: x 100 / 1000)
_POSZ_P, _VELZ_P, _ACCZ_P, _ACCZ_I, _ACCZ_HZ = 1.0, 5.0, 0.05, 0.1, 20.0

_FLOATS = ("drag_per_m", "momentum_drag_per_s", "thrust_lag_s", "lean_max_deg", "pos_p", "vel_p", "vel_i", "vel_d",
           "vel_imax_mps2", "vel_filter_hz", "d_filter_hz", "shaper_accel_mps2", "jerk_max_mps3",
           "angle_accel_max_dps2", "hover_throttle", "lean_limit_tc_s", "inflow_per_m", "estimate_lag_s")


@dataclass(frozen=True)
class Airframe:
    """A multirotor and its autopilot's horizontal position controller, as the ground station models it.

    Controller (ArduCopter parameter names and defaults; the GCS reads the vehicle's own values):
    ``pos_p`` PSC_POSXY_P [1/s], ``vel_p`` PSC_VELXY_P [1/s], ``vel_i`` PSC_VELXY_I [1/s^2], ``vel_d``
    PSC_VELXY_D [-], ``vel_imax_mps2`` PSC_VELXY_IMAX / 100, ``vel_filter_hz`` PSC_VELXY_FLTE, ``d_filter_hz``
    PSC_VELXY_FLTD.  Input shaper: ``shaper_accel_mps2`` WPNAV_ACCEL / 100 (0: no shaper, the command is the
    target), ``jerk_max_mps3`` PSC_JERK_XY, ``angle_accel_max_dps2`` ATC_ACCEL_P_MAX / 100 (it caps the jerk
    and the attitude shaper's angular acceleration; 0: no cap).  Attitude: ``thrust_lag_s`` ATC_INPUT_TC, the
    tilt's time constant.  Lean limit: ``lean_max_deg`` ANGLE_MAX; ``hover_throttle`` the throttle (ThI) that
    hovers, 0 for no altitude loop (vertical thrust exactly the weight, no altitude-hold lean limit), else the
    limit acos(ThI / 0.8) low-passed over ``lean_limit_tc_s`` (ATC_ANG_LIM_TC).  Airframe (SITL's frame model):
    ``drag_per_m`` quadratic drag per body axis [1/m] (a = k |v_b| v_b), ``momentum_drag_per_s`` rotor
    momentum drag [1/s] (scaled by sqrt(T/W)), ``inflow_per_m`` the thrust lost to air entering the disc
    [1/m] (g / v_hover^2; a = x v_in^2).  ``estimate_lag_s``: how far the autopilot's estimate (EKF3, what the
    controller flies on and the log's POS shows) lags the true state (SITL: ~0.03 s).
    """

    name: str
    drag_per_m: float = 0.0
    momentum_drag_per_s: float = 0.0
    thrust_lag_s: float = 0.1
    lean_max_deg: float = 60.0
    pos_p: float = 1.0
    vel_p: float = 2.0
    vel_i: float = 1.0
    vel_d: float = 0.5
    vel_imax_mps2: float = 10.0
    vel_filter_hz: float = 5.0
    d_filter_hz: float = 5.0
    shaper_accel_mps2: float = 0.0
    jerk_max_mps3: float = 40.0
    angle_accel_max_dps2: float = 0.0
    hover_throttle: float = 0.0
    lean_limit_tc_s: float = 1.0
    inflow_per_m: float = 0.0
    estimate_lag_s: float = 0.0
    source: str = ""  # where the numbers come from

    def __post_init__(self):
        for f in _FLOATS:
            v = getattr(self, f)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"airframe {self.name}: {f} = {v!r}; allowed: a finite number >= 0")
        if not 0 < self.lean_max_deg < 89:
            raise ValueError(f"airframe {self.name}: lean_max_deg = {self.lean_max_deg}; allowed: 0 < x < 89")
        if self.thrust_lag_s <= 0:
            raise ValueError(f"airframe {self.name}: thrust_lag_s must be > 0")
        if self.hover_throttle >= _LEAN_THROTTLE_MAX:
            raise ValueError(f"airframe {self.name}: hover_throttle = {self.hover_throttle}; allowed: 0 <= x < 0.8")
        if self.jerk_max_mps3 <= 0 and self.shaper_accel_mps2 > 0:
            raise ValueError(f"airframe {self.name}: jerk_max_mps3 must be > 0 with a shaper")

    @property
    def accel_max_mps2(self) -> float:
        """The horizontal acceleration at ANGLE_MAX (altitude held): g tan(lean_max)."""
        return GRAVITY * math.tan(math.radians(self.lean_max_deg))

    @property
    def althold_accel_max_mps2(self) -> float:
        """The horizontal acceleration ArduCopter allows in hover with altitude held: g tan of the smaller of
        ANGLE_MAX and acos(ThI / 0.8) (get_althold_lean_angle_max_cd keeps 20 % of the thrust for attitude
        control) at the hover throttle; lower at speed, where the rotors' inflow costs thrust and the throttle
        rises.  ANGLE_MAX's alone (:attr:`accel_max_mps2`) without a hover throttle."""
        lean = math.radians(self.lean_max_deg)
        if self.hover_throttle > 0:
            lean = min(lean, math.acos(self.hover_throttle / _LEAN_THROTTLE_MAX))
        return GRAVITY * math.tan(lean)

    @property
    def shaper_jerk_mps3(self) -> float:
        """The jerk GUIDED's shaper uses: min(PSC_JERK_XY, 0.5 sqrt(WPNAV_ACCEL ATC_ACCEL_P_MAX g)) (AC_PosControl)."""
        snap = math.radians(self.angle_accel_max_dps2) * GRAVITY
        return min(self.jerk_max_mps3, 0.5 * math.sqrt(self.shaper_accel_mps2 * snap)) if snap > 0 else self.jerk_max_mps3

    def with_controller(self, **gains) -> "Airframe":
        """The same airframe under other controller gains or limits (as read from a vehicle)."""
        return replace(self, **{k: float(v) for k, v in gains.items() if v is not None})

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "Airframe":
        """From :meth:`to_dict` (older files without the newer fields keep their defaults); unknown keys refused."""
        known = set(cls.__dataclass_fields__)
        bad = sorted(set(d) - known)
        if bad:
            raise ValueError(f"airframe: unknown field(s) {bad}; allowed: {sorted(known)}")
        return cls(**d)


def _consts(af: Airframe, h: float, limits: bool = True) -> tuple:
    A = af.shaper_accel_mps2
    J = af.shaper_jerk_mps3 if A > 0 else 0.0
    alpha = math.radians(af.angle_accel_max_dps2) if af.angle_accel_max_dps2 > 0 else 1e9
    return (h, af.pos_p, af.vel_p, af.vel_i, af.vel_d, af.vel_imax_mps2,
            1.0 - math.exp(-2.0 * math.pi * af.vel_filter_hz * h), 1.0 - math.exp(-2.0 * math.pi * af.d_filter_hz * h),
            A, J, (0.5 * J / A) if A > 0 else 0.0, (J / A) if A > 0 else 0.0, A if A > 0 else 1e9,
            1.0 / af.thrust_lag_s, alpha, math.radians(af.lean_max_deg) if limits else math.radians(88.0),
            af.hover_throttle, h / (h + af.lean_limit_tc_s), af.drag_per_m, af.momentum_drag_per_s, af.inflow_per_m,
            1.0 - math.exp(-2.0 * math.pi * _ACCZ_HZ * h), bool(limits), af.estimate_lag_s)


def _sqrtc(ex, ey, p, lim, inv_dt):
    """AP_Math sqrt_controller on a 2-vector: p e inside |e| <= lim / p^2, sqrt(2 lim (|e| - lim / 2p^2)) beyond,
    at most |e| / dt (it never overshoots in one step)."""
    n = math.hypot(ex, ey)
    if n < 1e-12:
        return 0.0, 0.0
    if p > 0 and n <= lim / (p * p):
        s = p
    else:
        s = math.sqrt(2.0 * lim * (n - (0.5 * lim / (p * p) if p > 0 else 0.0))) / n
    s = min(s, inv_dt)
    return s * ex, s * ey


# state vector indices
(PX, PY, VX, VY, Z, VZ, TX, TY, WX, WY, PTX, PTY, VTX, VTY, ATX, ATY, IX, IY, EX, EY, DX, DY, LX, LY,
 IZ, EZ, AZ, THI, LEAN, FX, FY, INIT, AX, AY) = range(34)


def _run(c, x, P, V, A, sub, out):
    """Advance state ``x`` (list, in place) over the commands (K, 2) each held ``sub`` steps of c[0] (the command
    integrated with its own v and a in between); ``out`` (K, 6) gets pos, vel, horizontal thrust before each."""
    (h, pp, kp, ki, kd, imax, ae, ad, Ash, J, KPv, KPa, Acorr, inv_tau, alpha, lean_max, thr_h, lean_a, kq, cm,
     kin, az_a, limits, lag) = c
    hl = 0.5 * lag * lag
    ih = 1.0 / h
    g = GRAVITY
    sqrt, hypot, atan, acos, cos, sin, tan = math.sqrt, math.hypot, math.atan, math.acos, math.cos, math.sin, math.tan
    for k in range(len(P)):
        if out is not None:
            out[k] = (x[PX] - x[VX] * lag + x[AX] * hl, x[PY] - x[VY] * lag + x[AY] * hl,
                      x[VX] - x[AX] * lag, x[VY] - x[AY] * lag, x[FX], x[FY])
        pcx, pcy = P[k]
        vcx, vcy = V[k]
        acx, acy = A[k]
        for _ in range(sub):
            vx, vy = x[VX], x[VY]
            # what the controller sees: the estimate, the truth ``lag`` ago
            px, py = x[PX] - vx * lag + x[AX] * hl, x[PY] - vy * lag + x[AY] * hl
            vx, vy = vx - x[AX] * lag, vy - x[AY] * lag
            lx, ly = x[LX], x[LY]
            # 2. shaped target
            if Ash > 0:
                if x[INIT] == 0.0:
                    x[PTX], x[PTY], x[VTX], x[VTY], x[ATX], x[ATY], x[INIT] = pcx, pcy, vcx, vcy, acx, acy, 1.0
                ptx, pty, vtx, vty, atx, aty = x[PTX], x[PTY], x[VTX], x[VTY], x[ATX], x[ATY]
                dpx, dpy = vtx * h + 0.5 * atx * h * h, vty * h + 0.5 * aty * h * h
                dvx, dvy = atx * h, aty * h
                if lx != 0.0 or ly != 0.0:  # update_pos_vel_accel_xy: the whole step is dropped, not its part along the limit
                    if dpx * lx + dpy * ly > 0 and (ptx - px) * lx + (pty - py) * ly > 0:
                        dpx = dpy = 0.0
                    if dvx * lx + dvy * ly > 0 and x[EX] * lx + x[EY] * ly > 0:
                        dvx = dvy = 0.0
                ptx, pty, vtx, vty = ptx + dpx, pty + dpy, vtx + dvx, vty + dvy
                cx, cy = _sqrtc(pcx - ptx, pcy - pty, KPv, 0.5 * Ash, ih)
                gx, gy = vcx + cx, vcy + cy
                cx, cy = _sqrtc(gx - vtx, gy - vty, KPa, J, ih)
                n = hypot(cx, cy)
                if n > Ash:
                    cx, cy = cx * Ash / n, cy * Ash / n
                gx, gy = acx + cx - atx, acy + cy - aty
                n = hypot(gx, gy)
                if n > J * h:
                    gx, gy = gx * J * h / n, gy * J * h / n
                atx, aty = atx + gx, aty + gy
                x[PTX], x[PTY], x[VTX], x[VTY], x[ATX], x[ATY] = ptx, pty, vtx, vty, atx, aty
            else:
                ptx, pty, vtx, vty, atx, aty = pcx, pcy, vcx, vcy, acx, acy
            # 3. position loop, 4. velocity PID
            cx, cy = _sqrtc(ptx - px, pty - py, pp, Acorr, ih)
            efx = x[EX] + ae * (vtx + cx - vx - x[EX])
            efy = x[EY] + ae * (vty + cy - vy - x[EY])
            if x[INIT] < 2.0:
                x[EX], x[EY], x[INIT] = efx, efy, 2.0 if Ash > 0 else 3.0
            dfx = x[DX] + ad * ((efx - x[EX]) / h - x[DX])
            dfy = x[DY] + ad * ((efy - x[EY]) / h - x[DY])
            ix, iy = x[IX], x[IY]
            dix, diy = ki * efx * h, ki * efy * h
            n0 = hypot(ix, iy)
            ix, iy = ix + dix, iy + diy
            n = hypot(ix, iy)
            if dix * lx + diy * ly > 0 and n > n0:
                ix, iy, n = ix * n0 / n, iy * n0 / n, n0
            if n > imax:
                ix, iy = ix * imax / n, iy * imax / n
            ux_, uy_ = atx + kp * efx + ix + kd * dfx, aty + kp * efy + iy + kd * dfy
            # 5. lean limit (limit_accel_xy against the shaped velocity)
            lim_ang = lean_max
            if thr_h > 0 and limits:
                lim_ang = min(lean_max, max(x[LEAN], _LEAN_FLOOR))
            amax = g * tan(lim_ang)
            cxx, cyy = ux_, uy_
            n = hypot(cxx, cyy)
            lx = ly = 0.0
            if n > amax:
                sp = hypot(vtx, vty)
                if sp < 1e-6:
                    cxx, cyy = cxx * amax / n, cyy * amax / n
                else:
                    tux, tuy = vtx / sp, vty / sp
                    al = cxx * tux + cyy * tuy
                    crx, cry = cxx - al * tux, cyy - al * tuy
                    cr = hypot(crx, cry)
                    if cr >= amax:
                        cxx, cyy = crx * amax / cr, cry * amax / cr
                    else:
                        room = sqrt(amax * amax - cr * cr)
                        al = max(-room, min(room, al))
                        cxx, cyy = crx + al * tux, cry + al * tuy
                lx, ly = ux_, uy_
            x[LX], x[LY] = lx, ly
            # 6. attitude: tilt angle vector towards atan(|a|/g) along a, rate target shaped with alpha
            n = hypot(cxx, cyy)
            th = atan(n / g)
            tdx, tdy = (cxx * th / n, cyy * th / n) if n > 1e-12 else (0.0, 0.0)
            wdx, wdy = _sqrtc(tdx - x[TX], tdy - x[TY], inv_tau, alpha, ih)
            ddx, ddy = wdx - x[WX], wdy - x[WY]
            n = hypot(ddx, ddy)
            if n > alpha * h:
                ddx, ddy = ddx * alpha * h / n, ddy * alpha * h / n
            wx, wy = x[WX] + ddx, x[WY] + ddy
            tx, ty = x[TX] + wx * h, x[TY] + wy * h
            # 7. altitude loop and thrust
            tilt = hypot(tx, ty)
            ct, st = cos(tilt), sin(tilt)
            ex_, ey_ = (tx / tilt, ty / tilt) if tilt > 1e-12 else (1.0, 0.0)
            nx, ny, nz = st * ex_, st * ey_, ct  # thrust axis (body up) in ENU
            vz = x[VZ]
            vx, vy = x[VX], x[VY]  # the airframe flies on the truth
            vn = vx * nx + vy * ny + vz * nz
            if thr_h > 0:
                azt = _VELZ_P * (-_POSZ_P * x[Z] - vz)
                ez = x[EZ] + az_a * (azt - x[AZ] - x[EZ])
                iz = x[IZ] + _ACCZ_I * ez * h
                thi = thr_h + _ACCZ_P * ez + iz
                tw = max(thi / thr_h / max(ct, 0.1), 0.0)
                x[EZ], x[IZ], x[THI] = ez, iz, thi
                x[LEAN] += lean_a * (acos(min(max(thi / _LEAN_THROTTLE_MAX, 0.0), 1.0)) - x[LEAN])
                vin = vn if vn > 0 else 0.0
                tm = max(g * tw - kin * vin * vin, 0.0)
            else:
                tm = g / ct
            # 8. drag in body axes (x: the velocity's direction in the disc plane; z: the thrust axis)
            ax, ay, az = tm * nx, tm * ny, tm * nz - g
            fx, fy = ax, ay
            if kq > 0 or cm > 0:
                mom = cm * sqrt(max(tm, 0.0) / g)
                bx, by, bz = vx - vn * nx, vy - vn * ny, vz - vn * nz
                vb = sqrt(bx * bx + by * by + bz * bz)
                f = kq * vb + mom
                fz = (kq * abs(vn) + mom) * vn
                ax -= f * bx + fz * nx
                ay -= f * by + fz * ny
                az -= f * bz + fz * nz
            if thr_h <= 0:
                az = 0.0
            vx, vy = vx + ax * h, vy + ay * h
            vz = vz + az * h
            x[PX], x[PY], x[VX], x[VY], x[AX], x[AY] = x[PX] + vx * h, x[PY] + vy * h, vx, vy, ax, ay
            x[Z], x[VZ], x[AZ] = x[Z] + vz * h, vz, az
            x[TX], x[TY], x[WX], x[WY] = tx, ty, wx, wy
            x[IX], x[IY], x[EX], x[EY], x[DX], x[DY], x[FX], x[FY] = ix, iy, efx, efy, dfx, dfy, fx, fy
            vcx += acx * h  # the autopilot integrates the command between setpoints
            vcy += acy * h
            pcx += (vcx - 0.5 * acx * h) * h
            pcy += (vcy - 0.5 * acy * h) * h
    return x


def _steady(af: Airframe, pos, vel, acc) -> list:
    """The state flying at ``vel`` with ``acc``, altitude held: the tilt, thrust and integrator that balance drag."""
    x = [0.0] * 34
    vx, vy = float(vel[0]), float(vel[1])
    ax, ay = float(acc[0]), float(acc[1])
    lag = af.estimate_lag_s  # ``pos``, ``vel``: the estimate; the truth is ``lag`` ahead
    x[PX], x[PY] = float(pos[0]) + vx * lag + 0.5 * ax * lag * lag, float(pos[1]) + vy * lag + 0.5 * ay * lag * lag
    x[VX], x[VY], x[AX], x[AY] = vx + ax * lag, vy + ay * lag, ax, ay
    c = _consts(af, STEP_S)
    cx, cy, tw = ax, ay, 1.0  # the controller's accel command (g tan(tilt) along it), the thrust / weight
    for _ in range(30):  # fixed point: command -> tilt -> thrust -> drag -> command
        n = math.hypot(cx, cy)
        th = math.atan(n / GRAVITY)
        x[TX], x[TY] = (cx * th / n, cy * th / n) if n > 1e-12 else (0.0, 0.0)
        tw = _hold_ratio(c, x, 1.0 / math.cos(th)) if af.hover_throttle > 0 else 1.0 / math.cos(th)
        fx, fy, _ = _forces(c, x, tw)
        cx, cy = cx + (ax - fx), cy + (ay - fy)
    tm, (ct, st, ex_, ey_, _) = _thrust(c, x, tw)
    x[FX], x[FY] = tm * st * ex_, tm * st * ey_
    if af.hover_throttle > 0:
        x[IZ] = af.hover_throttle * (tw * ct - 1.0)
        x[THI] = af.hover_throttle + x[IZ]
        x[LEAN] = math.acos(min(max(x[THI] / _LEAN_THROTTLE_MAX, 0.0), 1.0))
    x[IX], x[IY] = cx - ax, cy - ay
    n = math.hypot(x[IX], x[IY])
    if n > af.vel_imax_mps2 > 0:  # beyond IMAX the position error carries the rest (the loop settles there)
        x[IX], x[IY] = x[IX] * af.vel_imax_mps2 / n, x[IY] * af.vel_imax_mps2 / n
    return x


def _thrust(c, x, tw):
    tilt = math.hypot(x[TX], x[TY])
    ct, st = math.cos(tilt), math.sin(tilt)
    ex_, ey_ = (x[TX] / tilt, x[TY] / tilt) if tilt > 1e-12 else (1.0, 0.0)
    vn = (x[VX] * ex_ + x[VY] * ey_) * st
    vin = max(vn, 0.0) if c[16] > 0 else 0.0  # the inflow loss only with the altitude loop that makes it up
    return max(GRAVITY * tw - c[20] * vin * vin, 0.0), (ct, st, ex_, ey_, vn)


def _forces(c, x, tw):
    """Horizontal and vertical acceleration (ax, ay, az) in the state's tilt with thrust ratio ``tw``."""
    tm, (ct, st, ex_, ey_, vn) = _thrust(c, x, tw)
    nx, ny, nz = st * ex_, st * ey_, ct
    ax, ay, az = tm * nx, tm * ny, tm * nz - GRAVITY
    kq, cm = c[18], c[19]
    mom = cm * math.sqrt(tm / GRAVITY)
    bx, by, bz = x[VX] - vn * nx, x[VY] - vn * ny, -vn * nz
    f = kq * math.sqrt(bx * bx + by * by + bz * bz) + mom
    fz = (kq * abs(vn) + mom) * vn
    return ax - f * bx - fz * nx, ay - f * by - fz * ny, az - f * bz - fz * nz


def _hold_ratio(c, x, tw):
    for _ in range(20):  # the thrust ratio whose vertical acceleration is 0 (secant-free: d az / d tw ~ g cos)
        az = _forces(c, x, tw)[2]
        tw -= az / (GRAVITY * max(math.cos(math.hypot(x[TX], x[TY])), 0.1))
    return tw


@dataclass(frozen=True)
class LoopState:
    """The closed loop's state (the emulator carries it between its steps): ``x`` the loop's variables."""

    x: tuple

    @property
    def pos(self) -> tuple:
        return self.x[PX], self.x[PY]

    @property
    def vel(self) -> tuple:
        return self.x[VX], self.x[VY]

    @property
    def thrust(self) -> tuple:
        """The horizontal thrust acceleration (drag not included)."""
        return self.x[FX], self.x[FY]

    @property
    def integ(self) -> tuple:
        return self.x[IX], self.x[IY]

    @classmethod
    def steady(cls, af: Airframe, pos, vel, acc=(0.0, 0.0)) -> "LoopState":
        """Flying at ``vel`` with ``acc``, altitude held, with the thrust that balances drag (the integrator holding it)."""
        return cls(tuple(_steady(af, pos, vel, acc)))


def step(af: Airframe, s: LoopState, pc, vc, ac, h: float) -> LoopState:
    """One step of ``h`` s (<= :data:`STEP_S`) of the loop tracking the command (position ``pc``, velocity ``vc``,
    acceleration ``ac``; horizontal) -- the same function the emulator's ArduPilot profile flies."""
    x = list(s.x)
    _run(_consts(af, h), x, ((float(pc[0]), float(pc[1])),), ((float(vc[0]), float(vc[1])),),
         ((float(ac[0]), float(ac[1])),), 1, None)
    return LoopState(tuple(x))


def track(af: Airframe, t_s, pos_cmd, vel_cmd, acc_cmd, *, start=None, limits: bool = True) -> dict:
    """The closed loop's response to commands sampled on the uniform grid ``t_s`` (K,) with step
    :data:`STEP_S` or a multiple of it; ``*_cmd`` (K, 2).  ``start``: (pos (2,), vel (2,)) at t_s[0]
    (default: the first command, in steady flight).  ``limits``: False flies without the lean limit.
    Returns {"pos", "vel", "thrust"} (K, 2): position, velocity and horizontal thrust acceleration at every
    grid time.  Between grid points the command is integrated forward with its own velocity and
    acceleration, as the autopilot does between setpoints."""
    t = np.asarray(t_s, float)
    P, V, A = (np.asarray(x, float).reshape(len(t), 2) for x in (pos_cmd, vel_cmd, acc_cmd))
    dt = float(t[1] - t[0]) if len(t) > 1 else STEP_S
    sub = max(1, int(round(dt / STEP_S)))
    x = _steady(af, P[0] if start is None else start[0], V[0] if start is None else start[1], A[0])
    out = np.empty((len(t), 6))
    _run(_consts(af, dt / sub, limits), x, P.tolist(), V.tolist(), A.tolist(), sub, out)
    return {"pos": out[:, 0:2], "vel": out[:, 2:4], "thrust": out[:, 4:6]}


def thrust_demand(af: Airframe, vel, acc) -> np.ndarray:
    """The horizontal acceleration command (K,) [m/s^2] a perfectly tracked reference needs: g tan(tilt) of the
    tilt that flies ``acc`` at ``vel`` against drag, altitude held (what ANGLE_MAX must allow)."""
    v = np.asarray(vel, float).reshape(-1, 2)
    a = np.asarray(acc, float).reshape(-1, 2)
    out = np.empty(len(v))
    for k in range(len(v)):
        x = _steady(replace(af, vel_imax_mps2=1e9), (0.0, 0.0), v[k], a[k])
        out[k] = GRAVITY * math.tan(math.hypot(x[TX], x[TY]))
    return out
