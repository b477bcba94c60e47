"""The vehicle's I/O loop: one socket (a pymavlink connection string), the clocks, signing.

This is the only part of the vehicle that touches a socket or reads a clock.  It
decodes every datagram with the bridge's codec (:mod:`mavlink_bridge.dialect`: MAVLink 2,
robust parsing, optional signing), hands the messages to :class:`sim.vehicle.Vehicle`,
and sends what it returns.  Garbage, unknown messages, bad signatures and send errors
are counted and logged (rate-limited) and never stop the loop.

**Peers** (``udpin``/``udp``, a listening socket): the vehicle answers a bounded set of
recent peers (:class:`PeerSet`: at most :data:`MAX_PEERS`, each dropped after
:data:`PEER_IDLE_S` of wall time without a datagram from it).  A sender becomes a peer with
a datagram holding at least one good frame -- on a signed link, a frame whose signature
checked out (``get_signed()``; an unsigned HEARTBEAT, which the signing policy lets through,
does not count).  When the set is full a newcomer is not admitted: a live peer is never
displaced.  Heartbeats and telemetry go to the live peers; the replies to a datagram go to
its sender (peer or not).  ``udpout``/``tcp``/``tcpin`` have one fixed peer and are unchanged.

**Stopping**: SIGTERM/SIGINT (main thread) set the stop event, checked between datagrams;
should the loop not have returned :data:`STOP_GRACE_S` later (a blocking call, such as
pymavlink's TCP reconnect), the process exits at once with 128 + the signal number.

Clocks: the wall clock is ``time.monotonic()`` (system-wide on Linux, so processes
started with the same ``clock_epoch`` share one simulated clock); simulated time is
``(monotonic - clock_epoch) * speedup`` seconds since "boot".
"""

from __future__ import annotations

import logging
import os
import select
import signal
import threading
import time
from dataclasses import dataclass

__all__ = ["SimClock", "EndpointOptions", "PeerSet", "run_endpoint", "open_transport", "MAX_PEERS", "PEER_IDLE_S",
           "STOP_GRACE_S"]

log = logging.getLogger(__name__)

MAX_DATAGRAMS_PER_PASS = 256  # bounded reading so telemetry stays on time under a flood
MAX_WAIT_S = 0.05
MAX_PEERS = 8  # udpin: peers answered at once
PEER_IDLE_S = 10.0  # udpin: a peer silent this long (wall time) is dropped
STOP_GRACE_S = 0.5  # after SIGTERM/SIGINT: then exit without waiting for the loop
UDP_MAX_DATAGRAM = 65535


@dataclass(frozen=True)
class SimClock:
    """Simulated time = (monotonic wall time - epoch) * speedup."""

    speedup: float = 1.0
    epoch: float = 0.0

    def sim(self, wall: float) -> float:
        return (wall - self.epoch) * self.speedup

    def wall(self, sim: float) -> float:
        return self.epoch + sim / self.speedup


@dataclass(frozen=True)
class EndpointOptions:
    connect: str
    speedup: float = 1.0
    clock_epoch: float | None = None  # monotonic seconds; None = now
    signing_key: bytes | None = None
    signing_state: str | None = None  # signing state file (mavlink_bridge.signing_state); None = memory only
    max_peers: int = MAX_PEERS  # udpin only
    peer_idle_s: float = PEER_IDLE_S  # udpin only


class PeerSet:
    """The recent peers of a listening UDP socket (sans-IO; ``now`` is wall time in seconds).

    ``heard(addr, now)`` after a datagram from ``addr`` that counts (module docstring):
    True if ``addr`` is a peer now (refreshed or admitted), False if the set was full.
    ``live(now)``: the peers heard within ``idle_s``, oldest admission first.
    """

    def __init__(self, max_peers: int = MAX_PEERS, idle_s: float = PEER_IDLE_S):
        if max_peers < 1 or not idle_s > 0:
            raise ValueError(f"PeerSet: got max_peers={max_peers}, idle_s={idle_s}; allowed: >= 1, > 0")
        self.max_peers, self.idle_s = int(max_peers), float(idle_s)
        self._last: dict = {}  # address -> wall time last heard
        self.admitted = self.refused = self.expired = self.most = 0

    def __len__(self) -> int:
        return len(self._last)

    def __contains__(self, addr) -> bool:
        return addr in self._last

    def expire(self, now: float) -> None:
        for addr in [a for a, t in self._last.items() if now - t > self.idle_s]:
            del self._last[addr]
            self.expired += 1

    def heard(self, addr, now: float) -> bool:
        self.expire(now)
        if addr in self._last:
            self._last[addr] = max(self._last[addr], now)
            return True
        if len(self._last) >= self.max_peers:
            self.refused += 1
            return False
        self._last[addr] = now
        self.admitted += 1
        self.most = max(self.most, len(self._last))
        return True

    def live(self, now: float) -> list:
        self.expire(now)
        return list(self._last)


def open_transport(connect: str, sysid: int, compid: int):
    """A pymavlink connection used only as a byte transport (udpin/udpout/udp/tcp/tcpin strings)."""
    import os

    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(connect, source_system=sysid, source_component=compid, dialect="common",
                                      autoreconnect=True)
    _bind_loopback_if_local(conn)
    return conn


def _bind_loopback_if_local(conn) -> None:
    """udpout to a loopback address: bind the (otherwise auto-bound 0.0.0.0) socket to 127.0.0.1,
    so nothing off this machine can send to the vehicle."""
    import ipaddress
    import socket

    dest = getattr(conn, "destination_addr", None)
    port = getattr(conn, "port", None)
    if getattr(conn, "udp_server", True) or dest is None or port is None or port.family != socket.AF_INET:
        return
    try:
        if ipaddress.ip_address(socket.gethostbyname(dest[0])).is_loopback and port.getsockname()[1] == 0:
            port.bind(("127.0.0.1", 0))
    except (OSError, ValueError):
        pass


def _is_stream(conn) -> bool:
    return type(conn).__name__ in ("mavtcp", "mavtcpin", "mavserial")


def run_endpoint(vehicle, opts: EndpointOptions, stop: threading.Event | None = None, ready=None) -> dict:
    """Serve ``vehicle`` on ``opts.connect`` until ``stop`` is set (or SIGTERM/SIGINT in the main thread).

    Returns the counters (datagrams, messages, bad, send errors, peers; ``signal``: the signal
    that stopped it, if one did).  ``ready(conn)`` is called once the socket is open.  The
    vehicle's stream limits follow ``opts.speedup`` (:meth:`sim.vehicle.Vehicle.set_speedup`).
    """
    from mavlink_bridge import dialect
    from mavlink_bridge.signing import VEHICLE_ALLOW_UNSIGNED, Signing

    stop = stop or threading.Event()
    received: list = []  # signals that stopped the loop
    restore = _install_stop_signals(stop, received) if threading.current_thread() is threading.main_thread() else None
    cfg = vehicle.cfg
    signing = (Signing(opts.signing_key, 0, VEHICLE_ALLOW_UNSIGNED, state_file=opts.signing_state)
               if opts.signing_key else None)
    mav = dialect.codec(cfg.sysid, cfg.compid, signing, signing_clock=time.time)
    if cfg.speedup != opts.speedup:
        vehicle.set_speedup(opts.speedup)
        cfg = vehicle.cfg
    clock = SimClock(opts.speedup, time.monotonic() if opts.clock_epoch is None else opts.clock_epoch)
    conn = None
    counters = {"datagrams": 0, "messages": 0, "bad": 0, "send_errors": 0, "rejected_signature": 0}
    try:
        conn = open_transport(opts.connect, cfg.sysid, cfg.compid)
        link = _Link(conn, dialect, mav, counters, PeerSet(opts.max_peers, opts.peer_idle_s))
        if ready:
            ready(conn)
        log.info("vehicle sysid %d on %s (speedup %g%s)", cfg.sysid, opts.connect, opts.speedup,
                 ", signing" if signing else "")
        _serve(vehicle, link, clock, stop, signed=signing is not None)
    finally:
        if conn is not None:
            try:
                conn.close()
            except Exception:  # noqa: BLE001
                pass
        dialect.release(mav)  # saves the signing state file, if any
        if restore:
            restore()
        if received:
            counters["signal"] = received[0]
        log.info("vehicle sysid %d stopped: %s", cfg.sysid, counters)
    return counters


def _serve(vehicle, link, clock: SimClock, stop: threading.Event, signed: bool) -> None:
    """The loop: tick (heartbeats first), wait for a datagram or the next event, read a bounded batch."""
    last_warn = 0.0
    counters = link.counters
    while not stop.is_set():
        wall = time.monotonic()
        link.broadcast(vehicle.tick(clock.sim(wall), wall), wall)
        wall = time.monotonic()
        wake = min(clock.wall(vehicle.next_sim_event()), vehicle.next_wall_event())
        if not link.wait(min(max(wake - wall, 0.0), MAX_WAIT_S)):
            continue
        for _ in range(MAX_DATAGRAMS_PER_PASS):
            if stop.is_set():
                return
            data, addr = link.recv()
            if not data:
                break
            counters["datagrams"] += 1
            wall = time.monotonic()
            sim = clock.sim(wall)
            good = []
            for msg in link.parse(data):
                if link.dialect.is_bad(msg):
                    counters["bad"] += 1
                    if "signature" in str(getattr(msg, "reason", "")).lower():
                        counters["rejected_signature"] += 1
                    if wall - last_warn > 5.0:
                        last_warn = wall
                        log.warning("dropped bad data (%d so far): %s", counters["bad"],
                                    getattr(msg, "reason", msg.get_type()))
                    continue
                good.append(msg)
            if not good:
                continue
            if addr is not None and (not signed or any(_signed(m) for m in good)):
                link.peers.heard(addr, wall)
            if not vehicle.behind:  # catching up is tick's job: one bounded chunk per pass, not one per datagram
                link.broadcast(vehicle.advance(sim, wall), wall)  # what fell due goes to the peers, not the sender
            for msg in good:
                counters["messages"] += 1
                link.reply(vehicle.receive(msg, vehicle.sim_now, wall), addr)


def _signed(msg) -> bool:
    get = getattr(msg, "get_signed", None)
    return bool(get()) if get is not None else False


class _Link:
    """The transport as the loop uses it: wait, recv (with the sender's address), broadcast, reply.

    A listening UDP socket (``udpin``/``udp``) is read and written directly (pymavlink's
    ``mavudp`` would answer every address that ever sent a datagram, forever); the others go
    through pymavlink's ``recv``/``write`` (one peer).
    """

    def __init__(self, conn, dialect, mav, counters: dict, peers: PeerSet):
        self.conn, self.dialect, self.mav, self.counters, self.peers = conn, dialect, mav, counters, peers
        self.server = type(conn).__name__ == "mavudp" and bool(getattr(conn, "udp_server", False))
        self.stream = _is_stream(conn)
        if self.server:
            counters.update(peers=0, peers_most=0, peers_refused=0, peers_expired=0)

    def wait(self, timeout: float) -> bool:
        port = getattr(self.conn, "port", None)
        if port is not None and getattr(port, "fileno", None) is not None:
            try:
                readable, _, _ = select.select([port], [], [], timeout)
                return bool(readable)
            except (OSError, ValueError):
                pass
        time.sleep(timeout)
        return True

    def recv(self):
        """(bytes, sender address or None); (b"", None) when nothing is waiting."""
        try:
            if self.server:
                return self.conn.port.recvfrom(UDP_MAX_DATAGRAM)
            return self.conn.recv() or b"", None
        except (BlockingIOError, InterruptedError):
            return b"", None
        except OSError as e:
            log.debug("recv failed: %s", e)
            return b"", None

    def parse(self, data) -> list:
        if not self.stream:
            return self.dialect.parse(self.mav, data)
        try:
            return self.mav.parse_buffer(bytes(data)) or []
        except Exception as e:  # noqa: BLE001
            return [self.dialect.load().MAVLink_bad_data(bytes(data), f"parser error: {e}")]

    def broadcast(self, msgs, now: float) -> None:
        """To every live peer (udpin) or the one peer."""
        if msgs:
            self._send(msgs, self.peers.live(now) if self.server else None)
        if self.server:
            p = self.peers
            self.counters.update(peers=len(p), peers_most=p.most, peers_refused=p.refused, peers_expired=p.expired)

    def reply(self, msgs, addr) -> None:
        """To the sender of the datagram being answered."""
        if msgs:
            self._send(msgs, [addr] if self.server and addr is not None else None)

    def _send(self, msgs, dests) -> None:
        for msg in msgs:
            try:
                buf = self.dialect.pack(self.mav, msg)
            except Exception:  # noqa: BLE001
                self.counters["send_errors"] += 1
                log.exception("cannot pack %s", msg.get_type())
                continue
            for dest in (dests if dests is not None else (None,)):
                try:
                    if dest is None:
                        self.conn.write(buf)
                    else:
                        self.conn.port.sendto(buf, dest)
                except OSError as e:  # peer not there yet (ICMP refused), buffer full: try again next time
                    self.counters["send_errors"] += 1
                    log.debug("send %s failed: %s", msg.get_type(), e)


def _install_stop_signals(stop: threading.Event, received: list):
    """SIGTERM/SIGINT set ``stop``, are appended to ``received`` and arm a :data:`STOP_GRACE_S` watchdog;
    returns the restorer."""
    timers: list = []

    def on_signal(signum, _frame):
        stop.set()
        received.append(signum)
        if not timers:
            t = threading.Timer(STOP_GRACE_S, _force_exit, args=(signum,))
            t.daemon = True
            timers.append(t)
            t.start()

    old = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}

    def restore():
        for t in timers:
            t.cancel()
        for sig, handler in old.items():
            signal.signal(sig, handler)

    return restore


def _force_exit(signum: int) -> None:  # pragma: no cover - only when the loop is stuck
    os.write(2, f"vehicle: loop did not stop within {STOP_GRACE_S:g} s of signal {signum}; exiting\n".encode())
    os._exit(128 + signum)
