"""MAVLink 2 message signing, per link.

A link with a :class:`Signing` signs every frame it sends and rejects every incoming frame
that is unsigned or wrongly signed (bad signature, replayed or stale timestamp), except
message ids in the policy's ``allow_unsigned`` set.  The GCS allows nothing unsigned;
:data:`VEHICLE_ALLOW_UNSIGNED` (HEARTBEAT, RADIO_STATUS) is the usual vehicle policy, so a
ground station without the key still sees the vehicle but cannot command it.

Keys are 32 bytes, from a file (32 raw bytes, or 64 hex digits) or the SHA-256 of a
passphrase (MAVProxy's ``signing setup <passphrase>`` convention).  Timestamps are in
MAVLink units, 10 us since 2015-01-01 00:00 UTC; a link's clock follows the wall clock (the
caller passes it in) so a restarted ground station is not rejected as a replay.

The check itself is ours (:mod:`.signing_check`, installed into the pymavlink codec by
:func:`apply_signing`): signature first, timestamps after, so a forged frame changes nothing.
With ``state_file`` the stream timestamps and the clock survive restarts
(:mod:`.signing_state`) and a new stream may start at most
:data:`PERSISTED_NEW_STREAM_WINDOW_S` behind our clock; without one they live in memory and
the spec's :data:`SPEC_NEW_STREAM_WINDOW_S` applies.
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import re
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from planner.errors import A2GError

__all__ = ["Signing", "SigningError", "CodecSigning", "load_key", "key_from_passphrase", "resolve_key",
           "apply_signing", "timestamp_from_unix", "vehicle_state_file", "VEHICLE_ALLOW_UNSIGNED",
           "MAVLINK_EPOCH_UNIX_S", "SPEC_NEW_STREAM_WINDOW_S", "PERSISTED_NEW_STREAM_WINDOW_S"]

MAVLINK_EPOCH_UNIX_S = 1420070400  # 2015-01-01 00:00:00 UTC
KEY_BYTES = 32
# HEARTBEAT (0) and RADIO_STATUS (109): what autopilots accept unsigned on a signed link
VEHICLE_ALLOW_UNSIGNED = frozenset({0, 109})
# a stream never seen may start this far behind our clock: the spec's (and pymavlink's) one minute...
SPEC_NEW_STREAM_WINDOW_S = 60.0
# ...and with a state file, which remembers every stream seen before, ten seconds: enough for the
# clocks of two machines kept by NTP, and a frame captured but never delivered is stale sooner
PERSISTED_NEW_STREAM_WINDOW_S = 10.0


class SigningError(A2GError, ValueError):
    """A signing key could not be read or is malformed."""


@dataclass(frozen=True)
class Signing:
    """Signing configuration of one link.

    ``key``: 32 bytes.  ``link_id``: 0..255, distinguishes this link's stream at the peer.
    ``allow_unsigned``: message ids accepted unsigned (default: none).  ``state_file``: where
    stream timestamps and the clock persist (:mod:`.signing_state`; None = memory only).
    ``new_stream_window_s``: how far behind our clock a new stream may start (default
    :data:`PERSISTED_NEW_STREAM_WINDOW_S` with a state file, :data:`SPEC_NEW_STREAM_WINDOW_S` without).
    """

    key: bytes
    link_id: int = 0
    allow_unsigned: frozenset = frozenset()
    state_file: str | Path | None = None
    new_stream_window_s: float | None = None

    def __post_init__(self):
        if not isinstance(self.key, (bytes, bytearray)) or len(self.key) != KEY_BYTES:
            raise SigningError(f"signing key: expected {KEY_BYTES} bytes, got "
                               f"{len(self.key) if isinstance(self.key, (bytes, bytearray)) else type(self.key).__name__}")
        if not 0 <= int(self.link_id) <= 255:
            raise SigningError(f"signing link_id: got {self.link_id}; allowed: 0..255")
        w = self.new_stream_window_s
        if w is not None and not 0 <= float(w) <= 3600:
            raise SigningError(f"signing new_stream_window_s: got {w}; allowed: 0..3600 s")
        object.__setattr__(self, "key", bytes(self.key))
        object.__setattr__(self, "allow_unsigned", frozenset(int(i) for i in self.allow_unsigned))

    @property
    def window_s(self) -> float:
        """The new-stream window in effect (s)."""
        if self.new_stream_window_s is not None:
            return float(self.new_stream_window_s)
        return PERSISTED_NEW_STREAM_WINDOW_S if self.state_file is not None else SPEC_NEW_STREAM_WINDOW_S

    def with_link_id(self, link_id: int) -> "Signing":
        return dataclasses.replace(self, link_id=link_id)

    def __repr__(self) -> str:  # never print the key
        return (f"Signing(key=<{KEY_BYTES} bytes>, link_id={self.link_id}, allow_unsigned={sorted(self.allow_unsigned)}, "
                f"state_file={None if self.state_file is None else str(self.state_file)!r}, window_s={self.window_s:g})")


def vehicle_state_file(key_file: str | Path, sysid: int) -> Path:
    """Default state file of a vehicle: ``<key file>.sysid<N>.state`` beside the key (vehicles may share a key)."""
    k = Path(key_file)
    return k.with_name(f"{k.name}.sysid{int(sysid)}.state")


def key_from_passphrase(passphrase: str) -> bytes:
    """SHA-256 of the UTF-8 passphrase (32 bytes)."""
    if not passphrase:
        raise SigningError("signing passphrase: empty")
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def load_key(path: str | Path) -> bytes:
    """Read a key file: exactly 32 raw bytes, or 64 hex digits (surrounding whitespace allowed)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise SigningError(f"signing key {p}: cannot read ({e.strerror})") from None
    if len(data) == KEY_BYTES:
        return data
    text = data.strip()
    if re.fullmatch(rb"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text.decode())
    raise SigningError(f"signing key {p}: {len(data)} bytes; expected {KEY_BYTES} raw bytes or 64 hex digits")


def resolve_key(key_file: str | Path | None = None, passphrase: str | None = None) -> bytes | None:
    """The key from a file or a passphrase (at most one of them), or None for no signing."""
    if key_file is not None and passphrase is not None:
        raise SigningError("give a signing key file or a passphrase, not both")
    if key_file is not None:
        return load_key(key_file)
    if passphrase is not None:
        return key_from_passphrase(passphrase)
    return None


def timestamp_from_unix(unix_s: float) -> int:
    """Signing timestamp (10 us units since 2015-01-01) for a UNIX time in seconds."""
    return max(0, int((unix_s - MAVLINK_EPOCH_UNIX_S) * 100_000))


class CodecSigning:
    """The signing state bound into one pymavlink codec (``mav.a2g_signing``).

    pymavlink's ``MAVLink.decode`` calls ``mav.check_signature(msgbuf, sysid, compid)`` for
    every signed frame; :func:`apply_signing` points that at :meth:`check_signature`, which
    asks :class:`~mavlink_bridge.signing_check.SigningState`.  pymavlink's own counters
    (``mav.signing.goodsig_count`` ...) keep counting; :attr:`verdicts` says why frames failed.
    :func:`mavlink_bridge.dialect.pack` calls :meth:`before_pack` / :meth:`after_pack` around
    each signed frame, so the clock follows the wall clock and never goes back.
    """

    def __init__(self, mav, state, now_ticks: Callable[[], int] | None, state_file=None):
        self._mav = mav
        self.state = state
        self._now = now_ticks
        self._file = state_file
        self._lock = state_file.lock if state_file is not None else threading.RLock()
        self.verdicts = collections.Counter()

    def _ticks(self):
        return None if self._now is None else self._now()

    def check_signature(self, msgbuf, src_system: int, src_component: int) -> bool:
        with self._lock:
            c = self.state.check(bytes(msgbuf), self._ticks())
            self.verdicts[c.verdict] += 1
            if c.ok:
                self._mav.signing.timestamp = max(self._mav.signing.timestamp, self.state.local)
            return c.ok

    def before_pack(self) -> None:
        with self._lock:
            self._mav.signing.timestamp = self.state.stamp(self._ticks())

    def after_pack(self) -> None:
        with self._lock:
            self.state.used(self._mav.signing.timestamp)

    def release(self) -> None:
        """Save the exact state and let go of the state file (the last user of it closes it)."""
        f, self._file = self._file, None
        if f is not None:
            f.release()


def apply_signing(mav, signing: Signing, timestamp: int | None = None,
                  clock: Callable[[], float] | None = None) -> CodecSigning:
    """Configure a pymavlink ``MAVLink`` codec: sign outgoing, reject unsigned except the allow-list.

    ``timestamp``: initial signing timestamp; ``clock``: UNIX seconds, which the signing clock
    never falls behind.  Neither given: the wall clock (the only clock read outside
    :mod:`mavlink_bridge.link` and ``sim.endpoint``, and only when the caller gives none);
    only ``timestamp``: a counter from there (deterministic tests).  With
    ``signing.state_file`` the clock also never starts below the persisted one.
    """
    from .signing_check import SigningState
    from .signing_state import StateFile

    if timestamp is None and clock is None:
        import time

        clock = time.time
    now = None if clock is None else (lambda: timestamp_from_unix(clock()))
    start = max(int(timestamp or 0), now() if now is not None else 0)
    state_file = None
    if signing.state_file is not None:
        state_file = StateFile.acquire(signing.state_file, signing.key, window_s=signing.window_s, now_ticks=start)
        state = state_file.state
    else:
        state = SigningState(signing.key, window_s=signing.window_s, local=start)
    binding = CodecSigning(mav, state, now, state_file)
    allow = signing.allow_unsigned
    mav.signing.secret_key = signing.key
    mav.signing.link_id = int(signing.link_id)
    mav.signing.timestamp = state.local
    mav.signing.stream_timestamps = state.streams  # the same table, for anyone who reads pymavlink's
    mav.signing.sign_outgoing = True
    # pymavlink calls this for unsigned frames and for frames our check rejected; False drops the frame
    mav.signing.allow_unsigned_callback = lambda _mav, msg_id: msg_id in allow
    mav.check_signature = binding.check_signature  # instance attribute: shadows pymavlink's method
    mav.a2g_signing = binding
    return binding
