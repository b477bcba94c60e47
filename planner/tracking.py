"""How a multirotor under its autopilot's position controller follows a streamed reference -- and how to
command it so that it follows the plan's.

A GUIDED/OFFBOARD setpoint stream (position, velocity, acceleration feed-forward) is tracked by the
autopilot's cascade: position P, velocity PID, acceleration feed-forward, a lean-angle limit, then the
attitude loop (a lag) and the airframe, which drag slows down.  ArduCopter's controller
(AC_PosControl: ``PSC_POSXY_P``, ``PSC_VELXY_P/I/D``, ``PSC_VELXY_IMAX``, ``PSC_VELXY_FLTE/FLTD``) has no
drag model: on a real airframe at 20 m/s drag is most of the thrust (ArduPilot SITL's default quad:
~14 m/s^2), which only the velocity loop's feedback supplies, so the vehicle falls metres behind the
reference (SITL, case1-flyable: 3.4 m).

:class:`Airframe` is that closed loop as a small model: the controller's gains (read from the
vehicle, ArduCopter's names and defaults), the airframe's drag (per body axis quadratic plus
rotor momentum drag) and thrust lag, and the lean limit at which it saturates.
:func:`track` integrates it (one scalar time-stepping loop -- a closed loop is sequential in time --
on a fixed 400 Hz grid, like the autopilot's own loop).  :func:`compensate` inverts it: iterative
learning control on the model (sp <- sp + gain * error, advanced by ``lead_s`` and smoothed) finds
the setpoints whose *response* is the plan's reference; the result samples like a
:class:`planner.reference.Reference` and is what a ground station streams.  The emulator's ArduPilot
profile (:mod:`sim`) flies the same model, and ``benchmarks/ardupilot_calibrate.py`` fits its
airframe numbers to ArduCopter SITL flights (:data:`ARDUCOPTER_SITL`).

Units: metres, seconds, m/s, m/s^2, horizontal ENU (x east, y north).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np

__all__ = ["Airframe", "ARDUCOPTER_SITL", "AIRFRAMES", "LoopState", "step", "track", "compensate", "Compensated",
           "thrust_demand", "GRAVITY", "STEP_S"]

GRAVITY = 9.80665
STEP_S = 0.0025  # 400 Hz, ArduCopter's main loop rate


@dataclass(frozen=True)
class Airframe:
    """A multirotor and its autopilot's horizontal position controller, as the ground station models it.

    Controller (ArduCopter parameter names, its defaults; the GCS reads the vehicle's own values):
    ``pos_p`` PSC_POSXY_P [1/s], ``vel_p`` PSC_VELXY_P [1/s], ``vel_i`` PSC_VELXY_I [1/s^2],
    ``vel_d`` PSC_VELXY_D [-], ``vel_imax_mps2`` PSC_VELXY_IMAX / 100, ``vel_filter_hz`` PSC_VELXY_FLTE,
    ``d_filter_hz`` PSC_VELXY_FLTD.  Airframe (calibrated): ``drag_per_m`` quadratic drag per body axis
    [1/m] (a = k |v_b| v_b), ``momentum_drag_per_s`` rotor momentum drag [1/s] (scaled by sqrt of the
    thrust in g), ``thrust_lag_s`` first-order lag of the horizontal thrust acceleration behind its
    command (the attitude loop), ``lean_max_deg`` the lean angle at which the controller's acceleration
    saturates (ArduCopter: the smaller of ANGLE_MAX and the altitude-hold limit acos(hover thrust / 0.8)).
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
    source: str = ""  # where the numbers come from

    def __post_init__(self):
        for f in ("drag_per_m", "momentum_drag_per_s", "thrust_lag_s", "lean_max_deg", "pos_p", "vel_p", "vel_i",
                  "vel_d", "vel_imax_mps2", "vel_filter_hz", "d_filter_hz"):
            v = getattr(self, f)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"airframe {self.name}: {f} = {v!r}; allowed: a finite number >= 0")
        if not 0 < self.lean_max_deg < 89:
            raise ValueError(f"airframe {self.name}: lean_max_deg = {self.lean_max_deg}; allowed: 0 < x < 89")
        if self.thrust_lag_s <= 0:
            raise ValueError(f"airframe {self.name}: thrust_lag_s must be > 0")

    @property
    def accel_max_mps2(self) -> float:
        """The horizontal acceleration at the lean limit (altitude held): g tan(lean_max)."""
        return GRAVITY * math.tan(math.radians(self.lean_max_deg))

    def with_controller(self, **gains) -> "Airframe":
        """The same airframe under other controller gains (as read from a vehicle)."""
        return replace(self, **{k: float(v) for k, v in gains.items() if v is not None})

    def to_dict(self) -> dict:
        return asdict(self)


#: ArduCopter 4.5.7 SITL's default quad (``--model +``) under copter.parm's controller defaults, fitted
#: to SITL flights of case1/case2-flyable by benchmarks/ardupilot_calibrate.py (docs/sim.md, "ArduPilot").
ARDUCOPTER_SITL = Airframe("arducopter-sitl", drag_per_m=0.0452, momentum_drag_per_s=0.2347, thrust_lag_s=0.1508,
                           lean_max_deg=64.33, pos_p=1.4753, vel_p=1.4012, vel_i=0.5597, vel_d=0.0237,
                           source="fitted by benchmarks/ardupilot_calibrate.py to ArduCopter 4.5.7 SITL flights of "
                                  "case1-ardupilot inside the airframe's envelope (effective gains; the vehicle's "
                                  "PSC_POSXY_P 1, PSC_VELXY_P 2, I 1, D 0.5)")
#: No drag, no lag: what the ideal point mass and our PX4-like emulator fly (no compensation needed).
IDEAL = Airframe("ideal", thrust_lag_s=1e-6, lean_max_deg=88.0, source="no airframe model")
AIRFRAMES = {a.name: a for a in (ARDUCOPTER_SITL, IDEAL)}


def _drag(af: Airframe, vx: float, vy: float, ax: float, ay: float) -> tuple[float, float]:
    """Horizontal drag deceleration of the airframe flying at (vx, vy) with horizontal thrust (ax, ay).

    The nose points along the velocity (ArduCopter GUIDED's default yaw), so the body pitches by the
    thrust along the velocity and rolls by the thrust across it; the air velocity in body axes gives a
    quadratic drag per axis (k |v_b| v_b, SITL's frame model) plus rotor momentum drag on the body's
    horizontal axes, scaled by sqrt(thrust / weight); both are turned back to earth axes."""
    sp = math.hypot(vx, vy)
    if sp < 1e-9:
        return 0.0, 0.0
    ux, uy = vx / sp, vy / sp
    a_along, a_across = ax * ux + ay * uy, -ax * uy + ay * ux
    pitch = math.atan2(a_along, GRAVITY)
    roll = math.atan2(a_across * math.cos(pitch), GRAVITY)
    cp, sp_, cr, sr = math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll)
    # body axes (nose forward, right, down) in (along, across, down): pitch nose-down, then roll right
    fwd = (cp, 0.0, sp_)
    right = (sp_ * sr, cr, -cp * sr)
    down = (-sp_ * cr, sr, cp * cr)
    vb = (sp * fwd[0], sp * right[0], sp * down[0])  # the air velocity (along, 0, 0) in body axes
    k = af.drag_per_m
    mom = af.momentum_drag_per_s * math.sqrt(math.sqrt(GRAVITY * GRAVITY + ax * ax + ay * ay) / GRAVITY)
    db = (k * abs(vb[0]) * vb[0] + mom * vb[0], k * abs(vb[1]) * vb[1] + mom * vb[1], k * abs(vb[2]) * vb[2])
    along = db[0] * fwd[0] + db[1] * right[0] + db[2] * down[0]
    across = db[0] * fwd[1] + db[1] * right[1] + db[2] * down[1]
    return along * ux - across * uy, along * uy + across * ux


def _limit(vx: float, vy: float, cx: float, cy: float, amax: float) -> tuple[float, float]:
    """ArduCopter's limit_accel_xy: |a| <= amax, the component across the direction of travel first."""
    n = math.hypot(cx, cy)
    if n <= amax:
        return cx, cy
    sp = math.hypot(vx, vy)
    if sp < 1e-6:
        return cx * amax / n, cy * amax / n
    ux, uy = vx / sp, vy / sp
    along = cx * ux + cy * uy
    crx, cry = cx - along * ux, cy - along * uy
    cross = math.hypot(crx, cry)
    if cross >= amax:
        return crx * amax / cross, cry * amax / cross
    room = math.sqrt(amax * amax - cross * cross)
    along = max(-room, min(room, along))
    return crx + along * ux, cry + along * uy


@dataclass(frozen=True)
class LoopState:
    """The closed loop's horizontal state: position, velocity, thrust acceleration, the velocity loop's integrator,
    filtered error and filtered derivative, and the previous filtered error (None before the first step)."""

    pos: tuple
    vel: tuple
    thrust: tuple
    integ: tuple
    err: tuple = (0.0, 0.0)
    der: tuple = (0.0, 0.0)
    prev: tuple | None = None

    @classmethod
    def steady(cls, af: Airframe, pos, vel, acc=(0.0, 0.0)) -> "LoopState":
        """Flying at ``vel`` with ``acc`` and the thrust that balances drag (the integrator holding the drag)."""
        vx, vy = float(vel[0]), float(vel[1])
        dx, dy = _drag(af, vx, vy, float(acc[0]), float(acc[1]))
        return cls((float(pos[0]), float(pos[1])), (vx, vy), (float(acc[0]) + dx, float(acc[1]) + dy), (dx, dy))


def step(af: Airframe, s: LoopState, pc, vc, ac, h: float) -> LoopState:
    """One step of ``h`` s (<= :data:`STEP_S`) of the loop tracking the command (position ``pc``, velocity ``vc``,
    acceleration ``ac``; horizontal) -- the same function the emulator's ArduPilot profile flies."""
    px, py = s.pos
    vx, vy = s.vel
    ax, ay = s.thrust
    ex = vc[0] + af.pos_p * (pc[0] - px) - vx
    ey = vc[1] + af.pos_p * (pc[1] - py) - vy
    ae = 1.0 - math.exp(-2.0 * math.pi * af.vel_filter_hz * h)
    ad = 1.0 - math.exp(-2.0 * math.pi * af.d_filter_hz * h)
    efx, efy = s.err[0] + ae * (ex - s.err[0]), s.err[1] + ae * (ey - s.err[1])
    prev = s.prev if s.prev is not None else (efx, efy)
    dfx = s.der[0] + ad * ((efx - prev[0]) / h - s.der[0])
    dfy = s.der[1] + ad * ((efy - prev[1]) / h - s.der[1])
    ix, iy = s.integ[0] + af.vel_i * efx * h, s.integ[1] + af.vel_i * efy * h
    n = math.hypot(ix, iy)
    if n > af.vel_imax_mps2:
        ix, iy = ix * af.vel_imax_mps2 / n, iy * af.vel_imax_mps2 / n
    cx, cy = _limit(vc[0], vc[1], ac[0] + af.vel_p * efx + ix + af.vel_d * dfx,
                    ac[1] + af.vel_p * efy + iy + af.vel_d * dfy, af.accel_max_mps2)
    lag = 1.0 - math.exp(-h / af.thrust_lag_s)  # the first-order lag over h, exactly (stable for any lag)
    ax += (cx - ax) * lag
    ay += (cy - ay) * lag
    dx, dy = _drag(af, vx, vy, ax, ay)
    vx += (ax - dx) * h
    vy += (ay - dy) * h
    return LoopState((px + vx * h, py + vy * h), (vx, vy), (ax, ay), (ix, iy), (efx, efy), (dfx, dfy), (efx, efy))


def track(af: Airframe, t_s, pos_cmd, vel_cmd, acc_cmd, *, start=None) -> dict:
    """The closed loop's response to commands sampled on the uniform grid ``t_s`` (K,) with step
    :data:`STEP_S` or a multiple of it; ``*_cmd`` (K, 2).  ``start``: (pos (2,), vel (2,)) at t_s[0]
    (default: the first command, in steady flight).  Returns {"pos", "vel", "thrust"} (K, 2):
    position, velocity and horizontal thrust acceleration at every grid time.  Between grid points the
    command is integrated forward with its own velocity and acceleration, as the autopilot does between
    setpoints."""
    t = np.asarray(t_s, float)
    P, V, A = (np.asarray(x, float).reshape(len(t), 2) for x in (pos_cmd, vel_cmd, acc_cmd))
    dt = float(t[1] - t[0]) if len(t) > 1 else STEP_S
    sub = max(1, int(round(dt / STEP_S)))
    h = dt / sub
    s = LoopState.steady(af, P[0] if start is None else start[0], V[0] if start is None else start[1], A[0])
    out = np.empty((len(t), 6))
    for k in range(len(t)):
        out[k] = (*s.pos, *s.vel, *s.thrust)
        pcx, pcy = P[k]
        vcx, vcy = V[k]
        acx, acy = A[k]
        for _ in range(sub):
            s = step(af, s, (pcx, pcy), (vcx, vcy), (acx, acy), h)
            vcx += acx * h  # the autopilot integrates the command between setpoints
            vcy += acy * h
            pcx += (vcx - 0.5 * acx * h) * h
            pcy += (vcy - 0.5 * acy * h) * h
    return {"pos": out[:, 0:2], "vel": out[:, 2:4], "thrust": out[:, 4:6]}


def thrust_demand(af: Airframe, vel, acc) -> np.ndarray:
    """Horizontal thrust acceleration (K,) [m/s^2] a perfectly tracked reference needs: |a + drag(v)|."""
    v = np.asarray(vel, float).reshape(-1, 2)
    a = np.asarray(acc, float).reshape(-1, 2)
    out = np.empty(len(v))
    for k in range(len(v)):  # drag depends on the lean, which depends on the thrust: a fixed point
        tx, ty = a[k]
        for _ in range(4):
            dx, dy = _drag(af, v[k, 0], v[k, 1], tx, ty)
            tx, ty = a[k, 0] + dx, a[k, 1] + dy
        out[k] = math.hypot(tx, ty)
    return out


@dataclass(frozen=True)
class Compensated:
    """A reference pre-compensated for an airframe: samples like :class:`planner.reference.Reference`.

    ``base``: the plan's reference; ``t_s`` (K,) / ``offset_m`` (K, 2): the horizontal setpoint offset
    on the grid (its velocity and acceleration are the spline's derivatives); ``predicted_error_m``:
    the model's largest position error over [0, T] when flying the compensated setpoints, and
    ``uncompensated_error_m`` the same for the plain reference; ``iterations`` run."""

    base: object
    airframe: Airframe
    t_s: np.ndarray
    offset_m: np.ndarray
    predicted_error_m: float
    uncompensated_error_m: float
    iterations: int
    peak_thrust_mps2: float
    _spline: object = field(repr=False, compare=False, default=None)

    @property
    def duration_s(self) -> float:
        return self.base.duration_s

    @property
    def kind(self) -> str:
        return f"{self.base.kind}+compensated"

    def sample(self, t):
        t = np.atleast_1d(np.asarray(t, float))
        pos, vel, acc = self.base.sample(t)
        pos, vel, acc = pos.copy(), vel.copy(), acc.copy()
        inside = (t >= self.t_s[0]) & (t <= self.t_s[-1])
        if np.any(inside):
            ti = t[inside]
            pos[inside, :2] += self._spline(ti)
            vel[inside, :2] += self._spline(ti, 1)
            acc[inside, :2] += self._spline(ti, 2)
        return pos, vel, acc

    def to_dict(self) -> dict:
        return {"airframe": self.airframe.name, "iterations": self.iterations,
                "predicted_error_m": self.predicted_error_m, "uncompensated_error_m": self.uncompensated_error_m,
                "max_offset_m": float(np.max(np.linalg.norm(self.offset_m, axis=1))) if len(self.offset_m) else 0.0,
                "peak_thrust_mps2": self.peak_thrust_mps2, "airframe_accel_max_mps2": self.airframe.accel_max_mps2}


def _smooth_offset(t, y, knot_s: float, fade):
    """A quintic least-squares B-spline through ``y * fade`` (K, 2) with knots every ``knot_s``: smooth
    acceleration and continuous jerk for the streamed feed-forward; ``fade`` (K,) is 0 with its first two
    derivatives at both ends, so the stream joins the plain reference smoothly."""
    from scipy.interpolate import make_lsq_spline

    k = 5
    inner = np.arange(t[0] + knot_s, t[-1] - knot_s / 2, knot_s)
    knots = np.concatenate([np.repeat(t[0], k + 1), inner, np.repeat(t[-1], k + 1)])
    return make_lsq_spline(t, y * fade[:, None], knots, k=k, axis=0)


def compensate(reference, af: Airframe, *, lead_in_s: float = 2.0, tail_s: float = 2.0, grid_s: float = 0.01,
               iterations: int = 12, gain: float = 0.8, lead_s: float = 0.1, knot_s: float = 0.2,
               tol_m: float = 0.005, saturate: bool = False) -> Compensated:
    """Setpoints whose closed-loop response under ``af`` is ``reference`` on [0, T] (see the module doc).

    Iterative learning on the model: the offset starts at 0; each iteration flies the model from
    ``lead_in_s`` before t0 (hovering at the start) to ``tail_s`` after T, adds ``gain`` times the position
    error ``lead_s`` later (the loop's delay) and fits a quintic B-spline with knots every ``knot_s``
    (:func:`_smooth_offset`: the offset, its velocity and its acceleration are what is streamed, so they must
    be smooth -- an autopilot's input shaping limits their jerk), zero at both ends so the stream joins the
    plain reference.  Stops at ``tol_m`` or after ``iterations``; the iterate with the smallest error is
    kept.  Deterministic.

    ``saturate``: learn against the lean limit too.  Off by default: how ArduCopter shares a saturated
    thrust between the axes is not in the model, and setpoints learnt against the model's way of saturating
    flew worse on SITL (2.3 m against 0.8 m) than ones learnt without it; the reported
    ``peak_thrust_mps2`` against ``accel_max_mps2`` says when a plan asks the airframe for more than it has."""
    model = af if saturate else replace(af, lean_max_deg=88.0)
    T = float(reference.duration_s)
    t = np.round(np.arange(-lead_in_s, T + tail_s + grid_s / 2, grid_s) / grid_s) * grid_s
    pos, vel, acc = reference.sample(t)
    want = pos[:, :2]
    inside = (t >= 0) & (t <= T)
    x = np.clip(np.minimum((t + lead_in_s) / lead_in_s, (T + tail_s - t) / tail_s), 0.0, 1.0)
    fade = x ** 3 * (10.0 - 15.0 * x + 6.0 * x * x)  # smoothstep: 0, 1 with zero slope and curvature at both ends
    shift = max(1, int(round(lead_s / grid_s)))
    offset = np.zeros_like(want)
    spline = _smooth_offset(t, offset, knot_s, fade)
    best = None
    err0 = math.nan
    done = 0
    for it in range(iterations + 1):
        resp = track(model, t, want + offset, vel[:, :2] + spline(t, 1), acc[:, :2] + spline(t, 2),
                     start=(want[0], vel[0, :2]))
        e = want - resp["pos"]
        worst = float(np.max(np.linalg.norm(e[inside], axis=1)))
        if it == 0:
            err0 = worst
        if best is None or worst < best[0]:
            best = (worst, offset.copy(), spline, float(np.max(np.linalg.norm(resp["thrust"][inside], axis=1))))
        done = it
        if worst <= tol_m or it == iterations:
            break
        ahead = np.vstack([e[shift:], np.repeat(e[-1:], shift, axis=0)])
        spline = _smooth_offset(t, offset + gain * ahead, knot_s, fade)
        offset = spline(t)
    worst, offset, spline, peak = best
    return Compensated(reference, af, t, offset, worst, err0, done, peak, spline)
