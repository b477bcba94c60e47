"""Vehicle dynamics limits: the one place that says what a flyable track is.

With ``uav.a_max_mps2`` or ``uav.j_max_mps3`` set, a UAV's track is the C2 cubic spline
through its slot points u[0..N], clamped to the boundary velocities
(:mod:`planner.reference`).  It is flyable when, on every slot interval,

* speed: the three Bezier control points of the (quadratic) velocity curve have norm
  <= V_max, so ``|v(t)| <= V_max`` at every instant (convex hull), and therefore also
  ``|u[n] - u[n-1]| <= V_max dt`` (2);
* acceleration: ``|a| <= a_max`` at both knots (acceleration is linear in t between
  knots, so its peak norm is at a knot: exact);
* jerk: ``|j| <= j_max`` (constant per interval: exact);
* boundary states: v(0) and v(T) are the scenario's start/end velocities (by construction)
  and a(0) = a(T) = 0, so the acceleration does not step where the reference meets the
  constant-velocity (hover) states before t0 and after T.

All of these are second-order cones in the slot points and knot velocities, which are
tied together by the linear spline-continuity equations; so P8/P10 stay SOCPs.
:func:`spline_constraints` builds them for cvxpy (normalised units: positions in
D = V_max dt, velocities in V_max, time in dt), :func:`dynamics_violations` checks a
track with the same formulas in SI units, and :func:`shortest_feasible_slots` finds the
shortest mission that the limits allow (for the scenario's cross-field check).
Without limits the paper's kinematics hold: only (2).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .reference import CUBIC, Reference, bezier_mid_velocity, interval_jerk, knot_accelerations

__all__ = ["Limits", "limits_for", "spline_constraints", "dynamics_violations", "DynamicsReport",
           "dynamics_report", "track_feasible", "shortest_feasible_slots", "REL_TOL"]

REL_TOL = 1e-6  # tolerance of the checks, relative to the limit
_SOLVE_MARGIN = 1.0 - 2e-5  # the SOCPs use limits this much tighter, so solver tolerances stay inside REL_TOL


@dataclass(frozen=True)
class Limits:
    """One UAV's limits: V_max; a_max/j_max (None = not limited); boundary velocities (2,)."""

    v_max_mps: float
    a_max_mps2: float | None
    j_max_mps3: float | None
    v_start_mps: np.ndarray
    v_end_mps: np.ndarray

    @property
    def limited(self) -> bool:
        return self.a_max_mps2 is not None or self.j_max_mps3 is not None


def limits_for(sc, uav: str) -> Limits:
    """The limits of ``uav`` ("alice" | "jack") in scenario ``sc``."""
    return Limits(sc.v_max_mps, sc.a_max_mps2, sc.j_max_mps3,
                  np.asarray(getattr(sc, f"{uav}_start_velocity_mps"), float),
                  np.asarray(getattr(sc, f"{uav}_end_velocity_mps"), float))


def spline_constraints(P, V, a_max_n, j_max_n, margin: float = _SOLVE_MARGIN) -> list:
    """Flyability of a normalised spline (h = 1): P, V are (N+1, 2) cvxpy expressions.

    ``a_max_n`` = a_max dt / V_max and ``j_max_n`` = j_max dt^2 / V_max (None or cvxpy
    Parameters/floats); speeds are in units of V_max, so the speed limit is 1.
    """
    import cvxpy as cp  # lazy: plan files and vehicles use this module without a solver

    p0, p1, v0, v1 = P[:-1], P[1:], V[:-1], V[1:]
    a0, a1 = knot_accelerations(p0, p1, v0, v1, 1.0)
    cons = [cp.norm(bezier_mid_velocity(p0, p1, v0, v1, 1.0), 2, axis=1) <= margin,
            cp.norm(V, 2, axis=1) <= margin]
    if P.shape[0] > 2:
        cons.append(a1[:-1] == a0[1:])  # C2: acceleration continuous at interior knots
    # outside [0, T] the reference moves at constant velocity (a hover by default): a = 0 at both ends,
    # or the acceleration would step at t0 and T (infinite jerk) and a jerk-limited vehicle lag behind
    cons += [a0[0] == 0, a1[-1] == 0]
    if a_max_n is not None:
        cons += [cp.norm(a0, 2, axis=1) <= margin * a_max_n, cp.norm(a1[-1:], 2, axis=1) <= margin * a_max_n]
    if j_max_n is not None:
        cons.append(cp.norm(interval_jerk(p0, p1, v0, v1, 1.0), 2, axis=1) <= margin * j_max_n)
    return cons


@dataclass(frozen=True)
class DynamicsReport:
    """Peaks of one continuous reference: speed (exact bound and dense sample), acceleration, jerk."""

    max_speed_mps: float  # max over intervals of the Bezier control-point norms (>= the true peak)
    max_speed_sampled_mps: float
    max_accel_mps2: float  # exact (knots); 0 for linear legs, whose corners are velocity jumps
    max_jerk_mps3: float
    max_velocity_jump_mps: float  # linear reference: the largest velocity change at a slot point


def dynamics_report(ref: Reference, samples_per_slot: int = 16) -> DynamicsReport:
    p, v, h = ref.pos_m, ref.vel_mps, ref.dt_s
    t = np.linspace(0.0, ref.duration_s, samples_per_slot * (len(p) - 1) + 1)
    sampled = float(np.max(np.linalg.norm(ref.sample(t)[1], axis=1)))
    if ref.kind == CUBIC:
        mid = bezier_mid_velocity(p[:-1], p[1:], v[:-1], v[1:], h)
        vmax = float(max(np.max(np.linalg.norm(v, axis=1)), np.max(np.linalg.norm(mid, axis=1), initial=0.0)))
        acc = float(np.max(np.linalg.norm(ref.acc_mps2, axis=1)))
        jerk = float(np.max(np.linalg.norm(ref.jerk_mps3, axis=1), initial=0.0))
        jump = 0.0
    else:
        legs = np.diff(p, axis=0) / h
        vmax = float(np.max(np.linalg.norm(legs, axis=1), initial=0.0))
        acc = jerk = 0.0
        full = np.vstack([np.zeros((1, 2)), legs, np.zeros((1, 2))])
        jump = float(np.max(np.linalg.norm(np.diff(full, axis=0), axis=1)))
    return DynamicsReport(vmax, sampled, acc, jerk, jump)


def dynamics_violations(ref: Reference, lim: Limits, who: str = "", rel_tol: float = REL_TOL) -> list[str]:
    """Breaches of the limits by a cubic reference, one line each naming the slot and the margin."""
    out = []
    if ref.kind != CUBIC:
        return out
    p, v, h = ref.pos_m, ref.vel_mps, ref.dt_s
    tag = f"{who} " if who else ""

    def check(values, limit, what, unit, slot_of):
        norms = np.linalg.norm(values, axis=1)
        bad = np.flatnonzero(norms > limit * (1 + rel_tol))
        if bad.size:
            i = int(bad[np.argmax(norms[bad])])
            out.append(f"{tag}{what} {norms[i]:.6g} {unit} > {limit:g} {unit} at slot {slot_of(i)}"
                       + (f" ({bad.size} slots)" if bad.size > 1 else ""))

    mid = bezier_mid_velocity(p[:-1], p[1:], v[:-1], v[1:], h)
    check(np.vstack([v, mid]), lim.v_max_mps, "speed", "m/s", lambda i: i if i < len(v) else i - len(v) + 1)
    if lim.a_max_mps2 is not None:
        check(ref.acc_mps2, lim.a_max_mps2, "acceleration", "m/s^2", lambda i: i)
    if lim.j_max_mps3 is not None:
        check(ref.jerk_mps3, lim.j_max_mps3, "jerk", "m/s^3", lambda i: i + 1)
    for name, want, got in (("start", lim.v_start_mps, v[0]), ("end", lim.v_end_mps, v[-1])):
        if np.linalg.norm(want - got) > rel_tol * max(lim.v_max_mps, 1.0):
            out.append(f"{tag}{name} velocity {got.tolist()} m/s, expected {want.tolist()} m/s")
    acc = ref.acc_mps2
    a_scale = max(lim.a_max_mps2 or 0.0, lim.v_max_mps / h, 1.0)
    for name, got in (("start", acc[0]), ("end", acc[-1])):
        if np.linalg.norm(got) > 10 * rel_tol * a_scale:
            out.append(f"{tag}{name} acceleration {np.linalg.norm(got):.3g} m/s^2, expected 0 (the reference "
                       "continues at constant velocity outside [0, T])")
    return out


def track_feasible(track_m: np.ndarray, dt_s: float, lim: Limits, rel_tol: float = REL_TOL) -> bool:
    ref = Reference.build(CUBIC, track_m, dt_s, 0.0, lim.v_start_mps, lim.v_end_mps)
    return not dynamics_violations(ref, lim, rel_tol=rel_tol)


# --- shortest mission under the limits (cross-field check of the scenario) ------------------
class _Reach:
    """Feasibility SOCP: a spline from start to end in N slots under the limits (DPP, compiled once per N)."""

    def __init__(self, n_slots: int, use_a: bool, use_j: bool):
        import cvxpy as cp

        self.P = cp.Variable((n_slots + 1, 2))
        self.V = cp.Variable((n_slots + 1, 2))
        self.p = {k: cp.Parameter(2) for k in ("start", "end", "v0", "v1")}
        self.a = cp.Parameter(nonneg=True) if use_a else None
        self.j = cp.Parameter(nonneg=True) if use_j else None
        cons = [self.P[0] == self.p["start"], self.P[-1] == self.p["end"],
                self.V[0] == self.p["v0"], self.V[-1] == self.p["v1"]]
        cons += spline_constraints(self.P, self.V, self.a, self.j, margin=1.0)
        self.problem = cp.Problem(cp.Minimize(0), cons)

    def feasible(self, sc_dt, lim: Limits, start, end) -> bool:
        import cvxpy as cp

        D, vm = lim.v_max_mps * sc_dt, lim.v_max_mps
        self.p["start"].value, self.p["end"].value = np.asarray(start) / D, np.asarray(end) / D
        self.p["v0"].value, self.p["v1"].value = lim.v_start_mps / vm, lim.v_end_mps / vm
        if self.a is not None:
            self.a.value = lim.a_max_mps2 * sc_dt / vm
        if self.j is not None:
            self.j.value = lim.j_max_mps3 * sc_dt**2 / vm
        try:
            with warnings.catch_warnings():  # "inaccurate" near the feasibility edge: the status says it
                warnings.simplefilter("ignore", UserWarning)
                self.problem.solve(solver=cp.CLARABEL, warm_start=False)  # a fresh solver: no history
        except cp.SolverError:
            return False
        return self.problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)


@lru_cache(maxsize=32)
def _reach(n_slots: int, use_a: bool, use_j: bool) -> _Reach:
    return _Reach(n_slots, use_a, use_j)


def _feasible(n, dt, lim, start, end) -> bool:
    return _reach(n, lim.a_max_mps2 is not None, lim.j_max_mps3 is not None).feasible(dt, lim, start, end)


def shortest_feasible_slots(n_slots: int, dt_s: float, lim: Limits, start, end, n_cap: int = 4096) -> int | None:
    """None if N slots suffice; else the smallest N' > N that does (or -1 if none up to ``n_cap``)."""
    if _feasible(n_slots, dt_s, lim, start, end):
        return None
    lo, hi = n_slots, n_slots
    while True:  # bounded: hi doubles up to n_cap
        hi = min(2 * hi, n_cap)
        if _feasible(hi, dt_s, lim, start, end):
            break
        if hi >= n_cap:
            return -1
        lo = hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if _feasible(mid, dt_s, lim, start, end):
            hi = mid
        else:
            lo = mid
    return hi
