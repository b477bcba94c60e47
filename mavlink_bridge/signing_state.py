"""The signing state file: stream timestamps and our signing clock, kept across restarts.

A small JSON file (UTF-8), replaced atomically (temporary file in the same directory, fsync,
``os.replace``, fsync of the directory), so a crash leaves the old or the new version, never
a mix::

    {
      "format": "a2g-isac signing state",
      "version": 1,
      "key_id": "3b0f3d6c9a1e22f1",
      "clean": false,
      "saved_unix_s": 1767225600.25,
      "local_timestamp": 1765382400123,
      "streams": [{"link_id": 0, "system": 255, "component": 190, "timestamp": 1765382400100}]
    }

``key_id``: the first 16 hex digits of SHA-256("a2g-isac signing state" NUL key): it tells
whether the file belongs to the key in use without revealing it.  ``local_timestamp``: the
next timestamp this side signs with; ``streams``: each peer stream's last accepted timestamp.
Timestamps are MAVLink signing units (10 us since 2015-01-01).  While the process runs the
values are upper bounds, saved *before* anything beyond them is accepted or signed (see
:class:`mavlink_bridge.signing_check.SigningState`; lease :data:`LEASE_S`, so about one write
per second while a stream is active); on a clean exit they are exact and ``clean`` is true.
On load they are used as they are: a frame at or below a stream's value is a replay.

A file of another key keeps only the clock (the old key's streams say nothing about the new
one).  A file that is not valid state is an error: delete it to start afresh (the file
exists to stop replays, so it is not guessed around).  One process at a time uses a state
file: it holds an exclusive ``flock`` on ``<state>.lock`` while open; within one process,
codecs that name the same file share one :class:`~mavlink_bridge.signing_check.SigningState`
(a GCS with two links).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import tempfile
import threading
import time
from pathlib import Path

from .signing_check import MAX_TIMESTAMP, SigningState, Snapshot

__all__ = ["StateFile", "key_id", "read_state", "write_state", "FORMAT", "VERSION", "LEASE_S"]

log = logging.getLogger(__name__)

FORMAT = "a2g-isac signing state"
VERSION = 1
LEASE_S = 1.0  # a save reserves this far ahead: at most about one write per second per active stream

_registry_lock = threading.Lock()
_registry: dict[str, "StateFile"] = {}


def _error(msg: str):
    from .signing import SigningError  # signing imports this module lazily; no cycle at import time

    return SigningError(msg)


def key_id(key: bytes) -> str:
    """A short, non-secret fingerprint of the key (which key a state file belongs to)."""
    return hashlib.sha256(b"a2g-isac signing state\x00" + bytes(key)).hexdigest()[:16]


def _int(value, name: str, lo: int, hi: int, path) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise _error(f"signing state {path}: {name} = {value!r}; allowed: an integer {lo}..{hi}. "
                     "Delete the file to start afresh")
    return value


def read_state(path, key: bytes) -> Snapshot | None:
    """The snapshot in ``path`` for ``key``; None if there is no file.  Raises SigningError if malformed."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as e:
        raise _error(f"signing state {p}: cannot read ({getattr(e, 'strerror', None) or e})") from None
    try:
        doc = json.loads(text)
    except ValueError as e:
        raise _error(f"signing state {p}: not JSON ({e}). Delete the file to start afresh") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or doc.get("version") != VERSION:
        raise _error(f"signing state {p}: not a {FORMAT!r} file of version {VERSION}. Delete the file to start afresh")
    local = _int(doc.get("local_timestamp"), "local_timestamp", 0, MAX_TIMESTAMP, p)
    if doc.get("key_id") != key_id(key):
        log.info("signing state %s belongs to another key: keeping its clock, not its streams", p)
        return Snapshot(local, {})
    rows = doc.get("streams")
    if not isinstance(rows, list):
        raise _error(f"signing state {p}: streams = {rows!r}; allowed: a list. Delete the file to start afresh")
    streams = {}
    for i, row in enumerate(rows):
        if not isinstance(row, dict):
            raise _error(f"signing state {p}: streams[{i}] = {row!r}; allowed: an object")
        k = tuple(_int(row.get(f), f"streams[{i}].{f}", 0, 255, p) for f in ("link_id", "system", "component"))
        streams[k] = max(streams.get(k, 0), _int(row.get("timestamp"), f"streams[{i}].timestamp", 0, MAX_TIMESTAMP, p))
    return Snapshot(local, streams)


def write_state(path, key: bytes, snap: Snapshot, *, clean: bool = False, wall: float | None = None) -> None:
    """Replace ``path`` atomically with ``snap`` (raises OSError)."""
    p = Path(path)
    doc = {
        "format": FORMAT, "version": VERSION, "key_id": key_id(key), "clean": bool(clean),
        "saved_unix_s": round(time.time() if wall is None else wall, 3),
        "local_timestamp": int(snap.local),
        "streams": [{"link_id": k[0], "system": k[1], "component": k[2], "timestamp": int(v)}
                    for k, v in sorted(snap.streams.items())],
    }
    data = (json.dumps(doc, indent=1) + "\n").encode("utf-8")
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o600)
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    try:  # make the rename itself durable
        dfd = os.open(p.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:  # pragma: no cover - directories that cannot be fsynced (some network file systems)
        pass


def _lock(path: Path):
    """An exclusive lock on ``<path>.lock`` (POSIX flock), or None where flock does not exist."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows: no cross-process guard
        return None
    lock_path = path.with_name(path.name + ".lock")
    try:
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o600)
    except OSError as e:
        raise _error(f"signing state {path}: cannot open {lock_path.name} ({e.strerror})") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise _error(f"signing state {path}: in use by another process (give each vehicle its own state file)") from None
    return fd


class StateFile:
    """An open state file and its :class:`SigningState`; shared per path within a process.

    Use :meth:`acquire` / :meth:`release` (reference counted): the last release saves the
    exact state (``clean``) and drops the lock.
    """

    def __init__(self, path: Path, key: bytes, window_s: float, now_ticks: int, lease_s: float):
        self.path = path
        self.key = bytes(key)
        self.lock = threading.RLock()  # the state may be used from several threads of one process
        self._refs = 0
        self._lock_fd = _lock(path)
        self.write_errors = 0
        try:
            snap = read_state(path, key) or Snapshot(0, {})
            # never start our clock below the persisted one (nor below the wall clock)
            self.state = SigningState(key, window_s=window_s, local=max(snap.local, now_ticks), streams=snap.streams,
                                      save=self._save, lease_s=lease_s)
            try:  # write at once: a directory we cannot write to is a start-up error, not a silent loss
                write_state(path, key, Snapshot(self.state.local, dict(self.state.streams)))
            except OSError as e:
                raise _error(f"signing state {path}: cannot write ({e.strerror or e})") from None
        except BaseException:
            self._unlock()
            raise

    @classmethod
    def acquire(cls, path, key: bytes, *, window_s: float, now_ticks: int, lease_s: float = LEASE_S) -> "StateFile":
        p = Path(path).expanduser().resolve()
        with _registry_lock:
            sf = _registry.get(str(p))
            if sf is not None and sf.key != bytes(key):
                raise _error(f"signing state {p}: already open in this process with another key")
            if sf is None:
                sf = cls(p, key, window_s, now_ticks, lease_s)
                _registry[str(p)] = sf
            sf._refs += 1
            return sf

    def release(self) -> None:
        with _registry_lock:
            self._refs -= 1
            if self._refs > 0:
                return
            _registry.pop(str(self.path), None)
        with self.lock:
            try:
                write_state(self.path, self.key, self.state.snapshot(), clean=True)
            except OSError as e:  # the bounds saved while running still hold
                log.warning("signing state %s: final save failed (%s)", self.path, e)
            self._unlock()

    def _save(self, snap: Snapshot) -> bool:
        try:
            write_state(self.path, self.key, snap)
            return True
        except OSError as e:
            self.write_errors += 1
            if self.write_errors == 1 or self.write_errors % 100 == 0:
                log.warning("signing state %s: cannot save (%s, %d failure(s)): frames beyond the saved "
                            "timestamps are rejected", self.path, e, self.write_errors)
            return False

    def _unlock(self) -> None:
        fd, self._lock_fd = getattr(self, "_lock_fd", None), None
        if fd is not None:
            os.close(fd)  # closing the descriptor drops the flock
