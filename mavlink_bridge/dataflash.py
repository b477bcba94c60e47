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
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

__all__ = ["HEAD", "FMT_TYPE", "Format", "DataFlashWriter", "DataFlashError"]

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


class DataFlashError(ValueError):
    """A message that the declared formats cannot hold (unknown name, wrong field count, out of range)."""


@dataclass(frozen=True)
class Format:
    """One message type: ``type_id`` (0..255, not 128), ``name`` (<= 4 ASCII), ``fmt`` (format characters,
    <= 16), ``columns`` (one name per character).  ``length`` is the whole message in bytes (header included)."""

    type_id: int
    name: str
    fmt: str
    columns: tuple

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

    @property
    def struct(self) -> struct.Struct:
        return struct.Struct("<" + "".join(_STRUCT[c] for c in self.fmt))

    @property
    def length(self) -> int:
        return 3 + self.struct.size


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

    >>> w = DataFlashWriter([Format(130, "POS", "QLLf", "TimeUS,Lat,Lng,Alt")])
    >>> w.write("POS", 1_000_000, -35.36, 149.16, 584.0)
    >>> data = w.to_bytes()
    """

    def __init__(self, formats):
        self._formats = {}
        self._chunks: list[bytes] = []
        for f in formats:
            if f.name in self._formats or any(g.type_id == f.type_id for g in self._formats.values()):
                raise DataFlashError(f"{f.name}: duplicate message name or type id {f.type_id}")
            self._formats[f.name] = f
            self._chunks.append(HEAD + bytes([FMT_TYPE]) + _FMT_STRUCT.pack(
                f.type_id, f.length, f.name.encode("ascii"), f.fmt.encode("ascii"), ",".join(f.columns).encode("ascii")))
        self._structs = {n: f.struct for n, f in self._formats.items()}
        self._heads = {n: HEAD + bytes([f.type_id]) for n, f in self._formats.items()}
        self.count = 0  # data messages written (FMT not counted)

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
