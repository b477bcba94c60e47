"""The mission's geofence as MAVLink fence items and autopilot parameters (pure code).

A :class:`planner.geofence.Geofence` is a convex inclusion polygon and/or an inclusion circle
(the region is their intersection) plus altitude limits.  The horizontal part travels with
the mission protocol as mission_type 1 (MAV_MISSION_TYPE_FENCE), the way QGroundControl
sends it (``GeoFenceManager::sendToVehicle``) and ArduPilot stores and returns it
(``MissionItemProtocol_Fence``):

* the polygon: one MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION (5001) per vertex, in order,
  param1 = the vertex count (the same on every vertex), param2 = inclusion group 0;
* the circle: one MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION (5003), param1 = radius (m),
  param2 = inclusion group 0;
* every item: frame MAV_FRAME_GLOBAL (0; the superseded GLOBAL_INT 5 is its synonym and
  the altitude is unused), x/y = latitude/longitude in degE7 of the ENU point (ground
  level) around the scenario's origin, z = 0, param3/param4 = 0, current = 0,
  autocontinue = 0, seq 0..n-1, polygon vertices first.

Both zones are in inclusion group 0: the spec's "inside ALL inclusion zones in a single
group" is exactly the intersection the planners keep to.  Altitude limits are not fence
items; they are vehicle parameters (:func:`fence_params`, ArduPilot's names).

Units: metres, degrees, degE7 (int) on the wire.
"""

from __future__ import annotations

import math

import numpy as np

from planner.errors import A2GError
from planner.geofence import DEFAULT_MARGIN_M, Geofence

from .geodesy import Origin, deg_to_e7, e7_to_deg, enu2geodetic, geodetic2enu
from .items import GLOBAL_FRAMES, MAV_FRAME_GLOBAL, MAV_MISSION_TYPE_FENCE, MissionItem

__all__ = ["FenceFormatError", "fence_items", "fence_from_items", "fence_params", "ground_enu",
           "MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION", "MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION",
           "FENCE_TYPE_ALT_MAX", "FENCE_TYPE_CIRCLE", "FENCE_TYPE_POLYGON", "FENCE_TYPE_ALT_MIN"]

MAV_CMD_NAV_FENCE_RETURN_POINT = 5000
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION = 5003
MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION = 5004

# ArduPilot FENCE_TYPE bits (AC_Fence.h)
FENCE_TYPE_ALT_MAX = 1
FENCE_TYPE_CIRCLE = 2  # the home-centred FENCE_RADIUS circle, not a fence item: never set here
FENCE_TYPE_POLYGON = 4  # every stored fence item: inclusion/exclusion polygons and circles
FENCE_TYPE_ALT_MIN = 8

_UNSUPPORTED = {MAV_CMD_NAV_FENCE_RETURN_POINT: "a return point", MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION:
                "an exclusion polygon", MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: "an exclusion circle"}


class FenceFormatError(A2GError, ValueError):
    """Fence items do not describe one inclusion polygon and/or one inclusion circle; names the item."""


def _vertex(e_m: float, n_m: float, origin: Origin) -> tuple[int, int]:
    lat, lon, _ = enu2geodetic(e_m, n_m, 0.0, origin)
    return int(deg_to_e7(lat)), int(deg_to_e7(lon))


def fence_items(geofence: Geofence | None, origin: Origin) -> tuple[MissionItem, ...]:
    """The fence items (mission_type 1) of ``geofence`` around ``origin``: the polygon's
    vertices (5001, param1 = vertex count) and then the circle (5003, param1 = radius m);
    ``()`` for None."""
    if geofence is None:
        return ()
    out: list[MissionItem] = []

    def item(command: int, param1: float, xy_m) -> MissionItem:
        x, y = _vertex(float(xy_m[0]), float(xy_m[1]), origin)
        return MissionItem(len(out), MAV_FRAME_GLOBAL, command, current=0, autocontinue=0, param1=param1,
                           x=x, y=y, z=0.0, mission_type=MAV_MISSION_TYPE_FENCE)

    if geofence.polygon_m is not None:
        poly = np.asarray(geofence.polygon_m, dtype=float)
        for v in poly:
            out.append(item(MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, float(len(poly)), v))
    if geofence.circle_center_m is not None:
        out.append(item(MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, float(geofence.circle_radius_m), geofence.circle_center_m))
    return tuple(out)


def ground_enu(lat_deg, lon_deg, origin: Origin):
    """(e, n) metres of the ground-level (u = 0) ENU point at ``lat_deg``/``lon_deg``: the inverse
    of the encoders' ``enu2geodetic(e, n, 0)``.  A point's ellipsoidal height at u = 0 grows
    as d^2 / (2 R) away from the origin (2.7 m at 5.8 km), which would shift e/n by millimetres
    if ignored; one correction of the height makes the inverse exact to float precision."""
    e, n, _ = geodetic2enu(lat_deg, lon_deg, origin.alt_m, origin)
    _, _, h = enu2geodetic(e, n, np.zeros_like(np.asarray(e, dtype=float)), origin)
    e, n, _ = geodetic2enu(lat_deg, lon_deg, h, origin)
    return e, n


def _enu(item: MissionItem, origin: Origin) -> list[float]:
    e, n = ground_enu(float(e7_to_deg(item.x)), float(e7_to_deg(item.y)), origin)
    return [float(e), float(n)]


def fence_from_items(items, origin: Origin) -> Geofence | None:
    """The :class:`~planner.geofence.Geofence` that fence items describe (None for no items):
    the polygon in ENU metres around ``origin`` (counter-clockwise, as the Geofence keeps it;
    a clockwise list is reversed) and the circle's centre and radius.

    The items carry no altitude limits (None here; they are parameters, :func:`fence_params`)
    and no planning margin (the default); combine with :func:`dataclasses.replace`.  Items
    must be mission_type 1 in a global frame, seq 0..n-1, with at most one inclusion polygon
    (>= 3 vertices, each carrying the count) and one inclusion circle; convexity is not
    checked here (:func:`planner.geofence.parse_geofence` does that for mission files).
    Anything else is a :class:`FenceFormatError` naming the item."""
    items = list(items)
    if not items:
        return None
    poly: list[list[float]] = []
    count = None
    centre = radius = None
    for k, it in enumerate(items):
        where = f"fence item {k}"
        if it.mission_type != MAV_MISSION_TYPE_FENCE:
            raise FenceFormatError(f"{where}: mission_type {it.mission_type}; expected {MAV_MISSION_TYPE_FENCE} (fence)")
        if it.seq != k:
            raise FenceFormatError(f"{where}: seq {it.seq}; expected {k} (items numbered 0, 1, 2, ...)")
        if it.command in _UNSUPPORTED:
            raise FenceFormatError(f"{where}: command {it.command} is {_UNSUPPORTED[it.command]}; only one inclusion "
                                   "polygon (5001) and one inclusion circle (5003) are supported")
        if it.command not in (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION):
            raise FenceFormatError(f"{where}: command {it.command}; expected 5001 (polygon vertex) or 5003 (circle)")
        if it.frame not in GLOBAL_FRAMES:
            raise FenceFormatError(f"{where}: frame {it.frame}; expected a global frame (0, 3, 5, 6, 10 or 11)")
        if not (-900_000_000 <= it.x <= 900_000_000 and -1_800_000_000 <= it.y <= 1_800_000_000):
            raise FenceFormatError(f"{where}: lat/lon {it.x}, {it.y} degE7 out of range")
        if it.command == MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION:
            if poly and len(poly) == count:
                raise FenceFormatError(f"{where}: a second inclusion polygon; only one is supported")
            n = it.param1
            if not (math.isfinite(n) and n == int(n) and n >= 3):
                raise FenceFormatError(f"{where}: param1 (vertex count) {n!r}; expected an integer >= 3")
            if count is not None and int(n) != count:
                raise FenceFormatError(f"{where}: param1 (vertex count) {int(n)} differs from the polygon's {count}")
            if centre is not None:
                raise FenceFormatError(f"{where}: polygon vertex after the circle; the polygon's vertices come first")
            count = int(n)
            poly.append(_enu(it, origin))
        else:
            if poly and len(poly) != count:
                raise FenceFormatError(f"{where}: circle after {len(poly)} of the polygon's {count} vertices")
            if centre is not None:
                raise FenceFormatError(f"{where}: a second inclusion circle; only one is supported")
            if not (math.isfinite(it.param1) and it.param1 > 0):
                raise FenceFormatError(f"{where}: param1 (radius) {it.param1!r} m; expected a finite number > 0")
            centre, radius = np.array(_enu(it, origin)), float(it.param1)
    if poly and len(poly) != count:
        raise FenceFormatError(f"fence item {len(items) - 1}: the polygon ends after {len(poly)} of its {count} vertices")
    polygon = None
    if poly:
        polygon = np.array(poly)
        nxt = np.roll(polygon, -1, axis=0)
        if float(np.sum(polygon[:, 0] * nxt[:, 1] - nxt[:, 0] * polygon[:, 1])) < 0:
            polygon = polygon[::-1].copy()
    return Geofence(polygon, centre, radius, None, None, DEFAULT_MARGIN_M)


def fence_params(geofence: Geofence | None) -> dict:
    """ArduPilot fence parameters for ``geofence`` (only those it sets; ``{}`` for None):

    * ``FENCE_ENABLE`` 1;
    * ``FENCE_TYPE``: :data:`FENCE_TYPE_POLYGON` (4, the stored fence items -- polygon and
      circle) plus :data:`FENCE_TYPE_ALT_MAX` (1) with ``max_alt_m`` and
      :data:`FENCE_TYPE_ALT_MIN` (8) with ``min_alt_m``; never the home-centred
      FENCE_RADIUS circle (2), which is not part of the mission's fence;
    * ``FENCE_ALT_MAX`` = ``max_alt_m``, ``FENCE_ALT_MIN`` = ``min_alt_m`` (metres above
      home), when set.

    PX4 has no per-mission altitude fence parameters of this kind (its GF_MAX_VER_DIST is a
    distance from home), so nothing PX4-specific is returned.
    """
    if geofence is None:
        return {}
    kind = FENCE_TYPE_POLYGON if (geofence.polygon_m is not None or geofence.circle_center_m is not None) else 0
    out: dict = {"FENCE_ENABLE": 1}
    if geofence.max_alt_m is not None:
        kind |= FENCE_TYPE_ALT_MAX
    if geofence.min_alt_m is not None:
        kind |= FENCE_TYPE_ALT_MIN
    out["FENCE_TYPE"] = kind
    if geofence.max_alt_m is not None:
        out["FENCE_ALT_MAX"] = float(geofence.max_alt_m)
    if geofence.min_alt_m is not None:
        out["FENCE_ALT_MIN"] = float(geofence.min_alt_m)
    return out
