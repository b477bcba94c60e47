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


def _cut(piece: bytes, lengths: dict) -> bytes:
    """``piece`` from its first message boundary: a header whose type is known and whose length leads to two more
    headers (the window starts anywhere in a message)."""
    i = piece.find(_HEAD)
    while i >= 0:
        ok, j = True, i
        for _ in range(3):
            n = lengths.get(piece[j + 2]) if j + 2 < len(piece) else None
            if not n or piece[j + n: j + n + 2] != _HEAD:
                ok = False
                break
            j += n
        if ok:
            return piece[i:]
        i = piece.find(_HEAD, i + 1)
    return b""


def _whole(blob: bytes, lengths: dict) -> bytes:
    """``blob`` (starting at a message) up to its last complete message."""
    i, n = 0, len(blob)
    while i + 3 <= n and blob[i:i + 2] == _HEAD:
        k = lengths.get(blob[i + 2])
        if not k or i + k > n:
            break
        i += k
    return blob[:i]


def fetch_window(run, target, t_from_s: float, t_to_s: float, *, tries: int = 4) -> tuple[bytes, dict]:
    """Head + the window [t_from_s, t_to_s] (vehicle boot clock) of the vehicle's newest log.  ``run(op)`` runs one
    operation on the vehicle's link and returns its outcome.  Returns (bytes, info) -- info: log id, size, bytes
    fetched, whether the window covers the span.  Raises ValueError when the log cannot be read at all."""
    from mavlink_bridge.log_client import LogDownloadOp, LogListOp

    listing = run(LogListOp(target))
    if not listing.ok or not listing.items:
        raise ValueError(f"listing the logs: {listing.message() if not listing.ok else 'the vehicle lists no logs'}")
    entry = listing.items[-1]
    size = int(entry.size_bytes)
    info = {"log_id": int(entry.log_id), "size_bytes": size}
    if size <= WHOLE_BELOW_BYTES:
        o = run(LogDownloadOp(target, entry.log_id, size))
        if not o.ok:
            raise ValueError(o.message())
        return o.data, {**info, "fetched_bytes": size, "whole": True}
    head_n, tail_n = min(HEAD_BYTES, size), min(TAIL_BYTES, size)
    o = run(LogDownloadOp(target, entry.log_id, size, ranges=((0, head_n), (size - tail_n, tail_n))))
    if not o.ok:
        raise ValueError(o.message())
    head, tail = o.data[:head_n], o.data[size - tail_n:]
    lengths = _lengths(head)
    head = _whole(head, lengths)
    span_h = time_span(head, types=("POS", "ATT", "IMU"))
    span_t = time_span(head + _cut(tail, lengths), types=("POS", "ATT", "IMU"))
    if span_h is None or span_t is None:
        raise ValueError("the log's head or tail holds no timed messages")
    (t_a, t_b), t_e = span_h, span_t[1]
    fetched = head_n + tail_n
    rate = (size - head_n) / max(t_e - t_b, 1e-3)  # bytes per second of the log, past the head
    margin = max(HEAD_BYTES, int(0.03 * size))
    lo = int(head_n + (t_from_s - t_b) * rate) - margin  # noqa: the head's own bytes are never asked twice
    hi = int(head_n + (t_to_s - t_b) * rate) + margin
    window = b""
    covered = False
    for _ in range(tries):
        lo, hi = max(head_n, lo), min(size, hi)
        o = run(LogDownloadOp(target, entry.log_id, size, ranges=((lo, hi - lo),)))
        if not o.ok:
            raise ValueError(o.message())
        fetched += hi - lo
        window = _whole(_cut(o.data[lo:hi], lengths), lengths)
        span = time_span(head + window, after_s=t_b)
        covered = span is not None and span[0] <= t_from_s and span[1] >= t_to_s
        if covered or (lo <= head_n and hi >= size):
            break
        if span is None or span[0] > t_from_s:
            lo -= 2 * margin
        if span is None or span[1] < t_to_s:
            hi += 2 * margin
        margin *= 2
    return head + window, {**info, "fetched_bytes": fetched, "whole": False, "window_bytes": (lo, hi),
                           "covers": covered}
