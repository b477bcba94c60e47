"""The vehicle side of a transfer service, as a sans-IO state machine: :class:`TransferServer`.

Long-lived (the emulated vehicle drives it), one per service: the mission service is
:class:`mavlink_bridge.mission_server.MissionServer`, the beamformer-table service
:class:`mavlink_bridge.beam_table.BeamTableServer`; the :class:`~mavlink_bridge.transfer_kinds.Kind`
says how the service spells its messages.  The GCS-side peer is :mod:`.transfer_client`::

    srv = MissionServer(sysid=1, compid=1, home_at_seq0=False, timeouts=Timeouts())
    out = srv.receive(msg, now)   # any message; out.handled says whether it was ours
    out = srv.tick(now)           # call at least every few tens of ms
    send out.send (replies are addressed to the requester), inspect out.events:
        Stored(service, mission_type, items, checksum, partner)   a new plan is in place
        Cleared(service, mission_type, partner)
        CurrentSet(seq, partner)                                  set-current accepted (missions)
        Aborted(service, operation, result, detail, partner)      a transfer failed
    srv.items(mission_type=0) -> tuple   (the stored plan)

The states and the messages each state accepts are a table (``_SERVER_TRANSITIONS``).
Spec rules (mavlink.io/en/services/mission.html): the vehicle drives uploads by
MISSION_REQUEST_INT; timeouts 1.5 s (0.25 s for item waits) and at most 5 retries per
step, then the server goes idle and the old plan stays (uploads are atomic); repeated
requests are answered again, at once; out-of-order items are dropped and the expected one
re-requested; a request for a seq out of range ends the transfer; a partner other than
the one in a transfer is answered DENIED; MISSION_REQUEST (legacy) is answered in kind.
Beyond the spec: after a completed upload the server answers a repeat of the last item
with the final ACK again (the GCS sends it when that ACK is lost), so a lost final ACK
does not fail an upload that succeeded.  During an upload, a repeat of the item it received
last is answered at once with its request for the next one (the GCS repeats that item when
the request did not reach it) -- unless the repeat comes within ``Timeouts.repeat_guard_s``
of that request: then it crossed the request or is a copy the link made, and answering it
would only keep a second request/item pair circulating.  The server's own timers stay the
spec's (a repeat answered re-arms the item wait, like any request sent; it is no retry).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Callable

from . import dialect
from .items import MAV_MISSION_TYPE_ALL
from .transfer_kinds import Kind, addressed_to, source_of
from .transfer_results import (ACCEPTED, CANCELLED, DENIED, ERROR, INVALID_SEQUENCE, MAV_MISSION_RESULT_NAMES,
                               NO_SPACE, NOTHING, UNSUPPORTED, Aborted, Cleared, Output, Result, Stored, Timeouts,
                               result_from_ack)

__all__ = ["TransferServer"]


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
    requested_at: float = 0.0  # when the request for ``expected`` last went out (uploads)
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
        if c is None or not addressed_to(msg, self.sysid, self.compid):
            return NOTHING
        role, mtype = c
        if mtype not in self.mission_types and not (role == "clear" and mtype == MAV_MISSION_TYPE_ALL):
            if role in ("count", "request_list", "clear"):
                return Output(send=(self.kind.ack(self._m, source_of(msg), UNSUPPORTED, mission_type=mtype),), handled=True)
            return Output(handled=True)
        partner = source_of(msg)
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
            s.requested_at = now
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
            s.requested_at = now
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
                           meta=meta, requested_at=now)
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
                s.requested_at = now
                return Output(send=(self.kind.request(self._m, partner, s.expected, mtype, s.legacy),))
            if seq == s.expected - 1 and now - s.requested_at >= self.timeouts.repeat_guard_s:
                # the GCS repeats the item we have: our request for the next one was lost, ask again at once
                s.deadline = now + self.timeouts.item_s
                s.requested_at = now
                return Output(send=(self.kind.request(self._m, partner, s.expected, mtype, s.legacy),))
            return NOTHING  # a copy, or an older duplicate of an item we already have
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
        s.requested_at = now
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
