"""MAVLink 2 signature verification and stream timestamps, sans-IO (no sockets, no clock, no files).

Why this exists: pymavlink 2.4.50's ``MAVLink.check_signature`` stores a frame's timestamp in
its stream table *before* it compares the signature.  One forged frame (any signature) from
255/190 with timestamp 2^48-2 then makes every later, correctly signed frame of that stream
"old".  The MAVLink C library checks the signature first; so does :func:`verify`, and only a
frame that passes every check changes :class:`SigningState`.

A signed MAVLink 2 frame::

    header (10: 0xFD, len, incompat_flags & 0x01, compat, seq, sysid, compid, msgid[3])
    payload (len) | crc (2) | link_id (1) | timestamp (6, little endian) | signature (6)

    signature = SHA-256(key + header + payload + crc + link_id + timestamp)[:6]

Timestamps count 10 us ticks since 2015-01-01 00:00 UTC.  A stream is one sender's
(link_id, sysid, compid); its timestamps must strictly increase.  A stream never seen before
is accepted only if its timestamp is at most ``window`` behind our own clock (the spec and
pymavlink: 60 s).  Our clock is the next timestamp we sign with; it never goes back, follows
the wall clock when the caller passes one in, and adopts larger timestamps of correctly signed
incoming frames (spec).

Persistence is injected: ``SigningState(save=...)`` calls ``save(Snapshot)`` with *upper
bounds* (each value plus a lease) before it accepts a timestamp beyond the bound it saved last,
or signs with one; so a state reloaded after a crash is never behind what was accepted or
used, and a steadily advancing stream costs one save per lease.  A failed save rejects the
frame (:attr:`Verdict.NOT_SAVED`): fail closed.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
from dataclasses import dataclass, field
from typing import Callable, Mapping

__all__ = ["Verdict", "Check", "Snapshot", "SigningState", "verify", "signature", "signature_block",
           "read_signature_block", "TICKS_PER_S", "MAX_TIMESTAMP", "SIGNATURE_BLOCK_LEN"]

MAGIC_V2 = 0xFD
HEADER_LEN = 10
CRC_LEN = 2
IFLAG_SIGNED = 0x01
SIGNATURE_LEN = 6
SIGNATURE_BLOCK_LEN = 13  # link_id (1) + timestamp (6) + signature (6)
TICKS_PER_S = 100_000  # timestamps are in 10 us units
MAX_TIMESTAMP = (1 << 48) - 1

StreamKey = tuple  # (link_id, src_system, src_component)


class Verdict(enum.Enum):
    """Why a signed frame was accepted or not."""

    OK = "ok"
    NOT_SIGNED = "not a signed MAVLink 2 frame"
    BAD_SIGNATURE = "bad signature"
    OLD_TIMESTAMP = "timestamp not newer than the stream's last"
    STALE_NEW_STREAM = "new stream older than the window"
    NOT_SAVED = "signing state could not be saved"


@dataclass(frozen=True)
class Check:
    """Outcome of one frame: the verdict, and the stream and timestamp the frame claims."""

    verdict: Verdict
    stream: StreamKey | None = None
    timestamp: int | None = None

    @property
    def ok(self) -> bool:
        return self.verdict is Verdict.OK


@dataclass(frozen=True)
class Snapshot:
    """What persists: our clock (next timestamp to sign with) and each stream's last timestamp.

    Saved while running, the values are upper bounds (a lease ahead); saved on close, exact.
    """

    local: int
    streams: Mapping = field(default_factory=dict)  # {(link_id, sysid, compid): timestamp}


def signature(key: bytes, signed_part: bytes) -> bytes:
    """The 6-byte signature of ``signed_part`` (the frame up to and including the timestamp)."""
    return hashlib.sha256(bytes(key) + bytes(signed_part)).digest()[:SIGNATURE_LEN]


def signature_block(key: bytes, frame: bytes, link_id: int, timestamp: int) -> bytes:
    """The 13 bytes to append to ``frame`` (header with the signed flag set, payload, crc)."""
    head = bytes([int(link_id)]) + int(timestamp).to_bytes(6, "little")
    return head + signature(key, bytes(frame) + head)


@dataclass(frozen=True)
class _Block:
    stream: StreamKey
    timestamp: int


def read_signature_block(frame: bytes) -> _Block | None:
    """The stream and timestamp of a complete signed MAVLink 2 frame, or None if it is not one."""
    n = len(frame)
    if n < HEADER_LEN + CRC_LEN + SIGNATURE_BLOCK_LEN or frame[0] != MAGIC_V2 or not frame[2] & IFLAG_SIGNED:
        return None
    if frame[1] + HEADER_LEN + CRC_LEN + SIGNATURE_BLOCK_LEN != n:
        return None
    link_id = frame[n - SIGNATURE_BLOCK_LEN]
    ts = int.from_bytes(bytes(frame[n - 12:n - 6]), "little")
    return _Block((link_id, frame[5], frame[6]), ts)


def verify(key: bytes, frame: bytes, streams: Mapping, local: int, window_ticks: int) -> Check:
    """Check one frame against a stream table, changing nothing.

    Order: the signature first (so a forged frame is rejected before its timestamp means
    anything), then the stream's last timestamp, or for a new stream the window behind
    ``local`` (our clock, ticks).
    """
    block = read_signature_block(frame)
    if block is None:
        return Check(Verdict.NOT_SIGNED)
    if not hmac.compare_digest(signature(key, bytes(frame[:-SIGNATURE_LEN])), bytes(frame[-SIGNATURE_LEN:])):
        return Check(Verdict.BAD_SIGNATURE, block.stream, block.timestamp)
    last = streams.get(block.stream)
    if last is not None:
        if block.timestamp <= last:
            return Check(Verdict.OLD_TIMESTAMP, block.stream, block.timestamp)
    elif block.timestamp + window_ticks < local:
        return Check(Verdict.STALE_NEW_STREAM, block.stream, block.timestamp)
    return Check(Verdict.OK, block.stream, block.timestamp)


class SigningState:
    """One side's signing timestamps for one key: the peers' streams and our own clock.

    ``window_s``: how far behind our clock a new stream may start.  ``local``: our clock at
    start (next timestamp to sign with).  ``streams``: known streams and their last (or
    bound) timestamps.  ``save``: ``save(Snapshot) -> bool``, or None for memory only;
    ``lease_s``: how far ahead of the current values a save reserves.
    """

    def __init__(self, key: bytes, *, window_s: float = 60.0, local: int = 0, streams: Mapping | None = None,
                 save: Callable[[Snapshot], bool] | None = None, lease_s: float = 1.0):
        if window_s < 0 or lease_s < 0:
            raise ValueError(f"window_s and lease_s must be >= 0, got {window_s}, {lease_s}")
        self.key = bytes(key)
        self.window_ticks = int(round(window_s * TICKS_PER_S))
        self.local = int(local)
        self.streams: dict = {tuple(k): int(v) for k, v in (streams or {}).items()}
        self._save = save
        self._lease = int(round(lease_s * TICKS_PER_S))
        # what the store holds now (bounds): a value beyond these needs a save first
        self._saved_local = self.local
        self._saved_streams = dict(self.streams)
        self.saves = 0

    def __repr__(self) -> str:
        return (f"SigningState(local={self.local}, streams={len(self.streams)}, "
                f"window_s={self.window_ticks / TICKS_PER_S:g}, persisted={self._save is not None})")

    def reference(self, now_ticks: int | None = None) -> int:
        """Our clock as the window sees it: never below the wall clock when one is given."""
        return self.local if now_ticks is None else max(self.local, int(now_ticks))

    def check(self, frame: bytes, now_ticks: int | None = None) -> Check:
        """Verify one frame; only an accepted frame advances its stream (and our clock)."""
        c = verify(self.key, frame, self.streams, self.reference(now_ticks), self.window_ticks)
        if not c.ok:
            return c
        local = max(self.local, c.timestamp)
        saved = self._saved_streams.get(c.stream)
        if self._save is not None and (saved is None or c.timestamp > saved):
            streams = dict(self.streams)
            streams[c.stream] = c.timestamp
            if not self._reserve(local, streams):
                return Check(Verdict.NOT_SAVED, c.stream, c.timestamp)
        self.streams[c.stream] = c.timestamp
        self.local = local
        return c

    def stamp(self, now_ticks: int | None = None) -> int:
        """The timestamp to sign the next frame with (then call :meth:`used`)."""
        self.local = min(self.reference(now_ticks), MAX_TIMESTAMP)
        if self._save is not None and self.local >= self._saved_local:
            self._reserve(self.local, self.streams)  # best effort: a reused timestamp only makes a peer drop a frame
        return self.local

    def used(self, next_timestamp: int) -> None:
        """The signer moved on to ``next_timestamp`` (pymavlink adds one per frame)."""
        self.local = max(self.local, int(next_timestamp))

    def snapshot(self) -> Snapshot:
        """The exact state (for a save on clean exit)."""
        return Snapshot(self.local, dict(self.streams))

    def _reserve(self, local: int, streams: Mapping) -> bool:
        lease = self._lease
        snap = Snapshot(min(local + lease, MAX_TIMESTAMP),
                        {k: min(v + lease, MAX_TIMESTAMP) for k, v in streams.items()})
        if not self._save(snap):
            return False
        self.saves += 1
        self._saved_local = snap.local
        self._saved_streams = dict(snap.streams)
        return True
