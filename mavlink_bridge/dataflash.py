"""DataFlash logs (ArduPilot's ``.BIN`` format), written: self-describing, pure, no I/O.

A DataFlash log is a sequence of messages, each ``0xA3 0x95 <type> <payload>``.  The
payload layout of every type is declared in the log itself by an ``FMT`` message (type
128: type, total length, 4-character name, format string, comma-separated columns), so
any reader -- ``pymavlink.DFReader``, ``mavlogdump.py``, MAVExplorer, UAV Log Viewer --
reads a log it has never seen.  ArduPilot writes its onboard logs in this format; our
emulated vehicles and the payload component write theirs in it too, so one reader and one
verification path serve every vehicle (docs/flight-log.md lists the messages we write).

Format characters (pymavlink ``DFReader.FORMAT_TO_STRUCT``): ``b B h H i I q Q`` integers,
``f`` float32, ``d`` float64, ``n``/``N``/``Z`` char[4]/[16]/[64], ``c``/``C`` int16/uint16
x 0.01, ``e``/``E`` int32/uint32 x 0.01, ``L`` int32 latitude/longitude x 1e-7, ``M`` a
flight-mode number (uint8).  :class:`DataFlashWriter` takes the *scaled* value for the
scaled kinds (degrees for ``L``, metres for ``e``) and stores the integer, as ArduPilot does.
The first column of every message we define is ``TimeUS`` (``Q``, microseconds since boot),
which DFReader uses as the message's time.

**Units.** A :class:`Format` may name a unit and a multiplier per column (ArduPilot's
one-character ids, :data:`UNITS` and :data:`MULTS`); the writer then adds ArduPilot's
``UNIT``/``MULT`` tables and one ``FMTU`` per such format after the ``FMT`` messages, so
MAVExplorer and ``mavlogdump.py --verbose`` show the units.

**Many messages at once.** :meth:`DataFlashWriter.write` packs one message (scalar Python,
for the few event messages); :func:`pack` packs whole numpy columns of one type into a
structured array (one element per message, header bytes included, scaled kinds rounded
and range-checked vectorised), :func:`interleave` joins several such arrays row by row
(message k of every type, then k + 1), and :meth:`DataFlashWriter.write_block` appends
the result -- no per-message Python loop for the high-rate streams.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

__all__ = ["HEAD", "FMT_TYPE", "UNITS", "MULTS", "Format", "DataFlashWriter", "DataFlashError", "pack",
           "interleave"]

HEAD = b"\xa3\x95"
FMT_TYPE = 0x80
_STRUCT = {"b": "b", "B": "B", "h": "h", "H": "H", "i": "i", "I": "I", "q": "q", "Q": "Q", "f": "f", "d": "d",
           "n": "4s", "N": "16s", "Z": "64s", "c": "h", "C": "H", "e": "i", "E": "I", "L": "i", "M": "B"}
_SCALE = {"c": 100.0, "C": 100.0, "e": 100.0, "E": 100.0, "L": 1e7}
_INT_RANGE = {"b": (-2 ** 7, 2 ** 7 - 1), "B": (0, 255), "M": (0, 127),  # DFReader reads M signed
              "h": (-2 ** 15, 2 ** 15 - 1),
              "H": (0, 2 ** 16 - 1), "c": (-2 ** 15, 2 ** 15 - 1), "C": (0, 2 ** 16 - 1), "i": (-2 ** 31, 2 ** 31 - 1),
              "e": (-2 ** 31, 2 ** 31 - 1), "L": (-2 ** 31, 2 ** 31 - 1), "I": (0, 2 ** 32 - 1), "E": (0, 2 ** 32 - 1),
              "q": (-2 ** 63, 2 ** 63 - 1), "Q": (0, 2 ** 64 - 1)}


#: ArduPilot's unit ids (``UNIT`` messages; AP_Logger's ``log_Units``, as ArduCopter 4.5 writes them).
UNITS = {"-": "", "?": "UNKNOWN", "A": "A", "a": "Ah", "d": "deg", "b": "B", "k": "deg/s", "D": "deglatitude",
         "e": "deg/s/s", "E": "rad/s", "G": "Gauss", "h": "degheading", "i": "A.s", "J": "W.s", "l": "l",
         "L": "rad/s/s", "m": "m", "n": "m/s", "o": "m/s/s", "O": "degC", "%": "%", "S": "satellites", "s": "s",
         "q": "rpm", "r": "rad", "U": "deglongitude", "u": "ppm", "v": "V", "P": "Pa", "w": "Ohm", "W": "Watt",
         "X": "W.h", "y": "l/s", "Y": "us", "z": "Hz", "#": "instance"}
#: ArduPilot's multiplier ids (``MULT`` messages; ``log_Multipliers``): the stored value times this is in the unit.
MULTS = {"-": 0.0, "?": 1.0, "2": 1e2, "1": 1e1, "0": 1.0, "A": 1e-1, "B": 1e-2, "C": 1e-3, "D": 1e-4, "E": 1e-5,
         "F": 1e-6, "G": 1e-7, "I": 1e-9, "!": 3.6, "/": 3600.0}
_UNIT_FMT = ("UNIT", "QbZ", "TimeUS,Id,Label")  # ArduPilot's own layouts of the three unit messages
_MULT_FMT = ("MULT", "Qbd", "TimeUS,Id,Mult")
_FMTU_FMT = ("FMTU", "QBNN", "TimeUS,FmtType,UnitIds,MultIds")
_NUMPY = {"b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4", "q": "<i8", "Q": "<u8", "f": "<f4",
          "d": "<f8", "n": "S4", "N": "S16", "Z": "S64", "c": "<i2", "C": "<u2", "e": "<i4", "E": "<u4", "L": "<i4",
          "M": "u1"}


class DataFlashError(ValueError):
    """A message that the declared formats cannot hold (unknown name, wrong field count, out of range)."""


@dataclass(frozen=True)
class Format:
    """One message type: ``type_id`` (0..255, not 128), ``name`` (<= 4 ASCII), ``fmt`` (format characters,
    <= 16), ``columns`` (one name per character).  ``length`` is the whole message in bytes (header included).

    ``units`` / ``mults``: optional, one ArduPilot unit id (:data:`UNITS`) / multiplier id
    (:data:`MULTS`) per column, ``"-"`` for none; the writer declares them in ``FMTU``.
    """

    type_id: int
    name: str
    fmt: str
    columns: tuple
    units: str = ""
    mults: str = ""

    def __post_init__(self):
        cols = tuple(self.columns.split(",")) if isinstance(self.columns, str) else tuple(self.columns)
        object.__setattr__(self, "columns", cols)
        if not (0 <= self.type_id <= 255) or self.type_id == FMT_TYPE:
            raise DataFlashError(f"{self.name}: type id {self.type_id}; allowed: 0..255 except {FMT_TYPE} (FMT)")
        if not (1 <= len(self.name) <= 4 and self.name.isascii()):
            raise DataFlashError(f"{self.name!r}: a name is 1-4 ASCII characters")
        bad = [c for c in self.fmt if c not in _STRUCT]
        if bad or not 1 <= len(self.fmt) <= 16:
            raise DataFlashError(f"{self.name}: format {self.fmt!r}; allowed: 1-16 of {''.join(_STRUCT)}")
        if len(cols) != len(self.fmt):
            raise DataFlashError(f"{self.name}: {len(self.fmt)} format characters but {len(cols)} columns")
        if len(",".join(cols)) > 64:
            raise DataFlashError(f"{self.name}: the column list is longer than 64 characters")
        for what, ids, table in (("units", self.units, UNITS), ("mults", self.mults, MULTS)):
            if ids and (len(ids) != len(self.fmt) or any(c not in table for c in ids)):
                raise DataFlashError(f"{self.name}: {what} {ids!r}; allowed: one of {''.join(table)} per column "
                                     f"({len(self.fmt)})")
        if bool(self.units) != bool(self.mults):
            raise DataFlashError(f"{self.name}: units and mults go together (got {self.units!r} / {self.mults!r})")

    @property
    def struct(self) -> struct.Struct:
        return struct.Struct("<" + "".join(_STRUCT[c] for c in self.fmt))

    @property
    def length(self) -> int:
        return 3 + self.struct.size

    @property
    def dtype(self) -> np.dtype:
        """One whole message (the three header bytes, then the columns) as a packed numpy dtype."""
        names = ["_head1", "_head2", "_type"] + list(self.columns)
        return np.dtype({"names": names, "formats": ["u1", "u1", "u1"] + [_NUMPY[c] for c in self.fmt]})


_FMT_STRUCT = struct.Struct("<BB4s16s64s")


def _encode(kind: str, value, name: str, column: str):
    if kind in "nNZ":
        raw = value.encode("ascii", "replace") if isinstance(value, str) else bytes(value)
        return raw
    if kind in "fd":
        return float(value)
    v = float(value) * _SCALE.get(kind, 1.0) if kind in _SCALE else value
    if isinstance(v, float):
        if not math.isfinite(v):
            raise DataFlashError(f"{name}.{column}: {value!r} is not finite (an integer field)")
        v = int(round(v))
    v = int(v)
    lo, hi = _INT_RANGE[kind]
    if not lo <= v <= hi:
        raise DataFlashError(f"{name}.{column}: {value!r} out of range for format {kind!r}")
    return v


class DataFlashWriter:
    """Build a DataFlash log in memory: the FMT messages of ``formats`` first, then :meth:`write` in order.

    When any format declares units, ``UNIT``/``MULT``/``FMTU`` messages (ArduPilot's layouts,
    type ids ``unit_type_ids``) follow the FMT messages, stamped ``time_us``.

    >>> w = DataFlashWriter([Format(130, "POS", "QLLf", "TimeUS,Lat,Lng,Alt")])
    >>> w.write("POS", 1_000_000, -35.36, 149.16, 584.0)
    >>> data = w.to_bytes()
    """

    def __init__(self, formats, *, time_us: int = 0, unit_type_ids: tuple = (115, 116, 114)):
        formats = list(formats)
        self._formats = {}
        self._chunks: list[bytes] = []
        with_units = [f for f in formats if f.units]
        if with_units:  # ArduPilot's UNIT, MULT, FMTU (and their ids) unless the caller declares them
            have = {f.name for f in formats}
            formats += [Format(i, n, fm, c) for i, (n, fm, c) in zip(unit_type_ids, (_UNIT_FMT, _MULT_FMT, _FMTU_FMT))
                        if n not in have]
        self._chunks.append(HEAD + bytes([FMT_TYPE]) + _FMT_STRUCT.pack(  # FMT describes itself first, as ArduPilot
            FMT_TYPE, 3 + _FMT_STRUCT.size, b"FMT", b"BBnNZ", b"Type,Length,Name,Format,Columns"))
        for f in formats:
            if f.name in self._formats or any(g.type_id == f.type_id for g in self._formats.values()):
                raise DataFlashError(f"{f.name}: duplicate message name or type id {f.type_id}")
            self._formats[f.name] = f
            self._chunks.append(HEAD + bytes([FMT_TYPE]) + _FMT_STRUCT.pack(
                f.type_id, f.length, f.name.encode("ascii"), f.fmt.encode("ascii"),
                ",".join(f.columns).encode("ascii")))
        self._structs = {n: f.struct for n, f in self._formats.items()}
        self._heads = {n: HEAD + bytes([f.type_id]) for n, f in self._formats.items()}
        self.count = 0  # data messages written (FMT not counted)
        if with_units:
            for uid in sorted({c for f in with_units for c in f.units}):
                self.write("UNIT", time_us, ord(uid), UNITS[uid])
            for mid in sorted({c for f in with_units for c in f.mults}):
                self.write("MULT", time_us, ord(mid), MULTS[mid])
            for f in with_units:
                self.write("FMTU", time_us, f.type_id, f.units, f.mults)

    @property
    def formats(self) -> dict:
        return dict(self._formats)

    def write(self, name: str, *values) -> None:
        """Append one ``name`` message; ``values`` in column order (scaled kinds in their units)."""
        f = self._formats.get(name)
        if f is None:
            raise DataFlashError(f"no format declared for message {name!r}")
        if len(values) != len(f.fmt):
            raise DataFlashError(f"{name}: {len(values)} values for {len(f.fmt)} columns ({','.join(f.columns)})")
        packed = [_encode(k, v, name, c) for k, v, c in zip(f.fmt, values, f.columns)]
        self._chunks.append(self._heads[name] + self._structs[name].pack(*packed))
        self.count += 1

    def write_block(self, data: bytes, count: int) -> None:
        """Append ``count`` already packed messages (:func:`pack` / :func:`interleave` output, as bytes)."""
        self._chunks.append(bytes(data))
        self.count += int(count)

    def size(self) -> int:
        return sum(len(c) for c in self._chunks)

    @property
    def mark(self) -> int:
        """A position in the log (the number of messages so far, FMT included), for :meth:`since`."""
        return len(self._chunks)

    def since(self, mark: int) -> bytes:
        """The bytes written after ``mark`` (a log file kept on disk grows by appending them)."""
        return b"".join(self._chunks[int(mark):])

    def to_bytes(self) -> bytes:
        return b"".join(self._chunks)


def pack(fmt: Format, *columns) -> np.ndarray:
    """``len(columns[0])`` messages of ``fmt`` as a structured array (:attr:`Format.dtype`), vectorised.

    ``columns``: one array-like per column, in column order, scaled kinds in their units
    (degrees for ``L``, the value before x 0.01 for ``c``/``C``/``e``/``E``); strings as bytes
    or str.  Integers are rounded to nearest and range-checked; the error names the column,
    the first offending row and its value.
    """
    if len(columns) != len(fmt.fmt):
        raise DataFlashError(f"{fmt.name}: {len(columns)} columns for {len(fmt.fmt)} ({','.join(fmt.columns)})")
    n = len(columns[0]) if columns else 0
    out = np.zeros(n, dtype=fmt.dtype)
    out["_head1"], out["_head2"], out["_type"] = HEAD[0], HEAD[1], fmt.type_id
    for kind, name, col in zip(fmt.fmt, fmt.columns, columns):
        if kind in "nNZ":  # text columns are rare (event messages): a list is fine
            out[name] = [c.encode("ascii", "replace") if isinstance(c, str) else bytes(c) for c in col]
            continue
        if kind in "fd":
            out[name] = np.asarray(col, dtype=float)
            continue
        a = np.asarray(col)
        if a.shape != (n,):
            raise DataFlashError(f"{fmt.name}.{name}: {a.shape[0] if a.ndim else 1} values for {n} messages")
        if kind in _SCALE or a.dtype.kind == "f":
            v = a.astype(float) * _SCALE.get(kind, 1.0)
            bad = ~np.isfinite(v)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise DataFlashError(f"{fmt.name}.{name}: {a[i].item()!r} (row {i}) is not finite (an integer field)")
            v = np.rint(v)
        else:
            v = a
        lo, hi = _INT_RANGE[kind]
        bad = (v < lo) | (v > hi)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise DataFlashError(f"{fmt.name}.{name}: {a[i].item()!r} (row {i}) out of range for format {kind!r}")
        out[name] = v.astype(out.dtype[name])
    return out


def interleave(*arrays: np.ndarray) -> np.ndarray:
    """Packed arrays of equal length joined row by row: element k is message k of each, in argument order.

    The result is one structured array (one element per row); ``.tobytes()`` is the byte stream.
    """
    if not arrays:
        return np.zeros(0, dtype=np.dtype([]))
    n = len(arrays[0])
    if any(len(a) != n for a in arrays):
        raise DataFlashError(f"interleave: lengths {[len(a) for a in arrays]} differ")
    row = np.dtype({"names": [f"m{i}" for i in range(len(arrays))], "formats": [a.dtype for a in arrays]})
    out = np.empty(n, dtype=row)
    for i, a in enumerate(arrays):
        out[f"m{i}"] = a
    return out
