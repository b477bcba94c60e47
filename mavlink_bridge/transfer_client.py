"""The GCS side of a transfer, as a sans-IO state machine: :class:`TransferClient`.

One object is one operation -- upload, download, clear or set-current -- against one
vehicle (queue them; :class:`mavlink_bridge.link.GroundStation` runs them one at a time).
No sockets, no clock: every method takes ``now`` (seconds, any monotonic origin) and
returns an :class:`~mavlink_bridge.transfer_results.Output`.  Messages in and out are
objects of the generated dialect (:func:`mavlink_bridge.dialect.load`); incoming ones must
come from a codec (``dialect.parse``) so their source ids are set.  The service is chosen
by the :class:`~mavlink_bridge.transfer_kinds.Kind` (missions, fences, rally points, or
beamformer tables); the vehicle-side peer is :mod:`.transfer_server`::

    op = TransferClient.upload(MISSION, items, target=(1, 1))   # or .download / .clear
    op = TransferClient.set_current(seq=3, target=(1, 1))       # missions only
    out = op.start(now); send(out.send)
    on every message: out = op.receive(msg, now); on a timer: out = op.tick(now)
    op.deadline  -> next time tick() has work (None when done)
    out.done     -> Outcome (result, step, detail, items, checksum) exactly once
    out.progress -> Progress(operation, done, total) per item

Inputs are checked in :meth:`TransferClient.start` before anything is sent.  The steps and
the messages each step accepts are a table (``_CLIENT_TRANSITIONS``).  Spec rules
(mavlink.io/en/services/mission.html): the vehicle drives uploads by MISSION_REQUEST_INT,
so while items are being requested the client only waits; a step times out after
``Timeouts.default_s`` (``item_s`` for item waits) and is retried at most
``Timeouts.retries`` times, and a repeated request for an earlier item counts as a retry;
MISSION_ACK codes map to :class:`~mavlink_bridge.transfer_results.Result`.  When the final
ACK of an upload is lost, the client repeats the last item, which the vehicle answers with
that ACK again.

Timing on a measured link (beyond the spec).  Given the link's
:class:`~mavlink_bridge.transfer_results.RttEstimator` (``rtt=``, or :meth:`bind_rtt`, which
:class:`~mavlink_bridge.link.GroundStation` calls), every wait is the estimator's RTO, capped
at the spec's value for that wait (``default_s``; ``item_s`` for item waits and, while items
are being requested, for the wait for the next request), and the replies to requests sent
exactly once feed the estimator (Karn's rule).  Before the first sample -- and without an
estimator -- the machine runs the spec's fixed timers exactly as above.  With a measured
link two things change: (1) while items are being requested and the next request does not
come within the RTO, the client repeats the item last requested (the vehicle then either
gets it or, already holding it, repeats its request at once: :mod:`.transfer_server`); (2)
a step gives up only after ``retries`` retries *and* the spec's budget for it,
(retries + 1) x the spec's wait, without progress -- short timeouts retransmit sooner, they
never give up sooner.  The first retries + 1 waits of a step are the RTO; later ones double,
up to ``default_s`` (a vehicle that is gone sees about as many repeats as with the spec's
timers).  A reply to a request that went out more than once is not timed, nor is a vehicle's
request later than its own item wait (``item_s``: it may be the vehicle's repeat); a second
reply to a repeated request tells the estimator its RTO was too short (``spurious``).
"""

from __future__ import annotations

import enum

from . import dialect
from .transfer_kinds import MISSION, Kind, MissionKind, addressed_to, source_of
from .transfer_results import (ACCEPTED, CANCELLED, GCS_COMPID, GCS_SYSID, INVALID_SEQUENCE,
                               MAV_MISSION_RESULT_NAMES, NOTHING, UINT16_MAX, Exchanges, Outcome, Output, Progress,
                               Result, RttEstimator, Timeouts, result_from_ack)

__all__ = ["TransferClient"]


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

# which of the spec's waits each step uses: "default" (default_s), "item" (item_s), "serve" (waiting for the
# vehicle's next request: default_s with the spec's timers, the RTO capped at item_s on a measured link)
_WAIT_KIND = {_Step.SEND_COUNT: "default", _Step.SERVE_ITEMS: "serve", _Step.WAIT_ACK: "default",
              _Step.WAIT_COUNT: "default", _Step.REQUEST_ITEMS: "item", _Step.WAIT_CLEAR: "default",
              _Step.WAIT_CURRENT: "default"}


class TransferClient:
    """One GCS operation (upload, download, clear, set-current) against one vehicle.

    Build with the classmethods; inputs are validated in :meth:`start` before anything is
    sent (an invalid input ends at once with ``Result.INVALID_INPUT``).
    """

    def __init__(self, kind: Kind, operation: str, target: tuple, *, items=(), seq: int = 0, meta=None,
                 source: tuple = (GCS_SYSID, GCS_COMPID), timeouts: Timeouts = Timeouts(),
                 tolerate_interim_nack: bool = True, rtt: RttEstimator | None = None):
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
        self.rtt = rtt
        self._x = Exchanges()
        self._since = 0.0  # when the current step started or last made progress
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

    def bind_rtt(self, rtt: RttEstimator | None) -> None:
        """Time this operation with the link's estimator (GroundStation does this for every op it runs)."""
        self.rtt = rtt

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
            self._x.sent("count", now)
            return self._enter(_Step.SEND_COUNT, now, k.count(m, t, len(self.items), self._checksum, self.meta))
        if self.operation == "download":
            self._x.sent("list", now)
            return self._enter(_Step.WAIT_COUNT, now, k.request_list(m, t))
        if self.operation == "clear":
            self._x.sent("clear", now)
            return self._enter(_Step.WAIT_CLEAR, now, k.clear(m, t))
        if self.operation == "set_current":
            self._x.sent("current", now)
            return self._enter(_Step.WAIT_CURRENT, now, self._set_current_msg())
        raise ValueError(f"unknown operation {self.operation!r}")

    def receive(self, msg, now: float) -> Output:
        if self.done or self.step is _Step.IDLE:
            return NOTHING
        if source_of(msg) != self.target or not addressed_to(msg, *self.source):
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
        if self._exhausted(now):
            return self._finish(Result.TIMEOUT, self._gave_up_text(now))
        self.retries += 1
        if self.rtt is not None:
            self.rtt.retransmitted()
        k, m, t = self.kind, self._m, self.target
        if self.step is _Step.SEND_COUNT:
            self._x.sent("count", now)
            return self._rearm(now, k.count(m, t, len(self.items), self._checksum, self.meta))
        if self.step is _Step.WAIT_ACK:  # the final ACK may be lost: repeat the last item to get it again
            self._x.sent(("item", len(self.items) - 1), now)
            return self._rearm(now, k.item(m, t, self.items[-1]))
        if self.step is _Step.SERVE_ITEMS:
            if not self._measured:  # the spec: the vehicle drives, only wait
                return self._rearm(now)
            # a measured link: repeat the item last requested -- lost, or the vehicle's next request was
            self._x.sent(("item", self._highest), now)
            return self._rearm(now, k.item(m, t, self.items[self._highest]))
        if self.step is _Step.WAIT_COUNT:
            self._x.sent("list", now)
            return self._rearm(now, k.request_list(m, t))
        if self.step is _Step.REQUEST_ITEMS:
            self._x.sent(("request", self._next), now)
            return self._rearm(now, k.request(m, t, self._next))
        if self.step is _Step.WAIT_CLEAR:
            self._x.sent("clear", now)
            return self._rearm(now, k.clear(m, t))
        if self.step is _Step.WAIT_CURRENT:
            self._x.sent("current", now)
            return self._rearm(now, self._set_current_msg())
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

    # --- timing -------------------------------------------------------------------------------
    @property
    def _measured(self) -> bool:
        """The link's round trip is known: adaptive waits (else the spec's fixed timers)."""
        return self.rtt is not None and self.rtt.known

    def _spec_wait(self, step=None) -> float:
        kind = _WAIT_KIND.get(step or self.step, "default")
        return self.timeouts.item_s if kind == "item" else self.timeouts.default_s

    def _wait_s(self) -> float:
        """How long the current step waits for an answer before repeating itself."""
        if not self._measured:
            return self._spec_wait()
        kind = _WAIT_KIND.get(self.step, "default")
        beyond = self.retries - self.timeouts.retries  # past the spec's count the waits double (a vehicle gone?)
        cap = self.timeouts.item_s if kind == "item" or (kind == "serve" and beyond < 0) else self.timeouts.default_s
        return self.rtt.rto(cap, beyond)

    def _budget_s(self) -> float:
        return (self.timeouts.retries + 1) * self._spec_wait()

    def _exhausted(self, now: float, retries: int | None = None) -> bool:
        """Give up?  The spec: after ``retries`` retries.  A measured link: also not before the spec's budget."""
        r = self.retries if retries is None else retries
        if r < self.timeouts.retries:
            return False
        return not self._measured or now >= self._since + self._budget_s() - 1e-9

    def _gave_up_text(self, now: float) -> str:
        if not self._measured:
            return f"gave up after {self.timeouts.retries} retries, {self._spec_wait():g} s each"
        return (f"gave up after {self.retries} retries in {now - self._since:.1f} s without progress "
                f"with timeouts adapted to the link's round trip; the spec's budget is {self._budget_s():g} s")

    def _arm(self, now: float) -> None:
        self.deadline = now + self._wait_s()
        if self._measured and self.retries >= self.timeouts.retries:  # the last wait ends at the spec's budget
            end = self._since + self._budget_s()
            if now < end < self.deadline:
                self.deadline = end

    def _sampled(self, key, now: float, below_s: float | None = None) -> None:
        """Time the reply to ``key`` (Karn's rule); ``below_s``: longer round trips are ambiguous too."""
        rtt = self._x.answered(key, now)
        if rtt is not None and self.rtt is not None and (below_s is None or rtt < below_s):
            self.rtt.sample(rtt)

    def _again(self, key) -> None:
        """A further reply to ``key``: if we had repeated that request, the repeat was spurious."""
        if self._x.again(key) and self.rtt is not None:
            self.rtt.spurious()

    def _enter(self, step, now, *msgs) -> Output:
        self.step = step
        self.retries = 0
        self._since = now
        self._arm(now)
        return Output(send=tuple(msgs))

    def _rearm(self, now, *msgs) -> Output:
        self._arm(now)
        return Output(send=tuple(msgs))

    def _finish(self, result: Result, detail: str = "", items=(), checksum=0, step: str | None = None,
                send=()) -> Output:
        text = step or self.step_text()
        self.step = _Step.DONE
        self.deadline = None
        self.outcome = Outcome(self.label, result, text, detail, tuple(items), checksum, self.heard, self.target,
                               dict(self.meta))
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
            # the vehicle repeats its request after its own item wait (item_s): a request that comes that late
            # may be that repeat, not the answer to our message, so it is not timed
            self._sampled("count" if self._highest < 0 else ("item", self._highest), now, self.timeouts.item_s)
            self._highest = seq
            self.retries = 0
            self._since = now
            progress = (Progress(self.label, seq + 1, n),)
        else:  # a repeated request counts as a retry (the vehicle lost our item)
            self._again("count" if seq == 0 else ("item", seq - 1))
            self.retries += 1
            if self._exhausted(now, self.retries - 1):
                return self._finish(Result.TIMEOUT, f"item {seq} requested {self.retries} times")
        self._served.add(seq)
        self.step = _Step.WAIT_ACK if len(self._served) == n else _Step.SERVE_ITEMS
        self._arm(now)
        self._x.sent(("item", seq), now)
        # a legacy MISSION_REQUEST is answered with MISSION_ITEM_INT too (spec recommendation)
        return Output(send=(self.kind.item(self._m, self.target, self.items[seq]),), progress=progress)

    def _up_ack(self, msg, now) -> Output:
        code = self.kind.ack_code(msg)
        n = len(self.items)
        if code == ACCEPTED:
            if n == 0 or len(self._served) == n:
                self._sampled(("item", n - 1) if n else "count", now)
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
        self._sampled("list", now)
        self._count, self._remote_checksum, self.meta = n, checksum, meta
        if n == 0:
            ack = self.kind.ack(self._m, self.target, ACCEPTED, 0, 0)
            return self._finish(Result.SUCCESS, send=(ack,))
        self._next = 0
        self._got = []
        self._x.sent(("request", 0), now)
        return self._enter(_Step.REQUEST_ITEMS, now, self.kind.request(self._m, self.target, 0))

    def _down_item(self, msg, now) -> Output:
        item = self.kind.parse_item(msg)
        seq = self.kind.item_seq(item)
        if seq != self._next:
            if seq > self._next:  # out of order: ask again for the one we need
                self._x.sent(("request", self._next), now)
                return Output(send=(self.kind.request(self._m, self.target, self._next),))
            self._again(("request", seq))
            return NOTHING  # a duplicate of one we already have
        self._sampled(("request", seq), now)
        self._got.append(item)
        self._next += 1
        self.retries = 0
        self._since = now
        progress = (Progress(self.label, self._next, self._count),)
        if self._next < self._count:
            self._arm(now)
            self._x.sent(("request", self._next), now)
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
        self._sampled("clear", now)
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
        self._sampled("current", now)  # (not MISSION_CURRENT: the vehicle streams it anyway)
        if r == 0:
            return self._finish(Result.SUCCESS)
        if r == 5:  # MAV_RESULT_IN_PROGRESS
            return NOTHING
        if r == 3 and not self._legacy_current:  # UNSUPPORTED: fall back to MISSION_SET_CURRENT
            self._legacy_current = True
            self._x.sent("current legacy", now)
            return self._rearm(now, self._set_current_msg())
        result = {1: Result.BUSY, 2: Result.DENIED, 3: Result.UNSUPPORTED, 6: Result.CANCELLED}.get(r, Result.ERROR)
        return self._finish(result, f"COMMAND_ACK result {r}")

    def _cur_current(self, msg, now) -> Output:
        if int(msg.seq) == self.seq:
            return self._finish(Result.SUCCESS)
        return NOTHING
