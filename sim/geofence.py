"""The emulated vehicle's geofence: zones built from the stored fence items, plus altitude limits (pure, numpy).

The fence is what the bridge's mission server stored for mission_type 1 (MAV_MISSION_TYPE_FENCE),
read the way PX4 reads it (``Geofence::checkPolygons``):

* MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION (5001) / _EXCLUSION (5002): param1 = the
  polygon's vertex count, x/y = latitude/longitude degE7; that many consecutive items of
  the same command with the same count form one polygon (at least 3 vertices);
* MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION (5003) / _EXCLUSION (5004): param1 = radius (m > 0),
  x/y = the centre;
* MAV_CMD_NAV_FENCE_RETURN_POINT (5000): accepted, not used.

A position is **inside** when it lies in at least one inclusion zone (if there are any) and
in no exclusion zone, and between the altitude limits (``alt_min_m`` <= z <= ``alt_max_m``,
metres above home; ``None`` = no limit).  Zones are projected once into the vehicle's local
frame (:class:`sim.local_frame.LocalFrame`), so the tests are planar: a polygon's edges are
straight lines in that frame (a few metres from great-circle edges only for fences tens of
km across).  Items that do not form valid zones are listed in :attr:`Fence.errors` and
left out (the vehicle reports them and its SYS_STATUS geofence health bit goes unhealthy).

:meth:`Fence.breach` says how a position breaks the fence (:class:`Breach`: which zone, how
far outside, the FENCE_STATUS breach type); :meth:`Fence.violations` does the same for many
points at once (mission feasibility).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = ["Zone", "Fence", "Breach", "fence_from_items", "format_distance", "POLYGON_INCLUSION",
           "POLYGON_EXCLUSION", "CIRCLE_INCLUSION", "CIRCLE_EXCLUSION", "RETURN_POINT", "BREACH_MINALT",
           "BREACH_MAXALT", "BREACH_BOUNDARY"]

RETURN_POINT, POLYGON_INCLUSION, POLYGON_EXCLUSION, CIRCLE_INCLUSION, CIRCLE_EXCLUSION = 5000, 5001, 5002, 5003, 5004
BREACH_MINALT, BREACH_MAXALT, BREACH_BOUNDARY = 1, 2, 3  # FENCE_BREACH_* (FENCE_STATUS.breach_type)


@dataclass(frozen=True, eq=False)
class Zone:
    """One fence zone in the local frame: a polygon (``vertices_m`` (K, 2)) or a circle (``centre_m``, ``radius_m``).

    ``seqs``: the first and last fence item it was built from; ``inclusion``: stay inside
    (else: stay outside).
    """

    kind: str  # "polygon" | "circle"
    inclusion: bool
    seqs: tuple[int, int]
    vertices_m: np.ndarray | None = None
    centre_m: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 0.0

    @property
    def label(self) -> str:
        items = f"item {self.seqs[0]}" if self.seqs[0] == self.seqs[1] else f"items {self.seqs[0]}-{self.seqs[1]}"
        return f"{'exclusion ' if not self.inclusion else ''}{self.kind} ({items})"

    @cached_property
    def _edges(self):
        """Polygon edges a -> b as (ax, ay, dx, dy, |d|^2), each (K,)."""
        a = self.vertices_m
        d = np.roll(a, -1, axis=0) - a
        return a[:, 0].copy(), a[:, 1].copy(), d[:, 0].copy(), d[:, 1].copy(), np.maximum(d[:, 0] ** 2 + d[:, 1] ** 2,
                                                                                          1e-300)

    def signed_distance_m(self, xy) -> np.ndarray:
        """(M, 2) local positions -> (M,) distance to the zone's boundary, negative inside the zone."""
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        px, py = p[:, 0:1], p[:, 1:2]  # (M, 1) against (K,) edges
        if self.kind == "circle":
            return np.hypot(px[:, 0] - self.centre_m[0], py[:, 0] - self.centre_m[1]) - self.radius_m
        ax, ay, dx, dy, d2 = self._edges
        rx, ry = px - ax, py - ay
        t = np.clip((rx * dx + ry * dy) / d2, 0.0, 1.0)
        dist = np.sqrt(np.min((rx - t * dx) ** 2 + (ry - t * dy) ** 2, axis=1))
        # even-odd ray casting (a ray towards +x)
        straddle = (ay > py) != (ay + dy > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = ax + (py - ay) * dx / dy
        inside = np.count_nonzero(straddle & (px < x_cross), axis=1) % 2 == 1
        return np.where(inside, -dist, dist)


@dataclass(frozen=True)
class Breach:
    """How a position breaks the fence: ``what`` (a zone label or "altitude max/min N m"), how far, FENCE_BREACH_*."""

    what: str
    distance_m: float
    breach_type: int

    @property
    def text(self) -> str:
        where = "inside" if self.what.startswith("exclusion") else ("above" if self.breach_type == BREACH_MAXALT else
                                                                     "below" if self.breach_type == BREACH_MINALT else
                                                                     "outside")
        return f"{self.what}, {format_distance(self.distance_m)} {where}"


@dataclass(frozen=True, eq=False)
class Fence:
    """The zones and altitude limits (module docstring); ``errors``: fence items left out, with why."""

    zones: tuple[Zone, ...] = ()
    alt_max_m: float | None = None
    alt_min_m: float | None = None
    errors: tuple[str, ...] = ()
    n_items: int = 0

    @property
    def present(self) -> bool:
        """Anything to enforce: a zone or an altitude limit."""
        return bool(self.zones) or self.alt_max_m is not None or self.alt_min_m is not None

    def violations(self, pos_m, check_alt_min=True) -> list:
        """(M, 3) local positions -> per point the worst :class:`Breach`, or None where inside."""
        p = np.asarray(pos_m, dtype=float).reshape(-1, 3)
        m = len(p)
        worst: list = [None] * m
        if m == 0:
            return worst
        incl = [z for z in self.zones if z.inclusion]
        if incl:
            d = np.stack([z.signed_distance_m(p[:, :2]) for z in incl])  # (Z, M)
            out = np.all(d > 0.0, axis=0)
            nearest = np.argmin(d, axis=0)
            for i in np.flatnonzero(out):
                worst[i] = Breach(incl[nearest[i]].label, float(d[nearest[i], i]), BREACH_BOUNDARY)
        for z in (z for z in self.zones if not z.inclusion):
            d = z.signed_distance_m(p[:, :2])
            for i in np.flatnonzero(d < 0.0):
                if worst[i] is None:
                    worst[i] = Breach(z.label, float(-d[i]), BREACH_BOUNDARY)
        if self.alt_max_m is not None:
            for i in np.flatnonzero(p[:, 2] > self.alt_max_m):
                if worst[i] is None:
                    worst[i] = Breach(f"altitude max {self.alt_max_m:g} m", float(p[i, 2] - self.alt_max_m),
                                      BREACH_MAXALT)
        if self.alt_min_m is not None and check_alt_min:
            for i in np.flatnonzero(p[:, 2] < self.alt_min_m):
                if worst[i] is None:
                    worst[i] = Breach(f"altitude min {self.alt_min_m:g} m", float(self.alt_min_m - p[i, 2]),
                                      BREACH_MINALT)
        return worst

    def breach(self, pos_m, check_alt_min: bool = True) -> Breach | None:
        """How the local position ``pos_m`` (3,) breaks the fence, or None when it is inside."""
        return self.violations(np.asarray(pos_m, dtype=float)[None, :3], check_alt_min)[0]

    def clearance_m(self, xy) -> float:
        """How far (m) a horizontal position inside the zones can move without changing that (inf: no zones).

        The larger depth inside a containing inclusion zone, capped by the distance to every
        exclusion zone; the vehicle re-checks only once it has moved that far (a hot path).
        """
        p = np.asarray(xy, dtype=float).reshape(1, 2)
        depth = math.inf
        incl = [z for z in self.zones if z.inclusion]
        if incl:
            depth = max(0.0, max(-float(z.signed_distance_m(p)[0]) for z in incl))
        for z in self.zones:
            if not z.inclusion:
                depth = min(depth, max(float(z.signed_distance_m(p)[0]), 0.0))
        return depth


def fence_from_items(items, to_local, alt_max_m: float | None = None, alt_min_m: float | None = None) -> Fence:
    """Fence items (``mavlink_bridge.items.MissionItem``, mission_type 1, in seq order) -> :class:`Fence`.

    ``to_local(lat_deg, lon_deg) -> (e, n)``: the vehicle's projection (vectorised).
    """
    items = list(items)
    zones: list[Zone] = []
    errors: list[str] = []
    i = 0
    for _ in range(len(items) + 1):  # bounded: every pass consumes at least one item
        if i >= len(items):
            break
        it = items[i]
        cmd = int(it.command)
        if cmd in (POLYGON_INCLUSION, POLYGON_EXCLUSION):
            n = int(it.param1) if math.isfinite(it.param1) and it.param1 == int(it.param1) else 0
            group = items[i:i + n] if n >= 3 else []
            if n < 3:
                errors.append(f"fence item {it.seq}: polygon vertex count {it.param1:g}, needs >= 3")
                i += 1
                continue
            if len(group) < n or any(int(g.command) != cmd or g.param1 != it.param1 for g in group):
                errors.append(f"fence item {it.seq}: polygon of {n} vertices is not {n} consecutive items")
                i += 1
                continue
            lat = np.array([g.x for g in group], dtype=float) * 1e-7
            lon = np.array([g.y for g in group], dtype=float) * 1e-7
            e, nn = to_local(lat, lon)
            zones.append(Zone("polygon", cmd == POLYGON_INCLUSION, (group[0].seq, group[-1].seq),
                              np.stack([np.asarray(e, float), np.asarray(nn, float)], axis=1)))
            i += n
        elif cmd in (CIRCLE_INCLUSION, CIRCLE_EXCLUSION):
            if not (math.isfinite(it.param1) and it.param1 > 0):
                errors.append(f"fence item {it.seq}: circle radius {it.param1:g} m, needs > 0")
            else:
                e, nn = to_local(it.x * 1e-7, it.y * 1e-7)
                zones.append(Zone("circle", cmd == CIRCLE_INCLUSION, (it.seq, it.seq), None, (float(e), float(nn)),
                                  float(it.param1)))
            i += 1
        else:
            if cmd != RETURN_POINT:
                errors.append(f"fence item {it.seq}: command {cmd} is not a fence zone")
            i += 1
    return Fence(tuple(zones), alt_max_m, alt_min_m, tuple(errors), len(items))


def format_distance(d_m: float) -> str:
    """Metres as PX4-style text: one decimal, in km from 10 km on."""
    return f"{d_m / 1000:.1f} km" if d_m >= 10_000 else f"{d_m:.1f} m"
