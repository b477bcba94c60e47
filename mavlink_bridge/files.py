"""Mission files: QGroundControl ``.plan`` and ``QGC WPL 110`` export, and import of both.

QGC WPL 110 (Mission Planner / MAVProxy): first line ``QGC WPL 110``, then one item per line,
12 tab-separated fields -- seq, current, frame, command, param1..4, lat (deg), lon (deg),
alt (m), autocontinue.  The file holds the item list exactly as uploaded: with home at seq 0
(ArduPilot style) line 0 is home; PX4 style, line 0 is the start waypoint.  NaN params are
written ``nan``; lat/lon with 8 decimals (exact for degE7); other numbers shortest-exact.

QGroundControl ``.plan`` (JSON, ``mission.version`` 2): the home position is
``plannedHomePosition`` [lat, lon, AMSL alt], never an item -- QGC inserts it itself for
ArduPilot (``firmwareType`` 3) -- so an ArduPilot-style item 0 is left out on export and
re-created from ``plannedHomePosition`` on import (``home_at_seq0=True``).  Items are
``SimpleItem``s with ``params`` [p1..p7] (lat/lon in degrees, ``null`` for NaN).  The
``geoFence`` section (version 2) carries the scenario's ``mavlink.geofence`` the way
QGroundControl saves one (``GeoFenceController::save``, ``QGCFencePolygon``/``QGCFenceCircle``
``saveToJson``): ``polygons`` [{``inclusion``, ``polygon`` [[lat, lon], ...], ``version`` 1}] and
``circles`` [{``circle`` {``center`` [lat, lon], ``radius`` m}, ``inclusion``, ``version`` 1}],
converted from local ENU metres around the home position (the scenario origin); without a
fence both lists are empty.  Altitude limits are not part of QGC's fence format (they are
vehicle parameters, :func:`mavlink_bridge.fence.fence_params`).  :func:`fence_from_qgc_plan`
reads the section back; :func:`from_qgc_plan` ignores it.

File names of a whole-plan export: see :func:`export_file_names`.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from planner.errors import A2GError

from .items import MAV_CMD_NAV_WAYPOINT, MissionItem

__all__ = ["MissionFileError", "to_wpl", "from_wpl", "to_qgc_plan", "from_qgc_plan", "qgc_geofence",
           "fence_from_qgc_plan", "export_plan_files", "export_file_names", "FORMATS"]

FORMATS = {"qgc-plan": ".plan", "wpl": ".waypoints"}
_NAV_WITH_POSITION = frozenset({16, 17, 18, 19, 21, 22, 82, 84, 85, 5000, 5001, 5002, 5003, 5004, 5100})


class MissionFileError(A2GError, ValueError):
    """A mission file is malformed; the message names the file, line or key."""


def _num(x: float) -> str:
    if math.isnan(x):
        return "nan"
    if x == int(x) and abs(x) < 1e15:
        return str(int(x))
    return repr(float(x))


# --- QGC WPL 110 ---------------------------------------------------------------------------------
def to_wpl(items) -> str:
    """QGC WPL 110 text for a mission item list."""
    lines = ["QGC WPL 110"]
    for it in items:
        lines.append("\t".join([str(it.seq), str(it.current), str(it.frame), str(it.command), _num(it.param1),
                                _num(it.param2), _num(it.param3), _num(it.param4), f"{it.x / 1e7:.8f}",
                                f"{it.y / 1e7:.8f}", _num(it.z), str(it.autocontinue)]))
    return "\n".join(lines) + "\n"


def from_wpl(text: str, source: str = "WPL") -> tuple[MissionItem, ...]:
    """Mission items from QGC WPL 110 text (``#`` comment lines and blank lines are skipped)."""
    lines = text.splitlines()
    if not lines or lines[0].strip() != "QGC WPL 110":
        first = lines[0].strip() if lines else ""
        raise MissionFileError(f"{source}: line 1 is {first[:40]!r}; expected 'QGC WPL 110'")
    items = []
    for ln, raw in enumerate(lines[1:], start=2):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        f = line.split()
        if len(f) != 12:
            raise MissionFileError(f"{source}: line {ln}: {len(f)} fields; expected 12 (seq current frame command "
                                   "p1 p2 p3 p4 lat lon alt autocontinue)")
        try:
            seq, cur, frame, cmd = (int(v) for v in f[:4])
            p1, p2, p3, p4, lat, lon, alt = (float(v) for v in f[4:11])
            auto = int(f[11])
        except ValueError as e:
            raise MissionFileError(f"{source}: line {ln}: {e}") from None
        if seq != len(items):
            raise MissionFileError(f"{source}: line {ln}: seq {seq}; expected {len(items)} (items must be numbered "
                                   "0, 1, 2, ...)")
        if seq == 0 and cmd == 0:  # Mission Planner writes home with command 0 at times
            cmd = MAV_CMD_NAV_WAYPOINT
        if not (math.isfinite(lat) and math.isfinite(lon)) or abs(lat) > 90 or abs(lon) > 180:
            raise MissionFileError(f"{source}: line {ln}: lat/lon {lat}, {lon} out of range")
        items.append(MissionItem(seq, frame, cmd, cur, auto, p1, p2, p3, p4, int(round(lat * 1e7)),
                                 int(round(lon * 1e7)), alt))
    return tuple(items)


# --- QGroundControl .plan ------------------------------------------------------------------------
def _json_num(x: float):
    if math.isnan(x):
        return None
    return int(x) if x == int(x) and abs(x) < 1e15 else float(x)


def qgc_geofence(geofence, origin) -> dict:
    """The ``geoFence`` section of a .plan file for a :class:`planner.geofence.Geofence` (or None:
    empty lists), vertices converted from ENU metres (at ground level) around ``origin``
    (:class:`mavlink_bridge.geodesy.Origin`)."""
    circles, polygons = [], []
    if geofence is not None:
        from .geodesy import enu2geodetic

        if geofence.polygon_m is not None:
            poly = np.asarray(geofence.polygon_m, dtype=float)
            lat, lon, _ = enu2geodetic(poly[:, 0], poly[:, 1], np.zeros(len(poly)), origin)
            polygons.append({"inclusion": True, "polygon": [[float(a), float(b)] for a, b in zip(lat, lon)],
                             "version": 1})
        if geofence.circle_center_m is not None:
            c = np.asarray(geofence.circle_center_m, dtype=float)
            lat, lon, _ = enu2geodetic(c[0], c[1], 0.0, origin)
            circles.append({"circle": {"center": [float(lat), float(lon)], "radius": float(geofence.circle_radius_m)},
                            "inclusion": True, "version": 1})
    return {"circles": circles, "polygons": polygons, "version": 2}


def to_qgc_plan(items, *, home_lat_deg: float, home_lon_deg: float, home_alt_m: float, home_at_seq0: bool = False,
                cruise_speed_mps: float = 15.0, geofence=None) -> dict:
    """A QGroundControl .plan document (dict) for a mission item list.

    ``geofence``: a :class:`planner.geofence.Geofence` in ENU metres around the home position,
    written to the ``geoFence`` section (:func:`qgc_geofence`); None leaves it empty."""
    body = list(items)[1:] if home_at_seq0 else list(items)
    out_items = []
    for k, it in enumerate(body, start=1):
        has_pos = it.command in _NAV_WITH_POSITION
        params = [_json_num(it.param1), _json_num(it.param2), _json_num(it.param3), _json_num(it.param4),
                  it.x / 1e7 if has_pos else _json_num(float(it.x)), it.y / 1e7 if has_pos else _json_num(float(it.y)),
                  _json_num(it.z)]
        d = {"autoContinue": bool(it.autocontinue), "command": it.command, "doJumpId": k, "frame": it.frame,
             "params": params, "type": "SimpleItem"}
        if has_pos:
            d.update({"AMSLAltAboveTerrain": None, "Altitude": _json_num(it.z),
                      "AltitudeMode": 1 if it.frame in (3, 6) else 2})
        out_items.append(d)
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "a2g-isac",
        "geoFence": qgc_geofence(geofence, _home_origin(home_lat_deg, home_lon_deg, home_alt_m)
                                             if geofence is not None else None),
        "rallyPoints": {"points": [], "version": 2},
        "mission": {
            "version": 2,
            "firmwareType": 3 if home_at_seq0 else 12,  # MAV_AUTOPILOT_ARDUPILOTMEGA / _PX4
            "vehicleType": 2,  # MAV_TYPE_QUADROTOR
            "globalPlanAltitudeMode": 1,
            "cruiseSpeed": cruise_speed_mps,
            "hoverSpeed": cruise_speed_mps,
            "plannedHomePosition": [home_lat_deg, home_lon_deg, home_alt_m],
            "items": out_items,
        },
    }


def _home_origin(lat, lon, alt):
    from .geodesy import Origin

    return Origin(float(lat), float(lon), float(alt))


def _plan_doc(doc, source: str) -> dict:
    if isinstance(doc, str):
        try:
            doc = json.loads(doc)
        except json.JSONDecodeError as e:
            raise MissionFileError(f"{source}: not JSON ({e.msg} at line {e.lineno})") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise MissionFileError(f"{source}: fileType is not 'Plan'")
    return doc


def from_qgc_plan(doc, *, home_at_seq0: bool = False, source: str = ".plan") -> tuple[MissionItem, ...]:
    """Mission items from a .plan document (dict or JSON text); SimpleItems only.  The
    ``geoFence`` and ``rallyPoints`` sections are not read here (:func:`fence_from_qgc_plan`).

    ``home_at_seq0``: prepend home (from ``plannedHomePosition``, frame 0) as item 0.
    """
    doc = _plan_doc(doc, source)
    mission = doc.get("mission")
    if not isinstance(mission, dict) or mission.get("version") != 2:
        raise MissionFileError(f"{source}: mission.version: expected 2")
    items = []
    if home_at_seq0:
        try:
            lat, lon, alt = (float(v) for v in mission["plannedHomePosition"])
        except (KeyError, TypeError, ValueError):
            raise MissionFileError(f"{source}: mission.plannedHomePosition: expected [lat, lon, alt]") from None
        items.append(MissionItem(0, 0, MAV_CMD_NAV_WAYPOINT, x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), z=alt))
    for i, d in enumerate(mission.get("items", [])):
        where = f"{source}: mission.items[{i}]"
        if not isinstance(d, dict) or d.get("type") != "SimpleItem":
            raise MissionFileError(f"{where}: type {d.get('type') if isinstance(d, dict) else d!r}; only "
                                   "SimpleItem is supported (expand complex items in QGroundControl first)")
        try:
            p = [math.nan if v is None else float(v) for v in d["params"]]
            if len(p) != 7:
                raise ValueError("params must have 7 values")
            cmd, frame = int(d["command"]), int(d["frame"])
        except (KeyError, TypeError, ValueError) as e:
            raise MissionFileError(f"{where}: {e}") from None
        has_pos = cmd in _NAV_WITH_POSITION
        x = int(round(p[4] * 1e7)) if has_pos else int(0 if math.isnan(p[4]) else p[4])
        y = int(round(p[5] * 1e7)) if has_pos else int(0 if math.isnan(p[5]) else p[5])
        items.append(MissionItem(len(items), frame, cmd, 0, int(bool(d.get("autoContinue", True))), p[0], p[1], p[2],
                                 p[3], x, y, 0.0 if math.isnan(p[6]) else p[6]))
    if items:
        items[0] = replace(items[0], current=1)
    return tuple(items)


def _latlon(v, where: str) -> tuple[float, float]:
    try:
        if isinstance(v, (str, bytes)) or len(v) not in (2, 3):
            raise ValueError
        lat, lon = float(v[0]), float(v[1])
    except (TypeError, ValueError):
        raise MissionFileError(f"{where}: got {v!r}; allowed: [lat, lon] in degrees") from None
    if not (math.isfinite(lat) and math.isfinite(lon)) or abs(lat) > 90 or abs(lon) > 180:
        raise MissionFileError(f"{where}: got {v!r}; allowed: [lat, lon] with |lat| <= 90, |lon| <= 180")
    return lat, lon


def fence_from_qgc_plan(doc, origin=None, *, source: str = ".plan"):
    """The ``geoFence`` section of a .plan document as a :class:`planner.geofence.Geofence` in ENU
    metres around ``origin`` (default: the file's ``plannedHomePosition``), or None when the file
    has no fence (no section, QGC's ignored version 1, or empty lists).

    What a :class:`~planner.geofence.Geofence` can hold is accepted: at most one inclusion
    polygon (convex) and one inclusion circle; altitude limits are not in the file (None) and
    the margin is the default.  Anything else is a :class:`MissionFileError` naming the key."""
    from planner.errors import ScenarioError
    from planner.geofence import parse_geofence

    from .fence import ground_enu

    doc = _plan_doc(doc, source)
    gf = doc.get("geoFence")
    where = f"{source}: geoFence"
    if gf is None:
        return None
    if not isinstance(gf, dict):
        raise MissionFileError(f"{where}: got {type(gf).__name__}; allowed: an object")
    if gf.get("version", 1) == 1:  # QGC ignores the old format too
        return None
    if gf.get("version") != 2:
        raise MissionFileError(f"{where}.version: got {gf.get('version')!r}; allowed: 2")
    polygons, circles = gf.get("polygons", []), gf.get("circles", [])
    if not isinstance(polygons, list) or not isinstance(circles, list):
        raise MissionFileError(f"{where}: polygons and circles must be lists")
    if not polygons and not circles:
        return None
    if len(polygons) > 1 or len(circles) > 1:
        raise MissionFileError(f"{where}: {len(polygons)} polygons and {len(circles)} circles; allowed: at most one "
                               "inclusion polygon and one inclusion circle (their intersection is the region)")
    if origin is None:
        home = doc.get("mission", {}).get("plannedHomePosition") if isinstance(doc.get("mission"), dict) else None
        try:
            origin = _home_origin(*home)
        except (TypeError, ValueError):
            raise MissionFileError(f"{source}: mission.plannedHomePosition: expected [lat, lon, alt]") from None
    spec: dict = {}
    for key, zones in (("polygons", polygons), ("circles", circles)):
        for i, z in enumerate(zones):
            zw = f"{where}.{key}[{i}]"
            if not isinstance(z, dict):
                raise MissionFileError(f"{zw}: got {z!r}; allowed: an object")
            if z.get("inclusion") is not True:
                raise MissionFileError(f"{zw}.inclusion: got {z.get('inclusion')!r}; allowed: true (exclusion zones "
                                       "are not supported)")
            if key == "polygons":
                verts = z.get("polygon")
                if not isinstance(verts, list):
                    raise MissionFileError(f"{zw}.polygon: got {verts!r}; allowed: a list of [lat, lon]")
                ll = np.array([_latlon(v, f"{zw}.polygon[{k}]") for k, v in enumerate(verts)]).reshape(-1, 2)
                e, n = ground_enu(ll[:, 0], ll[:, 1], origin)
                spec["polygon_m"] = [[float(a), float(b)] for a, b in zip(np.atleast_1d(e), np.atleast_1d(n))]
            else:
                c = z.get("circle")
                if not isinstance(c, dict) or "center" not in c or "radius" not in c:
                    raise MissionFileError(f"{zw}.circle: got {c!r}; allowed: {{center: [lat, lon], radius: m}}")
                lat, lon = _latlon(c["center"], f"{zw}.circle.center")
                e, n = ground_enu(lat, lon, origin)
                spec["circle"] = {"center_m": [float(e), float(n)], "radius_m": c["radius"]}
    try:
        return parse_geofence(spec, path=where)
    except ScenarioError as e:
        raise MissionFileError(str(e)) from None


# --- export of a whole plan ----------------------------------------------------------------------
def export_file_names(plan, fmt: str) -> list[str]:
    """The file names :func:`export_plan_files` writes: ``<scenario>-<scheme>-<uav><ext>``, the
    scenario name and the scheme made safe by :func:`planner.outputs.safe_basename`."""
    from planner.outputs import safe_basename

    from .mission_encoding import uav_names

    if fmt not in FORMATS:
        raise MissionFileError(f"format: {fmt!r}; allowed: {', '.join(FORMATS)}")
    base = f"{safe_basename(plan.scenario.name, 'mission')}-{safe_basename(plan.scheme, 'plan')}"
    return [f"{base}-{uav}{FORMATS[fmt]}" for uav in uav_names(plan)]


def export_plan_files(plan, out_dir, fmt: str, *, home_at_seq0: bool | None = None) -> list[Path]:
    """Write one file per UAV of ``plan`` into ``out_dir``: ``<scenario>-<scheme>-<uav>.plan|.waypoints``.

    All files or none (:class:`planner.outputs.FileSet`): every file is encoded first, written
    to a temporary file on the output directory's filesystem, and only then renamed into
    place; a failure removes what this call wrote and a directory it created, and raises an
    :class:`~planner.outputs.OutputError` naming the file (``exit_code`` 2 for a user's
    mistake such as an unwritable directory, 1 at run time).  File names never leave
    ``out_dir`` (see :func:`export_file_names`)."""
    from planner.outputs import FileSet

    from .mission_encoding import encode_mission, uav_names

    names = export_file_names(plan, fmt)
    sc = plan.scenario
    home0 = sc.home_at_seq0 if home_at_seq0 is None else home_at_seq0
    texts = []
    for uav in uav_names(plan):
        items = encode_mission(plan, uav, home_at_seq0=home0)
        if fmt == "wpl":
            texts.append(to_wpl(items))
        else:
            doc = to_qgc_plan(items, home_lat_deg=sc.origin_lat_deg, home_lon_deg=sc.origin_lon_deg,
                              home_alt_m=sc.origin_alt_m, home_at_seq0=home0, cruise_speed_mps=sc.v_max_mps,
                              geofence=getattr(sc, "geofence", None))
            texts.append(json.dumps(doc, indent=4) + "\n")
    with FileSet(out_dir, names) as fs:
        for name, text in zip(names, texts):
            fs.write(name, lambda t, text=text: t.write_text(text, encoding="utf-8"))
    return [Path(out_dir) / n for n in names]
