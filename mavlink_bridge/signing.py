"""MAVLink 2 message signing, per link.

A link with a :class:`Signing` signs every frame it sends and rejects every incoming frame
that is unsigned or wrongly signed (bad signature, replayed or stale timestamp), except
message ids in the policy's ``allow_unsigned`` set.  The GCS allows nothing unsigned;
:data:`VEHICLE_ALLOW_UNSIGNED` (HEARTBEAT, RADIO_STATUS) is the usual vehicle policy, so a
ground station without the key still sees the vehicle but cannot command it.

Keys are 32 bytes, from a file (32 raw bytes, or 64 hex digits) or the SHA-256 of a
passphrase (MAVProxy's ``signing setup <passphrase>`` convention).  Timestamps are in
MAVLink units, 10 us since 2015-01-01 00:00 UTC; a link starts from the wall clock (the
caller passes it in) so a restarted ground station is not rejected as a replay.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

from planner.errors import A2GError

__all__ = ["Signing", "SigningError", "load_key", "key_from_passphrase", "resolve_key", "apply_signing",
           "timestamp_from_unix", "VEHICLE_ALLOW_UNSIGNED", "MAVLINK_EPOCH_UNIX_S"]

MAVLINK_EPOCH_UNIX_S = 1420070400  # 2015-01-01 00:00:00 UTC
KEY_BYTES = 32
# HEARTBEAT (0) and RADIO_STATUS (109): what autopilots accept unsigned on a signed link
VEHICLE_ALLOW_UNSIGNED = frozenset({0, 109})


class SigningError(A2GError, ValueError):
    """A signing key could not be read or is malformed."""


@dataclass(frozen=True)
class Signing:
    """Signing configuration of one link.

    ``key``: 32 bytes.  ``link_id``: 0..255, distinguishes this link's stream at the peer.
    ``allow_unsigned``: message ids accepted unsigned (default: none).
    """

    key: bytes
    link_id: int = 0
    allow_unsigned: frozenset = frozenset()

    def __post_init__(self):
        if not isinstance(self.key, (bytes, bytearray)) or len(self.key) != KEY_BYTES:
            raise SigningError(f"signing key: expected {KEY_BYTES} bytes, got "
                               f"{len(self.key) if isinstance(self.key, (bytes, bytearray)) else type(self.key).__name__}")
        if not 0 <= int(self.link_id) <= 255:
            raise SigningError(f"signing link_id: got {self.link_id}; allowed: 0..255")
        object.__setattr__(self, "key", bytes(self.key))
        object.__setattr__(self, "allow_unsigned", frozenset(int(i) for i in self.allow_unsigned))

    def with_link_id(self, link_id: int) -> "Signing":
        return Signing(self.key, link_id, self.allow_unsigned)

    def __repr__(self) -> str:  # never print the key
        return f"Signing(key=<{KEY_BYTES} bytes>, link_id={self.link_id}, allow_unsigned={sorted(self.allow_unsigned)})"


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


def apply_signing(mav, signing: Signing, timestamp: int | None = None) -> None:
    """Configure a pymavlink ``MAVLink`` codec: sign outgoing, reject unsigned except the allow-list.

    ``timestamp``: initial signing timestamp; ``None`` takes the wall clock (the only clock
    read outside :mod:`mavlink_bridge.link`, and only when the caller gives none).
    """
    if timestamp is None:
        import time

        timestamp = timestamp_from_unix(time.time())
    allow = signing.allow_unsigned
    mav.signing.secret_key = signing.key
    mav.signing.link_id = int(signing.link_id)
    mav.signing.timestamp = int(timestamp)
    mav.signing.sign_outgoing = True
    # pymavlink calls this for unsigned *and* badly signed frames; False drops the frame
    mav.signing.allow_unsigned_callback = lambda _mav, msg_id: msg_id in allow
