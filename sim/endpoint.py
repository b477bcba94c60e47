"""The vehicle's I/O loop: one socket (a pymavlink connection string), the clocks, signing.

This is the only part of the vehicle that touches a socket or reads a clock.  It
decodes every datagram with the bridge's codec (:mod:`mavlink_bridge.dialect`: MAVLink 2,
robust parsing, optional signing), hands the messages to :class:`sim.vehicle.Vehicle`,
and sends what it returns.  Garbage, unknown messages, bad signatures and send errors
are counted and logged (rate-limited) and never stop the loop.

Clocks: the wall clock is ``time.monotonic()`` (system-wide on Linux, so processes
started with the same ``clock_epoch`` share one simulated clock); simulated time is
``(monotonic - clock_epoch) * speedup`` seconds since "boot".
"""

from __future__ import annotations

import logging
import select
import signal
import threading
import time
from dataclasses import dataclass

__all__ = ["SimClock", "EndpointOptions", "run_endpoint", "open_transport"]

log = logging.getLogger(__name__)

MAX_DATAGRAMS_PER_PASS = 256  # bounded reading so telemetry stays on time under a flood
MAX_WAIT_S = 0.05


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

    Returns the counters (datagrams, messages, bad, send errors).  ``ready(conn)`` is called
    once the socket is open.
    """
    from mavlink_bridge import dialect
    from mavlink_bridge.signing import VEHICLE_ALLOW_UNSIGNED, Signing

    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: stop.set())
    cfg = vehicle.cfg
    signing = (Signing(opts.signing_key, 0, VEHICLE_ALLOW_UNSIGNED, state_file=opts.signing_state)
               if opts.signing_key else None)
    mav = dialect.codec(cfg.sysid, cfg.compid, signing, signing_clock=time.time)
    clock = SimClock(opts.speedup, time.monotonic() if opts.clock_epoch is None else opts.clock_epoch)
    conn = open_transport(opts.connect, cfg.sysid, cfg.compid)
    stream = _is_stream(conn)
    counters = {"datagrams": 0, "messages": 0, "bad": 0, "send_errors": 0, "rejected_signature": 0}
    last_warn = 0.0
    if ready:
        ready(conn)
    log.info("vehicle sysid %d on %s (speedup %g%s)", cfg.sysid, opts.connect, opts.speedup,
             ", signing" if signing else "")

    def send(msgs):
        for msg in msgs:
            try:
                conn.write(dialect.pack(mav, msg))
            except OSError as e:  # peer not there yet (ICMP refused), buffer full: try again next time
                counters["send_errors"] += 1
                log.debug("send %s failed: %s", msg.get_type(), e)
            except Exception:  # noqa: BLE001
                counters["send_errors"] += 1
                log.exception("cannot pack %s", msg.get_type())

    try:
        while not stop.is_set():
            wall = time.monotonic()
            send(vehicle.tick(clock.sim(wall), wall))
            wall = time.monotonic()
            wake = min(clock.wall(vehicle.next_sim_event()), vehicle.next_wall_event())
            timeout = min(max(wake - wall, 0.0), MAX_WAIT_S)
            fd = getattr(getattr(conn, "port", None), "fileno", None)
            if fd is not None:
                try:
                    readable, _, _ = select.select([conn.port], [], [], timeout)
                except (OSError, ValueError):
                    readable = [True]
                    time.sleep(timeout)
            else:
                readable = [True]
                time.sleep(timeout)
            if not readable:
                continue
            for _ in range(MAX_DATAGRAMS_PER_PASS):
                try:
                    data = conn.recv()
                except OSError as e:
                    log.debug("recv failed: %s", e)
                    break
                if not data:
                    break
                counters["datagrams"] += 1
                if stream:
                    try:
                        msgs = mav.parse_buffer(bytes(data)) or []
                    except Exception as e:  # noqa: BLE001
                        msgs = [dialect.load().MAVLink_bad_data(bytes(data), f"parser error: {e}")]
                else:
                    msgs = dialect.parse(mav, data)
                wall = time.monotonic()
                sim = clock.sim(wall)
                for msg in msgs:
                    if dialect.is_bad(msg):
                        counters["bad"] += 1
                        if "signature" in str(getattr(msg, "reason", "")).lower():
                            counters["rejected_signature"] += 1
                        if wall - last_warn > 5.0:
                            last_warn = wall
                            log.warning("dropped bad data (%d so far): %s", counters["bad"],
                                        getattr(msg, "reason", msg.get_type()))
                        continue
                    counters["messages"] += 1
                    send(vehicle.receive(msg, sim, wall))
    finally:
        try:
            conn.close()
        except Exception:  # noqa: BLE001
            pass
        dialect.release(mav)  # saves the signing state file, if any
        log.info("vehicle sysid %d stopped: %s", cfg.sysid, counters)
    return counters
