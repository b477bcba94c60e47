"""The emulated vehicle's onboard log, recorded: its state on a fixed time grid, written as a DataFlash ``.BIN`` log.

Real autopilots record onboard at a high rate and serve the log over MAVLink's log
protocol (:mod:`mavlink_bridge.log_protocol`); verification belongs on that log, not on
the lossy live telemetry.  Our emulator writes the format ArduPilot writes (DataFlash:
self-describing FMT messages, :mod:`mavlink_bridge.dataflash`), with ArduPilot's message
names where one fits (:mod:`mavlink_bridge.log_formats`), so ``mavlogdump.py``,
MAVExplorer and :func:`sim.flightlog.read_flight_log` read it like an ArduPilot log.
Pure (numpy, no I/O, no clock):

- :class:`FlightLogRecorder` -- the vehicle calls ``record(t_s, ...)`` with its state; one
  record is kept per grid point ``k * period_s`` (>= 50 Hz) in preallocated numpy arrays
  that grow geometrically up to a hard cap (2 h at the grid rate by default); beyond it
  recording stops, and the log ends with a ``DSF`` message counting what was dropped.
- ``to_bytes()`` -- the DataFlash log: ``MSG``, ``PARM``, ``ORGN`` at the start; per
  record ``POS`` (the position the autopilot believes), ``SIM2`` (the true state, float64
  NED metres from home) and ``A2GV`` (mission item, beam slot, flags, behaviour);
  ``MODE`` / ``ARM`` before the record where they change.  Records are packed
  vectorised and incrementally (only records new since the last call are packed).

Today the emulator's estimate *is* its truth (POS and SIM2 hold the same state, POS
rounded to degE7 / float32); they are kept apart so that estimator noise can be added.

Units: simulated seconds since boot (written as integer microseconds); metres of the
vehicle's local-level frame (:mod:`sim.local_frame`: east/north of home, up = height
above home); ENU m/s; home as WGS-84 degrees and metres.
"""

from __future__ import annotations

import math

import numpy as np

from mavlink_bridge.dataflash import DataFlashWriter, interleave, pack
from mavlink_bridge.log_formats import (A2GV, A2GV_CRASHED, A2GV_FENCE_BREACH, ORGN_EKF_ORIGIN, ORGN_HOME, POS, SIM2,
                                        VEHICLE_FORMATS)

from .local_frame import LocalFrame

__all__ = ["FlightLogRecorder", "RECORD_DTYPE", "MAX_PERIOD_S", "DEFAULT_CAP_S", "EMULATOR_MSG", "MODE_REASON",
           "ARM_METHOD_MAVLINK", "ARM_METHOD_UNKNOWN"]

#: One record (the recorder's own buffer, not a file format).
RECORD_DTYPE = np.dtype([
    ("t_s", "<f8"),             # simulated time since boot
    ("pos_m", "<f8", (3,)),     # ENU metres from home (local-level frame)
    ("vel_mps", "<f4", (3,)),   # ENU m/s
    ("seq", "<u2"),             # current mission item
    ("beam_slot", "<i2"),       # beam-table slot applied, -1 none
    ("beh", "u1"),              # behaviour code (sim.modes.LOG_MODE_CODES, 3 failsafe hold, 4 geofence hold)
    ("mode", "u1"),             # MODE.Mode: ArduCopter's number of the mode (sim.modes.dataflash_mode)
    ("mode_num", "u1"),         # MODE.ModeNum: the autopilot's own number
    ("flags", "u1"),            # bit 0 armed, then A2GV.Flags shifted left by one (crashed, outside the geofence)
])
MAX_PERIOD_S = 0.02  # >= 50 Hz
DEFAULT_CAP_S = 2 * 3600.0
EMULATOR_MSG = "a2g-isac emulator"  # the first MSG of every log starts with it
_FIRST_CHUNK = 4096  # records (82 s at 50 Hz); then doubling up to the cap
_GRID_EPS = 1e-9  # s: a call this close before a grid point counts as on it
_ARMED = 0x01
_FLAG_SHIFT = 1
#: ArduPilot ModeReason of a MODE message, inferred from the behaviour code (GCS_COMMAND otherwise)
MODE_REASON = {3: 5, 4: 10}  # failsafe hold: GCS_FAILSAFE (offboard link lost); geofence hold: FENCE_BREACHED
_REASON_GCS_COMMAND = 2
ARM_METHOD_MAVLINK = 1  # ArduPilot AP_Arming::Method: armed / disarmed by a MAVLink command
ARM_METHOD_UNKNOWN = 100  # the state at the start of a log that does not begin with an arming
#: MODE numbers when the caller gives none: ArduCopter's hold (LOITER), AUTO, GUIDED, LOITER, BRAKE per behaviour
_DEFAULT_MODE = {0: 5, 1: 3, 2: 4, 3: 5, 4: 17}


class FlightLogRecorder:
    """Records the vehicle's state once per grid point ``k * period_s`` and writes it as a DataFlash log.

    ``period_s`` <= 0.02 (>= 50 Hz).  ``max_records``: hard cap (default: 2 h of records);
    past it recording stops, :attr:`capped` is set and :attr:`dropped` counts the grid
    points that were not kept.  ``home_*``: home (NaN: none; then the log has no ORGN and
    no POS, only the truth relative to an unknown home).  ``params``: (name, value,
    default) triples written as PARM at the log's start (``sysid`` as MAV_SYS_ID when
    absent); ``convention``: the vehicle's mode convention (the log says which numbering
    MODE.ModeNum uses).  Call :meth:`record` as often as you like; step the integration to
    :attr:`next_due_s` so that every record's state is exactly the state at its grid time.
    """

    def __init__(self, period_s: float = MAX_PERIOD_S, *, sysid: int = 0, compid: int = 0,
                 home_lat_deg: float = math.nan, home_lon_deg: float = math.nan, home_alt_m: float = math.nan,
                 label: str = "", max_records: int | None = None, params=(), convention: str = "generic"):
        period_s = float(period_s)
        if not (0.0 < period_s <= MAX_PERIOD_S):
            raise ValueError(f"period_s: got {period_s!r}; allowed: 0 < period_s <= {MAX_PERIOD_S} (>= 50 Hz)")
        if not (0 <= int(sysid) <= 255 and 0 <= int(compid) <= 255):
            raise ValueError(f"sysid/compid: got {sysid}/{compid}; allowed: 0..255")
        label = str(label)
        if len(f"{EMULATOR_MSG}: {label}") > 64 or not label.isascii():
            raise ValueError(f"label: got {label!r}; allowed: at most {62 - len(EMULATOR_MSG)} ASCII characters")
        cap = math.ceil(DEFAULT_CAP_S / period_s) if max_records is None else int(max_records)
        if not 1 <= cap <= 2**32 - 1:
            raise ValueError(f"max_records: got {max_records!r}; allowed: 1..{2**32 - 1}")
        self.period_s = period_s
        self.max_records = cap
        self.sysid, self.compid = int(sysid), int(compid)
        self.home = (float(home_lat_deg), float(home_lon_deg), float(home_alt_m))
        self._frame = LocalFrame(*self.home) if all(math.isfinite(h) for h in self.home) else None
        self.label = label
        self.convention = str(convention)
        self._params = [(str(n), float(v), float(d)) for n, v, d in params]
        if not any(n == "MAV_SYS_ID" for n, _, _ in self._params):
            self._params.insert(0, ("MAV_SYS_ID", float(self.sysid), float(self.sysid)))
        self._param_events: list = []  # (record index, t_s, name, value, default): PARM written mid-log
        self._buf = np.zeros(min(_FIRST_CHUNK, cap), dtype=RECORD_DTYPE)
        self._n = 0
        self._k = 0  # index of the next grid point due
        self.dropped = 0
        self._rows = None  # the packed POS/SIM2/A2GV rows of records [0, len(_rows))
        self._cache = (None, b"")

    # --- state -----------------------------------------------------------------------------------
    def __len__(self) -> int:
        return self._n

    @property
    def next_due_s(self) -> float:
        """The simulated time (s) of the next grid point to record (``k * period_s``)."""
        return self._k * self.period_s

    @property
    def capped(self) -> bool:
        """True once the record cap was reached (later grid points are counted in :attr:`dropped`)."""
        return self._n >= self.max_records

    # --- recording -------------------------------------------------------------------------------
    def record(self, t_s: float, pos_enu_m, vel_enu_mps, mode: int, current_seq: int, beam_slot: int,
               armed: bool, crashed: bool = False, fence_breach: bool = False, *,
               dataflash_mode: tuple[int, int] | None = None) -> bool:
        """Keep the state at ``t_s`` if a grid point is due (``t_s >= next_due_s``); True if recorded.

        ``t_s``: simulated s since boot; ``pos_enu_m``: ENU m from home; ``vel_enu_mps``:
        ENU m/s; ``mode``: the behaviour code 0..4 (A2GV.Beh); ``current_seq``: 0..65535;
        ``beam_slot``: -1..32767; ``armed`` (ARM), ``crashed``, ``fence_breach`` (A2GV.Flags);
        ``dataflash_mode``: (MODE.Mode, MODE.ModeNum), 0..127 each (default: ArduCopter's
        number of the behaviour).  Calls before the next grid point are ignored.  A call
        that skipped grid points keeps one record at ``t_s``; the gap shows in the times.
        """
        t = float(t_s)
        if t < self._k * self.period_s - _GRID_EPS:
            return False
        mode_pair = dataflash_mode if dataflash_mode is not None else (_DEFAULT_MODE.get(int(mode), 0),) * 2
        if not (0 <= mode <= 255 and 0 <= current_seq <= 65535 and -1 <= beam_slot <= 32767
                and all(0 <= int(x) <= 127 for x in mode_pair) and 0.0 <= t < 1.8e13):
            raise ValueError(f"record at t={t:g} s: mode {mode} (allowed 0..255), current_seq {current_seq} "
                             f"(allowed 0..65535), beam_slot {beam_slot} (allowed -1..32767), dataflash_mode "
                             f"{mode_pair} (allowed 0..127 each), t_s (allowed 0..1.8e13)")
        self._k = math.floor(t / self.period_s + _GRID_EPS) + 1
        if self._n >= self.max_records:
            self.dropped += 1
            return False
        if self._n == len(self._buf):
            self._grow()
        flags = ((_ARMED if armed else 0) | (A2GV_CRASHED << _FLAG_SHIFT if crashed else 0)
                 | (A2GV_FENCE_BREACH << _FLAG_SHIFT if fence_breach else 0))
        self._buf[self._n] = (t, pos_enu_m, vel_enu_mps, current_seq, beam_slot, mode, mode_pair[0], mode_pair[1],
                              flags)
        self._n += 1
        return True

    def param(self, t_s: float, name: str, value: float, default: float = math.nan) -> None:
        """A parameter changed at ``t_s``: a PARM message before the next record (as ArduPilot logs a change)."""
        self._param_events.append((self._n, float(t_s), str(name), float(value), float(default)))

    def _grow(self) -> None:
        """Double the record array (at most to the cap): amortised O(1) per record, no per-record objects."""
        bigger = np.zeros(min(2 * len(self._buf), self.max_records), dtype=RECORD_DTYPE)
        bigger[: self._n] = self._buf[: self._n]
        self._buf = bigger

    # --- output ----------------------------------------------------------------------------------
    def records(self) -> np.ndarray:
        """The records so far (a read-only view of :data:`RECORD_DTYPE` rows)."""
        r = self._buf[: self._n]
        r.setflags(write=False)
        return r

    def to_bytes(self) -> bytes:
        """The log so far as DataFlash bytes (docs/flight-log.md)."""
        key = (self._n, len(self._param_events), self.dropped)
        if self._cache[0] == key:
            return self._cache[1]
        rec = self._buf[: self._n]
        t_us = np.rint(rec["t_s"] * 1e6).astype(np.uint64)
        t0 = int(t_us[0]) if self._n else 0
        w = DataFlashWriter(VEHICLE_FORMATS, time_us=t0)
        w.write("MSG", t0, f"{EMULATOR_MSG}: {self.label}" if self.label else EMULATOR_MSG)
        own = "ArduCopter's" if self.convention == "ardupilot" else "PX4's nav_state"
        w.write("MSG", t0, f"MODE.Mode: ArduCopter mode number; MODE.ModeNum: {own}")
        for name, value, default in self._params:
            w.write("PARM", t0, name, value, default)
        if self._frame is not None:
            for kind in (ORGN_EKF_ORIGIN, ORGN_HOME):
                w.write("ORGN", t0, kind, self.home[0], self.home[1], self.home[2])
        rows = self._packed_rows(rec, t_us)
        events = self._events(rec, t_us)
        start = 0
        for index, msg in events:
            if index > start:
                w.write_block(rows[start:index].tobytes(), (index - start) * len(rows.dtype.names))
                start = index
            w.write(*msg)
        if self._n > start:
            w.write_block(rows[start:].tobytes(), (self._n - start) * len(rows.dtype.names))
        if self.dropped:
            w.write("DSF", int(t_us[-1]) if self._n else 0, min(self.dropped * len(rows.dtype.names), 2**32 - 1),
                    0, 0, 0, 0, 0)
        data = w.to_bytes()
        self._cache = (key, data)
        return data

    def _packed_rows(self, rec: np.ndarray, t_us: np.ndarray) -> np.ndarray:
        """POS, SIM2, A2GV of every record, packed row by row (only the records new since the last call)."""
        done = 0 if self._rows is None else len(self._rows)
        if done < self._n:
            r, t = rec[done:], t_us[done:]
            e, n, u = r["pos_m"][:, 0], r["pos_m"][:, 1], r["pos_m"][:, 2]
            ve, vn, vu = (r["vel_mps"][:, i].astype(float) for i in range(3))
            sim2 = pack(SIM2, t, n, e, -u, vn, ve, -vu, np.sqrt(ve * ve + vn * vn + vu * vu), np.full(len(r), np.nan))
            a2gv = pack(A2GV, t, r["seq"], r["beam_slot"], r["flags"] >> _FLAG_SHIFT, r["beh"])
            if self._frame is not None:
                lat, lon = self._frame.to_global_array(e, n)
                pos = pack(POS, t, lat, lon, self.home[2] + u, u, u)
                new = interleave(pos, sim2, a2gv)
            else:
                new = interleave(sim2, a2gv)
            self._rows = new if self._rows is None else np.concatenate([self._rows, new])
        return self._rows

    def _events(self, rec: np.ndarray, t_us: np.ndarray) -> list:
        """(record index, message) to write before that record: MODE and ARM where they change, PARM changes."""
        if not self._n:
            return []
        mode = np.stack([rec["mode"], rec["mode_num"], rec["beh"]], axis=1).astype(int)
        armed = (rec["flags"] & _ARMED).astype(bool)
        mode_at = np.flatnonzero(np.r_[True, np.any(mode[1:] != mode[:-1], axis=1)])
        arm_at = np.flatnonzero(np.r_[True, armed[1:] != armed[:-1]])
        out = []
        for i in mode_at.tolist():
            m, num, beh = mode[i].tolist()
            out.append((i, 0, ("MODE", int(t_us[i]), m, num, MODE_REASON.get(beh, _REASON_GCS_COMMAND))))
        for i in arm_at.tolist():
            method = ARM_METHOD_MAVLINK if i > 0 or armed[0] else ARM_METHOD_UNKNOWN
            out.append((i, 1, ("ARM", int(t_us[i]), int(armed[i]), 0, 0, method)))
        for i, t, name, value, default in self._param_events:
            out.append((i, 2, ("PARM", int(round(t * 1e6)), name, value, default)))
        out.sort(key=lambda x: (x[0], x[1]))
        return [(i, msg) for i, _, msg in out]

    def snapshot(self):
        """The log so far as a :class:`sim.flightlog.FlightLog`, read back through the one reader."""
        from .flightlog_read import read_flight_log

        return read_flight_log(self.to_bytes())
