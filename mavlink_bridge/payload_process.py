"""The payload component as a process: its two links, the clock, signals and the log file around
:class:`~mavlink_bridge.payload.PayloadCore` (``a2g-isac payload``).

Besides :mod:`.link` (whose transports and codecs it uses) this is the only bridge module that
reads a clock and waits on sockets.  Two links, each a pymavlink-style connection string
(:func:`~mavlink_bridge.link.parse_connection`):

- ``connect``, the **GCS side**: the GCS (or a router in front of it).  Optionally signed
  (``signing_key``: unsigned HEARTBEAT / RADIO_STATUS pass, as on the vehicles).
- ``autopilot``, the **autopilot side**: e.g. ``tcp:127.0.0.1:5762`` (an ArduCopter SITL's
  second serial port), ``udpin:``/``udpout:``.  Only common-dialect messages go this way
  (:class:`~mavlink_bridge.payload.PayloadOutput` refuses anything else).  A TCP link the
  autopilot closes is reopened every :data:`RECONNECT_S` (one attempt each, never blocking the
  loop for long).

Nothing is forwarded from one link to the other: the payload is a component, not a router.  When
``autopilot == connect`` there is one link (to a router that carries both): messages from the
autopilot's ``(sysid, 1)`` are the autopilot side, the rest the GCS side.

The loop ticks the core, waits on both links until the core's next deadline (at most
:data:`MAX_WAIT_S`), and hands every decoded message to the core with its side.  With
``log_dir`` the DataFlash log is also kept on disk (``payload-sysid<N>-<K>.BIN``, the first free
K), appended every second and at exit.  SIGTERM / SIGINT (main thread) stop it.
"""

from __future__ import annotations

import gc
import logging
import select
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from planner.errors import A2GError

from .link import LinkError, VehicleLink
from .payload import AUTOPILOT_COMPID, DEFAULT_COMPID, PayloadCore
from .transfer_results import GCS_COMPID, GCS_SYSID

__all__ = ["PayloadOptions", "PayloadProcessError", "run_payload", "signing_state_file", "MAX_WAIT_S", "RECONNECT_S"]

log = logging.getLogger(__name__)

MAX_WAIT_S = 0.05
RECONNECT_S = 1.0
LOG_FLUSH_S = 1.0


class PayloadProcessError(A2GError):
    """A step of the payload process failed at run time (exit 1)."""

    exit_code = 1


@dataclass(frozen=True)
class PayloadOptions:
    """What ``a2g-isac payload`` takes (see the module docstring).  ``clock_rate``: autopilot seconds per
    wall second (1; a SITL run with ``--speedup X``: X)."""

    sysid: int
    connect: str
    autopilot: str
    compid: int = DEFAULT_COMPID
    signing_key: bytes | None = None
    signing_state: str | None = None
    log_dir: str | None = None
    clock_rate: float = 1.0


def signing_state_file(key_file: str | Path, sysid: int, compid: int) -> Path:
    """Default signing state file of a payload: ``<key file>.sysid<N>.compid<C>.state`` (the autopilot of the same
    sysid may keep ``<key file>.sysid<N>.state`` beside it)."""
    k = Path(key_file)
    return k.with_name(f"{k.name}.sysid{int(sysid)}.compid{int(compid)}.state")


class _Links:
    """The GCS link and the autopilot link (possibly the same one); reopens a closed TCP autopilot link."""

    def __init__(self, opts: PayloadOptions, signing):
        self.opts, self.signing = opts, signing
        self.gcs = self._open("GCS", opts.connect, (GCS_SYSID, GCS_COMPID), signing)
        self.shared = opts.autopilot.strip() == opts.connect.strip()
        try:
            self.autopilot = self.gcs if self.shared else self._open("autopilot", opts.autopilot,
                                                                      (opts.sysid, AUTOPILOT_COMPID), None)
        except PayloadProcessError:
            self.gcs.close()
            raise
        self._retry_at = 0.0

    def _open(self, side: str, conn: str, target, signing, connect_timeout_s: float = 3.0) -> VehicleLink:
        try:
            return VehicleLink(f"{side} link", conn, *target, source=(self.opts.sysid, self.opts.compid),
                               signing=signing, connect_timeout_s=connect_timeout_s)
        except LinkError as e:
            raise PayloadProcessError(f"opening the {side} link: {e}") from None

    @property
    def open_links(self) -> list:
        links = [self.gcs] if self.shared else [self.gcs, self.autopilot]
        return [l for l in links if not l.closed]

    def side(self, link: VehicleLink, msg, autopilot: tuple) -> str:
        if self.shared:
            return "autopilot" if (msg.get_srcSystem(), msg.get_srcComponent()) == autopilot else "gcs"
        return "gcs" if link is self.gcs else "autopilot"

    def reconnect(self, now: float) -> None:
        if self.shared or not self.autopilot.closed or now < self._retry_at:
            return
        self._retry_at = now + RECONNECT_S
        try:
            fresh = self._open("autopilot", self.opts.autopilot, (self.opts.sysid, AUTOPILOT_COMPID), None, 0.0)
        except PayloadProcessError as e:
            log.debug("%s", e)
            return
        self.autopilot.close()
        self.autopilot = fresh
        log.warning("autopilot link %s reopened", self.opts.autopilot)

    def wait(self, timeout: float) -> list:
        links = self.open_links
        if not links:
            time.sleep(timeout)
            return []
        try:
            readable, _, _ = select.select(links, [], [], max(0.0, timeout))
        except (InterruptedError, OSError, ValueError):
            return []
        return readable

    def close(self) -> None:
        self.gcs.close()
        if not self.shared:
            self.autopilot.close()


class _LogFile:
    """The DataFlash log on disk, appended as it grows."""

    def __init__(self, directory: str, sysid: int):
        d = Path(directory)
        try:
            d.mkdir(parents=True, exist_ok=True)
            for k in range(1, 10000):
                self.path = d / f"payload-sysid{sysid}-{k:04d}.BIN"
                try:
                    self._f = open(self.path, "xb")
                    break
                except FileExistsError:
                    continue
            else:
                raise OSError(f"no free log file name in {d} (9999 logs)")
        except OSError as e:
            raise PayloadProcessError(f"creating the log file in {d}: {getattr(e, 'strerror', None) or e}") from None
        self._mark = 0
        self._next = 0.0

    def flush(self, core: PayloadCore, now: float | None = None) -> None:
        if now is not None and now < self._next:
            return
        self._next = (now or 0.0) + LOG_FLUSH_S
        try:
            self._f.write(core.log.since(self._mark))
            self._f.flush()
        except OSError as e:
            raise PayloadProcessError(f"writing the log file {self.path}: {e.strerror or e}") from None
        self._mark = core.log.mark

    def close(self, core: PayloadCore) -> None:
        try:
            self.flush(core)
        finally:
            self._f.close()


def run_payload(opts: PayloadOptions, stop: threading.Event | None = None, ready: Callable | None = None,
                clock: Callable[[], float] = time.monotonic, on_event: Callable | None = None) -> dict:
    """Serve the payload component until ``stop`` is set (or SIGTERM / SIGINT in the main thread).

    ``ready(core, links)`` once both links are open; ``on_event(event)`` for every event of the core
    (:class:`~mavlink_bridge.payload.SlotApplied`: where an array driver switches its weights).
    Returns counters (messages per side, switches, schedules; ``signal`` when one stopped it;
    ``log_file``).  Raises :class:`PayloadProcessError` naming the step that failed.
    """
    from .signing import VEHICLE_ALLOW_UNSIGNED, Signing

    stop = stop or threading.Event()
    received: list = []
    restore = _install_stop_signals(stop, received) if threading.current_thread() is threading.main_thread() else None
    signing = (Signing(opts.signing_key, 0, VEHICLE_ALLOW_UNSIGNED, state_file=opts.signing_state)
               if opts.signing_key else None)
    core = PayloadCore(opts.sysid, opts.compid, clock_rate=opts.clock_rate)
    counters = {"gcs_messages": 0, "autopilot_messages": 0}
    links = logfile = None
    try:
        logfile = _LogFile(opts.log_dir, opts.sysid) if opts.log_dir else None
        links = _Links(opts, signing)
        if ready is not None:
            ready(core, links)
        log.info("payload %d/%d: GCS link %s, autopilot link %s%s", opts.sysid, opts.compid, opts.connect,
                 opts.autopilot, " (one link)" if links.shared else "")
        gc.collect()
        gc.freeze()  # the start-up heap out of every later collection: beams switch at slot times, not after a GC pause
        _serve(core, links, logfile, clock, stop, counters, on_event)
    finally:
        if links is not None:
            links.close()
        if logfile is not None:
            logfile.close(core)
            counters["log_file"] = str(logfile.path)
        if restore:
            restore()
        if received:
            counters["signal"] = received[0]
        counters.update(core.stats)
    return counters


def _serve(core: PayloadCore, links: _Links, logfile, clock, stop: threading.Event, counters: dict, on_event) -> None:
    def deliver(out) -> None:
        for msg in out.send:
            links.gcs.send(msg)
        for msg in out.to_autopilot:
            links.autopilot.send(msg)
        if on_event is not None:
            for ev in out.events:
                on_event(ev)

    while not stop.is_set():
        now = clock()
        deliver(core.tick(now))
        if logfile is not None:
            logfile.flush(core, now)
        links.reconnect(now)
        deadline = core.deadline
        wait = MAX_WAIT_S if deadline is None else min(max(deadline - clock(), 0.0), MAX_WAIT_S)
        for link in links.wait(wait):
            _chunks, msgs = link.read()
            for msg in msgs:
                side = links.side(link, msg, core.autopilot)
                counters[f"{side}_messages"] += 1
                deliver(core.receive(msg, clock(), side))


def _install_stop_signals(stop: threading.Event, received: list):
    def on_signal(signum, _frame):
        stop.set()
        received.append(signum)

    old = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}

    def restore():
        for sig, handler in old.items():
            signal.signal(sig, handler)

    return restore
