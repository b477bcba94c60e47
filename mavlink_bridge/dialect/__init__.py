"""The a2g-isac MAVLink dialect: common.xml plus the beamformer-table and payload-schedule messages.

The XML lives beside this file (``a2g_isac.xml``, which includes the vendored
``common.xml`` -> ``standard.xml`` -> ``minimal.xml`` of pymavlink 2.4.50).  The Python
module is generated with pymavlink's mavgen (MAVLink 2) on first use into a cache and
imported from there; nothing generated is committed.  The cache file name carries a hash
of the four XML files and the pymavlink version, so an edited XML regenerates itself.
Cache directory: ``mavlink_bridge/dialect/_generated/`` when writable, else
``$XDG_CACHE_HOME/a2g-isac/dialect`` (``~/.cache/...``), else the system temp dir.
Generation takes about 0.3 s and is safe against concurrent processes (atomic rename).

Stable API (used by ``sim``; keep it):

``load() -> module``
    The generated module (``MAVLink``, ``MAVLink_*_message`` classes, ``MAV_*`` and
    ``A2G_*`` constants, ``enums``).  Cached per process.
``codec(source_system, source_component, signing=None, signing_timestamp=None, signing_clock=None) -> MAVLink``
    A MAVLink 2 codec object that packs with the given source ids, parses robustly
    (garbage becomes ``BAD_DATA`` messages, never an exception) and, with a
    :class:`mavlink_bridge.signing.Signing`, signs everything it packs and rejects
    incoming unsigned or wrongly signed frames except the policy's allow-list
    (rejected frames come out of :func:`parse` as ``BAD_DATA`` with reason
    ``"Invalid signature"``).  The signature check is the bridge's own
    (:mod:`mavlink_bridge.signing_check`: signature before timestamps, so a forged frame
    changes no state), installed in place of pymavlink's ``check_signature``.
    ``signing_timestamp``: initial signing timestamp in MAVLink units (10 us since
    2015-01-01); ``signing_clock``: UNIX seconds the signing clock never falls behind;
    neither given: the wall clock.
``pack(mav, msg) -> bytes``
    One frame for ``msg`` (advances the codec's sequence number and, signed, its clock).
``release(mav)``
    Done with a signing codec: saves its signing state file, if any (idempotent).
``parse(mav, datagram) -> list``
    Every message in one datagram (parser state is reset first, so a truncated or corrupt
    datagram cannot spoil the next one).  Includes ``BAD_DATA`` entries for garbage;
    use :func:`is_bad` to filter.
``is_bad(msg) -> bool``
    True for ``BAD_DATA`` / ``UNKNOWN_*`` pseudo-messages.
``register_with_mavutil() -> module``
    Make the generated module importable as ``pymavlink.dialects.v20.a2g_isac`` and select
    it with ``mavutil.set_dialect`` (for tools built on mavutil, e.g. reading a .tlog).

Message ids of the beamformer-table service and the payload's schedule: :data:`MSG_IDS` (10650000-10650007).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io
import os
import sys
import tempfile
import threading
from pathlib import Path

__all__ = ["NAME", "XML_PATH", "MSG_IDS", "load", "codec", "pack", "from_component", "parse", "is_bad", "release",
           "register_with_mavutil", "DialectError"]

NAME = "a2g_isac"
_HERE = Path(__file__).resolve().parent
XML_PATH = _HERE / f"{NAME}.xml"
_XML_FILES = (XML_PATH, _HERE / "common.xml", _HERE / "standard.xml", _HERE / "minimal.xml")

MSG_IDS = {
    "A2G_BEAM_TABLE_COUNT": 10650000,
    "A2G_BEAM_TABLE_REQUEST_LIST": 10650001,
    "A2G_BEAM_TABLE_REQUEST": 10650002,
    "A2G_BEAM_TABLE_ENTRY": 10650003,
    "A2G_BEAM_TABLE_ACK": 10650004,
    "A2G_BEAM_TABLE_CLEAR_ALL": 10650005,
    "A2G_BEAM_SCHEDULE": 10650006,
    "A2G_BEAM_STATUS": 10650007,
}

_lock = threading.Lock()
_module = None


class DialectError(RuntimeError):
    """The dialect could not be generated or imported."""


def _fingerprint() -> str:
    import pymavlink

    h = hashlib.sha256()
    for f in _XML_FILES:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    h.update(getattr(pymavlink, "__version__", "?").encode())
    try:
        from importlib.metadata import version

        h.update(version("pymavlink").encode())
    except Exception:  # pragma: no cover - metadata missing
        pass
    return h.hexdigest()[:16]


def _cache_dirs():
    yield _HERE / "_generated"
    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    yield Path(xdg) / "a2g-isac" / "dialect"
    yield Path(tempfile.gettempdir()) / f"a2g-isac-dialect-{os.getuid() if hasattr(os, 'getuid') else 0}"


def _generate(target: Path) -> None:
    from pymavlink.generator import mavgen

    target.parent.mkdir(parents=True, exist_ok=True)
    # mavgen appends ".py" to an output name without it, so the temporary name ends in .py
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".tmp-{target.stem}-", suffix=".py")
    os.close(fd)
    try:
        opts = mavgen.Opts(tmp, wire_protocol="2.0", language="Python3", validate=False)
        chatter = io.StringIO()
        with contextlib.redirect_stdout(chatter), contextlib.redirect_stderr(chatter):
            ok = mavgen.mavgen(opts, [str(XML_PATH)])
        if not ok or os.path.getsize(tmp) == 0:
            raise DialectError(f"mavgen failed on {XML_PATH}:\n{chatter.getvalue()}")
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _module_path() -> Path:
    name = f"{NAME}_{_fingerprint()}.py"
    errors = []
    for d in _cache_dirs():
        p = d / name
        if p.is_file():
            return p
        try:
            _generate(p)
            return p
        except OSError as e:  # read-only install dir etc.: try the next cache
            errors.append(f"{d}: {e}")
    raise DialectError("cannot generate the MAVLink dialect in any cache directory: " + "; ".join(errors))


def load():
    """The generated MAVLink 2 module of the a2g-isac dialect (generated on first use)."""
    global _module
    if _module is not None:
        return _module
    with _lock:
        if _module is None:
            os.environ.setdefault("MAVLINK20", "1")
            path = _module_path()
            modname = f"mavlink_bridge.dialect._generated_{NAME}"
            spec = importlib.util.spec_from_file_location(modname, path)
            mod = importlib.util.module_from_spec(spec)
            sys.modules[modname] = mod
            try:
                spec.loader.exec_module(mod)
            except Exception as e:
                del sys.modules[modname]
                raise DialectError(f"cannot import the generated dialect {path}: {e}") from e
            missing = [n for n, i in MSG_IDS.items() if getattr(mod, f"MAVLINK_MSG_ID_{n}", None) != i]
            if missing:
                raise DialectError(f"generated dialect {path} lacks {missing}")
            _module = mod
    return _module


def codec(source_system: int, source_component: int, signing=None, signing_timestamp: int | None = None,
          signing_clock=None):
    """A MAVLink 2 codec (``MAVLink`` object, no file) with robust parsing and optional signing."""
    mav_mod = load()
    mav = mav_mod.MAVLink(None, srcSystem=int(source_system), srcComponent=int(source_component))
    mav.robust_parsing = True
    if signing is not None:
        from ..signing import apply_signing

        apply_signing(mav, signing, signing_timestamp, signing_clock)
    return mav


def from_component(msg, compid: int):
    """Mark ``msg`` to be sent as component ``compid`` of the packing system (one process playing two
    components of a vehicle, e.g. autopilot 1 and payload 191; :func:`pack` honours it)."""
    msg.a2g_source_component = int(compid)
    return msg


def pack(mav, msg) -> bytes:
    """Pack ``msg`` into one frame with ``mav``'s source ids (or the component :func:`from_component` set)
    and signature, and advance its seq."""
    guard = getattr(mav, "a2g_signing", None) if mav.signing.sign_outgoing else None
    if guard is not None:
        guard.before_pack()
    comp = getattr(msg, "a2g_source_component", None)
    if comp is not None:
        own, mav.srcComponent = mav.srcComponent, comp
        try:
            buf = msg.pack(mav)
        finally:
            mav.srcComponent = own
    else:
        buf = msg.pack(mav)
    if guard is not None:
        guard.after_pack()
    mav.seq = (mav.seq + 1) % 256
    mav.total_packets_sent += 1
    mav.total_bytes_sent += len(buf)
    return buf


def _reset_parser(mav) -> None:
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = 8  # HEADER_LEN_V1 + 2, as MAVLink.__init__ sets it
    mav.have_prefix_error = False


def parse(mav, datagram: bytes) -> list:
    """All messages (and BAD_DATA pseudo-messages) in one datagram; never raises on garbage."""
    _reset_parser(mav)
    out = []
    try:
        got = mav.parse_buffer(bytes(datagram))
        if got:
            out.extend(got)
    except Exception as e:  # noqa: BLE001 - a hostile datagram must never escape as an exception
        bad = load().MAVLink_bad_data(bytes(datagram), f"parser error: {e}")
        out.append(bad)
    _reset_parser(mav)
    return out


def release(mav) -> None:
    """Done with ``mav``: save and close its signing state file, if it has one (idempotent)."""
    guard = getattr(mav, "a2g_signing", None)
    if guard is not None:
        guard.release()


def is_bad(msg) -> bool:
    """True for parser pseudo-messages (BAD_DATA, UNKNOWN_<id>)."""
    t = msg.get_type()
    return t == "BAD_DATA" or t.startswith("UNKNOWN_")


def register_with_mavutil():
    """Expose the dialect as ``pymavlink.dialects.v20.a2g_isac`` and select it in mavutil."""
    mod = load()
    import pymavlink.dialects.v20 as v20

    sys.modules[f"pymavlink.dialects.v20.{NAME}"] = mod
    setattr(v20, NAME, mod)  # mavutil.set_dialect walks attributes after __import__
    from pymavlink import mavutil

    mavutil.set_dialect(NAME)
    return mod
