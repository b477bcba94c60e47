"""GCS side of the MAVLink log protocol: list, download and fetch operations, sans-IO.

The protocol (messages, rules) is described in :mod:`mavlink_bridge.log_protocol`; the
shared constants and types are :mod:`mavlink_bridge.log_types`; the vehicle-side peer is
:class:`mavlink_bridge.log_server.LogServer`.  ``_LogOp`` is the common lifecycle;
:class:`LogFetchOp` composes :class:`LogListOp` and :class:`LogDownloadOp`.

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

import zlib

import numpy as np

from .command import RequestOp
from .log_types import LAST_LOG, LOG_DATA_BYTES, TO_END, LogEntry, LogOutcome, missing_runs, n_chunks
from .mission_protocol import NOTHING, Output, Progress, Result, Timeouts

__all__ = ["LogListOp", "LogDownloadOp", "LogFetchOp"]


def _src(msg) -> tuple:
    return (msg.get_srcSystem(), msg.get_srcComponent())


class _LogOp(RequestOp):
    """Common lifecycle of the GCS log operations: :class:`~mavlink_bridge.command.RequestOp`'s
    state (target, timeouts, deadline, retries, outcome), with their own start/tick/finish."""

    label = "log"
    step = "waiting for the vehicle"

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

    def _msg(self):  # RequestOp.start sends it; tick repeats it
        return self._m.MAVLink_log_request_list_message(self.target[0], self.target[1], 0, LAST_LOG)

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
        return Output(send=(self._msg(),))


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
                 timeouts: Timeouts = Timeouts(), merge_gap_chunks: int = 16, ranges=None):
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
        # ranges: ((ofs, count), ...) -- only these bytes are fetched (a flight's window of a long log); the
        # rest of ``data`` stays zero and ``pieces`` holds the ranges' bytes
        self.ranges = None if ranges is None else tuple((max(0, int(o)), max(0, int(c))) for o, c in ranges)
        if self.ranges is not None and n:
            self._have[:] = True
            for o, c in self.ranges:
                self._have[o // LOG_DATA_BYTES: n_chunks(min(o + c, self.size))] = False
        self.pieces: tuple = ()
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
        if self.ranges is not None:
            if self._have.all():
                return self._complete()
            return Output(send=(self._request_missing(),))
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
        if self.ranges is not None:
            self.pieces = tuple(self.data[o: o + c] for o, c in self.ranges)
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
