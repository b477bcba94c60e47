"""What the transfer machines take in and give back, shared by both sides.

The GCS side (:mod:`.transfer_client`) and the vehicle side (:mod:`.transfer_server`,
:mod:`.mission_server`) speak the same vocabulary, defined here and nowhere else:

- configuration: :class:`Timeouts` (spec: 1.5 s, 0.25 s for item waits, 5 retries) and the
  GCS's own ids (:data:`GCS_SYSID`, :data:`GCS_COMPID`);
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

__all__ = ["Timeouts", "Result", "Outcome", "Progress", "Output", "NOTHING", "Stored", "Cleared", "CurrentSet",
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
