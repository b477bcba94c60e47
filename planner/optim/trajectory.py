"""Trajectory subproblems: Alice (P8.t_2) and Jack (P10.t_3), trust-region SCA.

In iteration t, with the beams and the other UAV fixed, the moving UAV's positions
u[1..N-1] solve the second-order cone program (positions in units of D_max so that the
numbers stay near 1; u[0] and u[N] are the fixed end points (1), slot N is flown at
the end point, DESIGN reading 1):

    max  sum_n rho_n^T u[n]                                   (35)/(44), constants dropped
    s.t. ||u[n] - u[n-1]|| <= D_max,  n = 1..N                (2), second-order cones
         g_n^T u[n] >= c_n                                    (41)-(42) / (48), linearised (3)
         ||u[n] - u^(t)[n]|| <= psi                           (43) / (49), trust region
         a_h^T u[n] <= b_h - m,  ||u[n] - c|| <= r - m        geofence (when set), n = 1..N-1

rho_n is the gradient of the true per-slot secrecy rate (:mod:`planner.optim.gradients`)
for slots whose rate is positive and 0 where [.]^+ clips it (there the true objective
does not depend on the position to first order).  The linearised separation is an
inner approximation of (3) (a convex function lies above its tangent), so every
iterate keeps the UAVs apart; when |H_a - H_j| >= d_min, (3) cannot bind (reading 11)
and the linearisation is switched off (g = 0, c = -1) instead of restricting steps.
Under ``mavlink.geofence`` every interior slot point stays inside the fence shrunk by its
margin m (:func:`planner.geofence.planning_margin_m`): one linear row per polygon edge and
slot, one second-order cone per slot for a circle; these are exact (convex), so an iterate
inside the fence keeps the SOCP feasible.  Without a fence the programme has none of these
rows (the data are the same as before the fence existed).

Without dynamics limits the SOCP is assembled as Clarabel data directly
(:meth:`_TrustRegionTrajectory.direct_data`); the flyable plans' version (the C2-spline cones of
:mod:`planner.dynamics`) is a cvxpy problem compiled once per shape.

Beyond the paper's fixed shrink factor (psi <- r psi every iteration): a step is accepted
only if the true ASR (the model) improves; a rejected step shrinks psi by r and is
retried, an accepted one keeps psi, or enlarges it to psi / r (at most
``solver.trust_radius_m``) when its true gain is at least 3/4 of the linear model's (the
usual trust-region rule: a radius that only shrank within a block made the BCD crawl).
Every accepted step is therefore an ascent step and the block is monotone.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import threading

import clarabel
import numpy as np

from ..dynamics import limits_for, spline_constraints, track_feasible
from ..errors import SolverError
from ..geofence import CHECK_TOL_M, cvxpy_constraints, fence_shape, planning_margin_m
from .rates import asr as _model_asr
from .gradients import rate_and_gradients
from .solve import OPTIMAL, SolveStats, assert_dpp, clarabel_solve

__all__ = ["AliceTrajectory", "JackTrajectory", "TrajectoryStep"]

_PSI_MIN_M = 1e-3  # stop shrinking below this trust radius
_GROW_RATIO = 0.75  # an accepted step that gains this share of the predicted gain enlarges psi


@dataclass
class TrajectoryStep:
    """Outcome of one trajectory block."""

    track_m: np.ndarray  # (N+1, 2) the moving UAV's new track
    asr_bps_hz: float
    iterations: int  # conic solves (accepted + rejected)
    accepted: int
    final_radius_m: float


class _TrustRegionTrajectory:
    """Shared SOCP of P8 and P10 for N slots (N - 1 free positions)."""

    block = ""
    who = ""  # "alice" | "jack"

    def __init__(self, n_slots: int, use_a: bool = False, use_j: bool = False, fence_edges: int = 0,
                 fence_circle: bool = False):
        self.n_slots = n_slots
        self.use_a, self.use_j = use_a, use_j
        self.fence_edges, self.fence_circle = fence_edges, fence_circle  # the geofence's shape (0, False: none)
        self.limited = use_a or use_j
        self._lock = threading.Lock()  # the cvxpy problem's Parameters are shared by the threads using this shape
        self._cvx = None

    def _build(self):
        """The cvxpy formulation (built on first use: the flyable plans' path and the tests' reference)."""
        import cvxpy as cp

        n_slots, k = self.n_slots, self.n_slots - 1
        self.U = cp.Variable((k, 2))
        self.p = {
            "rho": cp.Parameter((k, 2)), "u_t": cp.Parameter((k, 2)), "psi": cp.Parameter(nonneg=True),
            "start": cp.Parameter(2), "end": cp.Parameter(2), "sep_g": cp.Parameter((k, 2)), "sep_c": cp.Parameter(k),
        }
        p = self.p
        full = cp.vstack([cp.reshape(p["start"], (1, 2), order="C"), self.U, cp.reshape(p["end"], (1, 2), order="C")])
        cons = [cp.norm(self.U - p["u_t"], 2, axis=1) <= p["psi"],  # (43)/(49)
                cp.sum(cp.multiply(p["sep_g"], self.U), axis=1) >= p["sep_c"]]  # (42)/(48)
        if self.limited:  # flyable plans: the C2 spline's speed/acceleration/jerk cones (planner.dynamics)
            self.V = cp.Variable((n_slots + 1, 2))
            p.update({"v0": cp.Parameter(2), "v1": cp.Parameter(2)})
            self.a = cp.Parameter(nonneg=True) if self.use_a else None
            self.j = cp.Parameter(nonneg=True) if self.use_j else None
            cons += [self.V[0] == p["v0"], self.V[-1] == p["v1"]]
            cons += spline_constraints(full, self.V, self.a, self.j)
        else:
            cons.append(cp.norm(full[1:] - full[:-1], 2, axis=1) <= 1.0)  # (2) in units of D_max
        fence_p, fence_cons = cvxpy_constraints(self.U, self.fence_edges, self.fence_circle)  # none without a fence
        p.update(fence_p)
        cons += fence_cons
        return assert_dpp(cp.Problem(cp.Maximize(cp.sum(cp.multiply(p["rho"], self.U))), cons), self.block)

    @property
    def problem(self):
        with self._lock:
            if self._cvx is None:
                self._cvx = self._build()
        return self._cvx

    @classmethod
    def compiled(cls, n_slots: int, use_a: bool = False, use_j: bool = False, fence_edges: int = 0,
                 fence_circle: bool = False):
        return _compiled(cls, n_slots, use_a, use_j, fence_edges, fence_circle)

    @classmethod
    def for_scenario(cls, sc):
        return cls.compiled(sc.n_slots, sc.a_max_mps2 is not None, sc.j_max_mps3 is not None, *fence_shape(sc.geofence))

    def _fence(self, sc) -> dict:
        """The shrunk geofence's data in units of D_max ({} without one)."""
        if sc.geofence is None:
            return {}
        inner = sc.geofence.inner(planning_margin_m(sc.geofence, sc.d_max_m), sc.d_max_m)
        if inner.shape != (self.fence_edges, self.fence_circle):  # for_scenario picks the right shape
            raise ValueError(f"{self.block}: compiled for a fence of shape {(self.fence_edges, self.fence_circle)}, "
                             f"not this scenario's {inner.shape}")
        return inner.values()

    def _limits(self, sc) -> dict:
        """The dynamics parameters of the flyable formulation (normalised), {} without limits."""
        if not self.limited:
            return {}
        lim = limits_for(sc, self.who)
        vm = sc.v_max_mps
        v = {"v0": lim.v_start_mps / vm, "v1": lim.v_end_mps / vm}
        if self.use_a:
            v["a"] = lim.a_max_mps2 * sc.dt_s / vm
        if self.use_j:
            v["j"] = lim.j_max_mps3 * sc.dt_s**2 / vm
        return v

    # --- the moving UAV's view of the scenario --------------------------------------------
    def _ends(self, sc):
        return (sc.alice_start_m, sc.alice_end_m) if self.who == "alice" else (sc.jack_start_m, sc.jack_end_m)

    def _gradient(self, rate, grad_a, grad_j):
        return grad_a if self.who == "alice" else grad_j

    def _asr(self, sc, mine_full, other_full, W_a, W_j) -> float:
        a, j = (mine_full, other_full) if self.who == "alice" else (other_full, mine_full)
        return _model_asr(sc, a[1:], j[1:], W_a, W_j)

    # --- the block ---------------------------------------------------------------------------
    def optimise(self, sc, mine_full, other_full, W_a, W_j, stats: SolveStats, max_iter: int | None = None,
                 radius_m: float | None = None) -> TrajectoryStep:
        """Trust-region SCA on the moving UAV's track (N+1, 2), the other track and beams fixed."""
        n, D = sc.n_slots, sc.d_max_m
        mine = np.array(mine_full, dtype=float)
        asr = self._asr(sc, mine, other_full, W_a, W_j)
        start, end = self._ends(sc)
        if n < 2 or np.linalg.norm(end - start) >= n * D * (1 - 1e-9):
            return TrajectoryStep(mine, asr, 0, 0, 0.0)  # a single feasible track (or none free)
        v = {"start": start / D, "end": end / D, **self._limits(sc), **self._fence(sc)}  # this call's data
        psi = sc.trust_radius_m if radius_m is None else radius_m
        max_iter = sc.sca_max_iter if max_iter is None else max_iter
        dh2 = (sc.h_a_m - sc.h_j_m) ** 2
        sep_binds = dh2 < sc.d_min_m**2
        iters = accepted = 0
        rate = grad = None
        while iters < max_iter and psi >= _PSI_MIN_M:
            if grad is None:
                a, j = (mine, other_full) if self.who == "alice" else (other_full, mine)
                rate, ga, gj = rate_and_gradients(sc, a[1:-1], j[1:-1], W_a[:-1], W_j[:-1])
                grad = np.where((rate > 0)[:, None], self._gradient(rate, ga, gj), 0.0)
                if not np.any(grad):
                    break  # every free slot clipped at 0 or stationary
                v["rho"] = grad * D / max(np.max(np.abs(grad * D)), 1e-300)  # scale-free objective
                x_t = mine[1:-1] / D
                v["u_t"] = x_t
                if sep_binds:  # (42)/(48): ||x_t - y||^2 + 2 (x_t - y)^T (x - x_t) + dh^2 >= d_min^2
                    y = other_full[1:-1] / D
                    g = 2.0 * (x_t - y)
                    v["sep_g"] = g
                    v["sep_c"] = (sc.d_min_m**2 - dh2) / D**2 - np.sum((x_t - y) ** 2, 1) + np.sum(g * x_t, 1)
                else:
                    v["sep_g"] = np.zeros_like(x_t)
                    v["sep_c"] = -np.ones(len(x_t))
            status, U = self._solve(v, psi / D, stats)
            iters += 1
            if status != OPTIMAL:  # retry once with a smaller trust region, then give up
                psi *= sc.trust_shrink
                status, U = self._solve(v, psi / D, stats)
                iters += 1
                if status != OPTIMAL:
                    raise SolverError(f"{self.block} ({self.who}'s trajectory): Clarabel status {status!r} at "
                                      f"SCA iteration {iters} (all slots 1..{n - 1} are coupled), radius {psi:.3g} m")
            cand = mine.copy()
            cand[1:-1] = U * D
            cand_asr = self._asr(sc, cand, other_full, W_a, W_j)
            if cand_asr > asr + 1e-12 and self._feasible(sc, cand, other_full):
                gain = cand_asr - asr
                predicted = float(np.sum(grad * (cand[1:-1] - mine[1:-1]))) / n  # the linear model's gain
                if gain >= _GROW_RATIO * predicted:  # the model is good out to psi: trust it further
                    psi = min(psi / sc.trust_shrink, sc.trust_radius_m)
                mine, asr, grad = cand, cand_asr, None
                accepted += 1
                if gain < sc.sca_tol:
                    break
            else:
                psi *= sc.trust_shrink
        return TrajectoryStep(mine, asr, iters, accepted, psi)

    def _solve(self, v: dict, psi_n: float, stats: SolveStats):
        """One conic solve with the data ``v`` at trust radius ``psi_n`` (units of D_max): (status, U or None).

        Without dynamics limits the SOCP is handed to Clarabel directly (:meth:`direct_data`);
        with them, the compiled cvxpy problem (the C2-spline cones of planner.dynamics) is solved."""
        if self.limited:
            problem = self.problem
            with self._lock:
                for key, val in {**v, "psi": psi_n}.items():
                    if key in ("a", "j"):
                        getattr(self, key).value = val
                    else:
                        self.p[key].value = val
                status = stats.solve(problem, self.block)
                return status, (np.array(self.U.value) if status == OPTIMAL else None)
        q, A, b, cones = self.direct_data(v, psi_n)
        status, x = clarabel_solve(q, A, b, cones)
        stats.record(self.block, status)
        return status, (x.reshape(-1, 2) if status == OPTIMAL else None)

    def direct_data(self, v: dict, psi: float):
        """The SOCP of the module docstring as Clarabel data (x = U row by row):
        min -rho . U  s.t.  (sep_g . U_n >= sep_c) [rows that can bind], ||U_n - u_t,n|| <= psi,
        ||u[n] - u[n-1]|| <= 1 (n = 1..N, u[0] = start, u[N] = end); under a geofence also
        fence_A U_n <= fence_b (after the separation rows) and ||U_n - fence_c|| <= fence_r (after the
        speed cones), so the fence-free data are unchanged."""
        k = self.n_slots - 1
        nv = 2 * k
        rho, u_t = np.asarray(v["rho"], float), np.asarray(v["u_t"], float)
        g, c = np.asarray(v["sep_g"], float), np.asarray(v["sep_c"], float)
        start, end = np.asarray(v["start"], float), np.asarray(v["end"], float)
        sep = np.flatnonzero(np.any(g != 0, axis=1) | (c > 0))  # g = 0, c = -1 (reading 11) cannot bind
        n_sep, n_soc = len(sep), k + self.n_slots
        rows = n_sep + 3 * n_soc
        A = np.zeros((rows, nv))
        b = np.zeros(rows)
        cols = np.arange(k)
        A[np.arange(n_sep), 2 * sep], A[np.arange(n_sep), 2 * sep + 1] = -g[sep, 0], -g[sep, 1]
        b[:n_sep] = -c[sep]
        r0 = n_sep + 3 * cols  # trust region (43)/(49): (psi, U_n - u_t,n) in SOC
        b[r0] = psi
        A[r0 + 1, 2 * cols], A[r0 + 2, 2 * cols + 1] = -1.0, -1.0
        b[r0 + 1], b[r0 + 2] = -u_t[:, 0], -u_t[:, 1]
        r1 = n_sep + 3 * k + 3 * np.arange(self.n_slots)  # speed (2): (1, u[n] - u[n-1]) in SOC
        b[r1] = 1.0
        for d in (0, 1):
            A[r1[:-1] + 1 + d, 2 * cols + d] = -1.0  # + u[n] (n = 1..N-1 are the variables)
            A[r1[1:] + 1 + d, 2 * cols + d] = 1.0  # - u[n-1]
            b[r1[0] + 1 + d] = -start[d]
            b[r1[-1] + 1 + d] = end[d]
        cones = ([clarabel.NonnegativeConeT(n_sep)] if n_sep else []) + [clarabel.SecondOrderConeT(3)] * n_soc
        if "fence_b" in v:  # polygon: row (n, h) is A_h U_n <= b_h, inserted after the separation rows
            fA, fb = np.asarray(v["fence_A"], float), np.asarray(v["fence_b"], float)
            H = len(fb)
            slot, h = np.divmod(np.arange(k * H), H)
            L = np.zeros((k * H, nv))
            L[np.arange(k * H), 2 * slot], L[np.arange(k * H), 2 * slot + 1] = fA[h, 0], fA[h, 1]
            A, b = np.vstack([A[:n_sep], L, A[n_sep:]]), np.concatenate([b[:n_sep], fb[h], b[n_sep:]])
            cones = [clarabel.NonnegativeConeT(n_sep + k * H)] + cones[1 if n_sep else 0:]
        if "fence_c" in v:  # circle: (r, U_n - c) in SOC per slot, after the speed cones
            c = np.asarray(v["fence_c"], float)
            C = np.zeros((3 * k, nv))
            C[3 * cols + 1, 2 * cols], C[3 * cols + 2, 2 * cols + 1] = -1.0, -1.0
            cb = np.tile([float(v["fence_r"]), -c[0], -c[1]], k)
            A, b = np.vstack([A, C]), np.concatenate([b, cb])
            cones = cones + [clarabel.SecondOrderConeT(3)] * k
        return -rho.reshape(-1), A, b, cones

    def _feasible(self, sc, mine, other) -> bool:
        """(2) and (3) on the candidate, with the model's tolerances; the dynamics limits when set."""
        step = np.linalg.norm(np.diff(mine, axis=0), axis=1)
        if np.any(step > sc.d_max_m * (1 + 1e-7) + 1e-7):
            return False
        if self.limited and not track_feasible(mine, sc.dt_s, limits_for(sc, self.who)):
            return False
        if sc.geofence is not None and np.any(sc.geofence.outside_m(mine) > -sc.geofence.margin_m + CHECK_TOL_M):
            return False
        sep2 = np.sum((mine[1:] - other[1:]) ** 2, axis=1) + (sc.h_a_m - sc.h_j_m) ** 2
        return bool(np.all(sep2 >= (sc.d_min_m * (1 - 1e-7)) ** 2))


@lru_cache(maxsize=64)  # one compiled problem per (UAV, N, limits, fence) shape
def _compiled(cls, n_slots, use_a=False, use_j=False, fence_edges=0, fence_circle=False):
    return cls(n_slots, use_a, use_j, fence_edges, fence_circle)


class AliceTrajectory(_TrustRegionTrajectory):
    """(P8.t_2): Alice's trajectory for fixed beams and Jack's trajectory."""

    block = "P8"
    who = "alice"


class JackTrajectory(_TrustRegionTrajectory):
    """(P10.t_3): Jack's trajectory for fixed beams and Alice's trajectory."""

    block = "P10"
    who = "jack"
