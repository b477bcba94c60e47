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
from dataclasses import dataclass, field

import numpy as np

from .tracking_model import GRAVITY, STEP_S, Airframe, LoopState, step, thrust_demand, track

__all__ = ["Airframe", "ARDUCOPTER_SITL", "AIRFRAMES", "LoopState", "step", "track", "compensate", "Compensated",
           "thrust_demand", "GRAVITY", "STEP_S"]

#: ArduCopter 4.5.7 SITL's default quad (``--model +``) under copter.parm's controller and the limits the GCS sets
#: (docs/tracking-model.md): the controller's true gains and filters, SITL's frame drag, inflow and attitude
#: shaping; fitted where marked by benchmarks/ardupilot_calibrate.py.
ARDUCOPTER_SITL = Airframe("arducopter-sitl", drag_per_m=0.0305, momentum_drag_per_s=0.282, thrust_lag_s=0.1616,
                           lean_max_deg=70.0, pos_p=1.217, vel_p=1.7283, vel_i=0.8399, vel_d=0.4374, vel_imax_mps2=10.0,
                           vel_filter_hz=5.0, d_filter_hz=5.0, shaper_accel_mps2=10.0, jerk_max_mps3=40.0,
                           angle_accel_max_dps2=1100.0, hover_throttle=0.345, lean_limit_tc_s=1.0,
                           inflow_per_m=GRAVITY / 580.0, estimate_lag_s=0.0327,
                           source="ArduCopter's structure and SITL's frame (research note); drag, momentum drag, "
                                  "attitude lag, estimate lag and effective PSC gains fitted by "
                                  "benchmarks/ardupilot_calibrate.py to 1x SITL flights of case2-ardupilot (x1-run), "
                                  "case1/2-ardupilot and case1/2-flyable (bench2, 20 m/s, at the lean limit), both copters; "
                                  "hover ThI 0.345 (CTUN, every flight) (the vehicle's PSC_POSXY_P 1, PSC_VELXY_P 2, "
                                  "I 1, D 0.5: the effective gains still absorb missing structure); limits per flight "
                                  "from its PARM records")
#: No drag, no lag: what the ideal point mass and our PX4-like emulator fly (no compensation needed).
IDEAL = Airframe("ideal", thrust_lag_s=1e-6, lean_max_deg=88.0, source="no airframe model")
AIRFRAMES = {a.name: a for a in (ARDUCOPTER_SITL, IDEAL)}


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
        resp = track(af, t, want + offset, vel[:, :2] + spline(t, 1), acc[:, :2] + spline(t, 2),
                     start=(want[0], vel[0, :2]), limits=saturate)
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
