"""The ``fast`` scheme's trajectory SOCPs, written straight to Clarabel (no cvxpy).

The variables are both UAVs' interior slot points u[1..N-1] (the ends are fixed (1)),
in units of D = V_max dt.  Every constraint is a linear map of the full tracks, built
once per scenario from the one source of truth of the kinematics:

* ideal kinematics (2): |u[n] - u[n-1]| <= D per leg;
* under ``uav.a_max_mps2`` / ``uav.j_max_mps3``: the cones of
  :func:`planner.dynamics.spline_constraints` (speed through the Bezier hull, knot
  accelerations, per-interval jerk, a(0) = a(T) = 0).  The clamped spline's knot
  velocities are linear in the slot points; their matrix is
  :func:`planner.reference.spline_velocities` applied to unit vectors, so the SOCP and the
  checks use the same formulas;
* geofence (``mavlink.geofence``, when set): every interior slot point inside the fence shrunk
  by its margin (:func:`planner.geofence.planning_margin_m`): one linear row per polygon edge
  and slot, ``a_h^T u[n] <= b_h - margin``, and one second-order cone per slot for a circle,
  ``|u[n] - c| <= r - margin`` (fixed rows; without a fence the programme has none of them);
* separation (3), linearised at the current point: e_n^T (u_a[n] - u_j[n]) >= sqrt(d_min^2
  - (H_a - H_j)^2) with e_n the unit vector between the UAVs (an inner approximation);
* separation between the slot points (beyond the paper's (3), so the pre-flight gate's
  continuous check holds): on each leg the relative position Alice - Jack is a straight line
  (ideal kinematics) or a cubic Bezier curve (splines) whose control points are linear in
  the variables; all of them in the half-plane e_l^T r >= sep, e_l the unit vector to the
  leg's control hull's point closest to the origin at the current point, keeps the whole
  leg at least sep apart (the curve lies in the hull).  The current point is feasible
  whenever its legs are (e_l separates the hull from the disc).  Only when the altitudes
  alone do not keep d_min (sep > 0), so the shipped missions' programmes are unchanged;
* a box trust region around the current point.

:class:`TrackProgram` holds the fixed rows; :meth:`TrackProgram.solve` adds the moving
ones (objective, separation, trust region) and calls Clarabel with one thread, so the
result does not depend on the machine's thread count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..dynamics import _SOLVE_MARGIN, limits_for
from ..errors import SolverError
from ..geofence import planning_margin_m
from ..reference import bezier_mid_velocity, interval_jerk, knot_accelerations, spline_velocities

__all__ = ["TrackProgram", "CLARABEL_SETTINGS"]

# every direct Clarabel solve of the fast scheme (recorded in the plan's solver section)
CLARABEL_SETTINGS = {"max_threads": 1, "verbose": False, "max_iter": 200}


@dataclass
class _Rows:
    """Linear rows on one UAV's full normalised state X = [P (N+1); V (N+1)] per coordinate."""

    eq: np.ndarray  # (m0, 2N+2): eq X = 0 (both coordinates)
    soc: np.ndarray  # (k, 2N+2): |soc_r X| <= lim_r (the two coordinates form the cone)
    lim: np.ndarray  # (k,)


def _uav_rows(sc, uav: str) -> tuple[_Rows, np.ndarray, np.ndarray]:
    """The kinematic rows of one UAV, and its fixed boundary velocities (2,) in units of V_max."""
    n = sc.n_slots
    lim = limits_for(sc, uav)
    eye = np.eye(n + 1)
    zero = np.zeros((n + 1, n + 1))
    EP, EV = np.hstack([eye, zero]), np.hstack([zero, eye])
    v0, v1 = lim.v_start_mps / lim.v_max_mps, lim.v_end_mps / lim.v_max_mps
    if not sc.has_dynamics_limits:  # ideal kinematics (2): |P[n] - P[n-1]| <= 1
        return _Rows(np.zeros((0, 2 * n + 2)), EP[1:] - EP[:-1], np.full(n, _SOLVE_MARGIN)), v0, v1
    h = 1.0  # time in dt, velocity in V_max: the spline of P with h = 1
    p0, p1, w0, w1 = EP[:-1], EP[1:], EV[:-1], EV[1:]
    a0, a1 = knot_accelerations(p0, p1, w0, w1, h)
    # C2 at interior knots, and a(0) = a(T) = 0 (the reference meets the constant-velocity
    # states outside [0, T] without an acceleration step)
    eq = np.vstack([a1[:-1] - a0[1:], a0[:1], a1[-1:]])
    soc, lims = [EV, bezier_mid_velocity(p0, p1, w0, w1, h)], [np.full(n + 1, _SOLVE_MARGIN), np.full(n, _SOLVE_MARGIN)]
    if lim.a_max_mps2 is not None:
        an = lim.a_max_mps2 * sc.dt_s / lim.v_max_mps
        soc += [a0, a1[-1:]]
        lims += [np.full(n, _SOLVE_MARGIN * an), np.full(1, _SOLVE_MARGIN * an)]
    if lim.j_max_mps3 is not None:
        jn = lim.j_max_mps3 * sc.dt_s**2 / lim.v_max_mps
        soc.append(interval_jerk(p0, p1, w0, w1, h))
        lims.append(np.full(n, _SOLVE_MARGIN * jn))
    return _Rows(eq, np.vstack(soc), np.concatenate(lims)), v0, v1


class TrackProgram:
    """The fixed part of the SOCP over both UAVs' interior points (one per scenario).

    Variables (units of D, and of V_max for velocities): per UAV and coordinate the
    interior slot points, then (cubic references only) the interior knot velocities,
    tied to the points by the spline's continuity equations.
    """

    def __init__(self, sc):
        self.sc = sc
        self.n = n = sc.n_slots
        self.D = sc.v_max_mps * sc.dt_s
        self.k = k = n - 1  # interior points per UAV
        self.cubic = bool(sc.has_dynamics_limits)
        self.nv = (8 if self.cubic else 4) * k
        self.fixed = {"alice": (np.asarray(sc.alice_start_m, float), np.asarray(sc.alice_end_m, float)),
                      "jack": (np.asarray(sc.jack_start_m, float), np.asarray(sc.jack_end_m, float))}
        self.sep = float(np.sqrt(max(sc.d_min_m**2 - (sc.h_a_m - sc.h_j_m) ** 2, 0.0))) / self.D
        self.v_bounds = {}
        eq_A, eq_b, soc_A, soc_b = [], [], [], []
        for w, uav in enumerate(("alice", "jack")):
            rows, v0, v1 = _uav_rows(sc, uav)
            self.v_bounds[uav] = (v0, v1)
            start, end = (x / self.D for x in self.fixed[uav])
            const = {}
            for name, M in (("eq", rows.eq), ("soc", rows.soc)):
                # constant part: the fixed end points and boundary velocities
                c = M[:, :1] * start + M[:, n:n + 1] * end
                c = c + M[:, n + 1:n + 2] * v0 + M[:, 2 * n + 1:] * v1
                const[name] = c  # (m, 2)
            for coord in range(2):
                if len(rows.eq):
                    eq_A.append(self._place(rows.eq, w, coord))
                    eq_b.append(-const["eq"][:, coord])  # s = b - A z = 0  <->  M X = 0
            m = len(rows.lim)
            # SOC r: (lim_r, M_r X_x, M_r X_y) = b - A z  ->  A = -(variable part), b = (lim, const)
            t_rows = sp.csr_matrix((m, self.nv))
            blocks = sp.vstack([t_rows, -self._place(rows.soc, w, 0), -self._place(rows.soc, w, 1)]).tocsr()
            perm = np.arange(3 * m).reshape(3, m).T.ravel()  # interleave (t_r, x_r, y_r)
            soc_A.append(blocks[perm])
            soc_b.append(np.stack([rows.lim, const["soc"][:, 0], const["soc"][:, 1]], axis=1).ravel())
        self.A_fence = self.b_fence = None  # the fence's linear rows (s = b - A z >= 0), None without a polygon
        if sc.geofence is not None:
            inner = sc.geofence.inner(planning_margin_m(sc.geofence, sc.d_max_m), self.D)
            lin, cones = self._fence_rows(inner)
            if lin is not None:
                self.A_fence, self.b_fence = lin
            if cones is not None:  # after the kinematic cones, so the fence-free data keep their order
                soc_A.append(cones[0])
                soc_b.append(cones[1])
        self._legs = self._leg_rows() if self.sep > 0 else None
        self.A_eq = sp.vstack(eq_A).tocsc() if eq_A else sp.csc_matrix((0, self.nv))
        self.b_eq = np.concatenate(eq_b) if eq_b else np.zeros(0)
        self.A_soc = sp.vstack(soc_A).tocsc()
        self.b_soc = np.concatenate(soc_b)
        self.n_soc = len(self.b_soc) // 3

    def _fence_rows(self, inner):
        """The shrunk fence on both UAVs' interior points: ((A, b) of ``A z <= b`` or None, (A, b) of the
        circle's cones (r, u - c) in SOC or None), vectorised over slots and edges."""
        k, H = self.k, inner.n_halfplanes
        slot = np.arange(k)
        lin = cones = None
        if H:
            h, i = np.divmod(np.arange(H * k), k)  # row h k + i: edge h at interior slot i
            r = np.arange(H * k)
            vals, rows = np.concatenate([inner.A[h, 0], inner.A[h, 1]]), np.concatenate([r, r])
            cols = [np.concatenate([self._pcol(w, 0) + i, self._pcol(w, 1) + i]) for w in range(2)]
            blocks = [sp.coo_matrix((vals, (rows, cols[w])), shape=(H * k, self.nv)).tocsr() for w in range(2)]
            lin = (sp.vstack(blocks).tocsr(), np.tile(inner.b[h], 2))
        if inner.has_circle:
            r3 = 3 * slot  # cone i: (radius, x_i - cx, y_i - cy) = b - A z
            cols = [np.concatenate([self._pcol(w, 0) + slot, self._pcol(w, 1) + slot]) for w in range(2)]
            blocks = [sp.coo_matrix((-np.ones(2 * k), (np.concatenate([r3 + 1, r3 + 2]), cols[w])),
                                    shape=(3 * k, self.nv)).tocsr() for w in range(2)]
            cone_b = np.tile([inner.radius, -inner.center[0], -inner.center[1]], 2 * k)
            cones = (sp.vstack(blocks).tocsr(), cone_b)
        return lin, cones

    def _leg_rows(self):
        """Relative control points Alice - Jack of every leg as (Rx, Ry, Rc, fixed, per_leg): row r is
        ``(Rx_r z, Ry_r z) + Rc_r`` (units of D); ``per_leg`` control points per leg, legs in order."""
        n = self.n
        eye = np.eye(n + 1)
        EP = np.hstack([eye, np.zeros((n + 1, n + 1))])
        EV = np.hstack([np.zeros((n + 1, n + 1)), eye])
        if self.cubic:  # Bezier control points of leg i: P_i, P_i + V_i / 3, P_i+1 - V_i+1 / 3, P_i+1 (h = 1)
            cp = [EP[:-1], EP[:-1] + EV[:-1] / 3.0, EP[1:] - EV[1:] / 3.0, EP[1:]]
        else:
            cp = [EP[:-1], EP[1:]]
        M = np.stack(cp, axis=1).reshape(-1, 2 * n + 2)  # leg-major rows
        var = [[self._place(M, w, c) for c in range(2)] for w in range(2)]
        Rx, Ry = (var[0][0] - var[1][0]).tocsr(), (var[0][1] - var[1][1]).tocsr()
        const = []
        for uav in ("alice", "jack"):
            start, end = (x / self.D for x in self.fixed[uav])
            v0, v1 = self.v_bounds[uav]
            c = M[:, :1] * start + M[:, n:n + 1] * end
            if self.cubic:
                c = c + M[:, n + 1:n + 2] * v0 + M[:, 2 * n + 1:] * v1
            const.append(c)
        fixed = (np.asarray(abs(Rx).sum(axis=1)).ravel() == 0) & (np.asarray(abs(Ry).sum(axis=1)).ravel() == 0)
        return Rx, Ry, const[0] - const[1], fixed, len(cp)

    def _leg_separation(self, z0: np.ndarray):
        """The rows (A, b) of ``A z <= b`` keeping every leg sep apart, linearised at ``z0``."""
        Rx, Ry, Rc, fixed, per = self._legs
        rel = np.stack([Rx @ z0, Ry @ z0], axis=1) + Rc  # (legs * per, 2)
        pts = rel.reshape(self.n, per, 2)
        pairs = [(i, j) for i in range(per) for j in range(i + 1, per)]  # the hull's edges are among these
        p, q = pts[:, [i for i, _ in pairs]], pts[:, [j for _, j in pairs]]
        d = q - p
        s = np.clip(-np.sum(p * d, axis=-1) / np.maximum(np.sum(d * d, axis=-1), 1e-300), 0.0, 1.0)
        near = p + s[..., None] * d  # (legs, pairs, 2)
        best = np.argmin(np.linalg.norm(near, axis=-1), axis=1)
        e = near[np.arange(self.n), best]
        e = e / np.maximum(np.linalg.norm(e, axis=1), 1e-12)[:, None]
        fixed = fixed.reshape(self.n, per)
        fixed_ok = np.all(~fixed | (np.linalg.norm(pts, axis=-1) >= self.sep * (1 - 1e-9)), axis=1)
        # a fixed point (start, end, boundary velocity) outside e's half-plane: turn e towards it
        short = fixed & (np.sum(pts * e[:, None, :], axis=-1) < self.sep)
        for leg in np.flatnonzero(fixed_ok & short.any(axis=1)):
            c = pts[leg, np.flatnonzero(short[leg])[0]]
            e[leg] = c / np.linalg.norm(c)
        use = (fixed_ok[:, None] & ~fixed).ravel()  # a leg whose fixed points are too close is left alone
        ex, ey = np.repeat(e[:, 0], per)[use], np.repeat(e[:, 1], per)[use]
        A = -(sp.diags(ex) @ Rx[use] + sp.diags(ey) @ Ry[use])
        b = ex * Rc[use, 0] + ey * Rc[use, 1] - self.sep
        return A.tocsr(), b

    def _pcol(self, w: int, coord: int) -> int:
        return (2 * w + coord) * self.k

    def _vcol(self, w: int, coord: int) -> int:
        return 4 * self.k + (2 * w + coord) * self.k

    def _place(self, M: np.ndarray, w: int, coord: int) -> sp.csr_matrix:
        """The interior columns of rows M (on [P; V]) placed at the variables of (uav w, coord)."""
        n, k = self.n, self.k
        out = sp.lil_matrix((M.shape[0], self.nv))
        pc = self._pcol(w, coord)
        out[:, pc:pc + k] = M[:, 1:n]
        if self.cubic:
            vc = self._vcol(w, coord)
            out[:, vc:vc + k] = M[:, n + 2:2 * n + 1]
        return out.tocsr()

    # --- packing ------------------------------------------------------------------------
    def pack(self, alice_m: np.ndarray, jack_m: np.ndarray) -> np.ndarray:
        """Full tracks (N+1, 2) -> the variable vector (interior points and, for cubic
        references, the clamped spline's interior knot velocities)."""
        tracks = (np.asarray(alice_m, float), np.asarray(jack_m, float))
        parts = [tr[1:-1, c] / self.D for tr in tracks for c in range(2)]
        if self.cubic:
            for uav, tr in zip(("alice", "jack"), tracks):
                v0, v1 = self.v_bounds[uav]
                vel = spline_velocities(tr / self.D, 1.0, v0, v1)
                parts += [vel[1:-1, 0], vel[1:-1, 1]]
        return np.concatenate(parts)

    def unpack(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        out = []
        for w, uav in enumerate(("alice", "jack")):
            start, end = self.fixed[uav]
            x, y = (z[self._pcol(w, c):self._pcol(w, c) + self.k] for c in range(2))
            out.append(np.vstack([start, np.stack([x, y], 1) * self.D, end]))
        return out[0], out[1]

    # --- one SOCP ---------------------------------------------------------------------------
    def solve(self, z0: np.ndarray, grad: np.ndarray | None, radius: float | None,
              target: np.ndarray | None = None) -> np.ndarray | None:
        """Maximise ``grad . z`` (or, with ``target``, minimise sum_n |u[n] - target[n]|) over
        the feasible set, with separation linearised at ``z0`` and |z - z0|_inf <= ``radius``.

        Returns the new point, or None when Clarabel does not report "Solved".
        """
        import clarabel

        nv, k, npos = self.nv, self.k, 4 * self.k
        a, j = self.unpack(z0)
        diff = (a - j)[1:-1] / self.D
        dist = np.linalg.norm(diff, axis=1)
        e = diff / np.maximum(dist, 1e-12)[:, None]
        # e^T (a - j) >= sep  ->  s = -sep + e^T (a - j) >= 0  ->  A = -(rows), b = -sep
        rows = []
        if self.sep > 0:
            S = sp.hstack([sp.diags(e[:, 0]), sp.diags(e[:, 1]), -sp.diags(e[:, 0]), -sp.diags(e[:, 1]),
                           sp.csr_matrix((k, nv - npos))])
            rows.append((-S.tocsr(), np.full(k, -self.sep)))
            rows.append(self._leg_separation(z0))
        extra_cols = 0
        q = np.zeros(nv)
        soc_extra_A, soc_extra_b = [], []
        if target is not None:
            # epigraph: min sum t_n with |z_n - target_n| <= t_n per UAV and slot
            extra_cols = 2 * k
            q = np.concatenate([q, np.ones(extra_cols)])
            m = 2 * k  # one cone (t, x, y) per UAV and interior slot
            which, i = np.divmod(np.arange(m), k)
            xcol, ycol = (2 * which) * k + i, (2 * which + 1) * k + i
            r = np.arange(m) * 3
            A_epi = sp.coo_matrix((-np.ones(3 * m), (np.concatenate([r, r + 1, r + 2]),
                                                      np.concatenate([nv + np.arange(m), xcol, ycol]))),
                                  shape=(3 * m, nv + extra_cols)).tocsr()
            soc_extra_A.append(A_epi)
            soc_extra_b.append(np.stack([np.zeros(m), -target[xcol], -target[ycol]], axis=1).ravel())
        else:
            q[:npos] = -np.asarray(grad, float)

        def widen(M):
            return sp.hstack([M, sp.csr_matrix((M.shape[0], extra_cols))]).tocsr() if extra_cols else M

        if radius is not None:  # on the positions only (the velocities follow them)
            I = sp.hstack([sp.identity(npos), sp.csr_matrix((npos, nv - npos))]).tocsr()
            rows.append((I, z0[:npos] + radius))
            rows.append((-I, -(z0[:npos] - radius)))
        if self.A_fence is not None:
            rows.append((self.A_fence, self.b_fence))
        A_blocks = [widen(self.A_eq)] + [widen(r) for r, _ in rows] + [widen(self.A_soc)] + soc_extra_A
        b_blocks = [self.b_eq] + [b for _, b in rows] + [self.b_soc] + soc_extra_b
        A = sp.vstack(A_blocks).tocsc()
        b = np.concatenate(b_blocks)
        n_nonneg = sum(len(b) for _, b in rows)
        cones = []
        if len(self.b_eq):
            cones.append(clarabel.ZeroConeT(len(self.b_eq)))
        if n_nonneg:
            cones.append(clarabel.NonnegativeConeT(n_nonneg))
        cones += [clarabel.SecondOrderConeT(3)] * (self.n_soc + (2 * k if target is not None else 0))
        settings = clarabel.DefaultSettings()
        for key, val in CLARABEL_SETTINGS.items():
            setattr(settings, key, val)
        P = sp.csc_matrix((nv + extra_cols, nv + extra_cols))
        sol = clarabel.DefaultSolver(P, q, A, b, cones, settings).solve()
        if str(sol.status) not in ("Solved",):
            return None
        return np.asarray(sol.x[:nv], float)

    def project(self, alice_m, jack_m) -> tuple[np.ndarray, np.ndarray]:
        """The feasible tracks closest (sum of distances per slot) to the given ones."""
        z0 = self.pack(alice_m, jack_m)
        z = self.solve(z0, None, None, target=z0)
        if z is None:
            raise SolverError("fast: no flyable tracks near the lattice path (Clarabel did not solve the projection)")
        return self.unpack(z)
