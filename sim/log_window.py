"""A flight's window of a long DataFlash log, fetched over MAVLink's log protocol.

ArduCopter logs from arming to disarming at ~60-120 kB per simulated second (IMU, ESC, SITL's
400 Hz SIM2, ...), so a log of a take-off, a 10 s mission and a landing is 10-25 MB, and its
LOG_DATA download over a SITL link takes minutes.  Verification needs only the mission's window
(t0 - a few s to t0 + T + a few s) and the log's head (the FMT/UNIT/MULT/FMTU messages that
describe every message, and the parameters).  :func:`fetch_window`:

1. lists the logs and takes the newest; a small one is downloaded whole;
2. downloads the head and the tail, reads their times with ``pymavlink.DFReader``;
3. places the window by the log's (nearly constant) byte rate between them, with a margin;
4. downloads it, checks that its messages cover the window, and widens it where they do not;
5. returns head + window, the window cut at a message boundary (a DataFlash reader reads it as
   one log: the FMTs come first, then the messages of the window).
"""

from __future__ import annotations

__all__ = ["fetch_window", "time_span", "WHOLE_BELOW_BYTES"]

WHOLE_BELOW_BYTES = 3 << 20
HEAD_BYTES = 256 << 10
TAIL_BYTES = 64 << 10
_HEAD = b"\xa3\x95"


def time_span(blob: bytes, types=("POS",), after_s: float = -1.0) -> tuple[float, float] | None:
    """(first, last) TimeUS [s] of the ``types`` messages later than ``after_s`` in a DataFlash blob (None: none).
    Read with the one DFReader path (:func:`mavlink_bridge.dataflash_read.read_dataflash`)."""
    import numpy as np

    from mavlink_bridge.dataflash_read import read_dataflash

    lt = read_dataflash(blob, types)
    t = [lt[n]["TimeUS"].astype(float) / 1e6 for n in types if lt.has(n) and "TimeUS" in lt[n]]
    t = np.concatenate(t) if t else np.zeros(0)
    t = t[t > after_s]
    return (float(t.min()), float(t.max())) if len(t) else None


def _lengths(head: bytes) -> dict:
    """{type id: message length} from the head's FMT messages."""
    from mavlink_bridge.dataflash_read import read_dataflash

    return read_dataflash(head, ()).lengths


def _framed(blob: bytes, lengths: dict, start: int) -> bool:
    """Whether three messages chain from ``start`` (each length known, each followed by a header or the end)."""
    j = start
    for _ in range(3):
        if j + 3 > len(blob) or blob[j:j + 2] != _HEAD:
            return j >= len(blob) and j > start
        n = lengths.get(blob[j + 2])
        if not n or (j + n < len(blob) and blob[j + n: j + n + 2] != _HEAD):
            return False
        j += n
    return True


def _cut(piece: bytes, lengths: dict) -> bytes:
    """``piece`` from its first message boundary (a window starts anywhere in a message)."""
    i = piece.find(_HEAD)
    while i >= 0 and not _framed(piece, lengths, i):
        i = piece.find(_HEAD, i + 1)
    return b"" if i < 0 else piece[i:]


def _whole(blob: bytes, lengths: dict) -> bytes:
    """The complete messages of ``blob`` (which starts at a message), in order.  ArduPilot writes a type's FMT
    when it first logs it, so a window may hold types the head does not describe: their lengths are learnt
    from FMT messages on the way; a message of a type still unknown is skipped to the next framed header; a
    message cut by the end is dropped."""
    lengths = dict(lengths)
    out, i, n = [], 0, len(blob)
    while i + 3 <= n:
        if blob[i:i + 2] != _HEAD:
            j = blob.find(_HEAD, i + 1)
            while j >= 0 and not _framed(blob, lengths, j):
                j = blob.find(_HEAD, j + 1)
            if j < 0:
                break
            i = j
            continue
        t = blob[i + 2]
        k = lengths.get(t)
        if t == 0x80 and i + 5 <= n:  # FMT: type, length, name, format, columns
            lengths[blob[i + 3]] = blob[i + 4]
            k = 89
        if not k:
            i += 1
            continue
        if i + k > n:
            break
        out.append(blob[i:i + k])
        i += k
    return b"".join(out)


PROBES = 16  # probes placed evenly through a long log to map its times to byte offsets
PROBE_BYTES = 24 << 10


def _probe_time(head: bytes, piece: bytes, lengths: dict, after_s: float) -> float | None:
    span = time_span(head + _whole(_cut(piece, lengths), lengths), types=("POS", "ATT"), after_s=after_s)
    return None if span is None else span[0]


def fetch_window(run, target, t_from_s: float, t_to_s: float, *, tries: int = 4) -> tuple[bytes, dict]:
    """Head + the window [t_from_s, t_to_s] (vehicle boot clock) of the vehicle's newest log.  ``run(op)`` runs one
    operation on the vehicle's link and returns its outcome.  Returns (bytes, info) -- info: log id, size, bytes
    fetched, whether the window covers the span.  Raises ValueError when the log cannot be read at all.

    The log's byte rate is not constant (the take-off, the mission and the landing log at different rates), so
    the window is placed from :data:`PROBES` small probes through the log (their first message times, linearly
    interpolated), then widened on the side that does not cover the span, fetching only the new bytes."""
    import numpy as np

    from mavlink_bridge.log_client import LogDownloadOp, LogListOp

    listing = run(LogListOp(target))
    if not listing.ok or not listing.items:
        raise ValueError(f"listing the logs: {listing.message() if not listing.ok else 'the vehicle lists no logs'}")
    entry = listing.items[-1]
    size = int(entry.size_bytes)
    info = {"log_id": int(entry.log_id), "size_bytes": size}

    def fetch(ranges):
        o = run(LogDownloadOp(target, entry.log_id, size, ranges=tuple(ranges)))
        if not o.ok:
            raise ValueError(o.message())
        return o.data

    if size <= WHOLE_BELOW_BYTES:
        o = run(LogDownloadOp(target, entry.log_id, size))
        if not o.ok:
            raise ValueError(o.message())
        return o.data, {**info, "fetched_bytes": size, "whole": True}
    head_n = min(HEAD_BYTES, size)
    starts = [int(size * k / PROBES) for k in range(1, PROBES)] + [size - PROBE_BYTES]
    data = fetch([(0, head_n)] + [(o, PROBE_BYTES) for o in starts])
    lengths = _lengths(data[:head_n])
    head = _whole(data[:head_n], lengths)
    span_h = time_span(head, types=("POS", "ATT"))
    if span_h is None:
        raise ValueError("the log's head holds no timed messages")
    offs, times = [len(head)], [span_h[1]]
    for o in starts:
        t = _probe_time(head, data[o:o + PROBE_BYTES], lengths, span_h[1])
        if t is not None and t > times[-1]:
            offs.append(o)
            times.append(t)
    fetched = head_n + PROBE_BYTES * len(starts)
    offs.append(size)
    times.append(times[-1] + (times[-1] - times[-2]) / max(offs[-2] - offs[-3], 1) * (size - offs[-2])
                 if len(times) > 2 else times[-1] + 1.0)
    lo = int(np.interp(t_from_s, times, offs)) - PROBE_BYTES
    hi = int(np.interp(t_to_s, times, offs)) + PROBE_BYTES
    lo, hi = max(len(head), lo), min(size, hi)
    got = fetch([(lo, hi - lo)])[lo:hi]
    fetched += hi - lo
    step = max(size // PROBES, PROBE_BYTES)
    covered = False
    for _ in range(tries):
        window = _whole(_cut(got, lengths), lengths)
        span = time_span(head + window, after_s=span_h[1])
        covered = span is not None and span[0] <= t_from_s and span[1] >= t_to_s
        if covered or (lo <= len(head) and hi >= size):
            break
        if span is None or span[0] > t_from_s:  # widen downwards: only the new bytes
            new = max(len(head), lo - step)
            got = fetch([(new, lo - new)])[new:lo] + got
            fetched += lo - new
            lo = new
        if span is None or span[1] < t_to_s:
            new = min(size, hi + step)
            got = got + fetch([(hi, new - hi)])[hi:new]
            fetched += new - hi
            hi = new
        step *= 2
    window = _whole(_cut(got, lengths), lengths)
    return head + window, {**info, "fetched_bytes": fetched, "whole": False, "window_bytes": (lo, hi),
                           "covers": covered}
