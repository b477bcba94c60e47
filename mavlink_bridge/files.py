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
``SimpleItem``s with ``params`` [p1..p7] (lat/lon in degrees, ``null`` for NaN).
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

from planner.errors import A2GError

from .items import MAV_CMD_NAV_WAYPOINT, MissionItem

__all__ = ["MissionFileError", "to_wpl", "from_wpl", "to_qgc_plan", "from_qgc_plan", "export_plan_files",
           "FORMATS"]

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


def to_qgc_plan(items, *, home_lat_deg: float, home_lon_deg: float, home_alt_m: float, home_at_seq0: bool = False,
                cruise_speed_mps: float = 15.0) -> dict:
    """A QGroundControl .plan document (dict) for a mission item list."""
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
        "geoFence": {"circles": [], "polygons": [], "version": 2},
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


def from_qgc_plan(doc, *, home_at_seq0: bool = False, source: str = ".plan") -> tuple[MissionItem, ...]:
    """Mission items from a .plan document (dict or JSON text); SimpleItems only.

    ``home_at_seq0``: prepend home (from ``plannedHomePosition``, frame 0) as item 0.
    """
    if isinstance(doc, str):
        try:
            doc = json.loads(doc)
        except json.JSONDecodeError as e:
            raise MissionFileError(f"{source}: not JSON ({e.msg} at line {e.lineno})") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise MissionFileError(f"{source}: fileType is not 'Plan'")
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


# --- export of a whole plan ----------------------------------------------------------------------
def export_plan_files(plan, out_dir, fmt: str, *, home_at_seq0: bool | None = None) -> list[Path]:
    """Write one file per UAV of ``plan``: ``<scenario>-<scheme>-<uav>.plan|.waypoints``."""
    from .mission_encoding import encode_mission, uav_names

    if fmt not in FORMATS:
        raise MissionFileError(f"format: {fmt!r}; allowed: {', '.join(FORMATS)}")
    sc = plan.scenario
    home0 = sc.home_at_seq0 if home_at_seq0 is None else home_at_seq0
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise MissionFileError(f"{out}: cannot create directory ({e.strerror})") from None
    paths = []
    for uav in uav_names(plan):
        items = encode_mission(plan, uav, home_at_seq0=home0)
        path = out / f"{sc.name}-{plan.scheme}-{uav}{FORMATS[fmt]}"
        if fmt == "wpl":
            text = to_wpl(items)
        else:
            doc = to_qgc_plan(items, home_lat_deg=sc.origin_lat_deg, home_lon_deg=sc.origin_lon_deg,
                              home_alt_m=sc.origin_alt_m, home_at_seq0=home0, cruise_speed_mps=sc.v_max_mps)
            text = json.dumps(doc, indent=4) + "\n"
        try:
            path.write_text(text, encoding="utf-8")
        except OSError as e:
            raise MissionFileError(f"{path}: cannot write ({e.strerror})") from None
        paths.append(path)
    return paths
