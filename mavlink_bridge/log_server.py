"""Vehicle side of the MAVLink log protocol: :class:`LogServer`, sans-IO.

The protocol (messages, rules) is described in :mod:`mavlink_bridge.log_protocol`; the
shared constants and types are :mod:`mavlink_bridge.log_types`.  The server is one of the
vehicle's long-lived machines (:class:`mavlink_bridge.vehicle_side.VehicleProtocols`,
next to the mission and table servers); its GCS peers are in :mod:`mavlink_bridge.log_client`.

Vehicle side -- :class:`LogServer` (long-lived, like the mission and table servers)::

    srv = LogServer(sysid, compid, provider)      # provider() -> [(log_id, time_utc_s, data_bytes), ...]
    out = srv.receive(msg, now)   # out.handled for LOG_* messages addressed to it
    out = srv.tick(now)           # continues a stream; srv.deadline: when it next has work (None: idle)

The provider is called once per session (at LOG_REQUEST_LIST, or at the first
LOG_REQUEST_DATA when there is no snapshot): offsets stay consistent while the vehicle's
recorder keeps growing; LOG_REQUEST_END (or ``idle_s`` without log traffic) drops the
snapshot.  Rate limit: at most ``burst`` messages (32) per ``interval_s`` (10 ms), i.e.
<= 3,200 LOG_DATA/s ~ 290 kB/s of log, so one request cannot flood the link or starve
telemetry; the rest follows on later ticks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from . import dialect
from .log_types import LAST_LOG, LOG_DATA_BYTES, TO_END
from .mission_protocol import NOTHING, Output

__all__ = ["LogServer"]

_LOG_REQUESTS = frozenset({"LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_REQUEST_END", "LOG_ERASE"})


def _addressed_to(msg, sysid: int, compid: int) -> bool:
    return getattr(msg, "target_system", 0) in (0, sysid) and getattr(msg, "target_component", 0) in (0, compid)


@dataclass
class _Stream:
    """One LOG_REQUEST_DATA being answered: bytes [ofs, end) of ``data``."""

    log_id: int
    data: bytes
    ofs: int
    end: int


class LogServer:
    """Vehicle side of the log protocol (see the module doc).

    ``provider() -> iterable of (log_id, time_utc_s, data_bytes)``: the logs now (ids
    1..65535, unique).  ``burst`` / ``interval_s``: rate limit (messages per tick, minimum
    time between ticks that send).  ``idle_s``: a snapshot unused this long is taken
    again at the next request.  ``erase()``: called on LOG_ERASE (None: LOG_ERASE ignored).
    ``now`` is any monotonic clock (the emulated vehicle passes its wall clock).
    """

    def __init__(self, sysid: int, compid: int = 1, provider: Callable = lambda: (), *, burst: int = 32,
                 interval_s: float = 0.01, idle_s: float = 60.0, erase: Callable | None = None):
        if int(burst) < 1 or not float(interval_s) >= 0.0:
            raise ValueError(f"burst {burst!r} / interval_s {interval_s!r}: allowed burst >= 1, interval_s >= 0")
        self.sysid, self.compid = int(sysid), int(compid)
        self.provider = provider
        self.burst, self.interval_s, self.idle_s = int(burst), float(interval_s), float(idle_s)
        self.erase = erase
        self._logs: dict[int, tuple[int, bytes]] | None = None  # snapshot: id -> (time_utc_s, data)
        self._last_use = -math.inf
        self._queue: list = []  # prebuilt replies (LOG_ENTRY, empty LOG_DATA) before the stream
        self._stream: _Stream | None = None
        self._next_send = -math.inf
        self.stats = {"lists": 0, "requests": 0, "log_data": 0, "ends": 0}
        self._m = dialect.load()

    # --- state -----------------------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        """Replies are waiting to be sent."""
        return bool(self._queue) or self._stream is not None

    @property
    def deadline(self) -> float | None:
        """When :meth:`tick` next has messages to send (None: nothing pending)."""
        return self._next_send if self.busy else None

    # --- entry points ----------------------------------------------------------------------------
    def receive(self, msg, now: float) -> Output:
        t = msg.get_type()
        if t not in _LOG_REQUESTS or not _addressed_to(msg, self.sysid, self.compid):
            return NOTHING
        getattr(self, "_on_" + t.lower())(msg, now)
        return Output(send=self._pump(now), handled=True)

    def tick(self, now: float) -> Output:
        sent = self._pump(now)
        return Output(send=sent) if sent else NOTHING

    # --- handlers --------------------------------------------------------------------------------
    def _on_log_request_list(self, msg, now) -> None:
        self.stats["lists"] += 1
        logs = self._snapshot(now, fresh=True)
        self._stream = None
        self._queue = [e for e in self._queue if e.get_type() != "LOG_ENTRY"]
        if not logs:
            self._queue.append(self._m.MAVLink_log_entry_message(0, 0, 0, 0, 0))
            return
        start, end = int(msg.start), int(msg.end)
        last = max(logs)
        for log_id in sorted(logs):
            if start <= log_id <= (last if end == LAST_LOG else end):
                t_utc, data = logs[log_id]
                self._queue.append(self._m.MAVLink_log_entry_message(log_id, len(logs), last, t_utc, len(data)))

    def _on_log_request_data(self, msg, now) -> None:
        self.stats["requests"] += 1
        logs = self._snapshot(now, fresh=False)
        log_id, ofs, count = int(msg.id), int(msg.ofs), int(msg.count)
        data = logs[log_id][1] if log_id in logs else b""
        end = len(data) if count == TO_END else min(len(data), ofs + count)
        if ofs >= end:  # past the end, an empty request or an unknown id: one empty piece
            self._stream = None
            self._queue.append(self._m.MAVLink_log_data_message(log_id, ofs, 0, bytes(LOG_DATA_BYTES)))
            return
        self._stream = _Stream(log_id, data, ofs, end)  # replaces the request being streamed

    def _on_log_request_end(self, msg, now) -> None:
        self.stats["ends"] += 1
        self._drop()

    def _on_log_erase(self, msg, now) -> None:
        if self.erase is not None:
            self.erase()
            self._drop()

    # --- internals -------------------------------------------------------------------------------
    def _drop(self) -> None:
        self._logs, self._stream, self._queue = None, None, []

    def _snapshot(self, now: float, fresh: bool) -> dict:
        """The logs of this session, taken from the provider when ``fresh``, absent or idle too long."""
        if fresh or self._logs is None or now - self._last_use > self.idle_s:
            logs = {}
            for log_id, t_utc, data in self.provider():
                log_id = int(log_id)
                if not 1 <= log_id <= 65535 or log_id in logs:
                    raise ValueError(f"log provider: log id {log_id}; allowed: unique ids 1..65535")
                if len(data) > 0xFFFFFFFE:
                    raise ValueError(f"log provider: log {log_id} has {len(data)} bytes; allowed: < 4 GiB")
                logs[log_id] = (min(max(int(t_utc), 0), 0xFFFFFFFF), bytes(data))
            self._logs = logs
        self._last_use = now
        return self._logs

    def _pump(self, now: float) -> tuple:
        """Up to ``burst`` pending replies, if the rate limit allows sending at ``now``."""
        if not self.busy or now < self._next_send:
            return ()
        out = self._queue[: self.burst]
        del self._queue[: self.burst]
        s = self._stream
        while s is not None and len(out) < self.burst:
            piece = s.data[s.ofs: min(s.ofs + LOG_DATA_BYTES, s.end)]
            out.append(self._m.MAVLink_log_data_message(s.log_id, s.ofs, len(piece),
                                                        piece + bytes(LOG_DATA_BYTES - len(piece))))
            s.ofs += len(piece)
            if s.ofs >= s.end:
                self._stream = s = None
        self.stats["log_data"] += sum(m.get_type() == "LOG_DATA" for m in out)
        self._next_send = now + self.interval_s
        return tuple(out)
