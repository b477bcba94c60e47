"""The onboard flight log: the vehicle's true state on a fixed time grid, as one binary blob.

Real autopilots record onboard at a high rate and serve the log over MAVLink's log
protocol (:mod:`mavlink_bridge.log_protocol`); verification belongs on that log, not on
the lossy live telemetry.  This module is pure (numpy, no I/O, no clock):

- :class:`FlightLogRecorder` -- the vehicle calls ``record(t_s, ...)`` with its *true*
  state; one record is kept per grid point ``k * period_s`` (>= 50 Hz).  Records live in
  preallocated numpy arrays that grow geometrically up to a hard cap (2 h at the grid
  rate by default); beyond it recording stops and the log says so (header flag).
- ``to_bytes()`` -- the documented little-endian format (docs/flight-log.md): an
  80-byte header (:data:`HEADER_DTYPE`) followed by fixed-size records
  (:data:`RECORD_DTYPE`), so any numpy user can read it with two ``np.frombuffer`` calls.
- :func:`read_flight_log` -- bytes -> a frozen :class:`FlightLog` (columns as read-only
  numpy arrays, header fields, ``track()`` for :mod:`sim.verify`), raising
  :class:`FlightLogError` naming what is wrong.

Units: simulated seconds since boot; metres of the vehicle's local-level frame
(:mod:`sim.local_frame`: east/north of home, z = height above home); ENU m/s; home as
WGS-84 degrees and metres (the vehicle's configured home).  Record flags: bit 0 armed,
bit 1 crashed (:data:`FLAG_CRASHED`), bit 2 outside the geofence (:data:`FLAG_FENCE_BREACH`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from planner.errors import A2GError

__all__ = ["MAGIC", "VERSION", "HEADER_DTYPE", "RECORD_DTYPE", "HEADER_SIZE", "RECORD_SIZE", "FLAG_ARMED",
           "FLAG_CRASHED", "FLAG_FENCE_BREACH", "HEADER_FLAG_CAPPED", "FlightLogError", "FlightLog", "FlightLogRecorder",
           "read_flight_log"]

MAGIC = b"A2GLOG"
VERSION = 1

#: Header, 80 bytes, little-endian, packed (offsets in docs/flight-log.md).
HEADER_DTYPE = np.dtype([
    ("magic", "S6"),            # b"A2GLOG"
    ("version", "<u2"),         # 1
    ("header_size", "<u2"),     # bytes before the first record (80 in version 1)
    ("record_size", "<u2"),     # bytes per record (52 in version 1)
    ("sysid", "u1"),
    ("compid", "u1"),
    ("flags", "u1"),            # bit 0: recording stopped at the record cap
    ("reserved", "u1"),
    ("period_s", "<f8"),        # grid period of the records
    ("count", "<u4"),           # number of records that follow
    ("dropped", "<u4"),         # grid points not recorded because the cap was reached
    ("home_lat_deg", "<f8"),    # WGS-84 latitude of home (the ENU origin)
    ("home_lon_deg", "<f8"),
    ("home_alt_m", "<f8"),      # ellipsoidal height of home
    ("label", "S24"),           # ASCII, NUL-padded (e.g. the vehicle's name)
])
#: One record, 52 bytes, little-endian, packed.
RECORD_DTYPE = np.dtype([
    ("t_s", "<f8"),             # simulated time since boot
    ("pos_m", "<f8", (3,)),     # ENU metres from home (float64: cm over km and more)
    ("vel_mps", "<f4", (3,)),   # ENU m/s
    ("seq", "<u2"),             # current mission item (MAVLink seq is uint16)
    ("beam_slot", "<i2"),       # beam-table slot applied, -1 none
    ("mode", "u1"),             # vehicle mode code (the vehicle's own small integers)
    ("flags", "u1"),            # bit 0: armed, bit 1: crashed (from the crash on), bit 2: outside the geofence
    ("reserved", "<u2"),
])
HEADER_SIZE = HEADER_DTYPE.itemsize
RECORD_SIZE = RECORD_DTYPE.itemsize
FLAG_ARMED = 0x01
FLAG_CRASHED = 0x02  # the vehicle has crashed (set from the crash on; sim.vehicle_safety)
FLAG_FENCE_BREACH = 0x04  # armed, airborne and outside its geofence at that instant
HEADER_FLAG_CAPPED = 0x01
MAX_PERIOD_S = 0.02  # >= 50 Hz
DEFAULT_CAP_S = 2 * 3600.0
_FIRST_CHUNK = 4096  # records (82 s at 50 Hz); then doubling up to the cap
_GRID_EPS = 1e-9  # s: a call this close before a grid point counts as on it

assert HEADER_SIZE == 80 and RECORD_SIZE == 52  # the documented layout


class FlightLogError(A2GError, ValueError):
    """Bytes that are not a readable flight log; the message names what is wrong."""


@dataclass(frozen=True, eq=False)
class FlightLog:
    """A flight log as read back: columns (read-only numpy arrays, one row per record) and header fields.

    ``t_s`` (K,) s; ``pos_m`` (K, 3) ENU m; ``vel_mps`` (K, 3) ENU m/s; ``mode`` (K,) uint8;
    ``seq`` (K,) uint16 current mission item; ``beam_slot`` (K,) int16 (-1 none);
    ``armed`` (K,) bool; ``flags`` (K,) uint8, the raw record flags (``crashed`` and
    ``fence_breach`` read its bits 1 and 2).  ``capped``: recording stopped at the record
    cap (``dropped`` grid points are missing at the end).
    """

    t_s: np.ndarray
    pos_m: np.ndarray
    vel_mps: np.ndarray
    mode: np.ndarray
    seq: np.ndarray
    beam_slot: np.ndarray
    armed: np.ndarray
    version: int = VERSION
    sysid: int = 0
    compid: int = 0
    period_s: float = MAX_PERIOD_S
    home_lat_deg: float = math.nan
    home_lon_deg: float = math.nan
    home_alt_m: float = math.nan
    label: str = ""
    capped: bool = False
    dropped: int = 0
    flags: np.ndarray | None = None

    @property
    def crashed(self) -> np.ndarray:
        """(K,) bool: the vehicle had crashed at that record (:data:`FLAG_CRASHED`)."""
        return self._flag(FLAG_CRASHED)

    @property
    def fence_breach(self) -> np.ndarray:
        """(K,) bool: the vehicle was outside its geofence (:data:`FLAG_FENCE_BREACH`)."""
        return self._flag(FLAG_FENCE_BREACH)

    def _flag(self, bit: int) -> np.ndarray:
        if self.flags is None:
            return np.zeros(len(self.t_s), dtype=bool)
        return (np.asarray(self.flags) & bit).astype(bool)

    def __len__(self) -> int:
        return len(self.t_s)

    def __repr__(self) -> str:
        span = f"t {self.t_s[0]:.3f}..{self.t_s[-1]:.3f} s" if len(self) else "empty"
        who = repr(self.label) if self.label else "vehicle"
        cap = f", capped ({self.dropped} grid points dropped)" if self.capped else ""
        return (f"FlightLog({who} sysid {self.sysid}: {len(self)} records at "
                f"{1.0 / self.period_s:g} Hz, {span}{cap})")

    def track(self):
        """The log as a :class:`sim.verify.FlownTrack` (what :func:`sim.verify.verify` takes)."""
        from .verify_types import FlownTrack  # lazy: verify_types imports the planner

        return FlownTrack(self.t_s, self.pos_m, self.vel_mps)

    def window(self, t_lo_s: float, t_hi_s: float) -> "FlightLog":
        """The records with ``t_lo_s <= t_s <= t_hi_s`` (same header fields)."""
        lo = int(np.searchsorted(self.t_s, t_lo_s, side="left"))
        hi = int(np.searchsorted(self.t_s, t_hi_s, side="right"))
        cols = {f: getattr(self, f)[lo:hi] for f in _COLUMNS if getattr(self, f) is not None}
        return dataclasses.replace(self, **cols)


_COLUMNS = ("t_s", "pos_m", "vel_mps", "mode", "seq", "beam_slot", "armed", "flags")


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _log_from_records(rec: np.ndarray, **header) -> FlightLog:
    """Columns of a record array (views; made read-only) plus header fields -> :class:`FlightLog`."""
    return FlightLog(t_s=_readonly(rec["t_s"]), pos_m=_readonly(rec["pos_m"]), vel_mps=_readonly(rec["vel_mps"]),
                     mode=_readonly(rec["mode"]), seq=_readonly(rec["seq"]), beam_slot=_readonly(rec["beam_slot"]),
                     armed=_readonly((rec["flags"] & FLAG_ARMED).astype(bool)), flags=_readonly(rec["flags"]), **header)


class FlightLogRecorder:
    """Records the vehicle's true state once per grid point ``k * period_s`` (see the module doc).

    ``period_s`` <= 0.02 (>= 50 Hz).  ``max_records``: hard cap (default: 2 h of records);
    past it recording stops, :attr:`capped` is set and :attr:`dropped` counts the grid
    points that were not kept.  ``sysid``/``compid``/``home_*``/``label`` go into the
    header.  Call :meth:`record` as often as you like; step the integration to
    :attr:`next_due_s` so that every record's state is exactly the state at its grid time.
    """

    def __init__(self, period_s: float = MAX_PERIOD_S, *, sysid: int = 0, compid: int = 0,
                 home_lat_deg: float = math.nan, home_lon_deg: float = math.nan, home_alt_m: float = math.nan,
                 label: str = "", max_records: int | None = None):
        period_s = float(period_s)
        if not (0.0 < period_s <= MAX_PERIOD_S):
            raise ValueError(f"period_s: got {period_s!r}; allowed: 0 < period_s <= {MAX_PERIOD_S} (>= 50 Hz)")
        if not (0 <= int(sysid) <= 255 and 0 <= int(compid) <= 255):
            raise ValueError(f"sysid/compid: got {sysid}/{compid}; allowed: 0..255")
        raw_label = str(label).encode("ascii", "replace")
        if len(raw_label) > 24:
            raise ValueError(f"label: got {label!r} ({len(raw_label)} bytes); allowed: at most 24 ASCII characters")
        cap = math.ceil(DEFAULT_CAP_S / period_s) if max_records is None else int(max_records)
        if not 1 <= cap <= 2**32 - 1:
            raise ValueError(f"max_records: got {max_records!r}; allowed: 1..{2**32 - 1}")
        self.period_s = period_s
        self.max_records = cap
        self.sysid, self.compid = int(sysid), int(compid)
        self.home = (float(home_lat_deg), float(home_lon_deg), float(home_alt_m))
        self.label = raw_label.decode("ascii")
        self._buf = np.zeros(min(_FIRST_CHUNK, cap), dtype=RECORD_DTYPE)
        self._n = 0
        self._k = 0  # index of the next grid point due
        self.dropped = 0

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
               armed: bool, crashed: bool = False, fence_breach: bool = False) -> bool:
        """Keep the state at ``t_s`` if a grid point is due (``t_s >= next_due_s``); True if recorded.

        ``t_s``: simulated s since boot; ``pos_enu_m``: ENU m from home; ``vel_enu_mps``:
        ENU m/s; ``mode``: 0..255; ``current_seq``: 0..65535; ``beam_slot``: -1..32767;
        ``armed``, ``crashed``, ``fence_breach``: the record's flag bits 0, 1, 2.
        Calls before the next grid point are ignored.  A call that skipped grid points
        (the caller jumped over them) keeps one record at ``t_s``; the gap shows in ``t_s``.
        """
        t = float(t_s)
        if t < self._k * self.period_s - _GRID_EPS:
            return False
        if not (0 <= mode <= 255 and 0 <= current_seq <= 65535 and -1 <= beam_slot <= 32767):
            raise ValueError(f"record at t={t:g} s: mode {mode} (allowed 0..255), current_seq {current_seq} "
                             f"(allowed 0..65535), beam_slot {beam_slot} (allowed -1..32767)")
        self._k = math.floor(t / self.period_s + _GRID_EPS) + 1
        if self._n >= self.max_records:
            self.dropped += 1
            return False
        if self._n == len(self._buf):
            self._grow()
        flags = ((FLAG_ARMED if armed else 0) | (FLAG_CRASHED if crashed else 0)
                 | (FLAG_FENCE_BREACH if fence_breach else 0))
        self._buf[self._n] = (t, pos_enu_m, vel_enu_mps, current_seq, beam_slot, mode, flags, 0)
        self._n += 1
        return True

    def _grow(self) -> None:
        """Double the record array (at most to the cap): amortised O(1) per record, no per-record objects."""
        bigger = np.zeros(min(2 * len(self._buf), self.max_records), dtype=RECORD_DTYPE)
        bigger[: self._n] = self._buf[: self._n]
        self._buf = bigger

    # --- output ----------------------------------------------------------------------------------
    def header(self) -> np.ndarray:
        """The header as a one-element :data:`HEADER_DTYPE` array (for the current record count)."""
        h = np.zeros(1, dtype=HEADER_DTYPE)
        h[0] = (MAGIC, VERSION, HEADER_SIZE, RECORD_SIZE, self.sysid, self.compid,
                HEADER_FLAG_CAPPED if self.capped else 0, 0, self.period_s, self._n, min(self.dropped, 2**32 - 1),
                *self.home, self.label.encode("ascii"))
        return h

    def to_bytes(self) -> bytes:
        """The log so far in the documented format (header + ``count`` records)."""
        return self.header().tobytes() + self._buf[: self._n].tobytes()

    def snapshot(self) -> FlightLog:
        """The log so far as a :class:`FlightLog`, without serialising (a copy of the records)."""
        return read_flight_log(self.to_bytes())


# --- reading ------------------------------------------------------------------------------------
def _record_dtype(record_size: int) -> np.dtype:
    """:data:`RECORD_DTYPE` padded to ``record_size`` bytes (a later layout that appends fields)."""
    if record_size == RECORD_SIZE:
        return RECORD_DTYPE
    return np.dtype({"names": list(RECORD_DTYPE.names),
                     "formats": [RECORD_DTYPE.fields[n][0] for n in RECORD_DTYPE.names],
                     "offsets": [RECORD_DTYPE.fields[n][1] for n in RECORD_DTYPE.names], "itemsize": record_size})


def read_header(data: bytes) -> np.void:
    """The checked header of a flight log (one :data:`HEADER_DTYPE` element); raises :class:`FlightLogError`."""
    data = memoryview(data)
    if len(data) < HEADER_SIZE:
        raise FlightLogError(f"flight log: {len(data)} bytes, shorter than the {HEADER_SIZE}-byte header "
                             "(truncated or empty)")
    h = np.frombuffer(data, dtype=HEADER_DTYPE, count=1)[0]
    if bytes(h["magic"]) != MAGIC:
        raise FlightLogError(f"not an a2g-isac flight log: starts with {bytes(data[:6])!r}, expected {MAGIC!r}")
    if int(h["version"]) != VERSION:
        raise FlightLogError(f"flight log version {int(h['version'])}: this reader knows version {VERSION} only")
    if int(h["header_size"]) < HEADER_SIZE or int(h["record_size"]) < RECORD_SIZE:
        raise FlightLogError(f"flight log: header_size {int(h['header_size'])} / record_size {int(h['record_size'])}; "
                             f"version {VERSION} needs at least {HEADER_SIZE} / {RECORD_SIZE}")
    if not (math.isfinite(float(h["period_s"])) and float(h["period_s"]) > 0):
        raise FlightLogError(f"flight log: period_s {float(h['period_s'])!r} is not a positive number")
    return h


def read_flight_log(data: bytes, *, allow_truncated: bool = False) -> FlightLog:
    """Bytes (from :meth:`FlightLogRecorder.to_bytes` or a download) -> :class:`FlightLog`.

    Raises :class:`FlightLogError` for data that is too short, has the wrong magic or
    version, or whose length does not match the header's record count.  With
    ``allow_truncated`` a short tail is tolerated: the complete records are returned.
    """
    h = read_header(data)
    hs, rs, count = int(h["header_size"]), int(h["record_size"]), int(h["count"])
    body = len(data) - hs
    if body < 0:
        raise FlightLogError(f"flight log truncated: {len(data)} bytes, shorter than its {hs}-byte header")
    have = body // rs
    if body != count * rs and not (allow_truncated and body < count * rs):
        what = "truncated" if body < count * rs else "has trailing bytes"
        raise FlightLogError(f"flight log {what}: the header says {count} records of {rs} bytes "
                             f"({count * rs} bytes), {body} bytes follow the {hs}-byte header "
                             f"({have} complete records)")
    rec = np.frombuffer(data, dtype=_record_dtype(rs), count=min(count, have), offset=hs)
    label = bytes(h["label"]).split(b"\x00", 1)[0].decode("ascii", "replace")
    return _log_from_records(rec, version=int(h["version"]), sysid=int(h["sysid"]), compid=int(h["compid"]),
                             period_s=float(h["period_s"]), home_lat_deg=float(h["home_lat_deg"]),
                             home_lon_deg=float(h["home_lon_deg"]), home_alt_m=float(h["home_alt_m"]), label=label,
                             capped=bool(int(h["flags"]) & HEADER_FLAG_CAPPED), dropped=int(h["dropped"]))
