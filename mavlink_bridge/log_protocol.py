"""The MAVLink log protocol (onboard logs), sans-IO, both sides.

Messages (common.xml): LOG_REQUEST_LIST(start, end) -> LOG_ENTRY(id, num_logs,
last_log_num, time_utc, size) per log; LOG_REQUEST_DATA(id, ofs, count) -> LOG_DATA(id,
ofs, count, data[90]) pieces; LOG_REQUEST_END ends the session; LOG_ERASE erases all.
Rules followed (PX4 / ArduPilot behaviour): no logs -> one LOG_ENTRY with id 0,
num_logs 0, last_log_num 0; log ids start at 1; a request streams ceil(count / 90)
LOG_DATA of at most 90 bytes (``count`` = bytes in that piece, the last one may be short),
``count`` 0xFFFFFFFF means "to the end", a request at or past the end is answered with one
LOG_DATA of count 0; a new LOG_REQUEST_DATA replaces the one being streamed.  Replies
carry no target fields: they are simply sent (to whoever the link answers).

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

GCS side -- operations :class:`mavlink_bridge.link.GroundStation` runs (``start`` /
``receive`` / ``tick`` / ``deadline`` / ``done`` / ``outcome``, like
:class:`~mavlink_bridge.command.RequestOp`):

- :class:`LogListOp` -- LOG_REQUEST_LIST until ``num_logs`` entries are in;
  ``outcome.items``: :class:`LogEntry` tuple sorted by id.
- :class:`LogDownloadOp` -- one log, byte-exact: requests it whole, tracks which 90-byte
  chunks arrived, and after ``timeouts.item_s`` without new data (``default_s`` before
  the first answer) re-requests only the missing chunks (runs closer than
  ``merge_gap_chunks`` coalesced), at most ``timeouts.retries`` times without progress;
  ends with LOG_REQUEST_END.  Duplicated or reordered LOG_DATA are harmless.
- :class:`LogFetchOp` -- list, then download the newest (or a given) log: one op, so a
  GroundStation repeat starts a fresh, consistent session.

Every GCS op ends with a :class:`LogOutcome` (an :class:`Outcome` with ``data`` and
``entry``), which ``GroundStation.run`` returns in its ``JobResult``; the op also keeps
``op.data``.  :class:`LogError` maps it to a :class:`LogResult` with a readable message.
"""

from __future__ import annotations

import enum
import math
import zlib
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from planner.errors import A2GError

from . import dialect
from .mission_protocol import NOTHING, Outcome, Output, Progress, Result, Timeouts

__all__ = ["LOG_DATA_BYTES", "TO_END", "LogEntry", "LogOutcome", "LogResult", "LogError", "convert_result",
           "LogServer", "LogListOp", "LogDownloadOp", "LogFetchOp", "missing_runs"]

LOG_DATA_BYTES = 90  # payload of one LOG_DATA
TO_END = 0xFFFFFFFF  # LOG_REQUEST_DATA.count: everything from ofs on
LAST_LOG = 0xFFFF  # LOG_REQUEST_LIST.end: up to the last log
_LOG_REQUESTS = frozenset({"LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_REQUEST_END", "LOG_ERASE"})


# --- values and results --------------------------------------------------------------------------
@dataclass(frozen=True)
class LogEntry:
    """One log on the vehicle: ``log_id`` (>= 1), ``time_utc_s`` (UNIX s, 0 unknown), ``size_bytes``."""

    log_id: int
    time_utc_s: int
    size_bytes: int


@dataclass(frozen=True)
class LogOutcome(Outcome):
    """:class:`Outcome` of a log operation: ``items`` the entries listed, ``entry`` the log
    downloaded, ``data`` its bytes (empty unless downloaded), ``checksum`` their CRC32."""

    entry: LogEntry | None = None
    data: bytes = field(default=b"", repr=False)


class LogResult(enum.Enum):
    SUCCESS = "success"
    TIMEOUT = "no answer from the vehicle"
    NOT_FOUND = "the vehicle has no such log"
    CHANGED = "the log on the vehicle is not the one it listed"
    INVALID_INPUT = "invalid request, nothing was sent"
    FAILED = "failed"


_CONVERT = {Result.SUCCESS: LogResult.SUCCESS, Result.TIMEOUT: LogResult.TIMEOUT, Result.ERROR: LogResult.NOT_FOUND,
            Result.PROTOCOL_ERROR: LogResult.CHANGED, Result.INVALID_INPUT: LogResult.INVALID_INPUT}


def convert_result(result: Result) -> LogResult:
    """Transfer-level :class:`Result` -> :class:`LogResult` (ERROR: no such log; PROTOCOL_ERROR: log changed)."""
    return _CONVERT.get(result, LogResult.FAILED)


class LogError(A2GError):
    """A log operation failed; names the vehicle, the operation, the step and what was seen."""

    def __init__(self, vehicle: str, outcome: Outcome):
        self.vehicle = vehicle
        self.outcome = outcome
        self.result = convert_result(outcome.result)
        text = f"{vehicle}: {outcome.operation} failed at step '{outcome.step}': {self.result.value}"
        super().__init__(text + (f" ({outcome.detail})" if outcome.detail else ""))


# --- pure helpers --------------------------------------------------------------------------------
def n_chunks(size_bytes: int) -> int:
    """Number of 90-byte LOG_DATA pieces of a log of ``size_bytes``."""
    return -(-int(size_bytes) // LOG_DATA_BYTES)


def missing_runs(have: np.ndarray, merge_gap: int = 0) -> np.ndarray:
    """Runs ``[lo, hi)`` of False in ``have`` (chunk flags), as an (R, 2) int array, lowest first.

    Runs separated by at most ``merge_gap`` True chunks are merged: re-fetching a few
    chunks that already arrived costs less than another request round trip.
    """
    miss = ~np.asarray(have, dtype=bool)
    edges = np.diff(np.concatenate(([0], miss.view(np.int8), [0])))
    lo, hi = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    if len(lo) > 1 and merge_gap > 0:
        keep = np.concatenate(([True], lo[1:] - hi[:-1] > merge_gap))  # a run starts a new group
        hi = hi[np.concatenate((keep[1:], [True]))]
        lo = lo[keep]
    return np.stack((lo, hi), axis=-1)


def _addressed_to(msg, sysid: int, compid: int) -> bool:
    return getattr(msg, "target_system", 0) in (0, sysid) and getattr(msg, "target_component", 0) in (0, compid)


def _src(msg) -> tuple:
    return (msg.get_srcSystem(), msg.get_srcComponent())


# --- vehicle side --------------------------------------------------------------------------------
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


# --- GCS side ------------------------------------------------------------------------------------
class _LogOp:
    """Common lifecycle of the GCS log operations (the :class:`~mavlink_bridge.command.RequestOp` contract)."""

    label = "log"
    step = "waiting for the vehicle"

    def __init__(self, target, timeouts: Timeouts):
        self.target = (int(target[0]), int(target[1]))
        self.timeouts = timeouts
        self.deadline: float | None = None
        self.retries = 0
        self.heard = False
        self.outcome: LogOutcome | None = None
        self._started = False
        self._m = dialect.load()

    @property
    def done(self) -> bool:
        return self.outcome is not None

    def _from_target(self, msg, kind: str) -> bool:
        return not self.done and self._started and msg.get_type() == kind and _src(msg) == self.target

    def _finish(self, result: Result, detail: str = "", send=(), step: str | None = None, **extra) -> Output:
        self.deadline = None
        self.outcome = LogOutcome(self.label, result, step or self.step, detail, heard=self.heard, target=self.target,
                                  **extra)
        return Output(send=tuple(send), done=self.outcome, handled=True)


class LogListOp(_LogOp):
    """LOG_REQUEST_LIST (all logs) until ``num_logs`` LOG_ENTRY are in; repeated after
    ``timeouts.default_s`` without a new entry, at most ``timeouts.retries`` times.

    ``outcome.items`` / ``op.entries``: :class:`LogEntry` sorted by id (empty: no logs).
    """

    label = "log list"
    step = "waiting for LOG_ENTRY"

    def __init__(self, target, *, timeouts: Timeouts = Timeouts()):
        super().__init__(target, timeouts)
        self._entries: dict[int, LogEntry] = {}
        self._num_logs: int | None = None

    @property
    def entries(self) -> tuple:
        return tuple(self._entries[i] for i in sorted(self._entries))

    def _request(self):
        return self._m.MAVLink_log_request_list_message(self.target[0], self.target[1], 0, LAST_LOG)

    def start(self, now: float) -> Output:
        if self._started:
            return NOTHING
        self._started = True
        self.deadline = now + self.timeouts.default_s
        return Output(send=(self._request(),))

    def receive(self, msg, now: float) -> Output:
        if not self._from_target(msg, "LOG_ENTRY"):
            return NOTHING
        self.heard = True
        self._num_logs = int(msg.num_logs)
        if self._num_logs == 0:
            return self._finish(Result.SUCCESS, items=())
        log_id = int(msg.id)
        if log_id == 0 or log_id in self._entries:
            return Output(handled=True)
        self._entries[log_id] = LogEntry(log_id, int(msg.time_utc), int(msg.size))
        self.retries = 0
        self.deadline = now + self.timeouts.default_s
        if len(self._entries) >= self._num_logs:
            return self._finish(Result.SUCCESS, items=self.entries)
        return Output(progress=(Progress(self.label, len(self._entries), self._num_logs),), handled=True)

    def tick(self, now: float) -> Output:
        if not self._started:
            return self.start(now)
        if self.done or now < self.deadline:
            return NOTHING
        if self.retries >= self.timeouts.retries:
            got = (f"{len(self._entries)} of {self._num_logs} LOG_ENTRY received, then nothing"
                   if self._num_logs else "no LOG_ENTRY")
            return self._finish(Result.TIMEOUT, f"{got} after {self.timeouts.retries} retries, "
                                                f"{self.timeouts.default_s:g} s each", items=self.entries)
        self.retries += 1
        self.deadline = now + self.timeouts.default_s
        return Output(send=(self._request(),))


class LogDownloadOp(_LogOp):
    """Download log ``log_id`` of ``size_bytes`` (from its LOG_ENTRY) byte-exact.

    Requests the whole log, then -- when a requested run's last chunk arrives, or after
    ``timeouts.item_s`` without new data (``default_s`` before the vehicle's first
    answer) -- the lowest run of missing 90-byte chunks (runs separated by at most
    ``merge_gap_chunks`` received chunks are fetched in one request).  Gives up after
    ``timeouts.retries`` timeouts in a row without a new byte.  LOG_REQUEST_END is sent on
    success only (a repeat after a failure then sees the same snapshot).  ``op.data``:
    the bytes once complete; ``op.received_bytes``: progress.
    """

    step = "waiting for LOG_DATA"

    def __init__(self, target, log_id: int, size_bytes: int, *, time_utc_s: int = 0,
                 timeouts: Timeouts = Timeouts(), merge_gap_chunks: int = 16):
        super().__init__(target, timeouts)
        self.log_id, self.size = int(log_id), int(size_bytes)
        self.entry = LogEntry(self.log_id, int(time_utc_s), self.size)
        self.merge_gap = int(merge_gap_chunks)
        self.label = f"log {self.log_id} download"
        self._valid = 1 <= self.log_id <= 65535 and 0 <= self.size <= 0xFFFFFFFE
        n = n_chunks(self.size) if self._valid else 0  # nothing is allocated for a refused request
        self._buf = bytearray(self.size if self._valid else 0)
        self._have = np.zeros(n, dtype=bool)
        self._run = (0, n)  # chunks [lo, hi) of the request being streamed
        self._reported = 0
        self.received_bytes = 0
        self.data: bytes | None = None
        self.stats = {"requests": 0, "log_data": 0, "duplicates": 0}

    # --- requests --------------------------------------------------------------------------------
    def _request(self, lo: int, hi: int, to_end: bool = False):
        self._run = (lo, hi)
        self.stats["requests"] += 1
        ofs = lo * LOG_DATA_BYTES
        count = TO_END if to_end else min(hi * LOG_DATA_BYTES, self.size) - ofs
        return self._m.MAVLink_log_request_data_message(self.target[0], self.target[1], self.log_id, ofs, count)

    def _request_missing(self):
        lo, hi = missing_runs(self._have, self.merge_gap)[0]
        return self._request(int(lo), int(hi))

    def _wait(self) -> float:
        return self.timeouts.item_s if self.heard else self.timeouts.default_s

    # --- lifecycle -------------------------------------------------------------------------------
    def start(self, now: float) -> Output:
        if self._started:
            return NOTHING
        self._started = True
        if not self._valid:
            bad = [f"log id {self.log_id} (allowed 1..65535)"] if not 1 <= self.log_id <= 65535 else []
            bad += [f"size {self.size} bytes (allowed 0..4294967294)"] if not 0 <= self.size <= 0xFFFFFFFE else []
            return self._finish(Result.INVALID_INPUT, "; ".join(bad), step="checking the request", entry=self.entry)
        if self.size == 0:
            return self._complete()
        self.deadline = now + self.timeouts.default_s
        # "to the end": a vehicle whose log grew since the listing shows it at once (data past size)
        return Output(send=(self._request(0, len(self._have), to_end=True),))

    def receive(self, msg, now: float) -> Output:
        if not self._from_target(msg, "LOG_DATA") or int(msg.id) != self.log_id:
            return NOTHING
        self.heard = True
        self.stats["log_data"] += 1
        ofs, count, size = int(msg.ofs), int(msg.count), self.size
        if count > LOG_DATA_BYTES:
            return Output(handled=True)  # malformed; the chunk will be re-requested
        if count == 0 or (count < LOG_DATA_BYTES and ofs + count < size) or ofs + count > size:
            if count == 0 and ofs >= size:
                return Output(handled=True)  # answer to a request at the end
            return self._finish(Result.ERROR if count == 0 and ofs == 0 else Result.PROTOCOL_ERROR,
                                self._size_problem(ofs, count), entry=self.entry)
        self._buf[ofs: ofs + count] = bytes(msg.data[:count])
        first = -(-ofs // LOG_DATA_BYTES)  # chunks wholly covered by this piece
        last = (ofs + count) // LOG_DATA_BYTES if ofs + count < size else len(self._have)
        run_end = self._run[1] - 1
        ended_run = first <= run_end < last and not self._have[run_end]
        fresh = int(np.count_nonzero(~self._have[first:last]))
        if not fresh:
            self.stats["duplicates"] += 1
            return Output(handled=True)
        tail = len(self._have) * LOG_DATA_BYTES - size  # the last chunk is short by this much
        self.received_bytes += fresh * LOG_DATA_BYTES - (tail if last == len(self._have) and not self._have[-1] else 0)
        self._have[first:last] = True
        self.retries = 0
        self.deadline = now + self._wait()
        if self._have.all():
            return self._complete()
        send = (self._request_missing(),) if ended_run else ()
        return Output(send=send, progress=self._progress(), handled=True)

    def tick(self, now: float) -> Output:
        if not self._started:
            return self.start(now)
        if self.done or now < self.deadline:
            return NOTHING
        if self.retries >= self.timeouts.retries:
            return self._finish(Result.TIMEOUT, self._timeout_detail(), entry=self.entry)
        self.retries += 1
        self.deadline = now + self._wait()
        return Output(send=(self._request_missing(),))

    # --- endings ---------------------------------------------------------------------------------
    def _complete(self) -> Output:
        self.data = bytes(self._buf)
        self.received_bytes = self.size
        end = self._m.MAVLink_log_request_end_message(self.target[0], self.target[1])
        out = self._finish(Result.SUCCESS, send=(end,), entry=self.entry, data=self.data,
                           checksum=zlib.crc32(self.data) & 0xFFFFFFFF)
        return Output(out.send, out.done, (Progress(self.label, self.size, self.size),), (), True)

    def _progress(self) -> tuple:
        """A :class:`Progress` (bytes) every 1 % of the log, not per message."""
        if self.received_bytes - self._reported < max(self.size // 100, 1):
            return ()
        self._reported = self.received_bytes
        return (Progress(self.label, self.received_bytes, self.size),)

    def _size_problem(self, ofs: int, count: int) -> str:
        if count == 0 and ofs == 0:
            return f"the vehicle has no data for log {self.log_id} (not on the vehicle, or erased)"
        if ofs + count > self.size:
            return (f"LOG_DATA up to byte {ofs + count} of log {self.log_id}, which was listed with {self.size} "
                    "bytes: the log changed since it was listed; list again")
        return (f"log {self.log_id} ends at byte {ofs + count} on the vehicle, but was listed with {self.size} "
                "bytes: the log changed since it was listed; list again")

    def _timeout_detail(self) -> str:
        got = f"{self.received_bytes} of {self.size} bytes"
        if self.heard:
            runs = missing_runs(self._have)
            first = int(runs[0, 0]) * LOG_DATA_BYTES
            return (f"{got}, {len(runs)} missing range(s) from byte {first}; nothing new after "
                    f"{self.timeouts.retries} re-requests, {self.timeouts.item_s:g} s each")
        return (f"no LOG_DATA for log {self.log_id} after {self.timeouts.retries} requests, "
                f"{self.timeouts.default_s:g} s each")


class LogFetchOp(_LogOp):
    """List the logs, then download one (``log_id``, default: the newest), as a single operation.

    A repeat by :class:`~mavlink_bridge.link.GroundStation` lists again, so the size it
    downloads always comes from the same session.  ``outcome.items``: every entry listed;
    ``outcome.entry`` / ``outcome.data``: the log downloaded (``op.data`` too).
    """

    label = "log download"

    def __init__(self, target, log_id: int | None = None, *, timeouts: Timeouts = Timeouts(),
                 merge_gap_chunks: int = 16):
        super().__init__(target, timeouts)
        self.log_id = log_id
        self.merge_gap = merge_gap_chunks
        self.listing = LogListOp(target, timeouts=timeouts)
        self.download: LogDownloadOp | None = None

    @property
    def _current(self):
        return self.download if self.download is not None else self.listing

    @property
    def data(self) -> bytes | None:
        return None if self.download is None else self.download.data

    def start(self, now: float) -> Output:
        if self._started:
            return NOTHING
        self._started = True
        return self._follow(self.listing.start(now), now)

    def receive(self, msg, now: float) -> Output:
        if self.done or not self._started:
            return NOTHING
        return self._follow(self._current.receive(msg, now), now)

    def tick(self, now: float) -> Output:
        if not self._started:
            return self.start(now)
        if self.done:
            return NOTHING
        return self._follow(self._current.tick(now), now)

    def _follow(self, out: Output, now: float) -> Output:
        """Pass a sub-operation's output on; when the listing ends, pick the log and start its download."""
        op = self._current
        self.heard = self.listing.heard or (self.download is not None and self.download.heard)
        self.deadline = op.deadline
        if out.done is None:
            return out
        entries = self.listing.entries
        if op is self.download or not out.done.ok:
            o = out.done
            end = self._finish(o.result, o.detail, send=out.send, step=f"{op.label}: {o.step}", items=entries,
                               entry=o.entry, data=o.data, checksum=o.checksum)
            return Output(end.send, end.done, out.progress, (), True)
        entry = self._choose(entries)
        if entry is None:
            ids = ", ".join(str(e.log_id) for e in entries)
            why = (f"log {self.log_id} is not on the vehicle (it lists {ids})" if entries
                   else "the vehicle lists no logs")
            return self._finish(Result.ERROR, why, send=out.send, step="choosing the log", items=entries)
        self.download = LogDownloadOp(self.target, entry.log_id, entry.size_bytes, time_utc_s=entry.time_utc_s,
                                      timeouts=self.timeouts, merge_gap_chunks=self.merge_gap)
        return Output(send=out.send, progress=out.progress, handled=True) + self._follow(self.download.start(now), now)

    def _choose(self, entries) -> LogEntry | None:
        if not entries:
            return None
        if self.log_id is None:
            return entries[-1]
        return next((e for e in entries if e.log_id == self.log_id), None)
