"""DataFlash logs read with pymavlink's ``DFReader``: bytes in, numpy columns out, errors that say what is wrong.

One reader for every DataFlash log we meet -- ArduPilot's own ``.BIN`` logs, our emulated
vehicles' and the payload component's (:mod:`mavlink_bridge.log_formats`).  Decoding is
DFReader's (``DFReader_binary``: the FMT-described layouts, the scaled kinds, garbage
skipping); this module only

* hands it the bytes as the file it needs (a temporary file, deleted afterwards), with
  its console chatter about skipped bytes captured (:attr:`LogTables.notes`);
* refuses an ``FMT`` whose declared length disagrees with its format string before
  DFReader acts on it (DFReader's indexer advances by the declared length, so a length
  of 0 would never finish), and uses DFReader's Python indexer on every install (the
  optional Cython one prints from C and treats a malformed FMT differently), and skips
  DFReader's search for a GPS time base (callers read ``TimeUS``; without GPS messages the
  search parses the whole log a second time);
* turns every exception of DFReader into :class:`DataFlashReadError` naming what failed;
* collects the messages of the requested types as numpy columns: each column scaled the
  way DFReader scales it (``L`` in degrees, ``c``/``C``/``e``/``E`` x 0.01), text as
  ``str``.  Rows are taken from ``DFMessage._elements`` (the unpacked tuple; one
  attribute per message instead of one ``__getattr__`` per field) and the scaling is
  vectorised.
"""

from __future__ import annotations

import contextlib
import functools
import io
import os
import struct
import tempfile
from dataclasses import dataclass, field

import numpy as np

from .dataflash import FMT_TYPE, HEAD

__all__ = ["DataFlashReadError", "LogTables", "read_dataflash"]

_MAX_NOTES = 5


class DataFlashReadError(ValueError):
    """Bytes that DFReader cannot read as a DataFlash log; the message says what is wrong."""


@dataclass(frozen=True)
class LogTables:
    """The requested message types of one log as columns.

    ``tables``: name -> {column -> numpy array} (one element per message, in log order;
    text columns as arrays of ``str``), only for types present.  ``formats``: every type
    the log declares, name -> column names; ``lengths``: type id -> bytes per message
    (header included).  ``notes``: the first lines DFReader printed (skipped bytes,
    unknown types); empty for a clean log.
    """

    tables: dict
    formats: dict
    size: int
    notes: tuple = field(default=())
    lengths: dict = field(default_factory=dict)

    def has(self, name: str) -> bool:
        """The log holds at least one ``name`` message."""
        return name in self.tables

    def __getitem__(self, name: str) -> dict:
        return self.tables[name]

    def count(self, name: str) -> int:
        t = self.tables.get(name)
        return 0 if t is None else len(next(iter(t.values())))


def read_dataflash(data: bytes, types) -> LogTables:
    """The messages of ``types`` (names) in the DataFlash log ``data``; raises :class:`DataFlashReadError`."""
    data = bytes(data)
    if not data:
        raise DataFlashReadError("empty (0 bytes)")
    if data[:3] != HEAD + bytes([FMT_TYPE]):
        raise DataFlashReadError(f"not a DataFlash log: it starts with {data[:8]!r}; a DataFlash log starts "
                                 "with an FMT message (0xA3 0x95 0x80)")
    fd, path = tempfile.mkstemp(prefix="a2g-dataflash-", suffix=".BIN")
    sink = io.StringIO()
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
            reader = _reader_class()(path, zero_time_base=True)
            try:
                rows = _collect(reader, set(types))
                fmts = {f.name: f for f in reader.formats.values()}
                lengths = {int(k): int(f.len) for k, f in reader.formats.items()}
            finally:
                reader.close()
    except DataFlashReadError:
        raise
    except Exception as e:  # noqa: BLE001 - whatever DFReader raises, the caller gets one error type
        note = _notes(sink)
        raise DataFlashReadError(f"pymavlink's DFReader could not read it ({type(e).__name__}: {e})"
                                 + (f"; DFReader said: {note[0]}" if note else "")) from None
    finally:
        with contextlib.suppress(OSError):
            os.unlink(path)
    tables = {name: _columns(fmts[name], r) for name, r in rows.items() if r}
    return LogTables(tables, {n: tuple(f.columns) for n, f in fmts.items()}, len(data), _notes(sink), lengths)


def _notes(sink: io.StringIO) -> tuple:
    return tuple(line for line in sink.getvalue().splitlines() if line.strip())[:_MAX_NOTES]


def _collect(reader, types: set) -> dict:
    """Every message of ``types`` as its unpacked tuple, per type (DFReader iterates, indexed by type)."""
    rows = {t: [] for t in types}
    want = sorted(types)
    while True:
        m = reader.recv_match(type=want)
        if m is None:
            return rows
        r = rows.get(m.get_type())
        if r is not None:
            r.append(m._elements)


def _columns(fmt, rows: list) -> dict:
    """The rows of one type as scaled numpy columns (DFReader's scaling, vectorised)."""
    from pymavlink.DFReader import FORMAT_TO_STRUCT, null_term

    n = len(fmt.columns)
    if any(len(r) != n for r in rows):
        raise DataFlashReadError(f"{fmt.name}: messages with other than its {n} columns (a type redefined mid-log)")
    out = {}
    for name, kind, col in zip(fmt.columns, fmt.msg_fmts, zip(*rows)):
        _, mul, typ = FORMAT_TO_STRUCT[kind]
        if typ is str:
            out[name] = np.array([null_term(c.decode("utf-8", "backslashreplace") if isinstance(c, bytes) else str(c))
                                  for c in col], dtype=object)
            continue
        if kind == "a":  # int16[32]
            out[name] = np.array(col, dtype=np.int16).reshape(len(col), -1)
            continue
        a = np.array(col, dtype=np.uint64 if kind == "Q" else np.float64 if typ is float else np.int64)
        if mul is not None:  # as DFReader: divide by 1/mul (more accurate for 1e-7 and 1e-2) or multiply
            a = a / (1.0 / mul) if 0.0 < mul < 1.0 else a * mul
        out[name] = a
    return out


@functools.cache
def _reader_class():
    """DFReader_binary whose format table refuses an FMT that declares a length its format does not have."""
    from pymavlink import DFReader

    class _Formats(dict):
        def __setitem__(self, type_id, fmt):
            need = 3 + struct.calcsize(fmt.msg_struct)
            if fmt.len != need:
                raise DataFlashReadError(f"FMT of {fmt.name!r} (type {type_id}) declares {fmt.len} bytes per message; "
                                         f"its format {fmt.format!r} needs {need}")
            super().__setitem__(type_id, fmt)

    class _CheckedReader(DFReader.DFReader_binary):
        def init_arrays(self, progress_callback=None):
            self.formats = _Formats(self.formats)
            return super().init_arrays(progress_callback)

        def init_clock(self):
            # the messages' TimeUS is what callers read; DFReader's search for a GPS time base would parse a
            # log without GPS messages (ours) a second time, end to end
            self.init_clock_usec()
            self._rewind(keep_messages=True)

        def init_arrays_fast(self, progress_callback=None):
            # DFReader's Python indexer on every install: the optional Cython one prints from C (not
            # capturable) and treats a malformed FMT differently (about 10 % slower: 0.3 s on a 5 MB log)
            return self.init_arrays(progress_callback)

    return _CheckedReader
