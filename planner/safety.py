"""Is a plan safe to fly?  The checks of the pre-flight gate, one problem per breach.

:func:`safety_problems` checks a plan's continuous reference -- what the vehicles are asked
to fly, not only the slot points -- against:

- **separation**: the 3-D distance between Alice and Jack >= d_min (3), at the slot points
  and between them (exact for straight legs: the minimum of a quadratic per leg; a dense
  sampling of 64 points per slot for splines);
- **speed**: V_max (2) (the leg speed of straight legs; the spline's Bezier bound);
- **acceleration / jerk**: uav.a_max_mps2 / uav.j_max_mps3 where set (spline knots, per-interval jerk);
- **geofence**: mavlink.geofence, horizontally on the reference (slot points for straight legs
  -- a leg between two inside points stays inside a convex fence -- dense samples for
  splines) and the fixed altitudes against its limits;
- **home distance**: with the home each vehicle reports (``homes``), no reference point
  farther than mavlink.max_home_distance_m from it.

Each :class:`SafetyProblem` names the UAV, the slot, the value and the limit.  A separation
below :data:`HARD_FLOOR_M` is ``hard``: :func:`check_plan_safe` refuses it even when forced
(so does non-finite data, which :func:`planner.plan.load_plan` already refuses to read).
:func:`check_plan_safe` is the gate itself, called by the one GCS path
(:func:`mavlink_bridge.uploader.upload_plan`) that `upload`, `run` and `fly` share; `plan`
prints :func:`unsafe_note` in its summary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .dynamics import REL_TOL
from .errors import A2GError
from .reference import CUBIC, bezier_mid_velocity

__all__ = ["SafetyProblem", "SafetyRefusal", "safety_problems", "check_plan_safe", "unsafe_note", "HARD_FLOOR_M",
           "SAMPLES_PER_SLOT"]

HARD_FLOOR_M = 5.0  # a 3-D separation below this is refused even with --force
SAMPLES_PER_SLOT = 64  # dense sampling of spline references (separation, fence, home distance)
_ABS_TOL_M = 1e-6


@dataclass(frozen=True)
class SafetyProblem:
    """One breach: ``check`` (separation, speed, acceleration, jerk, geofence, altitude, home), the UAV
    ("Alice", "Jack" or "Alice-Jack"), where (slot n, time since t0), the value and the limit."""

    check: str
    uav: str
    slot: int
    t_s: float
    value: float
    limit: float
    unit: str
    relation: str  # "<" or ">": value relation limit is the breach
    hard: bool = False
    detail: str = ""
    dt_s: float = 0.0  # slot length: a time off the slot points is "on the leg to slot n"

    @property
    def where(self) -> str:
        return _where(self.slot, self.t_s, self.dt_s)

    def line(self) -> str:
        if not math.isfinite(self.value):
            return f"{self.uav}: {self.check}: {self.detail}"
        what = {"separation": "3-D separation", "geofence": "outside the geofence by"}.get(self.check, self.check)
        limit = {"separation": "d_min", "speed": "V_max", "acceleration": "a_max", "jerk": "j_max",
                 "home": "mavlink.max_home_distance_m"}.get(self.check, "limit")
        if self.check == "geofence":
            text = f"{self.uav}: {what} {self.value:.2f} {self.unit} {self.where}"
        else:
            text = (f"{self.uav}: {what} {self.value:.2f} {self.unit} {self.relation} {limit} "
                    f"{self.limit:g} {self.unit} {self.where}")
        if self.detail:
            text += f" ({self.detail})"
        if self.hard:
            text += f" [below the {HARD_FLOOR_M:g} m hard floor: --force cannot override]"
        return text


class SafetyRefusal(A2GError):
    """The gate refused a plan; ``problems`` says why (one line each)."""

    def __init__(self, problems, forced: bool = False):
        self.problems = list(problems)
        hard = [p for p in self.problems if p.hard]
        head = (f"refused: {len(self.problems)} safety problem(s), nothing was sent"
                + ("; --force does not override the hard ones" if forced and hard else
                   "; --force sends it anyway (except a separation below "
                   f"{HARD_FLOOR_M:g} m)" if not forced else ""))
        # one line (the first problem, which a log or a one-line reader still sees), every problem below it
        first = self.problems[0].line() if self.problems else ""
        more = f" (+{len(self.problems) - 1} more below)" if len(self.problems) > 1 else ""
        super().__init__(f"{head}: {first}{more}")
        self.details = tuple(p.line() for p in self.problems)


def _where(slot: int, t_s: float, dt_s: float = 0.0) -> str:
    if slot == 0 and t_s == 0.0:
        return "from the start"
    if dt_s > 0 and abs(t_s - slot * dt_s) > 1e-9 * max(1.0, t_s):
        return f"on the leg to slot {slot} (t = {t_s:.2f} s)"
    return f"at slot {slot} (t = {t_s:.2f} s)"


def _slot_of(t_s, dt_s):
    """The slot a time belongs to: the slot point it is at, else the slot the leg arrives at."""
    return int(math.ceil(t_s / dt_s - 1e-9))


def _dense_times(sc, per_slot: int) -> np.ndarray:
    return np.linspace(0.0, sc.t_s, per_slot * sc.n_slots + 1)


def _separation(plan, sc) -> list[SafetyProblem]:
    ra, rj = plan.reference("alice"), plan.reference("jack")
    dh2 = (ra.alt_m - rj.alt_m) ** 2
    if ra.kind == CUBIC or rj.kind == CUBIC:
        t = _dense_times(sc, SAMPLES_PER_SLOT)
        d = np.sqrt(np.sum((ra.sample(t)[0][:, :2] - rj.sample(t)[0][:, :2]) ** 2, axis=1) + dh2)
        i = int(np.argmin(d))
        d_min, t_min = float(d[i]), float(t[i])
        legs = np.flatnonzero(d.reshape(-1)[1:].reshape(sc.n_slots, SAMPLES_PER_SLOT).min(axis=1)
                              < sc.d_min_m * (1 - REL_TOL) - _ABS_TOL_M)
    else:  # straight legs: the relative position is linear in time on each leg; minimise the quadratic
        r = ra.pos_m - rj.pos_m  # (N+1, 2)
        r0, dr = r[:-1], np.diff(r, axis=0)
        s = np.clip(-np.sum(r0 * dr, axis=1) / np.maximum(np.sum(dr * dr, axis=1), 1e-300), 0.0, 1.0)
        d_leg = np.sqrt(np.sum((r0 + s[:, None] * dr) ** 2, axis=1) + dh2)
        k = int(np.argmin(d_leg))
        d_min, t_min = float(d_leg[k]), float((k + s[k]) * sc.dt_s)
        legs = np.flatnonzero(d_leg < sc.d_min_m * (1 - REL_TOL) - _ABS_TOL_M)
    if d_min >= sc.d_min_m * (1 - REL_TOL) - _ABS_TOL_M:
        return []
    more = f"{legs.size} of {sc.n_slots} legs" if legs.size > 1 else ""
    return [SafetyProblem("separation", "Alice-Jack", _slot_of(t_min, sc.dt_s), t_min, d_min, sc.d_min_m, "m", "<",
                          hard=d_min < HARD_FLOOR_M, detail=more, dt_s=sc.dt_s)]


def _worst(check, uav, values, limit, unit, slots, times, dt_s: float = 0.0) -> list[SafetyProblem]:
    bad = np.flatnonzero(values > limit * (1 + REL_TOL) + 1e-9)
    if not bad.size:
        return []
    i = int(bad[np.argmax(values[bad])])
    detail = f"{bad.size} points" if bad.size > 1 else ""
    return [SafetyProblem(check, uav, int(slots[i]), float(times[i]), float(values[i]), limit, unit, ">", detail=detail,
                          dt_s=dt_s)]


def _dynamics(plan, sc, uav: str) -> list[SafetyProblem]:
    ref = plan.reference(uav)
    who = uav.capitalize()
    p, v, h = ref.pos_m, ref.vel_mps, ref.dt_s
    n = np.arange(1, len(p))
    out = []
    if ref.kind == CUBIC:
        mid = bezier_mid_velocity(p[:-1], p[1:], v[:-1], v[1:], h)
        speeds = np.concatenate([np.linalg.norm(v, axis=1), np.linalg.norm(mid, axis=1)])
        slots = np.concatenate([np.arange(len(p)), n])
        times = np.concatenate([ref.t_s, (n - 0.5) * h])
        out += _worst("speed", who, speeds, sc.v_max_mps, "m/s", slots, times, h)
        if sc.a_max_mps2 is not None:
            out += _worst("acceleration", who, np.linalg.norm(ref.acc_mps2, axis=1), sc.a_max_mps2, "m/s^2",
                          np.arange(len(p)), ref.t_s)
        if sc.j_max_mps3 is not None:
            out += _worst("jerk", who, np.linalg.norm(ref.jerk_mps3, axis=1), sc.j_max_mps3, "m/s^3", n, (n - 0.5) * h, h)
    else:
        legs = np.linalg.norm(np.diff(p, axis=0), axis=1) / h
        out += _worst("speed", who, legs, sc.v_max_mps, "m/s", n, (n - 0.5) * h, h)
    return out


def _points(ref, sc):
    """(times, horizontal positions) where a horizontal check must hold: slot points of straight legs
    (a convex check holds on a leg if it holds at both ends), dense samples of splines."""
    if ref.kind == CUBIC:
        t = _dense_times(sc, SAMPLES_PER_SLOT)
        return t, ref.sample(t)[0][:, :2]
    return ref.t_s, ref.pos_m


def _fence(plan, sc, uav: str) -> list[SafetyProblem]:
    fence = sc.geofence
    if fence is None:
        return []
    ref = plan.reference(uav)
    who = uav.capitalize()
    out = []
    why = fence.altitude_problem(ref.alt_m)
    if why:
        lim = fence.max_alt_m if ">" in why else fence.min_alt_m
        out.append(SafetyProblem("altitude", who, 0, 0.0, ref.alt_m, lim, "m", ">" if ">" in why else "<",
                                 detail="geofence altitude limit, the whole flight"))
    t, xy = _points(ref, sc)
    d = fence.outside_m(xy)
    bad = np.flatnonzero(d > _ABS_TOL_M)
    if bad.size:
        i = int(bad[np.argmax(d[bad])])
        out.append(SafetyProblem("geofence", who, _slot_of(t[i], sc.dt_s), float(t[i]), float(d[i]), 0.0, "m", ">",
                                 detail=f"{bad.size} points outside" if bad.size > 1 else "", dt_s=sc.dt_s))
    return out


def _home(plan, sc, uav: str, home_xy) -> list[SafetyProblem]:
    ref = plan.reference(uav)
    t, xy = _points(ref, sc)  # the farthest point of a straight leg from home is one of its ends
    d = np.linalg.norm(xy - np.asarray(home_xy, float)[:2], axis=1)
    return _worst("home", uav.capitalize(), d, sc.max_home_distance_m, "m", [_slot_of(x, sc.dt_s) for x in t], t,
                  sc.dt_s)


def safety_problems(plan, homes: dict | None = None) -> list[SafetyProblem]:
    """Every breach of the plan's reference (module docstring); ``homes``: {"alice": (x, y[, z]) ENU m, ...}
    as the vehicles report them (None: no home-distance check)."""
    sc = plan.scenario
    out: list[SafetyProblem] = []
    if plan.jack_m is not None:
        out += _separation(plan, sc)
    for u in plan.uavs:
        out += _dynamics(plan, sc, u)
        out += _fence(plan, sc, u)
        if homes is not None and homes.get(u) is not None:
            out += _home(plan, sc, u, homes[u])
    return out


def check_plan_safe(plan, *, force: bool = False, homes: dict | None = None, extra=()) -> list[SafetyProblem]:
    """The pre-flight gate: raises :class:`SafetyRefusal` (exit 2, nothing sent) if the plan breaks a limit,
    unless ``force`` -- which never overrides a ``hard`` problem.  ``extra``: problems found elsewhere (e.g.
    a vehicle that reports no home).  Returns the problems forced through (to be printed as warnings)."""
    problems = safety_problems(plan, homes) + list(extra)
    if problems and (not force or any(p.hard for p in problems)):
        raise SafetyRefusal(problems, forced=force)
    return problems


def unsafe_note(plan) -> str | None:
    """``unsafe: separation 2.17 m < 20 m at slot 9 (+2 more)`` for the summary of `plan`, or None if safe."""
    problems = safety_problems(plan)
    if not problems:
        return None
    p = problems[0]
    first = (f"{p.check} {p.value:.2f} {p.unit} outside {p.where}" if p.check == "geofence" else
             f"{p.check} {p.value:.2f} {p.unit} {p.relation} {p.limit:g} {p.unit} {p.where}")
    return "unsafe: " + first + (f" (+{len(problems) - 1} more)" if len(problems) > 1 else "")
