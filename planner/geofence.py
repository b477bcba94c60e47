"""The mission's geofence (``mavlink.geofence``): a convex inclusion region plus altitude limits.

The region is the intersection of an optional convex polygon and an optional circle, in the
scenario's local ENU metres (the frame of every other position in the mission file)::

    mavlink:
      geofence:
        polygon_m: [[-300, -300], [400, -300], [400, 300], [-300, 300]]   # convex, >= 3 vertices
        circle: {center_m: [50, 0], radius_m: 450}                          # optional
        min_alt_m: 20          # optional, metres above home
        max_alt_m: 150         # optional
        margin_m: 2            # the planners stay this far inside (default 2 m)

A convex region gives convex constraints: the polygon is a set of half-planes
``A u <= b`` (:meth:`Geofence.halfplanes`) and the circle one second-order cone, so the
trajectory programmes stay SOCPs.  :meth:`Geofence.outside_m` (vectorised) is how far a
point lies outside (<= 0 inside) -- the one test the planners, the pre-flight gate and the
emulated vehicle's mission check agree on; :meth:`Geofence.project` moves points onto the
region (used by the fixed benchmark paths; a projection onto a convex set never lengthens a
leg, so the speed limit keeps holding).

What the planners guarantee (every scheme, both UAVs): every slot point u[n], n = 0..N, lies
at least ``margin_m`` inside the region (``outside_m(u[n]) <= -margin_m``, checked with
:data:`CHECK_TOL_M` by :meth:`Geofence.slot_violations` and ``Plan.violations()``).  The
optimisers add the region shrunk by ``margin_m`` plus a little more
(:func:`planning_margin_m`: ``2e-5`` of D = V_max dt, so that conic-solver tolerances stay
inside the margin) as constraints on the interior slot points (:meth:`Geofence.inner`).
Between slot points, the straight legs of an ideal (``linear``) plan stay inside by
convexity; the C2 spline of a flyable (``cubic``) plan can bulge out between two slot points
by a little (at most 4.7 cm beyond the shrunk fence on case 1 flyable with a fence at y = 10 m,
sampled 64 times per slot: inside the default 2 m margin, measured, not guaranteed) -- that
continuous reference is not constrained here and is what the pre-flight gate checks.
The fixed paths use :func:`planner.trajectory.fhf_in_fence` (the projection below).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ScenarioError

__all__ = ["Geofence", "InnerRegion", "parse_geofence", "planning_margin_m", "fence_shape", "cvxpy_constraints",
           "DEFAULT_MARGIN_M", "MAX_VERTICES", "CHECK_TOL_M", "SOLVE_MARGIN_REL"]

DEFAULT_MARGIN_M = 2.0
CHECK_TOL_M = 1e-6  # slot points may be this much less than margin_m inside (rounding), as in (1)-(3)'s checks
SOLVE_MARGIN_REL = 2e-5  # the planners stay this share of D = V_max dt further inside than margin_m
MAX_VERTICES = 64
_XY_LIMIT_M = 1.0e5
_KEYS = ("polygon_m", "circle", "min_alt_m", "max_alt_m", "margin_m")


@dataclass(frozen=True, eq=False)
class Geofence:
    """A convex inclusion region (polygon and/or circle) and altitude limits (None: unlimited)."""

    polygon_m: np.ndarray | None  # (V, 2), counter-clockwise
    circle_center_m: np.ndarray | None  # (2,)
    circle_radius_m: float | None
    min_alt_m: float | None
    max_alt_m: float | None
    margin_m: float = DEFAULT_MARGIN_M

    def halfplanes(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, b) with unit outward normals: inside the polygon iff ``A u <= b`` (empty without a polygon)."""
        if self.polygon_m is None:
            return np.zeros((0, 2)), np.zeros(0)
        p = self.polygon_m
        edge = np.roll(p, -1, axis=0) - p
        normal = np.stack([edge[:, 1], -edge[:, 0]], axis=1)  # outward for a counter-clockwise polygon
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        return normal, np.sum(normal * p, axis=1)

    def outside_m(self, xy) -> np.ndarray:
        """Horizontal distance outside the region (Euclidean outside the polygon; <= 0 inside), per point."""
        xy = np.asarray(xy, dtype=float)
        out = np.full(xy.shape[:-1], -np.inf)
        if self.polygon_m is not None:
            A, b = self.halfplanes()
            s = xy @ A.T - b  # signed distance to each edge's line
            inside = np.all(s <= 0, axis=-1)
            d_edges = _distance_to_edges(xy, self.polygon_m)
            out = np.maximum(out, np.where(inside, np.max(s, axis=-1), d_edges))
        if self.circle_center_m is not None:
            out = np.maximum(out, np.linalg.norm(xy - self.circle_center_m, axis=-1) - self.circle_radius_m)
        return out

    def altitude_problem(self, alt_m: float) -> str | None:
        """Why a UAV flying at ``alt_m`` (above home) breaks the altitude limits, or None."""
        if self.max_alt_m is not None and alt_m > self.max_alt_m:
            return f"altitude {alt_m:g} m > geofence max_alt_m {self.max_alt_m:g} m"
        if self.min_alt_m is not None and alt_m < self.min_alt_m:
            return f"altitude {alt_m:g} m < geofence min_alt_m {self.min_alt_m:g} m"
        return None

    def project(self, xy, margin_m: float | None = None) -> np.ndarray:
        """Points (..., 2) moved onto the region shrunk by ``margin_m`` (default: the fence's margin),
        exactly: the Euclidean projection; points inside stay exactly where they are.

        In the plane the projection of an outside point lies on one edge line (the foot of the
        perpendicular), on the circle (radially), or at a corner where two of these meet; so it
        is the nearest *feasible* point among those candidates, vectorised over points.  (Alternating
        projections converge slowly into acute corners: metres off after 60 passes at 10 degrees.)
        """
        m = self.margin_m if margin_m is None else margin_m
        x = np.array(xy, dtype=float)
        P = x.reshape(-1, 2)
        A, b = self.halfplanes()
        b = b - m
        circle = self.circle_center_m is not None
        c = self.circle_center_m if circle else None
        r = max(self.circle_radius_m - m, 0.0) if circle else None
        if not len(b) and not circle:
            return x
        scale = max(1.0, float(np.max(np.abs(P), initial=0.0)), float(np.max(np.abs(b), initial=0.0)),
                    float(np.max(np.abs(c))) + r if circle else 0.0)
        tol = 1e-9 * scale

        def feasible(q, t):  # (..., 2) -> (...,)
            ok = np.all(q @ A.T - b <= t, axis=-1)
            if circle:
                ok &= np.linalg.norm(q - c, axis=-1) <= r + t
            return ok

        out = P.copy()
        outside = ~feasible(P, 0.0)
        if not outside.any():
            return x
        p = P[outside]
        cand = [p[:, None, :] - (p @ A.T - b)[:, :, None] * A[None]]  # feet on the edge lines (p, H, 2)
        corners = []
        H = len(b)
        if H >= 2:  # edge-line intersections
            i, j = np.triu_indices(H, 1)
            det = A[i, 0] * A[j, 1] - A[i, 1] * A[j, 0]
            keep = np.abs(det) > 1e-12
            i, j, det = i[keep], j[keep], det[keep]
            corners.append(np.stack([(b[i] * A[j, 1] - b[j] * A[i, 1]) / det,
                                     (A[i, 0] * b[j] - A[j, 0] * b[i]) / det], axis=1))
        if circle:
            d = p - c
            rd = np.linalg.norm(d, axis=1, keepdims=True)
            radial = c + r * np.divide(d, rd, out=np.zeros_like(d), where=rd > 0)
            cand.append(radial[:, None, :])
            if H:  # edge lines meet the circle
                delta = b - A @ c
                h = np.sqrt(np.maximum(r * r - delta**2, 0.0))
                meet = np.abs(delta) <= r
                foot = c + delta[:, None] * A
                tang = np.stack([-A[:, 1], A[:, 0]], axis=1)
                corners.append(np.vstack([(foot + h[:, None] * tang)[meet], (foot - h[:, None] * tang)[meet]]))
        fixed = np.vstack(corners) if corners else np.zeros((0, 2))
        fixed = fixed[feasible(fixed, tol)]
        moving = np.concatenate(cand, axis=1)  # (p, C, 2)
        moving_ok = feasible(moving, tol)
        allc = np.concatenate([moving, np.broadcast_to(fixed, (len(p),) + fixed.shape)], axis=1)
        ok = np.concatenate([moving_ok, np.ones((len(p), len(fixed)), bool)], axis=1)
        dist = np.where(ok, np.linalg.norm(allc - p[:, None, :], axis=-1), np.inf)
        best = np.argmin(dist, axis=1)
        if not np.all(np.isfinite(dist[np.arange(len(p)), best])):
            raise ValueError(f"geofence shrunk by {m:g} m is empty")  # the scenario loader rules this out
        out[outside] = allc[np.arange(len(p)), best]
        return out.reshape(x.shape)

    def inner(self, margin_m: float, scale_m: float = 1.0) -> "InnerRegion":
        """The region shrunk by ``margin_m`` as constraint data in units of ``scale_m`` (x = u / scale_m):
        ``A x <= b`` (unit outward normals, one row per polygon edge) and ``|x - center| <= radius``."""
        A, b = self.halfplanes()
        circle = self.circle_center_m is not None
        return InnerRegion(A, (b - margin_m) / scale_m,
                           self.circle_center_m / scale_m if circle else None,
                           (self.circle_radius_m - margin_m) / scale_m if circle else None)

    def slot_violations(self, track_m, who: str, tol_m: float = CHECK_TOL_M) -> list[str]:
        """One line if any slot point of ``track_m`` (N+1, 2; row n = slot n) lies less than ``margin_m``
        inside the region: how many, and the worst slot with how far outside (or how little inside) it is."""
        out = self.outside_m(np.asarray(track_m, float))
        bad = np.flatnonzero(out > -self.margin_m + tol_m)
        if not bad.size:
            return []
        n = int(bad[np.argmax(out[bad])])
        d = float(out[n])
        where = f"{d:.3f} m outside the fence" if d > 0 else f"only {-d:.3f} m inside the fence"
        return [f"{who} leaves the geofence shrunk by its margin ({self.margin_m:g} m) at {bad.size} slot point(s), "
                f"worst slot {n}: {where}"]

    def to_items(self) -> dict:
        """The region in a plain form for encoders: ``{"polygon_m": [[x, y], ...] | None, "circle": (c, r) | None}``."""
        return {"polygon_m": None if self.polygon_m is None else self.polygon_m.tolist(),
                "circle": None if self.circle_center_m is None else (self.circle_center_m.tolist(), self.circle_radius_m)}


@dataclass(frozen=True, eq=False)
class InnerRegion:
    """A shrunk fence as constraint data (see :meth:`Geofence.inner`); ``center``/``radius`` None without a circle."""

    A: np.ndarray  # (H, 2) unit outward normals (H = 0 without a polygon)
    b: np.ndarray  # (H,)
    center: np.ndarray | None  # (2,)
    radius: float | None

    @property
    def n_halfplanes(self) -> int:
        return len(self.b)

    @property
    def has_circle(self) -> bool:
        return self.center is not None

    @property
    def shape(self) -> tuple[int, bool]:
        """(edges, circle): what a compiled problem must be built for (:func:`cvxpy_constraints`)."""
        return self.n_halfplanes, self.has_circle

    def values(self) -> dict:
        """The Parameter values of :func:`cvxpy_constraints` (also the keys of P8/P10's direct data)."""
        v = {"fence_A": self.A, "fence_b": self.b} if self.n_halfplanes else {}
        if self.has_circle:
            v.update({"fence_c": self.center, "fence_r": self.radius})
        return v


def fence_shape(fence: Geofence | None) -> tuple[int, bool]:
    """(edges, circle) of a fence ((0, False) without one): the cache key of compiled problems."""
    if fence is None:
        return 0, False
    return (0 if fence.polygon_m is None else len(fence.polygon_m)), fence.circle_center_m is not None


def cvxpy_constraints(U, edges: int, circle: bool) -> tuple[dict, list]:
    """Parameters and constraints (DPP) keeping the rows of ``U`` (a (k, 2) cvxpy expression) inside an
    :class:`InnerRegion` of shape (``edges``, ``circle``): ``fence_A U_n <= fence_b`` and
    ``|U_n - fence_c| <= fence_r``; set the Parameters from :meth:`InnerRegion.values`."""
    import cvxpy as cp  # lazy: vehicles and plan files use this module without a solver

    k = U.shape[0]
    params, cons = {}, []
    if edges:
        params.update({"fence_A": cp.Parameter((edges, 2)), "fence_b": cp.Parameter(edges)})
        # explicit outer products rather than broadcasting: cvxpy's C++ canonicaliser supports only these
        cons.append(params["fence_A"] @ U.T <= cp.reshape(params["fence_b"], (edges, 1), order="C") @ np.ones((1, k)))
    if circle:
        params.update({"fence_c": cp.Parameter(2), "fence_r": cp.Parameter(nonneg=True)})
        centre = np.ones((k, 1)) @ cp.reshape(params["fence_c"], (1, 2), order="C")
        cons.append(cp.norm(U - centre, 2, axis=1) <= params["fence_r"])
    return params, cons


def planning_margin_m(fence: Geofence, d_max_m: float) -> float:
    """How far inside the planners aim: the fence's ``margin_m`` plus ``SOLVE_MARGIN_REL`` D (D = V_max dt)."""
    return fence.margin_m + SOLVE_MARGIN_REL * d_max_m


def _distance_to_edges(xy, poly):
    """Distance of each point to the polygon's boundary, (...,)."""
    p0 = poly
    p1 = np.roll(poly, -1, axis=0)
    e = p1 - p0  # (V, 2)
    rel = xy[..., None, :] - p0  # (..., V, 2)
    t = np.clip(np.sum(rel * e, axis=-1) / np.sum(e * e, axis=-1), 0.0, 1.0)
    d = rel - t[..., None] * e
    return np.min(np.linalg.norm(d, axis=-1), axis=-1)


def _num(path, v, allowed, lo=None, hi=None, lo_open=False):
    if (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v))
            or (lo is not None and (v < lo or (lo_open and v == lo))) or (hi is not None and v > hi)):
        raise ScenarioError(path, v, allowed)
    return float(v)


def _xy(path, v):
    allowed = "[x, y]: two finite numbers in metres, |x|, |y| <= 100 km"
    if (not isinstance(v, (list, tuple)) or len(v) != 2
            or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in v)):
        raise ScenarioError(path, v, allowed)
    a = np.array([float(c) for c in v])
    if not np.all(np.isfinite(a)) or np.any(np.abs(a) > _XY_LIMIT_M):
        raise ScenarioError(path, v, allowed)
    return a


def parse_geofence(value, path: str = "mavlink.geofence") -> Geofence:
    """Validate the ``mavlink.geofence`` mapping (raises :class:`ScenarioError` naming the key)."""
    if not isinstance(value, dict):
        raise ScenarioError(path, value, "a mapping with polygon_m and/or circle, optional min_alt_m, max_alt_m, margin_m")
    for k in value:
        if k not in _KEYS:
            raise ScenarioError(f"{path}.{k}", value[k], "one of the keys " + ", ".join(_KEYS))
    if "polygon_m" not in value and "circle" not in value:
        raise ScenarioError(path, value, "a mapping with polygon_m (a convex polygon) and/or circle {center_m, radius_m}")
    poly = None
    if "polygon_m" in value:
        pv = value["polygon_m"]
        if not isinstance(pv, list) or not 3 <= len(pv) <= MAX_VERTICES:
            raise ScenarioError(f"{path}.polygon_m", pv, f"a list of 3 to {MAX_VERTICES} [x, y] vertices")
        poly = np.array([_xy(f"{path}.polygon_m[{i}]", v) for i, v in enumerate(pv)])
        poly = _convex_ccw(poly, f"{path}.polygon_m", pv)
    centre = radius = None
    if "circle" in value:
        cv = value["circle"]
        if not isinstance(cv, dict) or set(cv) != {"center_m", "radius_m"}:
            raise ScenarioError(f"{path}.circle", cv, "a mapping {center_m: [x, y], radius_m: r}")
        centre = _xy(f"{path}.circle.center_m", cv["center_m"])
        radius = _num(f"{path}.circle.radius_m", cv["radius_m"], "a finite number in (0, 100000] m", 0.0, 1e5, lo_open=True)
    alt_allowed = "a finite number in [0, 10000] m (above home)"
    lo = _num(f"{path}.min_alt_m", value["min_alt_m"], alt_allowed, 0.0, 1e4) if "min_alt_m" in value else None
    hi = _num(f"{path}.max_alt_m", value["max_alt_m"], alt_allowed, 0.0, 1e4) if "max_alt_m" in value else None
    if lo is not None and hi is not None and hi <= lo:
        raise ScenarioError(f"{path}.max_alt_m", value["max_alt_m"], f"more than min_alt_m = {lo:g} m")
    margin = (_num(f"{path}.margin_m", value["margin_m"], "a finite number in [0, 1000] m", 0.0, 1e3)
              if "margin_m" in value else DEFAULT_MARGIN_M)
    return Geofence(poly, centre, radius, lo, hi, margin)


def _convex_ccw(poly: np.ndarray, path: str, raw) -> np.ndarray:
    """The polygon counter-clockwise; a non-convex, self-intersecting or degenerate one is an error."""
    e = np.roll(poly, -1, axis=0) - poly
    if np.any(np.linalg.norm(e, axis=1) <= 1e-9):
        raise ScenarioError(path, raw, "a convex polygon without repeated vertices")
    cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    area2 = float(np.sum(poly[:, 0] * np.roll(poly, -1, axis=0)[:, 1] - np.roll(poly, -1, axis=0)[:, 0] * poly[:, 1]))
    tol = 1e-9 * float(np.max(np.abs(cross), initial=1.0))
    sign = 1.0 if area2 > 0 else -1.0
    # convex and simple: every turn has the orientation's sign and the edges turn once around (2 pi)
    turns = np.arctan2(cross, np.sum(e * np.roll(e, -1, axis=0), axis=1))
    if abs(area2) <= 1e-9 or np.any(sign * cross < -tol) or abs(abs(float(np.sum(turns))) - 2 * math.pi) > 1e-6:
        raise ScenarioError(path, raw, "a convex polygon (vertices in order, no inward corners, not self-intersecting); "
                                       "the planners need a convex region")
    return poly if sign > 0 else poly[::-1].copy()
