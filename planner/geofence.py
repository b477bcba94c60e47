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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ScenarioError

__all__ = ["Geofence", "parse_geofence", "DEFAULT_MARGIN_M", "MAX_VERTICES"]

DEFAULT_MARGIN_M = 2.0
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

    def project(self, xy, margin_m: float | None = None, iterations: int = 60) -> np.ndarray:
        """Points moved onto the region shrunk by ``margin_m`` (default: the fence's margin); points
        inside stay put.  Dykstra's alternating projections onto the half-planes and the circle
        (exact in one pass for a single set), vectorised over points."""
        m = self.margin_m if margin_m is None else margin_m
        x = np.array(xy, dtype=float)
        A, b = self.halfplanes()
        b = b - m
        sets = [("h", A[i], b[i]) for i in range(len(b))]
        if self.circle_center_m is not None:
            sets.append(("c", self.circle_center_m, max(self.circle_radius_m - m, 0.0)))
        if not sets:
            return x
        corr = [np.zeros_like(x) for _ in sets]
        for _ in range(iterations if len(sets) > 1 else 1):
            for k, s in enumerate(sets):
                y = x + corr[k]
                p = _project_one(y, s)
                corr[k] = y - p
                x = p
        return x

    def to_items(self) -> dict:
        """The region in a plain form for encoders: ``{"polygon_m": [[x, y], ...] | None, "circle": (c, r) | None}``."""
        return {"polygon_m": None if self.polygon_m is None else self.polygon_m.tolist(),
                "circle": None if self.circle_center_m is None else (self.circle_center_m.tolist(), self.circle_radius_m)}


def _project_one(y, s):
    kind, a, b = s
    if kind == "h":
        over = y @ a - b
        return y - np.maximum(over, 0.0)[..., None] * a
    d = y - a
    r = np.linalg.norm(d, axis=-1, keepdims=True)
    scale = np.where(r > b, b / np.maximum(r, 1e-300), 1.0)
    return a + d * scale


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
