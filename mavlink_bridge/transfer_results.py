"""What the transfer machines take in and give back, shared by both sides.

The GCS side (:mod:`.transfer_client`) and the vehicle side (:mod:`.transfer_server`,
:mod:`.mission_server`) speak the same vocabulary, defined here and nowhere else:

- configuration: :class:`Timeouts` (spec: 1.5 s, 0.25 s for item waits, 5 retries) and the
  GCS's own ids (:data:`GCS_SYSID`, :data:`GCS_COMPID`);
- timing of the GCS side on a known link: :class:`RttEstimator` (one per link: SRTT, RTTVAR
  and the retransmission timeout, TCP's way) and :class:`Exchanges` (Karn's rule: which
  replies may be timed), used by :mod:`.transfer_client` and :class:`~.command.RequestOp`;
- results: :class:`Result`, the transfer-level result, and the MAV_MISSION_RESULT codes the
  vehicle answers with (``ACCEPTED`` ... ``CANCELLED``, their names in
  :data:`MAV_MISSION_RESULT_NAMES`), mapped to a :class:`Result` by :func:`result_from_ack`;
- outputs: every machine call returns an :class:`Output` (:data:`NOTHING` when it has nothing
  to do) carrying messages to send, :class:`Progress`, the GCS operation's final
  :class:`Outcome`, and the vehicle side's events :class:`Stored`, :class:`Cleared`,
  :class:`CurrentSet` and :class:`Aborted`.

The service modules (:mod:`.mission`, :mod:`.beam_table`, :mod:`.command`) map
:class:`Result` to their own service-level results.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

__all__ = ["Timeouts", "RttEstimator", "Exchanges", "Result", "Outcome", "Progress", "Output", "NOTHING", "Stored", "Cleared", "CurrentSet",
           "Aborted", "MAV_MISSION_RESULT_NAMES", "result_from_ack", "GCS_SYSID", "GCS_COMPID", "UINT16_MAX",
           "ACCEPTED", "ERROR", "UNSUPPORTED_FRAME", "UNSUPPORTED", "NO_SPACE", "INVALID", "INVALID_PARAM1",
           "INVALID_PARAM2", "INVALID_PARAM5_X", "INVALID_PARAM6_Y", "INVALID_PARAM7", "INVALID_SEQUENCE", "DENIED",
           "CANCELLED"]

GCS_SYSID = 255
GCS_COMPID = 190  # MAV_COMP_ID_MISSIONPLANNER
UINT16_MAX = 65535


@dataclass(frozen=True)
class Timeouts:
    """Per-step timeouts (s) and the retry budget (spec: 1.5 s, 0.25 s for item waits, 5 retries)."""

    default_s: float = 1.5
    item_s: float = 0.25
    retries: int = 5

    def budget_s(self) -> float:
        """Longest a GCS step waits before giving up: (retries + 1) * default_s."""
        return (self.retries + 1) * self.default_s

    @property
    def repeat_guard_s(self) -> float:
        """Vehicle side: a repeat of the item it already has that arrives sooner than this after its
        request for the next one crossed that request (or is a copy the link made), so it is not
        answered (item_s / 10: 25 ms with the spec's timers)."""
        return self.item_s / 10.0


class RttEstimator:
    """The round trip of one link, measured as TCP does (RFC 6298: Jacobson's SRTT and RTTVAR
    with Karn's rule), and the retransmission timeout (RTO) derived from it.

    ``sample(rtt_s)``: the round trip of an exchange whose request went out exactly once (the
    caller applies Karn's rule, see :class:`Exchanges`).  The first sample sets SRTT = R,
    RTTVAR = R / 2; later ones RTTVAR <- (1 - BETA) RTTVAR + BETA |SRTT - R|, then
    SRTT <- (1 - ALPHA) SRTT + ALPHA R, with ALPHA = 1/8, BETA = 1/4.  A sample ends any backoff.

    ``rto(cap_s, extra=0)``: how long to wait for a reply where the spec waits ``cap_s``:
    ``cap_s`` itself before the first sample (an unknown link gets the spec's timers), else
    max(SRTT + K RTTVAR, ``min_s``) (K = 4) times ``backoff`` ** (the link's backoff steps +
    ``extra``), never more than ``cap_s`` (the spec's value is the upper bound, also when it is
    below ``min_s``).  The operations pass ``extra`` = the retries beyond the spec's count in
    the step at hand (see :mod:`.transfer_client`).

    Backoff (Karn): TCP doubles the RTO on every timeout.  Here random loss on a measured
    link is the common case, and doubling after each loss more than doubles the recovery time
    at 30 % loss, so the link's RTO is doubled on evidence that it was too short:
    ``spurious()`` -- a second reply to a repeated request (the first copy was answered too,
    only late: the round trip grew beyond the RTO, and every reply would stay ambiguous).  The
    backoff lasts until the next sample.  ``retransmitted()`` counts repeats
    (``retransmissions``) without backing off.
    """

    ALPHA = 1.0 / 8.0
    BETA = 1.0 / 4.0
    K = 4.0
    MAX_BACKOFF_STEPS = 16

    def __init__(self, min_s: float = 0.05, backoff: float = 2.0):
        if not min_s > 0 or not backoff >= 1.0:
            raise ValueError(f"RttEstimator: min_s must be > 0 and backoff >= 1 (got {min_s!r}, {backoff!r})")
        self.min_s = float(min_s)
        self.backoff = float(backoff)
        self.srtt: float | None = None
        self.rttvar: float | None = None
        self.samples = 0
        self.retransmissions = 0
        self.spurious_count = 0
        self.backoff_steps = 0

    def __repr__(self) -> str:
        if self.srtt is None:
            return f"RttEstimator(no sample, min {self.min_s:g} s)"
        return (f"RttEstimator(srtt {1e3 * self.srtt:.2f} ms, rttvar {1e3 * self.rttvar:.2f} ms, "
                f"{self.samples} samples, {self.retransmissions} retransmissions, {self.spurious_count} spurious, "
                f"backoff x{self.backoff ** self.backoff_steps:g})")

    @property
    def known(self) -> bool:
        """Whether the link has been measured (before that, every wait is the spec's)."""
        return self.samples > 0

    def sample(self, rtt_s: float) -> None:
        r = max(0.0, float(rtt_s))
        if self.srtt is None:
            self.srtt, self.rttvar = r, r / 2.0
        else:
            self.rttvar = (1.0 - self.BETA) * self.rttvar + self.BETA * abs(self.srtt - r)
            self.srtt = (1.0 - self.ALPHA) * self.srtt + self.ALPHA * r
        self.samples += 1
        self.backoff_steps = 0

    def retransmitted(self) -> None:
        self.retransmissions += 1

    def spurious(self) -> None:
        self.spurious_count += 1
        self.backoff_steps = min(self.backoff_steps + 1, self.MAX_BACKOFF_STEPS)

    def base_rto(self) -> float | None:
        """max(SRTT + K RTTVAR, min_s) without backoff and cap (None before the first sample)."""
        if self.srtt is None:
            return None
        return max(self.srtt + self.K * self.rttvar, self.min_s)

    def rto(self, cap_s: float, extra: int = 0) -> float:
        base = self.base_rto()
        if base is None:
            return float(cap_s)
        steps = min(self.backoff_steps + max(0, int(extra)), 4 * self.MAX_BACKOFF_STEPS)
        return min(base * self.backoff ** steps, float(cap_s))


class Exchanges:
    """Karn's rule for one operation: which request went out when and how often, so that only
    the reply to a request sent exactly once is timed (a reply to a repeated request may answer
    either copy).  Keys name a request (e.g. ``("item", 3)``).

    ``sent(key, now)`` for every request sent; ``answered(key, now)`` when the reply it provokes
    arrives returns the round trip, or None when that request went out more than once, or never,
    or was answered already; ``again(key)`` for a further reply to it: True (once per key) when
    the request had been repeated -- both copies were answered, so the repeat was spurious.
    """

    def __init__(self):
        self._sent: dict = {}  # key -> [first sent at, sends, replies]

    def sent(self, key, now: float) -> None:
        got = self._sent.get(key)
        if got is None:
            self._sent[key] = [now, 1, 0]
        else:
            got[1] += 1

    def answered(self, key, now: float) -> float | None:
        got = self._sent.get(key)
        if got is None:
            return None
        got[2] += 1
        return now - got[0] if got[1] == 1 and got[2] == 1 else None

    def again(self, key) -> bool:
        got = self._sent.get(key)
        if got is None or got[1] < 2 or got[2] != 1:
            return False
        got[2] += 1
        return True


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
    meta: dict = field(default_factory=dict)  # what a download's COUNT said besides the count (beam tables: plan_id ...)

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
