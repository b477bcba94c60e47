"""GCS side of the payload component (:mod:`.payload`): schedule its slot clock, watch its status, read its log.

Operations for :class:`mavlink_bridge.link.GroundStation` (sans-IO, the request/reply
pattern of :class:`~mavlink_bridge.command.RequestOp`: repeated after ``timeouts.default_s``
-- or the link's RTO once measured -- at most ``timeouts.retries`` times):

- :class:`ScheduleOp` -- A2G_BEAM_SCHEDULE until an A2G_BEAM_STATUS settles it.  SUCCESS when a
  STATUS echoes the plan id and t0 with MAV_RESULT_ACCEPTED (a cancel, plan id 0: a STATUS with
  no schedule, whatever its result).  DENIED (plan id, slot length or slot count not the table's) ends it at once when
  the payload's STATUSTEXT reason came with it or the STATUS shows another plan; otherwise (a
  STATUS sent before our request arrived may carry an older result) it asks once more and ends
  at the second denial.  TEMPORARILY_REJECTED (no clock sync yet) keeps it asking; it ends BUSY
  only when the retries are spent.  ``op.status`` (and ``outcome.meta["status"]``) is the last
  :class:`PayloadStatus`: the payload's estimate of the autopilot clock and its TIMESYNC round trip.
- :class:`StatusWatchOp` -- MAV_CMD_REQUEST_MESSAGE(A2G_BEAM_STATUS) every ``request_s`` until a
  STATUS satisfies ``until(status)`` (e.g. the clock is synced, the schedule is over), TIMEOUT after
  ``timeout_s``.  Also tells whether a link reaches the payload at all: a router (or ArduPilot)
  may pass its HEARTBEAT, but only the payload answers with A2G_BEAM_STATUS.

Results: :class:`PayloadResult` (:func:`convert_result` from the transfer-level
:class:`~mavlink_bridge.transfer_results.Result`) and :class:`PayloadError`.

The log the payload serves (LOG_* at its component: :class:`~mavlink_bridge.log_client.LogFetchOp`
with ``target=(sysid, 191)``) is a DataFlash file; :func:`read_payload_log` reads it with
pymavlink's DFReader into a :class:`PayloadLog`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from planner.errors import A2GError

from . import dialect
from .command import MAV_RESULT_NAMES, RequestOp
from .payload import DEFAULT_COMPID, FLAG_CLOCK_SYNCED, FLAG_SCHEDULE_ACTIVE, FLAG_TABLE_PRESENT
from .transfer_results import NOTHING, Outcome, Output, Result, Timeouts

__all__ = ["PayloadStatus", "ScheduleOp", "StatusWatchOp", "PayloadResult", "PayloadError", "convert_result",
           "PayloadLog", "read_payload_log", "DEFAULT_COMPID"]

_ACCEPTED, _TEMPORARILY_REJECTED, _DENIED = 0, 1, 2  # MAV_RESULT
_STATUS_ID = dialect.MSG_IDS["A2G_BEAM_STATUS"]


@dataclass(frozen=True)
class PayloadStatus:
    """One A2G_BEAM_STATUS, as received at ``received_s`` (GCS clock)."""

    plan_id: int
    t0_us: int
    autopilot_time_us: int
    slot: int
    result: int
    clock_rtt_us: int
    flags: int
    received_s: float = 0.0

    @classmethod
    def from_message(cls, msg, received_s: float = 0.0) -> "PayloadStatus":
        return cls(int(msg.plan_id), int(msg.t0_us), int(msg.autopilot_time_us), int(msg.slot), int(msg.result),
                   int(msg.clock_rtt_us), int(msg.flags), float(received_s))

    @property
    def clock_synced(self) -> bool:
        return bool(self.flags & FLAG_CLOCK_SYNCED)

    @property
    def table_present(self) -> bool:
        return bool(self.flags & FLAG_TABLE_PRESENT)

    @property
    def schedule_active(self) -> bool:
        return bool(self.flags & FLAG_SCHEDULE_ACTIVE)

    @property
    def autopilot_time_s(self) -> float | None:
        return self.autopilot_time_us / 1e6 if self.clock_synced else None

    @property
    def result_name(self) -> str:
        return MAV_RESULT_NAMES.get(self.result, str(self.result))

    def describe(self) -> str:
        return (f"plan {self.plan_id:08x}, t0 {self.t0_us} us, slot {self.slot}, last schedule {self.result_name}, "
                f"clock {'synced' if self.clock_synced else 'not synced'} (rtt {self.clock_rtt_us} us), "
                f"{'a' if self.table_present else 'no'} table, schedule {'active' if self.schedule_active else 'idle'}")


def _from(op: RequestOp, msg, kind: str) -> bool:
    return (not op.done and op._started and msg.get_type() == kind
            and (msg.get_srcSystem(), msg.get_srcComponent()) == op.target)


class ScheduleOp(RequestOp):
    """A2G_BEAM_SCHEDULE to a payload until its A2G_BEAM_STATUS settles it (module docstring).

    ``plan_id``: the payload table's plan id (0 = cancel the schedule; the other arguments are
    then ignored); ``t0_s``: the autopilot's boot time [s] at which the slot clock starts;
    ``slot_s``, ``n_slots``: the table's slot length [s] and slot count.
    """

    step = "waiting for A2G_BEAM_STATUS"

    def __init__(self, target, plan_id: int, t0_s: float = 0.0, slot_s: float = 0.0, n_slots: int = 0, *,
                 timeouts: Timeouts = Timeouts()):
        super().__init__(target, timeouts)
        self.plan_id = int(plan_id)
        self.invalid = _check_schedule(self.plan_id, t0_s, slot_s, n_slots)
        cancel = self.plan_id == 0 or bool(self.invalid)
        self.t0_us = 0 if cancel else int(round(float(t0_s) * 1e6))
        self.slot_us = 0 if cancel else int(round(float(slot_s) * 1e6))
        self.n_slots = 0 if cancel else int(n_slots)
        self.label = "beam schedule" if self.plan_id else "beam schedule cancel"
        self.status: PayloadStatus | None = None
        self._reason = ""  # the payload's STATUSTEXT since our last request
        self._busy = ""  # why the payload rejected it for now (no clock sync)
        self._denials = 0

    def _msg(self):
        self._reason = ""
        return self._m.MAVLink_a2g_beam_schedule_message(self.target[0], self.target[1], self.plan_id, self.t0_us,
                                                         self.slot_us, self.n_slots)

    def start(self, now: float) -> Output:
        if self.invalid and not self._started:
            self._started = True
            return self._finish(Result.INVALID_INPUT, self.invalid)
        return super().start(now)

    def receive(self, msg, now: float) -> Output:
        if _from(self, msg, "STATUSTEXT"):
            text = msg.text.decode("ascii", "replace") if isinstance(msg.text, bytes) else str(msg.text)
            if text.startswith("schedule"):
                self._reason = text.rstrip("\x00")
                return Output(handled=True)
            return NOTHING
        if not _from(self, msg, "A2G_BEAM_STATUS"):
            return NOTHING
        st = self.status = PayloadStatus.from_message(msg, now)
        if self.plan_id == 0:  # a cancel is never refused: done once no schedule is left
            if st.t0_us == 0:
                self.heard = True
                return self._finish(Result.SUCCESS, "")
            return Output(handled=True)
        if st.result == _ACCEPTED and (st.plan_id, st.t0_us) == (self.plan_id, self.t0_us):
            self.heard = True
            return self._finish(Result.SUCCESS, "")
        if st.result == _DENIED:
            return self._denied(st)
        if st.result == _TEMPORARILY_REJECTED and not st.clock_synced:
            self._busy = self._reason or "the payload has no clock sync with its autopilot yet"
        return Output(handled=True)

    def _denied(self, st: PayloadStatus) -> Output:
        self.heard = True
        if self._reason:
            return self._finish(Result.DENIED, self._reason)
        if st.plan_id != self.plan_id:
            held = f"plan {st.plan_id:08x}" if st.table_present else "no table"
            return self._finish(Result.DENIED, f"the payload holds {held}, not plan {self.plan_id:08x}")
        self._denials += 1
        if self._denials >= 2:
            return self._finish(Result.DENIED, "the slot length or the slot count is not the payload table's")
        return Output(send=(self._msg(),), handled=True)  # this denial may answer an older request: ask once more

    def _finish(self, result, detail) -> Output:
        if result is Result.TIMEOUT and self._busy:
            result, detail = Result.BUSY, f"{self._busy} ({detail})"
        out = super()._finish(result, detail)
        if self.status is not None:
            self.outcome.meta["status"] = self.status
        return out


def _check_schedule(plan_id: int, t0_s, slot_s, n_slots) -> str:
    """'' or what is wrong with a schedule's arguments (checked before anything is sent)."""
    if not 0 <= plan_id <= 0xFFFFFFFF:
        return f"plan_id: got {plan_id}; allowed: 0..4294967295 (0 = cancel)"
    if plan_id == 0:
        return ""
    if not (math.isfinite(float(t0_s)) and 0 <= float(t0_s) * 1e6 < 2 ** 64):
        return f"t0_s: got {t0_s}; allowed: a finite autopilot boot time >= 0 s"
    if not (math.isfinite(float(slot_s)) and 1 <= round(float(slot_s) * 1e6) <= 0xFFFFFFFF):
        return f"slot_s: got {slot_s}; allowed: 1e-6 .. 4294.967295 s"
    if not (int(n_slots) == n_slots and 1 <= int(n_slots) <= 65535):
        return f"n_slots: got {n_slots}; allowed: 1..65535"
    return ""


class StatusWatchOp(RequestOp):
    """Ask a payload for A2G_BEAM_STATUS every ``request_s`` until ``until(status)``; TIMEOUT after ``timeout_s``."""

    step = "waiting for A2G_BEAM_STATUS"
    times_by_rtt = False  # its waits are the watch's period, not the link's

    def __init__(self, target, until: Callable[[PayloadStatus], bool] = lambda s: True, *, timeout_s: float = 10.0,
                 request_s: float = 1.0, label: str = "payload status"):
        if not (timeout_s > 0 and request_s > 0 and math.isfinite(timeout_s) and math.isfinite(request_s)):
            raise ValueError(f"timeout_s {timeout_s}, request_s {request_s}; allowed: finite > 0")
        retries = max(0, math.ceil(timeout_s / request_s - 1e-9) - 1)
        super().__init__(target, Timeouts(default_s=float(request_s), retries=retries))
        self.until, self.label = until, label
        self.status: PayloadStatus | None = None

    def _msg(self):
        m = self._m
        return m.MAVLink_command_long_message(self.target[0], self.target[1], m.MAV_CMD_REQUEST_MESSAGE, 0,
                                              float(_STATUS_ID), 0, 0, 0, 0, 0, 0)

    def receive(self, msg, now: float) -> Output:
        if not _from(self, msg, "A2G_BEAM_STATUS"):
            return NOTHING
        self.heard = True
        self.status = PayloadStatus.from_message(msg, now)
        if self.until(self.status):
            return self._finish(Result.SUCCESS, "")
        return Output(handled=True)

    def _finish(self, result, detail) -> Output:
        if result is Result.TIMEOUT and self.status is not None:
            detail = f"{detail}; last status: {self.status.describe()}"
        out = super()._finish(result, detail)
        if self.status is not None:
            self.outcome.meta["status"] = self.status
        return out


class PayloadResult(enum.Enum):
    SUCCESS = "accepted"
    TIMEOUT = "no A2G_BEAM_STATUS from the payload"
    DENIED = "the payload denied the schedule"
    NO_CLOCK_SYNC = "the payload has no clock sync with its autopilot"
    INVALID_INPUT = "invalid schedule, nothing was sent"
    FAILED = "failed"


_CONVERT = {Result.SUCCESS: PayloadResult.SUCCESS, Result.TIMEOUT: PayloadResult.TIMEOUT,
            Result.DENIED: PayloadResult.DENIED, Result.BUSY: PayloadResult.NO_CLOCK_SYNC,
            Result.INVALID_INPUT: PayloadResult.INVALID_INPUT}


def convert_result(result: Result) -> PayloadResult:
    return _CONVERT.get(result, PayloadResult.FAILED)


class PayloadError(A2GError):
    """A payload operation failed; names the vehicle, the operation, the step and what the payload said."""

    exit_code = 1

    def __init__(self, vehicle: str, outcome: Outcome):
        self.vehicle = vehicle
        self.outcome = outcome
        self.result = convert_result(outcome.result)
        super().__init__(f"{vehicle}: {outcome.message()}")


# --- the payload's log, read back ----------------------------------------------------------------
@dataclass(frozen=True)
class PayloadLog:
    """A payload's DataFlash log as arrays (times are the autopilot's boot clock, us).

    ``beam`` (K, 4) int64: TimeUS, Slot, Plan, T0US of every BEAM; ``clock`` (K, 3): TimeUS, OffsUS, RttUS;
    ``position`` (K, 4) float64: TimeUS, Lat deg, Lng deg, Alt m; ``schedules`` (K, 6) int64: PSCH rows;
    ``messages``: (TimeUS, text) of every MSG.
    """

    beam: np.ndarray
    clock: np.ndarray
    position: np.ndarray
    schedules: np.ndarray
    messages: tuple = field(default=())

    def switches(self, plan_id: int | None = None, t0_us: int | None = None) -> np.ndarray:
        """(K, 2) int64 TimeUS, Slot of the BEAM rows of one schedule (all when not given)."""
        keep = np.ones(len(self.beam), dtype=bool)
        if plan_id is not None:
            keep &= self.beam[:, 2] == plan_id
        if t0_us is not None:
            keep &= self.beam[:, 3] == t0_us
        return self.beam[keep][:, :2]


_COLUMNS = {"BEAM": ("TimeUS", "Slot", "Plan", "T0US"), "PCLK": ("TimeUS", "OffsUS", "RttUS"),
            "PPOS": ("TimeUS", "Lat", "Lng", "Alt"), "PSCH": ("TimeUS", "Plan", "T0US", "SlotUS", "NSlot", "Res")}


def read_payload_log(path: str | Path) -> PayloadLog:
    """Read a payload's DataFlash log file into a :class:`PayloadLog` (pymavlink's DFReader, through
    :func:`mavlink_bridge.dataflash_read.read_dataflash`; raises its :class:`DataFlashReadError`)."""
    from .dataflash_read import read_dataflash

    lt = read_dataflash(Path(path).read_bytes(), [*_COLUMNS, "MSG"])

    def arr(name, dtype):
        if not lt.has(name):
            return np.zeros((0, len(_COLUMNS[name])), dtype=dtype)
        return np.stack([lt[name][c].astype(dtype) for c in _COLUMNS[name]], axis=1)

    msgs = lt["MSG"] if lt.has("MSG") and {"TimeUS", "Message"} <= set(lt["MSG"]) else None
    messages = tuple(zip(msgs["TimeUS"].astype(int).tolist(), [str(m) for m in msgs["Message"]])) if msgs else ()
    return PayloadLog(arr("BEAM", np.int64), arr("PCLK", np.int64), arr("PPOS", np.float64), arr("PSCH", np.int64),
                      messages)
