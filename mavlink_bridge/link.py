"""Links to vehicles and the ground-station loop: the only module with sockets and a clock.

Connection strings follow pymavlink: ``udpin:HOST:PORT`` (listen; answer whoever sent
last -- nothing can be sent before the vehicle's first datagram), ``udpout:HOST:PORT``
(send to a fixed address), ``udp:`` (= udpin), ``tcp:HOST:PORT`` (connect), a bare
``HOST:PORT`` (= udpin); ``udpin://HOST:PORT`` URL style is accepted too.

:class:`GroundStation` (source 255/190) serves several vehicles concurrently in one
``select`` loop: each link runs a queue of operations (sans-IO machines from
:mod:`.mission_protocol`, :mod:`.beam_table`, :mod:`.command`), one at a time, stopping
at the first failure.  It sends a GCS HEARTBEAT per link every second, can write a
``.tlog`` (8-byte big-endian UNIX microseconds + raw frame, pymavlink's format), and
repeats an operation that timed out or was cancelled while the vehicle is known to be alive
(it answered this operation, or anything valid was heard from it on this link -- unless it
signs its traffic and we have no key) up to ``attempts`` times in all.  An operation whose
vehicle was never heard fails after the spec's budget, (retries + 1) x 1.5 s, with no
repeat, and the error says what the link saw (nothing at all, rejected signatures, a
vehicle that signs while we do not).

Each :class:`VehicleLink` measures its round trip (``link.rtt``, an
:class:`~mavlink_bridge.transfer_results.RttEstimator`; ``None`` = the spec's fixed timers
always): the station binds it to every operation it starts that can use it (``bind_rtt``),
so the operations' waits follow the link once it has been measured -- see
:mod:`.transfer_client` and :mod:`.command`.  It lives as long as the link, across runs.
"""

from __future__ import annotations

import dataclasses
import errno
import select
import ipaddress
import socket
import struct
import time
from dataclasses import dataclass, field
from typing import Callable

from planner.errors import A2GError

from . import dialect
from .mission_protocol import GCS_COMPID, GCS_SYSID, Outcome, Result
from .transfer_results import RttEstimator

__all__ = ["LinkError", "Endpoint", "parse_connection", "VehicleLink", "JobResult", "GroundStation"]

RETRYABLE = frozenset({Result.TIMEOUT, Result.CANCELLED, Result.PROTOCOL_ERROR})
MAX_DATAGRAM = 65535


class LinkError(A2GError):
    """A connection string is malformed or a socket cannot be opened."""


@dataclass(frozen=True)
class Endpoint:
    kind: str  # udpin | udpout | tcp
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_connection(text: str) -> Endpoint:
    """Parse a pymavlink-style connection string (see the module docstring)."""
    s = str(text).strip()
    allowed = "udpin:HOST:PORT, udpout:HOST:PORT, udp:HOST:PORT or tcp:HOST:PORT"
    kind = "udpin"
    if ":" in s:
        head, rest = s.split(":", 1)
        if head.lower() in ("udpin", "udpout", "udp", "tcp"):
            kind = {"udp": "udpin"}.get(head.lower(), head.lower())
            s = rest[2:] if rest.startswith("//") else rest
    if s.count(":") != 1:
        raise LinkError(f"connection {text!r}: expected {allowed}")
    host, port_s = s.rsplit(":", 1)
    try:
        port = int(port_s)
    except ValueError:
        raise LinkError(f"connection {text!r}: port {port_s!r} is not a number; expected {allowed}") from None
    if not 0 <= port <= 65535 or (port == 0 and kind != "udpin"):
        raise LinkError(f"connection {text!r}: port {port} out of range")
    host = host or ("0.0.0.0" if kind == "udpin" else "127.0.0.1")
    return Endpoint(kind, host, port)


class _Udp:
    stream = False

    def __init__(self, ep: Endpoint):
        self.ep = ep
        try:
            self.addr = socket.getaddrinfo(ep.host, ep.port, type=socket.SOCK_DGRAM)[0][4]
            fam = socket.AF_INET6 if ":" in self.addr[0] else socket.AF_INET
            self.sock = socket.socket(fam, socket.SOCK_DGRAM)
            self.sock.setblocking(False)
            if ep.kind == "udpin":
                self.sock.bind(self.addr)
                self.peer = None
            else:
                # a loopback peer gets a loopback-only socket: nothing off this machine can reach it
                loop = ipaddress.ip_address(self.addr[0].split("%")[0]).is_loopback
                any_addr = "::" if fam == socket.AF_INET6 else "0.0.0.0"
                local = ("::1" if fam == socket.AF_INET6 else "127.0.0.1") if loop else any_addr
                self.sock.bind((local, 0))
                self.peer = self.addr
        except OSError as e:
            raise LinkError(f"{ep}: cannot open ({e.strerror or e})") from None

    @property
    def ready(self) -> bool:
        return self.peer is not None

    @property
    def local_port(self) -> int:
        return self.sock.getsockname()[1]

    def fileno(self):
        return self.sock.fileno()

    def send(self, data: bytes) -> bool:
        if self.peer is None:
            return False
        try:
            self.sock.sendto(data, self.peer)
            return True
        except OSError:  # ICMP unreachable from an earlier datagram, buffer full: the protocol retries
            return False

    def recv_all(self) -> list[bytes]:
        out = []
        while True:
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:  # e.g. ECONNREFUSED reported for an earlier send
                return out
            if self.ep.kind == "udpin":
                self.peer = addr
            out.append(data)

    def close(self):
        self.sock.close()


class _Tcp:
    stream = True

    def __init__(self, ep: Endpoint, connect_timeout_s: float = 3.0):
        self.ep = ep
        end = time.monotonic() + connect_timeout_s
        while True:  # a vehicle that is still starting refuses for a moment: keep trying until the timeout
            try:
                self.sock = socket.create_connection((ep.host, ep.port), timeout=max(0.1, end - time.monotonic()))
                self.sock.setblocking(False)
                break
            except ConnectionRefusedError as e:
                if time.monotonic() >= end:
                    raise LinkError(f"{ep}: cannot connect ({e.strerror or e})") from None
                time.sleep(0.05)
            except OSError as e:
                raise LinkError(f"{ep}: cannot connect ({e.strerror or e})") from None
        self.closed = False

    ready = True
    local_port = 0

    def fileno(self):
        return self.sock.fileno()

    def send(self, data: bytes) -> bool:
        if self.closed:
            return False
        try:
            self.sock.sendall(data)
            return True
        except OSError:
            self.closed = True
            return False

    def recv_all(self) -> list[bytes]:
        out = []
        while not self.closed:
            try:
                data = self.sock.recv(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self.closed = True
                break
            if not data:
                self.closed = True
                break
            out.append(data)
        return out

    def close(self):
        self.sock.close()


class VehicleLink:
    """One vehicle: its transport, a MAVLink 2 codec (GCS source ids, optional signing), stats."""

    def __init__(self, name: str, connection: str, target_sysid: int, target_compid: int = 1, *,
                 source=(GCS_SYSID, GCS_COMPID), signing=None, connect_timeout_s: float = 3.0):
        self.name = name
        self.endpoint = parse_connection(connection)
        self.target = (int(target_sysid), int(target_compid))
        self.codec = dialect.codec(source[0], source[1], signing=signing, signing_clock=time.time)
        self.transport = (_Tcp(self.endpoint, connect_timeout_s) if self.endpoint.kind == "tcp"
                          else _Udp(self.endpoint))
        self.signing = signing
        self.stats = {"sent": 0, "received": 0, "bad": 0, "rejected_signature": 0, "other_source": 0}
        self.rtt: RttEstimator | None = RttEstimator()  # None: the spec's fixed timers for every operation
        self.heard_target = False  # any valid message from the target system/component so far
        self.target_signs = False  # the target's frames carry signatures

    def __repr__(self) -> str:
        return f"VehicleLink({self.name!r}, {self.endpoint}, target={self.target})"

    @property
    def label(self) -> str:
        return f"{self.name} (sysid {self.target[0]})"

    @property
    def ready(self) -> bool:
        return self.transport.ready

    @property
    def closed(self) -> bool:
        """A TCP connection the peer closed (or that failed); UDP links never close."""
        return bool(getattr(self.transport, "closed", False))

    def fileno(self):
        return self.transport.fileno()

    def encode(self, msg) -> bytes:
        return dialect.pack(self.codec, msg)

    def send(self, msg) -> bytes | None:
        data = self.encode(msg)
        if self.transport.send(data):
            self.stats["sent"] += 1
            return data
        return None

    def read(self) -> tuple[list[bytes], list]:
        """(raw chunks, decoded messages) available now, without blocking."""
        chunks = self.transport.recv_all()
        msgs = []
        for data in chunks:
            if self.transport.stream:
                got = self.codec.parse_buffer(data) or []
            else:
                got = dialect.parse(self.codec, data)
            for m in got:
                if dialect.is_bad(m):
                    self.stats["bad"] += 1
                    if "signature" in str(getattr(m, "reason", "")):
                        self.stats["rejected_signature"] += 1
                    continue
                self.stats["received"] += 1
                if (m.get_srcSystem(), m.get_srcComponent()) == self.target:
                    self.heard_target = True
                    hdr = getattr(m, "_header", None)
                    if hdr is not None and getattr(hdr, "incompat_flags", 0) & 0x01:
                        self.target_signs = True
                msgs.append(m)
        return chunks, msgs

    def diagnosis(self) -> str:
        """Why a silent vehicle may be silent, from what the link saw (empty if nothing to say)."""
        if self.stats["rejected_signature"]:
            return (f"{self.stats['rejected_signature']} frame(s) from the vehicle were rejected as unsigned or "
                    "wrongly signed: check the signing key on both sides")
        if self.target_signs and self.signing is None:
            return "the vehicle signs its messages, so it probably ignores unsigned ones: give the signing key"
        if not self.heard_target:
            return f"nothing at all was received from sysid {self.target[0]} on {self.endpoint}"
        return ""

    def close(self) -> None:
        self.transport.close()
        dialect.release(self.codec)  # saves the signing state file, if any


@dataclass
class JobResult:
    """One operation's outcome, how many attempts it took and how long (s)."""

    outcome: Outcome
    attempts: int
    elapsed_s: float


@dataclass
class _LinkState:
    link: VehicleLink
    queue: list
    op: object = None
    factory: Callable | None = None
    attempt: int = 0
    started_at: float = 0.0
    waiting_since: float | None = None
    results: list = field(default_factory=list)
    next_heartbeat: float = 0.0


class GroundStation:
    """A GCS (255/190 by default) driving operations on several vehicles at once."""

    def __init__(self, links, *, clock: Callable[[], float] = time.monotonic, wall: Callable[[], float] = time.time,
                 tlog=None, heartbeat_s: float = 1.0):
        self.links = {l.name: l for l in links}
        self.clock = clock
        self.wall = wall
        self.heartbeat_s = heartbeat_s
        self._tlog = open(tlog, "ab") if isinstance(tlog, (str, bytes)) or hasattr(tlog, "__fspath__") else tlog
        self._owns_tlog = self._tlog is not None and self._tlog is not tlog
        self._m = dialect.load()
        self._next_hb = {name: 0.0 for name in self.links}
        self._on_result = None

    # --- context --------------------------------------------------------------------------------
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        for l in self.links.values():
            l.close()
        if self._owns_tlog:
            self._tlog.close()

    # --- low level --------------------------------------------------------------------------------
    def _log(self, data: bytes) -> None:
        if self._tlog is not None:
            self._tlog.write(struct.pack(">Q", int(self.wall() * 1e6)) + data)

    def send(self, name: str, msg) -> bool:
        data = self.links[name].send(msg)
        if data is not None:
            self._log(data)
        return data is not None

    def _heartbeats(self, now: float) -> None:
        for name, link in self.links.items():
            if now >= self._next_hb[name] and link.ready:
                self._next_hb[name] = now + self.heartbeat_s
                self.send(name, self._m.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))  # GCS, INVALID autopilot, ACTIVE

    def _wait(self, timeout: float) -> list[VehicleLink]:
        fds = list(self.links.values())
        try:
            r, _, _ = select.select(fds, [], [], max(0.0, timeout))
        except InterruptedError:  # pragma: no cover
            return []
        except OSError as e:  # pragma: no cover - closed socket
            if e.errno == errno.EBADF:
                return []
            raise
        return r

    def _read(self, link: VehicleLink, on_message) -> list:
        chunks, msgs = link.read()
        for c in chunks:
            self._log(c)
        out = []
        for m in msgs:
            if (m.get_srcSystem(), m.get_srcComponent()) != link.target:
                link.stats["other_source"] += 1
            if on_message is not None:
                on_message(link.name, m)
            out.append(m)
        return out

    def pump(self, duration_s: float, on_message=None, until: Callable[[], bool] | None = None) -> None:
        """Receive (and heartbeat) for up to ``duration_s`` or until ``until()`` is true."""
        end = self.clock() + duration_s
        while True:
            now = self.clock()
            self._heartbeats(now)
            if now >= end or (until is not None and until()):
                return
            for link in self._wait(min(0.05, end - now)):
                self._read(link, on_message)

    # --- operations -------------------------------------------------------------------------------
    def run(self, jobs: dict, *, progress=None, on_message=None, on_result=None, attempts: int = 3,
            deadline_s: float | None = None) -> dict[str, list[JobResult]]:
        """Run each link's queue of operation factories concurrently.

        ``jobs``: {link name: [factory, ...]}; a factory takes no arguments and returns a fresh
        operation (so a failed one can be repeated).  ``progress(name, Progress)`` per item;
        ``on_result(name, JobResult)`` when an operation ends; ``on_message(name, msg)`` for
        every message received (telemetry included).
        Returns {link name: [JobResult, ...]} -- a queue stops at its first failure, so the
        last result of a list tells whether all of it succeeded.
        """
        t0 = self.clock()
        self._on_result = on_result
        states = {name: _LinkState(self.links[name], list(fs)) for name, fs in jobs.items()}
        for st in states.values():
            self._next(st, t0)

        def handle(st: _LinkState, out, now):
            for m in out.send:
                self.send(st.link.name, m)
            if progress is not None:
                for p in out.progress:
                    progress(st.link.name, p)
            if out.done is not None:
                self._finished(st, out.done, now, attempts)

        while any(st.op is not None for st in states.values()):
            now = self.clock()
            if deadline_s is not None and now - t0 > deadline_s:
                for st in states.values():
                    if st.op is not None:
                        self._record(st, Outcome(st.op.label, Result.TIMEOUT, "overall deadline",
                                                 f"{deadline_s:g} s passed", heard=st.op.heard,
                                                 target=st.link.target), now)
                        st.op = None
                break
            self._heartbeats(now)
            for st in states.values():
                if st.op is not None and st.waiting_since is not None:
                    self._maybe_start(st, now, handle)
            deadlines = [st.op.deadline for st in states.values() if st.op is not None and st.op.deadline is not None]
            wait = min([0.05] + [d - now for d in deadlines])
            readable = self._wait(wait)
            now = self.clock()
            for link in readable:
                st = states.get(link.name)
                for m in self._read(link, on_message):
                    if st is not None and st.op is not None and st.waiting_since is None:
                        handle(st, st.op.receive(m, now), now)
            for st in states.values():
                if st.op is not None and st.waiting_since is None:
                    now = self.clock()  # fresh for each op: a streamer computes its setpoint for this instant
                    handle(st, st.op.tick(now), now)
        return {name: st.results for name, st in states.items()}

    def _record(self, st: _LinkState, outcome: Outcome, now: float) -> None:
        res = JobResult(outcome, st.attempt, now - st.started_at)
        st.results.append(res)
        if self._on_result is not None:
            self._on_result(st.link.name, res)

    def _next(self, st: _LinkState, now: float) -> None:
        st.op = None
        if not st.queue:
            return
        st.factory = st.queue.pop(0)
        st.op = self._bound(st.factory(), st.link)
        st.attempt = 1
        st.started_at = now
        st.waiting_since = now

    @staticmethod
    def _bound(op, link: VehicleLink):
        """``op`` timed by ``link``'s round-trip estimator, if both have one."""
        bind = getattr(op, "bind_rtt", None)
        if bind is not None and link.rtt is not None:
            bind(link.rtt)
        return op

    def _maybe_start(self, st: _LinkState, now: float, handle) -> None:
        if st.link.ready:
            st.waiting_since = None
            handle(st, st.op.start(now), now)
            return
        budget = st.op.timeouts.budget_s()
        if now - st.waiting_since > budget:
            outcome = Outcome(st.op.label, Result.TIMEOUT, f"waiting for the vehicle's first datagram on {st.link.endpoint}",
                              f"nothing received in {budget:g} s", target=st.link.target)
            self._record(st, outcome, now)
            st.op = None
            st.queue.clear()

    def _finished(self, st: _LinkState, outcome: Outcome, now: float, attempts: int) -> None:
        link = st.link
        alive = outcome.heard or (link.heard_target and not (link.target_signs and link.signing is None))
        if not outcome.ok and outcome.result in RETRYABLE and alive and st.attempt < attempts:
            st.attempt += 1
            st.op = self._bound(st.factory(), link)
            st.waiting_since = now
            return
        if outcome.result is Result.TIMEOUT and not outcome.heard:
            why = link.diagnosis()
            if why:
                outcome = dataclasses.replace(outcome, detail=f"{outcome.detail}; {why}" if outcome.detail else why)
        self._record(st, outcome, now)
        if outcome.ok:
            self._next(st, now)
        else:
            st.op = None
            st.queue.clear()
