"""One reader for every vehicle's onboard log: DataFlash bytes (our emulator's or ArduPilot's) -> :class:`FlightLog`.

Decoding is pymavlink's ``DFReader`` (:func:`mavlink_bridge.dataflash_read.read_dataflash`);
this module turns the messages into the columns verification needs, vectorised:

* **time base**: the truth track's times when the log has one (``SIM2``: ArduPilot SITL's
  simulator state at ~400 Hz, our emulator's at its 50 Hz grid), else the estimate's
  (``POS``, ArduPilot ~10 Hz).  ``pos_m``/``vel_mps`` come from that track; the other
  track (``estimate_pos_m``) is interpolated onto it (NaN outside its span); modes,
  arming, flags and mission item are step functions sampled at each time (the latest
  message at or before it).
* **frame**: ENU metres relative to ``origin`` (default: the log's EKF origin, ORGN
  Type 0, else home).  ArduPilot's SIM2 is NED metres from SITL's home on ArduPilot's
  flat earth (``Location::offset``), and that home is found from SIM (true lat/lon/alt at
  10 Hz, the median of SIM minus SIM2); POS is latitude/longitude/AMSL altitude.  Both go
  through geodetic coordinates to :func:`mavlink_bridge.geodesy.geodetic2enu`.  Our
  emulator's SIM2 is its local-level frame (:mod:`sim.local_frame`) from its home: read
  relative to that home (the default, and ``run``/``fly``'s mission origin) it is used as
  it is, so nothing is lost to rounding; relative to another origin it goes through
  geodetic coordinates too.
* **modes**: our emulator logs its behaviour code (A2GV.Beh); for ArduPilot, MODE.ModeNum
  in ArduCopter's numbering: GUIDED -> offboard, AUTO -> mission, every other mode ->
  hold, which counts as failsafe hold (3) when the mode was entered for a failsafe
  (MODE.Rsn) and as geofence hold (4) when for a fence breach.
* **safety**: our emulator's A2GV.Flags; ArduPilot's ERR messages (CRASH_CHECK: crashed
  from then on; FAILSAFE_FENCE: outside the fence until the error is resolved, and at
  least the first sample at or after the breach, so a breach shorter than a sample period
  still shows).
  Arming: ARM (ArduPilot writes it on each transition), else EV ARMED / DISARMED.
"""

from __future__ import annotations

import math

import numpy as np

from mavlink_bridge.dataflash_read import DataFlashReadError, read_dataflash
from mavlink_bridge.geodesy import Origin, geodetic2enu
from mavlink_bridge.log_formats import A2GV_CRASHED, A2GV_FENCE_BREACH, ORGN_EKF_ORIGIN, ORGN_HOME

from .flightlog_types import AUTOPILOT_ARDUPILOT, AUTOPILOT_EMULATOR, FlightLog, FlightLogError, readonly
from .local_frame import LocalFrame
from .modes import LOG_FAILSAFE_HOLD, LOG_FENCE_HOLD, LOG_MODE_CODES

__all__ = ["read_flight_log", "behaviour_codes", "COPTER_OFFBOARD", "COPTER_MISSION", "FAILSAFE_REASONS",
           "FENCE_REASON", "ERR_CRASH_CHECK", "ERR_FAILSAFE_FENCE"]

_TYPES = ("POS", "SIM2", "SIM", "XKF1", "A2GV", "MODE", "ARM", "EV", "ERR", "ORGN", "MSG", "PARM", "CMD", "DSF")
COPTER_OFFBOARD = frozenset({4})  # GUIDED
COPTER_MISSION = frozenset({3})  # AUTO
#: ArduPilot ModeReason values of failsafes: RADIO, BATTERY, GCS, EKF, GPS_GLITCH, TERRAIN, CRASH, FAILSAFE,
#: LEAK, TETHER (libraries/AP_Vehicle/ModeReason.h)
FAILSAFE_REASONS = frozenset({3, 4, 5, 6, 7, 11, 19, 25, 29, 36})
FENCE_REASON = 10  # ModeReason FENCE_BREACHED
ERR_FAILSAFE_FENCE, ERR_CRASH_CHECK = 9, 12  # LogErrorSubsystem (libraries/AP_Logger/AP_Logger.h)
_EV_ARMED, _EV_DISARMED = 10, 11  # LogEvent
_LATLON_TO_M = 0.011131884502145034  # ArduPilot LOCATION_SCALING_FACTOR: metres per 1e-7 degree
_DEG_PER_M = 1e-7 / _LATLON_TO_M
_SAME_LAT_LON_DEG, _SAME_ALT_M = 0.6e-7, 0.006  # an origin this close to the log's home (degE7, cm) is that home
_NOT_COPTER = ("ArduPlane", "ArduRover", "Rover", "ArduSub", "Blimp", "AntennaTracker")


def read_flight_log(data: bytes, origin: Origin | None = None) -> FlightLog:
    """DataFlash bytes (a download, :meth:`FlightLogRecorder.to_bytes`, an ArduPilot ``.BIN``) -> :class:`FlightLog`.

    ``origin``: the frame of the positions (a :class:`mavlink_bridge.geodesy.Origin`, e.g.
    the mission's); default the log's EKF origin / home.  Raises :class:`FlightLogError`
    naming what is wrong (not DataFlash, unreadable, no position messages, a missing
    column, a time that goes back, an invalid coordinate).
    """
    try:
        lt = read_dataflash(data, _TYPES)
    except DataFlashReadError as e:
        raise FlightLogError(f"flight log: {e}") from None
    emulator = "A2GV" in lt.formats
    label = first_text(lt, "MSG", "Message")
    if not emulator and label.startswith(_NOT_COPTER):
        raise FlightLogError(f"flight log of {label!r}: only ArduCopter's mode numbers are mapped")
    has_truth, has_est = lt.has("SIM2"), lt.has("POS")
    if not (has_truth or has_est):
        note = f"; DFReader said: {lt.notes[0]}" if lt.notes else ""
        raise FlightLogError("flight log: no SIM2 (true state) or POS (estimate) messages; its messages: "
                             f"{', '.join(sorted(lt.tables)) or 'none'}{note}")
    home, ekf = _orgn(lt, ORGN_HOME), _orgn(lt, ORGN_EKF_ORIGIN)
    frame = origin if origin is not None else (ekf or home)
    if frame is None and not emulator and has_truth:  # an ArduPilot log without ORGN: SITL's home, if SIM says it
        frame = _sitl_home(lt, _need(lt, "SIM2", ("TimeUS", "PN", "PE", "PD")))
    ref = (home or ekf) if emulator else None  # our emulator's SIM2 is relative to its home (= its EKF origin)
    own_frame = ref is not None and (origin is None or _same_point(origin, ref))
    if emulator and origin is not None and ref is None:
        raise FlightLogError("flight log: no ORGN (home) message, so its positions cannot be put relative to the "
                             "origin given")

    truth = est = vel = None
    if has_truth:
        t, truth, vel = _truth(lt, emulator, ref if emulator else home, frame, own_frame)
    if has_est:
        t_est, est_m = _estimate(lt, frame, ref if own_frame else None)
        if truth is None:
            t, vel = t_est, _estimate_velocity(lt, t_est, est_m)
        else:
            est_m = np.stack([np.interp(t, t_est, est_m[:, k], left=np.nan, right=np.nan) for k in range(3)], axis=1) \
                if len(t_est) else np.full((len(t), 3), np.nan)
        est = est_m
    pos = truth if truth is not None else est
    cols = _emulator_columns(lt, t) if emulator else _ardupilot_columns(lt, t)
    sysid = _sysid(lt)
    dsf = _numeric(lt, "DSF", ("Dp",))
    dropped = int(np.nanmax(dsf["Dp"])) if dsf is not None and np.isfinite(np.nanmax(dsf["Dp"])) else 0
    return FlightLog(t_s=readonly(t), pos_m=readonly(pos), vel_mps=readonly(vel),
                     **{k: readonly(v) for k, v in cols.items()},
                     truth_pos_m=readonly(truth) if truth is not None else None,
                     estimate_pos_m=readonly(est) if est is not None else None,
                     source="truth" if truth is not None else "estimate",
                     autopilot=AUTOPILOT_EMULATOR if emulator else AUTOPILOT_ARDUPILOT, origin=frame, home=home,
                     period_s=_period(t), sysid=sysid, label=label,
                     dropped_messages=dropped)


def behaviour_codes(mode_num, reason) -> np.ndarray:
    """ArduCopter mode numbers and ModeReasons of MODE messages -> behaviour codes (module docstring)."""
    num, rsn = np.asarray(mode_num, dtype=int), np.asarray(reason, dtype=int)
    hold = np.where(rsn == FENCE_REASON, LOG_FENCE_HOLD,
                    np.where(np.isin(rsn, list(FAILSAFE_REASONS)), LOG_FAILSAFE_HOLD, LOG_MODE_CODES["hold"]))
    return np.where(np.isin(num, list(COPTER_OFFBOARD)), LOG_MODE_CODES["offboard"],
                    np.where(np.isin(num, list(COPTER_MISSION)), LOG_MODE_CODES["mission"], hold)).astype(np.uint8)


# --- tracks -----------------------------------------------------------------------------------------
def _truth(lt, emulator: bool, home, frame, own_frame: bool):
    """(t_s, ENU m relative to ``frame``, ENU m/s) of the SIM2 track."""
    s = _need(lt, "SIM2", ("TimeUS", "PN", "PE", "PD", "VN", "VE", "VD"))
    t = _times(s["TimeUS"], "SIM2")
    n, e, d = s["PN"], s["PE"], s["PD"]
    vel = np.stack([s["VE"], s["VN"], -s["VD"]], axis=1)
    if own_frame or frame is None:  # the emulator's own frame (or a log without a home: as it is)
        return t, np.stack([e, n, -d], axis=1), vel
    if emulator:
        lat, lon = LocalFrame(home.lat_deg, home.lon_deg, home.alt_m).to_global_array(e, n)
        alt = home.alt_m - d
    else:
        ref = _sitl_home(lt, s) or home or frame
        lat = ref.lat_deg + n * _DEG_PER_M
        lon = ref.lon_deg + e * _DEG_PER_M / np.cos(np.radians(ref.lat_deg + 0.5 * n * _DEG_PER_M))
        alt = ref.alt_m - d
    _check_lat_lon(lat, lon, "SIM2")
    return t, np.stack(geodetic2enu(lat, lon, alt, frame), axis=1), vel


def _sitl_home(lt, s) -> Origin | None:
    """ArduPilot SITL's home, the reference of SIM2: the median of SIM (true lat/lon/alt) minus SIM2 at SIM's times."""
    if not lt.has("SIM") or len(s["TimeUS"]) < 2:
        return None
    sim = _need(lt, "SIM", ("TimeUS", "Lat", "Lng", "Alt"))
    ts, t2 = sim["TimeUS"].astype(float), s["TimeUS"].astype(float)
    n, e, d = (np.interp(ts, t2, s[c]) for c in ("PN", "PE", "PD"))
    lat = np.median(sim["Lat"] - n * _DEG_PER_M)
    lon = np.median(sim["Lng"] - e * _DEG_PER_M / np.cos(np.radians(sim["Lat"] - 0.5 * n * _DEG_PER_M)))
    alt = np.median(sim["Alt"] + d)
    if not (abs(lat) <= 90 and abs(lon) <= 180 and math.isfinite(alt)):
        return None
    return Origin(float(lat), float(lon), float(alt))


def _estimate(lt, frame, own_home):
    """(t_s, ENU m) of the POS track: relative to ``frame``, or in the emulator's local frame around ``own_home``."""
    p = _need(lt, "POS", ("TimeUS", "Lat", "Lng", "Alt"))
    t = _times(p["TimeUS"], "POS")
    lat, lon, alt = p["Lat"], p["Lng"], p["Alt"]
    _check_lat_lon(lat, lon, "POS")
    if own_home is not None:
        e, n = LocalFrame(own_home.lat_deg, own_home.lon_deg, own_home.alt_m).to_local(lat, lon)
        return t, np.stack([e, n, alt - own_home.alt_m], axis=1)
    if frame is None:
        raise FlightLogError("flight log: POS positions but no ORGN (EKF origin or home) to put them relative to; "
                             "pass origin=")
    return t, np.stack(geodetic2enu(lat, lon, alt, frame), axis=1)


def _estimate_velocity(lt, t, pos) -> np.ndarray:
    """ENU m/s on the estimate's times: XKF1 (core 0) when logged, else differences of the positions."""
    x = _numeric(lt, "XKF1", ("TimeUS", "VN", "VE", "VD"))
    if x is not None:
        core0 = x["C"] == 0 if "C" in x and x["C"].dtype != object else np.ones(len(x["TimeUS"]), bool)
        tk = x["TimeUS"][core0].astype(float) / 1e6
        if len(tk):
            return np.stack([np.interp(t, tk, v) for v in (x["VE"][core0], x["VN"][core0], -x["VD"][core0])], axis=1)
    if len(t) < 2:
        return np.zeros((len(t), 3))
    return np.gradient(pos, t, axis=0) if np.all(np.diff(t) > 0) else np.zeros((len(t), 3))


# --- step columns ------------------------------------------------------------------------------------
def _emulator_columns(lt, t) -> dict:
    if not lt.has("A2GV"):  # declared, none written yet (a log cut before its first A2GV)
        a = {"TimeUS": np.zeros(0), "Seq": np.zeros(0, int), "Slot": np.zeros(0, int), "Flags": np.zeros(0, int),
             "Beh": np.zeros(0, int)}
    else:
        a = _need(lt, "A2GV", ("TimeUS", "Seq", "Slot", "Flags", "Beh"))
    ta = a["TimeUS"].astype(float) / 1e6
    flags = _hold(ta, a["Flags"].astype(int), t, 0)
    return {"mode": _hold(ta, a["Beh"], t, 0).astype(np.uint8), "seq": _hold(ta, a["Seq"], t, -1).astype(np.int32),
            "beam_slot": _hold(ta, a["Slot"], t, -1).astype(np.int16), "armed": _armed(lt, t),
            "crashed": (flags & A2GV_CRASHED).astype(bool), "fence_breach": (flags & A2GV_FENCE_BREACH).astype(bool)}


def _ardupilot_columns(lt, t) -> dict:
    mode = np.zeros(len(t), np.uint8)
    if lt.has("MODE"):
        m = _need(lt, "MODE", ("TimeUS", "ModeNum", "Rsn"))
        mode = _hold(m["TimeUS"].astype(float) / 1e6, behaviour_codes(m["ModeNum"], m["Rsn"]), t, 0).astype(np.uint8)
    seq = np.full(len(t), -1, np.int32)
    cmd = _numeric(lt, "CMD", ("TimeUS", "CNum"))
    if cmd is not None:
        seq = _hold(cmd["TimeUS"].astype(float) / 1e6, cmd["CNum"], t, -1).astype(np.int32)
    crashed = fence = np.zeros(len(t), bool)
    if lt.has("ERR"):
        err = _need(lt, "ERR", ("TimeUS", "Subsys", "ECode"))
        te = err["TimeUS"].astype(float) / 1e6
        crash = (err["Subsys"] == ERR_CRASH_CHECK) & (err["ECode"] != 0)
        if np.any(crash):
            crashed = t >= np.min(te[crash])
        f = err["Subsys"] == ERR_FAILSAFE_FENCE
        if np.any(f):
            out = err["ECode"][f] != 0
            fence = _hold(te[f], out.astype(int), t, 0).astype(bool)
            # a breach resolved before the next sample still marks that sample (none falls between samples)
            k = np.searchsorted(t, te[f][out], side="left")
            fence[k[k < len(t)]] = True
    return {"mode": mode, "seq": seq, "beam_slot": np.full(len(t), -1, np.int16), "armed": _armed(lt, t),
            "crashed": crashed, "fence_breach": fence}


def _armed(lt, t) -> np.ndarray:
    """Armed at each time: ARM transitions (before the first, the state it left), else EV ARMED/DISARMED."""
    arm, ev = _numeric(lt, "ARM", ("TimeUS", "ArmState")), _numeric(lt, "EV", ("TimeUS", "Id"))
    if arm is not None:
        ta, state = arm["TimeUS"].astype(float) / 1e6, arm["ArmState"].astype(int) != 0
    elif ev is not None:
        sel = np.isin(ev["Id"], [_EV_ARMED, _EV_DISARMED])
        ta, state = ev["TimeUS"][sel].astype(float) / 1e6, ev["Id"][sel] == _EV_ARMED
    else:
        return np.zeros(len(t), bool)
    if not len(ta):
        return np.zeros(len(t), bool)
    order = np.argsort(ta, kind="stable")
    return _hold(ta[order], state[order].astype(int), t, int(not state[order][0])).astype(bool)


# --- helpers -----------------------------------------------------------------------------------------
def _hold(t_events, values, t, before):
    """The value of the latest event at or before each of ``t`` (``before`` ahead of the first)."""
    values = np.asarray(values)
    if not len(t_events):
        return np.full(len(t), before, dtype=values.dtype if values.size else int)
    order = np.argsort(t_events, kind="stable")
    te, v = np.asarray(t_events)[order], values[order]
    i = np.searchsorted(te, t, side="right") - 1
    return np.where(i >= 0, v[np.maximum(i, 0)], before)


def _need(lt, name: str, columns) -> dict:
    """The columns of ``name``, numeric, or a FlightLogError naming what is missing."""
    if not lt.has(name):
        raise FlightLogError(f"flight log: no {name} messages")
    cols = lt[name]
    for c in columns:
        if c not in cols:
            raise FlightLogError(f"flight log: {name} has no column {c!r} (its columns: {', '.join(cols)})")
        if cols[c].dtype == object:
            raise FlightLogError(f"flight log: {name}.{c} is text, not a number")
    return cols


def _period(t: np.ndarray) -> float:
    """The median sample period, from whole microseconds (so a 50 Hz grid reads exactly 0.02 s)."""
    return float(np.median(np.diff(np.rint(t * 1e6)))) / 1e6 if len(t) > 1 else 0.0


def _numeric(lt, name: str, columns) -> dict | None:
    """The columns of ``name`` when the log has its messages with these columns, all numeric; else None."""
    cols = lt[name] if lt.has(name) else None
    if cols is None or any(c not in cols or cols[c].dtype == object for c in columns):
        return None
    return cols


def first_text(lt, name: str, column: str) -> str:
    """The first ``name.column`` text of the log ("" if none)."""
    col = lt[name].get(column) if lt.has(name) else None
    return str(col[0]) if col is not None and len(col) else ""


def _times(time_us: np.ndarray, name: str) -> np.ndarray:
    t = time_us.astype(float) / 1e6
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        i = int(back[0])
        raise FlightLogError(f"flight log: {name}.TimeUS goes back from {t[i]:.6f} s to {t[i + 1]:.6f} s at message "
                             f"{i + 1} (a log spanning a reboot?)")
    return t


def _check_lat_lon(lat, lon, name: str) -> None:
    bad = ~((np.abs(lat) <= 90.0) & (np.abs(lon) <= 360.0))
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise FlightLogError(f"flight log: {name} message {i}: lat {lat[i]!r}, lon {lon[i]!r} is not a position")


def _orgn(lt, kind: int) -> Origin | None:
    """The first ORGN of ``kind`` (EKF origin or home) as an Origin, or None."""
    if not lt.has("ORGN"):
        return None
    o = _need(lt, "ORGN", ("Type", "Lat", "Lng", "Alt"))
    i = np.flatnonzero(o["Type"] == kind)
    if not i.size:
        return None
    lat, lon, alt = (float(o[c][i[0]]) for c in ("Lat", "Lng", "Alt"))
    if not (abs(lat) <= 90 and abs(lon) <= 180 and math.isfinite(alt)):
        raise FlightLogError(f"flight log: ORGN Type {kind}: lat {lat!r}, lon {lon!r}, alt {alt!r} is not a position")
    return Origin(lat, lon, alt)


def _same_point(a: Origin, b: Origin) -> bool:
    return (abs(a.lat_deg - b.lat_deg) <= _SAME_LAT_LON_DEG and abs(a.lon_deg - b.lon_deg) <= _SAME_LAT_LON_DEG
            and abs(a.alt_m - b.alt_m) <= _SAME_ALT_M)


def _sysid(lt) -> int:
    p = lt["PARM"] if lt.has("PARM") else {}
    if "Name" not in p or "Value" not in p or p["Value"].dtype == object:
        return 0
    for name in ("MAV_SYS_ID", "SYSID_THISMAV"):
        i = np.flatnonzero(p["Name"] == name)
        if i.size and np.isfinite(p["Value"][i[0]]) and 0 <= p["Value"][i[0]] <= 255:
            return int(p["Value"][i[0]])
    return 0
