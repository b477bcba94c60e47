"""The MAVLink mission protocol as sans-IO state machines, one class per side.

No sockets, no clock: every method takes ``now`` (seconds, any monotonic origin) and
returns an :class:`Output` -- messages to send, progress, a final :class:`Outcome`
(GCS side) or events (vehicle side).  Messages in and out are objects of the generated
dialect (:func:`mavlink_bridge.dialect.load`); incoming ones must come from a codec
(``dialect.parse``) so their source ids are set.  The beamformer-table transfer
(:mod:`mavlink_bridge.beam_table`) runs on the same machines with another :class:`Kind`.

GCS side -- :class:`TransferClient` (one operation per object; queue them)::

    op = TransferClient.upload(MISSION, items, target=(1, 1))   # or .download / .clear
    op = TransferClient.set_current(seq=3, target=(1, 1))       # missions only
    out = op.start(now); send(out.send)
    on every message: out = op.receive(msg, now); on a timer: out = op.tick(now)
    op.deadline  -> next time tick() has work (None when done)
    out.done     -> Outcome (result, step, detail, items, checksum) exactly once
    out.progress -> Progress(operation, done, total) per item

Vehicle side -- :class:`MissionServer` (long-lived; the emulated vehicle drives it)::

    srv = MissionServer(sysid=1, compid=1, home_at_seq0=False, timeouts=Timeouts())
    out = srv.receive(msg, now)   # any message; out.handled says whether it was ours
    out = srv.tick(now)           # call at least every few tens of ms
    send out.send (replies are addressed to the requester), inspect out.events:
        Stored(service, mission_type, items, checksum, partner)   a new plan is in place
        Cleared(service, mission_type, partner)
        CurrentSet(seq, partner)                                  set-current accepted
        Aborted(service, operation, result, detail, partner)      a transfer failed
    srv.items(mission_type=0) -> tuple[MissionItem]   (the stored plan)
    srv.current / srv.set_current(seq, now) / srv.mission_current_message(...) /
    srv.item_reached_message(seq) / srv.home_item / srv.set_home(lat_e7, lon_e7, alt_m)

Spec rules implemented (mavlink.io/en/services/mission.html): the vehicle drives
uploads by MISSION_REQUEST_INT; timeouts 1.5 s (0.25 s for item waits) and at most 5
retries per step, then both sides go idle and the old plan stays (uploads are atomic);
repeated requests are answered again; out-of-order items are dropped and the expected one
re-requested; a request for a seq out of range ends the transfer; MISSION_ACK codes map to
:class:`Result`; a partner other than the one in a transfer is answered DENIED;
MISSION_REQUEST (legacy) is answered in kind.  Beyond the spec: after a completed upload
the vehicle answers a repeat of the last item with the final ACK again (the GCS sends it
when that ACK is lost), so a lost final ACK does not fail an upload that succeeded.
"""

from __future__ import annotations

import enum
import math
import zlib
from dataclasses import dataclass, field
from typing import Callable

from . import dialect
from .items import (GLOBAL_FRAMES, MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_WAYPOINT, MAV_MISSION_TYPE_ALL,
                    MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_RALLY, MissionItem)

__all__ = ["Timeouts", "Result", "Outcome", "Progress", "Output", "Stored", "Cleared", "CurrentSet", "Aborted",
           "Kind", "MissionKind", "MISSION", "FENCE", "RALLY", "TransferClient", "TransferServer", "MissionServer",
           "MAV_MISSION_RESULT_NAMES", "result_from_ack", "validate_mission_item", "DEFAULT_MISSION_COMMANDS",
           "GCS_SYSID", "GCS_COMPID"]

GCS_SYSID = 255
GCS_COMPID = 190  # MAV_COMP_ID_MISSIONPLANNER
UINT16_MAX = 65535


# --- configuration and results ----------------------------------------------------------------
@dataclass(frozen=True)
class Timeouts:
    """Per-step timeouts (s) and the retry budget (spec: 1.5 s, 0.25 s for item waits, 5 retries)."""

    default_s: float = 1.5
    item_s: float = 0.25
    retries: int = 5

    def budget_s(self) -> float:
        """Longest a GCS step waits before giving up: (retries + 1) * default_s."""
        return (self.retries + 1) * self.default_s


class Result(enum.Enum):
    """Transfer-level result (the value is a short human text)."""

    SUCCESS = "success"
    TIMEOUT = "no answer from the vehicle"
    # MAV_MISSION_RESULT codes the vehicle may answer with
    ERROR = "vehicle reported a generic error / is not accepting transfers (MAV_MISSION_ERROR)"
    UNSUPPORTED_FRAME = "coordinate frame not supported (MAV_MISSION_UNSUPPORTED_FRAME)"
    UNSUPPORTED = "command not supported (MAV_MISSION_UNSUPPORTED)"
    NO_SPACE = "too many items for the vehicle (MAV_MISSION_NO_SPACE)"
    INVALID = "an item parameter is invalid (MAV_MISSION_INVALID)"
    INVALID_PARAM1 = "param1 invalid (MAV_MISSION_INVALID_PARAM1)"
    INVALID_PARAM2 = "param2 invalid (MAV_MISSION_INVALID_PARAM2)"
    INVALID_PARAM3 = "param3 invalid (MAV_MISSION_INVALID_PARAM3)"
    INVALID_PARAM4 = "param4 invalid (MAV_MISSION_INVALID_PARAM4)"
    INVALID_PARAM5_X = "x / latitude invalid (MAV_MISSION_INVALID_PARAM5_X)"
    INVALID_PARAM6_Y = "y / longitude invalid (MAV_MISSION_INVALID_PARAM6_Y)"
    INVALID_PARAM7 = "z / altitude invalid (MAV_MISSION_INVALID_PARAM7)"
    INVALID_SEQUENCE = "item received out of sequence (MAV_MISSION_INVALID_SEQUENCE)"
    DENIED = "vehicle is not accepting commands from this partner (MAV_MISSION_DENIED)"
    CANCELLED = "operation cancelled (MAV_MISSION_OPERATION_CANCELLED)"
    UNKNOWN_ACK = "vehicle answered with an unknown MAV_MISSION_RESULT code"
    # found locally
    INVALID_INPUT = "invalid input, nothing was sent"
    PROTOCOL_ERROR = "the vehicle broke the protocol"
    CRC_MISMATCH = "table checksum mismatch"
    BUSY = "vehicle temporarily rejected the command"


MAV_MISSION_RESULT_NAMES = {
    0: "MAV_MISSION_ACCEPTED", 1: "MAV_MISSION_ERROR", 2: "MAV_MISSION_UNSUPPORTED_FRAME",
    3: "MAV_MISSION_UNSUPPORTED", 4: "MAV_MISSION_NO_SPACE", 5: "MAV_MISSION_INVALID",
    6: "MAV_MISSION_INVALID_PARAM1", 7: "MAV_MISSION_INVALID_PARAM2", 8: "MAV_MISSION_INVALID_PARAM3",
    9: "MAV_MISSION_INVALID_PARAM4", 10: "MAV_MISSION_INVALID_PARAM5_X", 11: "MAV_MISSION_INVALID_PARAM6_Y",
    12: "MAV_MISSION_INVALID_PARAM7", 13: "MAV_MISSION_INVALID_SEQUENCE", 14: "MAV_MISSION_DENIED",
    15: "MAV_MISSION_OPERATION_CANCELLED",
}
_ACK_RESULTS = {
    0: Result.SUCCESS, 1: Result.ERROR, 2: Result.UNSUPPORTED_FRAME, 3: Result.UNSUPPORTED, 4: Result.NO_SPACE,
    5: Result.INVALID, 6: Result.INVALID_PARAM1, 7: Result.INVALID_PARAM2, 8: Result.INVALID_PARAM3,
    9: Result.INVALID_PARAM4, 10: Result.INVALID_PARAM5_X, 11: Result.INVALID_PARAM6_Y, 12: Result.INVALID_PARAM7,
    13: Result.INVALID_SEQUENCE, 14: Result.DENIED, 15: Result.CANCELLED,
}
_RESULT_CODES = {r: c for c, r in _ACK_RESULTS.items()}
ACCEPTED, ERROR, UNSUPPORTED_FRAME, UNSUPPORTED, NO_SPACE, INVALID = 0, 1, 2, 3, 4, 5
INVALID_PARAM1, INVALID_PARAM2, INVALID_PARAM5_X, INVALID_PARAM6_Y, INVALID_PARAM7 = 6, 7, 10, 11, 12
INVALID_SEQUENCE, DENIED, CANCELLED = 13, 14, 15


def result_from_ack(code: int) -> Result:
    """MAV_MISSION_RESULT code -> :class:`Result` (unknown codes -> UNKNOWN_ACK)."""
    return _ACK_RESULTS.get(int(code), Result.UNKNOWN_ACK)


@dataclass(frozen=True)
class Outcome:
    """How a GCS operation ended.

    ``step``: the step it ended in (human text naming the awaited message);
    ``items``: downloaded items/entries; ``checksum``: the table CRC32 or the mission's
    CRC32 of its items; ``heard``: whether the vehicle answered at all.
    """

    operation: str
    result: Result
    step: str
    detail: str = ""
    items: tuple = ()
    checksum: int = 0
    heard: bool = False
    target: tuple = (0, 0)

    @property
    def ok(self) -> bool:
        return self.result is Result.SUCCESS

    def message(self) -> str:
        if self.ok:
            return f"{self.operation}: done"
        text = f"{self.operation} failed at step '{self.step}': {self.result.value}"
        return text + (f" ({self.detail})" if self.detail else "")


@dataclass(frozen=True)
class Progress:
    operation: str
    done: int
    total: int


@dataclass(frozen=True)
class Stored:
    service: str
    mission_type: int
    items: tuple
    checksum: int
    partner: tuple


@dataclass(frozen=True)
class Cleared:
    service: str
    mission_type: int
    partner: tuple


@dataclass(frozen=True)
class CurrentSet:
    seq: int
    partner: tuple | None


@dataclass(frozen=True)
class Aborted:
    service: str
    operation: str
    result: Result
    detail: str
    partner: tuple


@dataclass(frozen=True)
class Output:
    """What one call produced.  ``handled``: the message belonged to this machine's service."""

    send: tuple = ()
    done: Outcome | None = None
    progress: tuple = ()
    events: tuple = ()
    handled: bool = False

    def __add__(self, other: "Output") -> "Output":
        return Output(self.send + other.send, self.done or other.done, self.progress + other.progress,
                      self.events + other.events, self.handled or other.handled)


NOTHING = Output()


# --- message kinds -----------------------------------------------------------------------------
class Kind:
    """How one service spells the transfer messages.  Subclasses: :class:`MissionKind`,
    :class:`mavlink_bridge.beam_table.TableKind`.

    ``classify(msg)`` -> (role, mission_type) with role in {"count", "request", "item", "ack",
    "request_list", "clear"} or None when the message is not this service's.
    """

    service = "?"
    names = {"count": "COUNT", "request": "REQUEST", "item": "ITEM", "ack": "ACK", "request_list": "REQUEST_LIST",
             "clear": "CLEAR_ALL"}

    def classify(self, msg):  # pragma: no cover - abstract
        raise NotImplementedError

    def checksum(self, items) -> int:
        crc = 0
        for it in items:
            crc = zlib.crc32(it.packed(), crc)
        return crc & 0xFFFFFFFF

    def item_seq(self, item) -> int:
        return item.seq


class MissionKind(Kind):
    """MISSION_* messages for one mission_type (0 mission, 1 fence, 2 rally)."""

    service = "mission"
    names = {"count": "MISSION_COUNT", "request": "MISSION_REQUEST_INT", "item": "MISSION_ITEM_INT",
             "ack": "MISSION_ACK", "request_list": "MISSION_REQUEST_LIST", "clear": "MISSION_CLEAR_ALL"}
    _ROLES = {"MISSION_COUNT": "count", "MISSION_REQUEST_INT": "request", "MISSION_REQUEST": "request",
              "MISSION_ITEM_INT": "item", "MISSION_ITEM": "item", "MISSION_ACK": "ack",
              "MISSION_REQUEST_LIST": "request_list", "MISSION_CLEAR_ALL": "clear"}

    def __init__(self, mission_type: int = MAV_MISSION_TYPE_MISSION):
        self.mission_type = mission_type
        self.service = {0: "mission", 1: "fence", 2: "rally"}.get(mission_type, f"mission type {mission_type}")

    def classify(self, msg):
        role = self._ROLES.get(msg.get_type())
        if role is None:
            return None
        return role, int(getattr(msg, "mission_type", 0))

    # builders: (mav module, target, ...)
    def count(self, m, tgt, n, checksum=0, meta=None, mission_type=None):
        return m.MAVLink_mission_count_message(tgt[0], tgt[1], n, self._mt(mission_type))

    def request(self, m, tgt, seq, mission_type=None, legacy=False):
        cls = m.MAVLink_mission_request_message if legacy else m.MAVLink_mission_request_int_message
        return cls(tgt[0], tgt[1], seq, self._mt(mission_type))

    def item(self, m, tgt, item, legacy=False):
        if legacy:  # deprecated float MISSION_ITEM, answered only to MISSION_REQUEST
            gl = item.frame in GLOBAL_FRAMES
            x, y = (item.x / 1e7, item.y / 1e7) if gl else (item.x / 1e4, item.y / 1e4)
            return m.MAVLink_mission_item_message(tgt[0], tgt[1], item.seq, item.frame, item.command, item.current,
                                                  item.autocontinue, item.param1, item.param2, item.param3,
                                                  item.param4, x, y, item.z, item.mission_type)
        return item.to_message(m, tgt[0], tgt[1])

    def ack(self, m, tgt, code, count=0, checksum=0, mission_type=None):
        return m.MAVLink_mission_ack_message(tgt[0], tgt[1], code, self._mt(mission_type))

    def request_list(self, m, tgt, mission_type=None):
        return m.MAVLink_mission_request_list_message(tgt[0], tgt[1], self._mt(mission_type))

    def clear(self, m, tgt, mission_type=None):
        return m.MAVLink_mission_clear_all_message(tgt[0], tgt[1], self._mt(mission_type))

    # readers
    def parse_item(self, msg):
        return MissionItem.from_message(msg)

    def count_of(self, msg):
        return int(msg.count), 0, {}

    def ack_code(self, msg) -> int:
        return int(msg.type)

    def ack_checksum(self, msg) -> int:
        return 0

    def is_legacy(self, msg) -> bool:
        return msg.get_type() in ("MISSION_REQUEST", "MISSION_ITEM")

    def _mt(self, mission_type):
        return self.mission_type if mission_type is None else mission_type


MISSION = MissionKind(MAV_MISSION_TYPE_MISSION)
FENCE = MissionKind(MAV_MISSION_TYPE_FENCE)
RALLY = MissionKind(MAV_MISSION_TYPE_RALLY)


def _from(msg) -> tuple:
    return (msg.get_srcSystem(), msg.get_srcComponent())


def _addressed_to(msg, sysid: int, compid: int) -> bool:
    ts = getattr(msg, "target_system", 0)
    tc = getattr(msg, "target_component", 0)
    return ts in (0, sysid) and tc in (0, compid)


# --- GCS side ------------------------------------------------------------------------------------
class _Step(enum.Enum):
    IDLE = "not started"
    SEND_COUNT = "waiting for the first {request} after {count}"
    SERVE_ITEMS = "serving items"
    WAIT_ACK = "waiting for {ack} after the last item"
    WAIT_COUNT = "waiting for {count} after {request_list}"
    REQUEST_ITEMS = "requesting items"
    WAIT_CLEAR = "waiting for {ack} after {clear}"
    WAIT_CURRENT = "waiting for COMMAND_ACK / MISSION_CURRENT after MAV_CMD_DO_SET_MISSION_CURRENT"
    DONE = "done"


# role of an incoming message -> handler, per (operation, step).  Anything else is ignored.
_CLIENT_TRANSITIONS = {
    ("upload", _Step.SEND_COUNT): {"request": "_up_request", "ack": "_up_ack"},
    ("upload", _Step.SERVE_ITEMS): {"request": "_up_request", "ack": "_up_ack"},
    ("upload", _Step.WAIT_ACK): {"request": "_up_request", "ack": "_up_ack"},
    ("download", _Step.WAIT_COUNT): {"count": "_down_count", "ack": "_down_nack"},
    ("download", _Step.REQUEST_ITEMS): {"item": "_down_item", "ack": "_down_nack"},
    ("clear", _Step.WAIT_CLEAR): {"ack": "_clear_ack"},
    ("set_current", _Step.WAIT_CURRENT): {"command_ack": "_cur_ack", "current": "_cur_current"},
}


class TransferClient:
    """One GCS operation (upload, download, clear, set-current) against one vehicle.

    Build with the classmethods; inputs are validated in :meth:`start` before anything is
    sent (an invalid input ends at once with ``Result.INVALID_INPUT``).
    """

    def __init__(self, kind: Kind, operation: str, target: tuple, *, items=(), seq: int = 0, meta=None,
                 source: tuple = (GCS_SYSID, GCS_COMPID), timeouts: Timeouts = Timeouts(),
                 tolerate_interim_nack: bool = True):
        self.kind = kind
        self.operation = operation
        self.target = (int(target[0]), int(target[1]))
        self.source = (int(source[0]), int(source[1]))
        self.items = tuple(items)
        self.seq = int(seq)
        self.meta = dict(meta or {})
        self.timeouts = timeouts
        self.tolerate_interim_nack = tolerate_interim_nack
        self.label = f"{kind.service} {operation.replace('_', '-')}"
        self.step = _Step.IDLE
        self.deadline: float | None = None
        self.retries = 0
        self.heard = False
        self.outcome: Outcome | None = None
        self._m = dialect.load()
        # upload
        self._served: set[int] = set()
        self._highest = -1
        self._checksum = kind.checksum(self.items) if operation == "upload" else 0
        # download
        self._count = 0
        self._remote_checksum = 0
        self._next = 0
        self._got: list = []
        self._legacy_current = False

    # constructors
    @classmethod
    def upload(cls, kind: Kind, items, target, **kw) -> "TransferClient":
        return cls(kind, "upload", target, items=items, **kw)

    @classmethod
    def download(cls, kind: Kind, target, **kw) -> "TransferClient":
        return cls(kind, "download", target, **kw)

    @classmethod
    def clear(cls, kind: Kind, target, **kw) -> "TransferClient":
        return cls(kind, "clear", target, **kw)

    @classmethod
    def set_current(cls, seq: int, target, **kw) -> "TransferClient":
        return cls(MISSION, "set_current", target, seq=seq, **kw)

    # --- public API -----------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.outcome is not None

    def step_text(self) -> str:
        if self.step is _Step.SERVE_ITEMS:
            return f"serving items ({self._highest + 1}/{len(self.items)} requested)"
        if self.step is _Step.REQUEST_ITEMS:
            return f"requesting item {self._next}/{self._count}"
        return self.step.value.format(**self.kind.names)

    def start(self, now: float) -> Output:
        if self.step is not _Step.IDLE:
            return NOTHING
        problem = self._validate()
        if problem:
            self.step = _Step.DONE
            return self._finish(Result.INVALID_INPUT, problem, step="checking the input")
        k, m, t = self.kind, self._m, self.target
        if self.operation == "upload":
            return self._enter(_Step.SEND_COUNT, now, self.timeouts.default_s,
                               k.count(m, t, len(self.items), self._checksum, self.meta))
        if self.operation == "download":
            return self._enter(_Step.WAIT_COUNT, now, self.timeouts.default_s, k.request_list(m, t))
        if self.operation == "clear":
            return self._enter(_Step.WAIT_CLEAR, now, self.timeouts.default_s, k.clear(m, t))
        if self.operation == "set_current":
            return self._enter(_Step.WAIT_CURRENT, now, self.timeouts.default_s, self._set_current_msg())
        raise ValueError(f"unknown operation {self.operation!r}")

    def receive(self, msg, now: float) -> Output:
        if self.done or self.step is _Step.IDLE:
            return NOTHING
        if _from(msg) != self.target or not _addressed_to(msg, *self.source):
            return NOTHING
        role = self._role(msg)
        if role is None:
            return NOTHING
        self.heard = True
        handler = _CLIENT_TRANSITIONS.get((self.operation, self.step), {}).get(role)
        if handler is None:
            return Output(handled=True)
        out = getattr(self, handler)(msg, now)
        return Output(out.send, out.done, out.progress, out.events, True)

    def tick(self, now: float) -> Output:
        if self.step is _Step.IDLE:
            return self.start(now)
        if self.done or self.deadline is None or now < self.deadline:
            return NOTHING
        if self.retries >= self.timeouts.retries:
            wait = self.timeouts.item_s if self.step is _Step.REQUEST_ITEMS else self.timeouts.default_s
            return self._finish(Result.TIMEOUT, f"gave up after {self.timeouts.retries} retries, "
                                                f"{wait:g} s each")
        self.retries += 1
        k, m, t = self.kind, self._m, self.target
        if self.step is _Step.SEND_COUNT:
            return self._rearm(now, self.timeouts.default_s, k.count(m, t, len(self.items), self._checksum, self.meta))
        if self.step is _Step.WAIT_ACK:  # the final ACK may be lost: repeat the last item to get it again
            return self._rearm(now, self.timeouts.default_s, k.item(m, t, self.items[-1]))
        if self.step is _Step.SERVE_ITEMS:  # the vehicle drives: only wait
            return self._rearm(now, self.timeouts.default_s)
        if self.step is _Step.WAIT_COUNT:
            return self._rearm(now, self.timeouts.default_s, k.request_list(m, t))
        if self.step is _Step.REQUEST_ITEMS:
            return self._rearm(now, self.timeouts.item_s, k.request(m, t, self._next))
        if self.step is _Step.WAIT_CLEAR:
            return self._rearm(now, self.timeouts.default_s, k.clear(m, t))
        if self.step is _Step.WAIT_CURRENT:
            return self._rearm(now, self.timeouts.default_s, self._set_current_msg())
        return NOTHING  # pragma: no cover

    # --- helpers --------------------------------------------------------------------------------
    def _role(self, msg):
        if self.operation == "set_current":
            t = msg.get_type()
            if t == "COMMAND_ACK" and msg.command == 224:
                return "command_ack"
            if t == "MISSION_CURRENT":
                return "current"
            return None
        c = self.kind.classify(msg)
        if c is None:
            return None
        role, mtype = c
        if isinstance(self.kind, MissionKind) and mtype != self.kind.mission_type:
            return None  # e.g. fence traffic during a mission transfer
        return role

    def _validate(self) -> str:
        if self.operation == "upload":
            n = len(self.items)
            if n > UINT16_MAX - 1:
                return f"{n} items; at most {UINT16_MAX - 1} fit a transfer"
            seqs = [self.kind.item_seq(it) for it in self.items]
            if seqs != list(range(n)):
                bad = next(i for i, s in enumerate(seqs) if s != i)
                return f"item {bad} has seq {seqs[bad]}; sequence numbers must be 0..{n - 1}"
            if isinstance(self.kind, MissionKind):
                cur = sum(1 for it in self.items if it.current)
                if cur > 1:
                    return f"{cur} items are marked current; at most one may be"
                wrong = [it.seq for it in self.items if it.mission_type != self.kind.mission_type]
                if wrong:
                    return f"item {wrong[0]} has mission_type != {self.kind.mission_type}"
        if self.operation == "set_current" and not 0 <= self.seq < UINT16_MAX:
            return f"seq {self.seq} out of range"
        return ""

    def _enter(self, step, now, wait, *msgs) -> Output:
        self.step = step
        self.retries = 0
        self.deadline = now + wait
        return Output(send=tuple(msgs))

    def _rearm(self, now, wait, *msgs) -> Output:
        self.deadline = now + wait
        return Output(send=tuple(msgs))

    def _finish(self, result: Result, detail: str = "", items=(), checksum=0, step: str | None = None,
                send=()) -> Output:
        text = step or self.step_text()
        self.step = _Step.DONE
        self.deadline = None
        self.outcome = Outcome(self.label, result, text, detail, tuple(items), checksum, self.heard, self.target)
        return Output(send=tuple(send), done=self.outcome)

    # --- upload -----------------------------------------------------------------------------
    def _up_request(self, msg, now) -> Output:
        seq = int(msg.seq)
        n = len(self.items)
        if seq >= n:
            cancel = self.kind.ack(self._m, self.target, CANCELLED)
            return self._finish(Result.PROTOCOL_ERROR, f"vehicle requested seq {seq}, the upload has {n} items",
                                send=(cancel,))
        progress = ()
        if seq > self._highest:
            self._highest = seq
            self.retries = 0
            progress = (Progress(self.label, seq + 1, n),)
        else:  # a repeated request counts as a retry (the vehicle lost our item)
            self.retries += 1
            if self.retries > self.timeouts.retries:
                return self._finish(Result.TIMEOUT, f"item {seq} requested {self.retries} times")
        self._served.add(seq)
        self.step = _Step.WAIT_ACK if len(self._served) == n else _Step.SERVE_ITEMS
        self.deadline = now + self.timeouts.default_s
        # a legacy MISSION_REQUEST is answered with MISSION_ITEM_INT too (spec recommendation)
        return Output(send=(self.kind.item(self._m, self.target, self.items[seq]),), progress=progress)

    def _up_ack(self, msg, now) -> Output:
        code = self.kind.ack_code(msg)
        n = len(self.items)
        if code == ACCEPTED:
            if n == 0 or len(self._served) == n:
                bad = self._check_upload_ack(msg)
                if bad:
                    return self._finish(Result.CRC_MISMATCH, bad)
                return self._finish(Result.SUCCESS, checksum=self._checksum)
            return self._finish(Result.PROTOCOL_ERROR, f"vehicle acknowledged after {len(self._served)} of {n} "
                                                       "items were requested")
        if (code == INVALID_SEQUENCE and self.tolerate_interim_nack and self.step is _Step.SERVE_ITEMS):
            return NOTHING  # ArduPilot sends this mid-transfer and keeps requesting
        return self._finish(result_from_ack(code), f"{self.kind.names['ack']} "
                                                   f"{MAV_MISSION_RESULT_NAMES.get(code, code)}")

    def _check_upload_ack(self, msg) -> str:
        check = getattr(self.kind, "check_upload_ack", None)
        return check(msg, self.items, self._checksum) if check else ""

    # --- download ---------------------------------------------------------------------------
    def _down_count(self, msg, now) -> Output:
        n, checksum, meta = self.kind.count_of(msg)
        self._count, self._remote_checksum, self.meta = n, checksum, meta
        if n == 0:
            ack = self.kind.ack(self._m, self.target, ACCEPTED, 0, 0)
            return self._finish(Result.SUCCESS, send=(ack,))
        self._next = 0
        self._got = []
        return self._enter(_Step.REQUEST_ITEMS, now, self.timeouts.item_s, self.kind.request(self._m, self.target, 0))

    def _down_item(self, msg, now) -> Output:
        item = self.kind.parse_item(msg)
        seq = self.kind.item_seq(item)
        if seq != self._next:
            if seq > self._next:  # out of order: ask again for the one we need
                return Output(send=(self.kind.request(self._m, self.target, self._next),))
            return NOTHING  # a duplicate of one we already have
        self._got.append(item)
        self._next += 1
        self.retries = 0
        progress = (Progress(self.label, self._next, self._count),)
        if self._next < self._count:
            self.deadline = now + self.timeouts.item_s
            return Output(send=(self.kind.request(self._m, self.target, self._next),), progress=progress)
        checksum = self.kind.checksum(self._got)
        ack = self.kind.ack(self._m, self.target, ACCEPTED, self._count, checksum)
        if self._remote_checksum and checksum != self._remote_checksum:
            out = self._finish(Result.CRC_MISMATCH, f"received entries have CRC32 {checksum:08x}, the vehicle "
                                                    f"announced {self._remote_checksum:08x}", self._got, checksum,
                               send=(ack,))
        else:
            out = self._finish(Result.SUCCESS, items=self._got, checksum=checksum, send=(ack,))
        return Output(out.send, out.done, progress)

    def _down_nack(self, msg, now) -> Output:
        code = self.kind.ack_code(msg)
        if code == ACCEPTED:
            return NOTHING
        return self._finish(result_from_ack(code), f"{self.kind.names['ack']} {MAV_MISSION_RESULT_NAMES.get(code, code)}")

    # --- clear ------------------------------------------------------------------------------
    def _clear_ack(self, msg, now) -> Output:
        code = self.kind.ack_code(msg)
        if code == ACCEPTED:
            return self._finish(Result.SUCCESS)
        return self._finish(result_from_ack(code), f"{self.kind.names['ack']} {MAV_MISSION_RESULT_NAMES.get(code, code)}")

    # --- set current ------------------------------------------------------------------------
    def _set_current_msg(self):
        if self._legacy_current:
            return self._m.MAVLink_mission_set_current_message(self.target[0], self.target[1], self.seq)
        return self._m.MAVLink_command_long_message(self.target[0], self.target[1], 224, min(self.retries, 255),
                                                    float(self.seq), 0, 0, 0, 0, 0, 0)

    def _cur_ack(self, msg, now) -> Output:
        r = int(msg.result)
        if r == 0:
            return self._finish(Result.SUCCESS)
        if r == 5:  # MAV_RESULT_IN_PROGRESS
            return NOTHING
        if r == 3 and not self._legacy_current:  # UNSUPPORTED: fall back to MISSION_SET_CURRENT
            self._legacy_current = True
            return self._rearm(now, self.timeouts.default_s, self._set_current_msg())
        result = {1: Result.BUSY, 2: Result.DENIED, 3: Result.UNSUPPORTED, 6: Result.CANCELLED}.get(r, Result.ERROR)
        return self._finish(result, f"COMMAND_ACK result {r}")

    def _cur_current(self, msg, now) -> Output:
        if int(msg.seq) == self.seq:
            return self._finish(Result.SUCCESS)
        return NOTHING


# --- vehicle side --------------------------------------------------------------------------------
class _S(enum.Enum):
    IDLE = "idle"
    RECEIVING = "receiving"
    SENDING = "sending"


@dataclass
class _Session:
    partner: tuple
    mission_type: int
    count: int
    legacy: bool = False
    expected: int = 0
    retries: int = 0
    deadline: float = 0.0
    buffer: list = field(default_factory=list)
    items: tuple = ()
    checksum: int = 0
    meta: dict = field(default_factory=dict)


_SERVER_TRANSITIONS = {
    _S.IDLE: {"count": "_sv_count", "request_list": "_sv_request_list", "clear": "_sv_clear",
              "request": "_sv_stray_request", "item": "_sv_stray_item"},
    _S.RECEIVING: {"count": "_sv_count", "item": "_sv_item", "ack": "_sv_cancel", "request_list": "_sv_request_list",
                   "clear": "_sv_clear"},
    _S.SENDING: {"request": "_sv_request", "ack": "_sv_download_ack", "request_list": "_sv_request_list",
                 "count": "_sv_count", "clear": "_sv_clear"},
}


class TransferServer:
    """Vehicle side of one transfer service (missions or beamformer tables); see the module doc.

    ``mission_types``: the plan types stored (each independently).  ``validate(item) -> int``:
    MAV_MISSION_RESULT code for one received item (0 = accept).  ``max_items``: more -> NO_SPACE.
    ``clear_allowed(mission_type) -> bool``: False answers a clear with MAV_MISSION_DENIED.
    """

    def __init__(self, kind: Kind, sysid: int, compid: int = 1, *, mission_types=(0,), validate=None,
                 max_items: int = 1000, timeouts: Timeouts = Timeouts(), clear_allowed: Callable | None = None):
        self.kind = kind
        self.sysid, self.compid = int(sysid), int(compid)
        self.mission_types = tuple(mission_types)
        self.validate = validate or (lambda item: 0)
        self.max_items = int(max_items)
        self.timeouts = timeouts
        self.clear_allowed = clear_allowed or (lambda mission_type: True)
        self._plans: dict[int, tuple] = {t: () for t in self.mission_types}
        self._checksums: dict[int, int] = {t: 0 for t in self.mission_types}
        self._meta: dict[int, dict] = {t: {} for t in self.mission_types}
        self.state = _S.IDLE
        self._s: _Session | None = None
        self._last_upload: tuple | None = None  # (partner, mission_type, last item, ack message)
        self._m = dialect.load()

    # --- stored plans -----------------------------------------------------------------------------
    def items(self, mission_type: int = 0) -> tuple:
        """The stored items (entries) of one plan type, as uploaded."""
        return self._plans.get(mission_type, ())

    def checksum(self, mission_type: int = 0) -> int:
        return self._checksums.get(mission_type, 0)

    def meta(self, mission_type: int = 0) -> dict:
        return dict(self._meta.get(mission_type, {}))

    def replace_items(self, items, mission_type: int = 0, meta=None) -> None:
        """Store a plan directly (e.g. restored at start-up); no messages are produced."""
        self._store(mission_type, tuple(items), meta or {})

    @property
    def busy(self) -> bool:
        return self.state is not _S.IDLE

    @property
    def deadline(self) -> float | None:
        return self._s.deadline if self._s is not None else None

    def items_for_download(self, mission_type: int) -> tuple:
        return self.items(mission_type)

    # --- entry points -----------------------------------------------------------------------------
    def receive(self, msg, now: float) -> Output:
        c = self.kind.classify(msg)
        if c is None or not _addressed_to(msg, self.sysid, self.compid):
            return NOTHING
        role, mtype = c
        if mtype not in self.mission_types and not (role == "clear" and mtype == MAV_MISSION_TYPE_ALL):
            if role in ("count", "request_list", "clear"):
                return Output(send=(self.kind.ack(self._m, _from(msg), UNSUPPORTED, mission_type=mtype),), handled=True)
            return Output(handled=True)
        partner = _from(msg)
        if (self._s is not None and partner != self._s.partner and role in ("count", "request_list", "clear")):
            ack = self.kind.ack(self._m, partner, DENIED, mission_type=mtype)
            return Output(send=(ack,), events=(Aborted(self.kind.service, role, Result.DENIED,
                                                       f"busy with {self._s.partner}", partner),), handled=True)
        if self._s is not None and partner != self._s.partner:
            return Output(handled=True)
        handler = _SERVER_TRANSITIONS[self.state].get(role)
        if handler is None:
            return Output(handled=True)
        out = getattr(self, handler)(msg, partner, mtype, now)
        return Output(out.send, out.done, out.progress, out.events, True)

    def tick(self, now: float) -> Output:
        s = self._s
        if s is None or now < s.deadline:
            return NOTHING
        if self.state is _S.RECEIVING:
            s.retries += 1
            if s.retries > self.timeouts.retries:
                ack = self.kind.ack(self._m, s.partner, CANCELLED, mission_type=s.mission_type)
                return self._abort("upload", Result.TIMEOUT, f"no item {s.expected} after {self.timeouts.retries} "
                                                             "retries", send=(ack,))
            s.deadline = now + self.timeouts.item_s
            return Output(send=(self.kind.request(self._m, s.partner, s.expected, s.mission_type, s.legacy),))
        if self.state is _S.SENDING:  # the GCS drives a download; give up quietly when it goes silent
            return self._abort("download", Result.TIMEOUT, "the GCS stopped requesting items")
        return NOTHING  # pragma: no cover

    # --- internals --------------------------------------------------------------------------------
    def _store(self, mission_type, items, meta) -> int:
        self._plans[mission_type] = tuple(items)
        self._checksums[mission_type] = self.kind.checksum(items) if items else 0
        self._meta[mission_type] = dict(meta)
        self._on_stored(mission_type)
        return self._checksums[mission_type]

    def _on_stored(self, mission_type) -> None:
        """Hook for subclasses (reset the current item etc.)."""

    def _idle(self) -> None:
        self.state = _S.IDLE
        self._s = None

    def _abort(self, operation, result, detail, send=()) -> Output:
        partner = self._s.partner if self._s else (0, 0)
        self._idle()
        return Output(send=tuple(send), events=(Aborted(self.kind.service, operation, result, detail, partner),))

    def _sv_count(self, msg, partner, mtype, now) -> Output:
        n, checksum, meta = self.kind.count_of(msg)
        s = self._s
        if (self.state is _S.RECEIVING and s.count == n and s.mission_type == mtype and s.expected == 0):
            s.deadline = now + self.timeouts.item_s  # our first request was lost: ask again
            return Output(send=(self.kind.request(self._m, partner, 0, mtype, s.legacy),))
        self._idle()  # a new upload replaces any transfer in progress with this partner
        if n == 0:
            return self._clear(partner, mtype)
        if n > self.max_items:
            ack = self.kind.ack(self._m, partner, NO_SPACE, mission_type=mtype)
            return Output(send=(ack,), events=(Aborted(self.kind.service, "upload", Result.NO_SPACE,
                                                       f"{n} items, at most {self.max_items}", partner),))
        self.state = _S.RECEIVING
        self._s = _Session(partner, mtype, n, legacy=False, deadline=now + self.timeouts.item_s, checksum=checksum,
                           meta=meta)
        self._last_upload = None
        return Output(send=(self.kind.request(self._m, partner, 0, mtype),))

    def _sv_item(self, msg, partner, mtype, now) -> Output:
        s = self._s
        if mtype != s.mission_type:
            return NOTHING
        item = self.kind.parse_item(msg)
        seq = self.kind.item_seq(item)
        if self.kind.is_legacy(msg):
            s.legacy = True
        if seq != s.expected:
            if seq > s.expected:  # out of order: drop it, ask again for the one we need
                s.deadline = now + self.timeouts.item_s
                return Output(send=(self.kind.request(self._m, partner, s.expected, mtype, s.legacy),))
            return NOTHING  # duplicate of an item we already have
        code = self.validate(item)
        if code:
            ack = self.kind.ack(self._m, partner, code, mission_type=mtype)
            return self._abort("upload", result_from_ack(code), f"item {seq} rejected with "
                                                               f"{MAV_MISSION_RESULT_NAMES.get(code, code)}",
                               send=(ack,))
        s.buffer.append(item)
        s.expected += 1
        s.retries = 0
        s.deadline = now + self.timeouts.item_s
        if s.expected < s.count:
            return Output(send=(self.kind.request(self._m, partner, s.expected, mtype, s.legacy),))
        return self._commit(partner, mtype, now)

    def _commit(self, partner, mtype, now) -> Output:
        s = self._s
        items = tuple(s.buffer)
        check = getattr(self.kind, "check_received", None)
        problem = check(items, s.checksum, s.meta) if check else ""
        if problem:
            ack = self.kind.ack(self._m, partner, ERROR, len(items), self.kind.checksum(items), mission_type=mtype)
            return self._abort("upload", Result.CRC_MISMATCH, problem, send=(ack,))
        checksum = self._store(mtype, items, s.meta)
        ack = self.kind.ack(self._m, partner, ACCEPTED, len(items), checksum, mission_type=mtype)
        self._last_upload = (partner, mtype, items[-1], ack)
        self._idle()
        return Output(send=(ack,), events=(Stored(self.kind.service, mtype, items, checksum, partner),))

    def _sv_cancel(self, msg, partner, mtype, now) -> Output:
        if self.kind.ack_code(msg) == CANCELLED:
            return self._abort("upload", Result.CANCELLED, "cancelled by the GCS")
        return NOTHING

    def _sv_request_list(self, msg, partner, mtype, now) -> Output:
        self._idle()
        items = self.items_for_download(mtype)
        count = self.kind.count(self._m, partner, len(items), self.checksum(mtype), self.meta(mtype), mission_type=mtype)
        if not items:
            return Output(send=(count,))
        self.state = _S.SENDING
        self._s = _Session(partner, mtype, len(items), items=items,
                           deadline=now + self.timeouts.default_s * (self.timeouts.retries + 1))
        return Output(send=(count,))

    def _sv_request(self, msg, partner, mtype, now) -> Output:
        s = self._s
        if mtype != s.mission_type:
            return NOTHING
        seq = int(msg.seq)
        if seq >= s.count:
            ack = self.kind.ack(self._m, partner, INVALID_SEQUENCE, mission_type=mtype)
            return self._abort("download", Result.INVALID_SEQUENCE, f"GCS requested seq {seq} of {s.count}",
                               send=(ack,))
        s.deadline = now + self.timeouts.default_s * (self.timeouts.retries + 1)
        return Output(send=(self.kind.item(self._m, partner, s.items[seq], legacy=self.kind.is_legacy(msg)),))

    def _sv_download_ack(self, msg, partner, mtype, now) -> Output:
        if mtype == self._s.mission_type:
            self._idle()
        return NOTHING

    def _sv_stray_request(self, msg, partner, mtype, now) -> Output:
        # the download already timed out here but the GCS is still pulling: the plan is stored, answer
        items = self.items_for_download(mtype)
        seq = int(msg.seq)
        if seq < len(items):
            return Output(send=(self.kind.item(self._m, partner, items[seq], legacy=self.kind.is_legacy(msg)),))
        return NOTHING

    def _sv_stray_item(self, msg, partner, mtype, now) -> Output:
        # a repeat of the last item after a completed upload means our final ACK was lost
        last = self._last_upload
        if last is None or last[0] != partner or last[1] != mtype:
            return NOTHING
        item = self.kind.parse_item(msg)
        if self.kind.item_seq(item) == self.kind.item_seq(last[2]):
            return Output(send=(last[3],))
        return NOTHING

    def _sv_clear(self, msg, partner, mtype, now) -> Output:
        self._idle()
        return self._clear(partner, mtype)

    def _clear(self, partner, mtype) -> Output:
        types = self.mission_types if mtype == MAV_MISSION_TYPE_ALL else (mtype,)
        if not all(self.clear_allowed(t) for t in types):
            ack = self.kind.ack(self._m, partner, DENIED, mission_type=mtype)
            return Output(send=(ack,), events=(Aborted(self.kind.service, "clear", Result.DENIED,
                                                       "clearing is not allowed now", partner),))
        for t in types:
            self._store(t, (), {})
        self._last_upload = None
        ack = self.kind.ack(self._m, partner, ACCEPTED, mission_type=mtype)
        return Output(send=(ack,), events=tuple(Cleared(self.kind.service, t, partner) for t in types))


# --- missions, vehicle side ----------------------------------------------------------------------
DEFAULT_MISSION_COMMANDS = frozenset({
    16,   # NAV_WAYPOINT
    17,   # NAV_LOITER_UNLIM
    19,   # NAV_LOITER_TIME
    20,   # NAV_RETURN_TO_LAUNCH
    21,   # NAV_LAND
    22,   # NAV_TAKEOFF
    93,   # NAV_DELAY
    112,  # CONDITION_DELAY
    177,  # DO_JUMP
    178,  # DO_CHANGE_SPEED
    179,  # DO_SET_HOME
})
_FENCE_COMMANDS = frozenset({5000, 5001, 5002, 5003, 5004})
_RALLY_COMMANDS = frozenset({5100})
_NAV_COMMANDS = frozenset({16, 17, 18, 19, 20, 21, 22, 93, 5000, 5001, 5002, 5003, 5004, 5100})


def _finite(*xs) -> bool:
    return all(math.isfinite(x) for x in xs)


def validate_mission_item(item: MissionItem, supported=DEFAULT_MISSION_COMMANDS, max_speed_mps: float | None = None) -> int:
    """The MAV_MISSION_RESULT a vehicle answers for one item (0 = accepted).

    Positional (NAV_*, fence, rally) items need a global frame (0, 3, 5, 6) with lat/lon in
    range and a finite altitude; the emulator does not model terrain (frames 10, 11).
    """
    allowed = {0: supported, 1: _FENCE_COMMANDS, 2: _RALLY_COMMANDS}.get(item.mission_type, frozenset())
    if item.command not in allowed:
        return UNSUPPORTED
    if item.command in _NAV_COMMANDS and item.command not in (20, 93):
        if item.frame not in (0, 3, 5, 6):
            return UNSUPPORTED_FRAME
        if not -900_000_000 <= item.x <= 900_000_000:
            return INVALID_PARAM5_X
        if not -1_800_000_000 <= item.y <= 1_800_000_000:
            return INVALID_PARAM6_Y
        if not _finite(item.z):
            return INVALID_PARAM7
    if item.command == MAV_CMD_NAV_WAYPOINT:
        if not (_finite(item.param1) and item.param1 >= 0):
            return INVALID_PARAM1
        if not (_finite(item.param2) and item.param2 >= 0):
            return INVALID_PARAM2
    if item.command == MAV_CMD_DO_CHANGE_SPEED:
        if item.param1 not in (0.0, 1.0, 2.0, 3.0):
            return INVALID_PARAM1
        sp = item.param2
        if not (_finite(sp) and (sp > 0 or sp in (-1.0, -2.0))):
            return INVALID_PARAM2
        if max_speed_mps is not None and sp > max_speed_mps:
            return INVALID_PARAM2
    return ACCEPTED


class MissionServer(TransferServer):
    """Vehicle side of the mission protocol: missions, fences and rally points, set-current.

    ``home_at_seq0``: ArduPilot convention -- seq 0 of the mission is home; a download
    returns the vehicle's home there (see :meth:`set_home`), whatever was uploaded.
    ``supported_commands``: MAV_CMDs accepted in missions (others -> MAV_MISSION_UNSUPPORTED).
    ``max_speed_mps``: DO_CHANGE_SPEED above it -> MAV_MISSION_INVALID_PARAM2 (None: no check).
    Also answers MAV_CMD_DO_SET_MISSION_CURRENT (COMMAND_LONG/COMMAND_INT) with COMMAND_ACK
    plus MISSION_CURRENT, and the legacy MISSION_SET_CURRENT with MISSION_CURRENT; other
    commands are left to the caller (``handled`` is False).
    """

    def __init__(self, sysid: int, compid: int = 1, *, home_at_seq0: bool = False,
                 supported_commands=DEFAULT_MISSION_COMMANDS, max_speed_mps: float | None = None,
                 max_items: int = 1000, timeouts: Timeouts = Timeouts(), clear_allowed: Callable | None = None):
        super().__init__(MissionKind(), sysid, compid, mission_types=(0, 1, 2),
                         validate=lambda it: validate_mission_item(it, self.supported_commands, self.max_speed_mps),
                         max_items=max_items, timeouts=timeouts, clear_allowed=clear_allowed)
        self.home_at_seq0 = bool(home_at_seq0)
        self.supported_commands = frozenset(supported_commands)
        self.max_speed_mps = max_speed_mps
        self.home_item: MissionItem | None = None
        self.current = 0

    def set_home(self, lat_e7: int, lon_e7: int, alt_amsl_m: float) -> None:
        """The home position a download reports at seq 0 when ``home_at_seq0`` (frame 0, AMSL)."""
        self.home_item = MissionItem(0, 0, MAV_CMD_NAV_WAYPOINT, current=0, autocontinue=1, x=int(lat_e7),
                                     y=int(lon_e7), z=float(alt_amsl_m))

    def items_for_download(self, mission_type: int) -> tuple:
        items = self.items(mission_type)
        if mission_type == 0 and self.home_at_seq0 and items and self.home_item is not None:
            home = self.home_item
            items = (MissionItem(0, home.frame, home.command, items[0].current, 1, home.param1, home.param2,
                                 home.param3, home.param4, home.x, home.y, home.z),) + items[1:]
        return items

    def _on_stored(self, mission_type) -> None:
        if mission_type == 0:
            n = len(self.items(0))
            self.current = 1 if (self.home_at_seq0 and n > 1) else 0

    # --- set current --------------------------------------------------------------------------
    def set_current(self, seq: int, now: float = 0.0, partner: tuple | None = None) -> Output:
        """Make ``seq`` the current item.  Success: MISSION_CURRENT broadcast + CurrentSet event;
        an invalid seq: STATUSTEXT and no change (the spec's failure signal)."""
        n = len(self.items(0))
        if not 0 <= seq < n:
            text = f"set current: seq {seq} invalid, mission has {n} items".encode()[:50]
            return Output(send=(self._m.MAVLink_statustext_message(4, text),))  # MAV_SEVERITY_WARNING
        self.current = int(seq)
        return Output(send=(self.mission_current_message(),), events=(CurrentSet(self.current, partner),))

    def mission_current_message(self, mission_state: int = 0, mission_mode: int = 0):
        """MISSION_CURRENT for telemetry: current seq, total (UINT16_MAX when empty), state, mode."""
        n = len(self.items(0))
        return self._m.MAVLink_mission_current_message(self.current, n if n else UINT16_MAX, mission_state,
                                                       mission_mode)

    def item_reached_message(self, seq: int):
        return self._m.MAVLink_mission_item_reached_message(int(seq))

    def receive(self, msg, now: float) -> Output:
        t = msg.get_type()
        if t in ("COMMAND_LONG", "COMMAND_INT") and msg.command == 224:
            if not _addressed_to(msg, self.sysid, self.compid):
                return NOTHING
            return self._do_set_current(msg, now)
        if t == "MISSION_SET_CURRENT":
            if not _addressed_to(msg, self.sysid, self.compid):
                return NOTHING
            out = self.set_current(int(msg.seq), now, _from(msg))
            return Output(out.send, None, (), out.events, True)
        if t == "MISSION_WRITE_PARTIAL_LIST" and _addressed_to(msg, self.sysid, self.compid):
            ack = self.kind.ack(self._m, _from(msg), UNSUPPORTED, mission_type=int(getattr(msg, "mission_type", 0)))
            return Output(send=(ack,), handled=True)
        return super().receive(msg, now)

    def _do_set_current(self, msg, now) -> Output:
        partner = _from(msg)
        seq = int(msg.param1) if _finite(msg.param1) else -1
        n = len(self.items(0))
        if seq == -1:  # "no change" (only reset jump counters): accept
            ack = self._m.MAVLink_command_ack_message(224, 0, 0, 0, partner[0], partner[1])
            return Output(send=(ack, self.mission_current_message()), handled=True)
        if not 0 <= seq < n:
            ack = self._m.MAVLink_command_ack_message(224, 2, 0, 0, partner[0], partner[1])  # DENIED
            return Output(send=(ack,), handled=True)
        out = self.set_current(seq, now, partner)
        ack = self._m.MAVLink_command_ack_message(224, 0, 0, 0, partner[0], partner[1])
        return Output((ack,) + out.send, None, (), out.events, True)
