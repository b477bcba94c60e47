"""The command protocol, GCS side: COMMAND_LONG with retries, COMMAND_ACK results.

:class:`CommandClient` is a sans-IO operation like
:class:`~mavlink_bridge.transfer_client.TransferClient` (``start``/``receive``/``tick``,
``deadline``, ``outcome``), so :class:`mavlink_bridge.link.GroundStation` runs it next to
transfers.  A lost command or ACK is repeated after ``timeouts.default_s`` with the
``confirmation`` field incremented, at most ``timeouts.retries`` times; MAV_RESULT_IN_PROGRESS
keeps waiting.  Helpers build the usual commands (arm, mission start, set mode).
:class:`ParamSetOp` is the same request/reply pattern for PARAM_SET -> PARAM_VALUE.
"""

from __future__ import annotations

import enum
import struct

from planner.errors import A2GError

from . import dialect
from .transfer_results import GCS_COMPID, GCS_SYSID, NOTHING, Outcome, Output, Result, Timeouts

__all__ = ["CommandResult", "CommandError", "RequestOp", "CommandClient", "ParamSetOp", "convert_result", "arm_op", "mission_start_op",
           "MAV_RESULT_NAMES"]

MAV_RESULT_NAMES = {0: "MAV_RESULT_ACCEPTED", 1: "MAV_RESULT_TEMPORARILY_REJECTED", 2: "MAV_RESULT_DENIED",
                    3: "MAV_RESULT_UNSUPPORTED", 4: "MAV_RESULT_FAILED", 5: "MAV_RESULT_IN_PROGRESS",
                    6: "MAV_RESULT_CANCELLED"}
_FROM_MAV_RESULT = {0: Result.SUCCESS, 1: Result.BUSY, 2: Result.DENIED, 3: Result.UNSUPPORTED, 4: Result.ERROR,
                    6: Result.CANCELLED}


class CommandResult(enum.Enum):
    SUCCESS = "accepted"
    TIMEOUT = "no COMMAND_ACK from the vehicle"
    TEMPORARILY_REJECTED = "temporarily rejected"
    DENIED = "denied"
    UNSUPPORTED = "unsupported"
    FAILED = "failed"
    CANCELLED = "cancelled"
    INVALID_INPUT = "invalid command"


_CONVERT = {Result.SUCCESS: CommandResult.SUCCESS, Result.TIMEOUT: CommandResult.TIMEOUT,
            Result.BUSY: CommandResult.TEMPORARILY_REJECTED, Result.DENIED: CommandResult.DENIED,
            Result.UNSUPPORTED: CommandResult.UNSUPPORTED, Result.ERROR: CommandResult.FAILED,
            Result.CANCELLED: CommandResult.CANCELLED, Result.INVALID_INPUT: CommandResult.INVALID_INPUT}


def convert_result(result: Result) -> CommandResult:
    return _CONVERT.get(result, CommandResult.FAILED)


class CommandError(A2GError):
    def __init__(self, vehicle: str, outcome: Outcome):
        self.vehicle = vehicle
        self.outcome = outcome
        self.result = convert_result(outcome.result)
        super().__init__(f"{vehicle}: {outcome.message()}")


class RequestOp:
    """A single request repeated until the vehicle's reply, the pattern of the command and
    parameter protocols (sans-IO, run by :class:`mavlink_bridge.link.GroundStation`).

    Subclasses give ``_msg()`` (the request, rebuilt on every repeat), ``label``, ``step``
    (what is awaited, for the error message) and ``receive``; the request is repeated after
    ``timeouts.default_s`` at most ``timeouts.retries`` times, then the op ends with TIMEOUT.
    """

    step = "waiting for a reply"

    def __init__(self, target, timeouts: Timeouts):
        self.target = (int(target[0]), int(target[1]))
        self.timeouts = timeouts
        self.deadline: float | None = None
        self.retries = 0
        self.heard = False
        self.outcome: Outcome | None = None
        self._started = False
        self._m = dialect.load()

    @property
    def done(self) -> bool:
        return self.outcome is not None

    def _msg(self):  # pragma: no cover - abstract
        raise NotImplementedError

    def start(self, now: float) -> Output:
        if self._started:
            return NOTHING
        self._started = True
        self.deadline = now + self.timeouts.default_s
        return Output(send=(self._msg(),))

    def tick(self, now: float) -> Output:
        if not self._started:
            return self.start(now)
        if self.done or now < self.deadline:
            return NOTHING
        if self.retries >= self.timeouts.retries:
            return self._finish(Result.TIMEOUT, f"gave up after {self.timeouts.retries} retries, "
                                                f"{self.timeouts.default_s:g} s each")
        self.retries += 1
        self.deadline = now + self.timeouts.default_s
        return Output(send=(self._msg(),))

    def _finish(self, result, detail) -> Output:
        self.deadline = None
        self.outcome = Outcome(self.label, result, self.step, detail, heard=self.heard, target=self.target)
        return Output(done=self.outcome, handled=True)


class CommandClient(RequestOp):
    """One COMMAND_LONG to one vehicle, until its COMMAND_ACK."""

    step = "waiting for COMMAND_ACK"

    def __init__(self, command: int, params=(), target=(1, 1), *, name: str | None = None,
                 source=(GCS_SYSID, GCS_COMPID), timeouts: Timeouts = Timeouts()):
        super().__init__(target, timeouts)
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.command = int(command)
        self.params = p[:7]
        self.source = (int(source[0]), int(source[1]))
        self.label = f"command {name or self.command}"

    def _msg(self):
        return self._m.MAVLink_command_long_message(self.target[0], self.target[1], self.command,
                                                    min(self.retries, 255), *self.params)

    def receive(self, msg, now: float) -> Output:
        if self.done or not self._started or msg.get_type() != "COMMAND_ACK":
            return NOTHING
        if (msg.get_srcSystem(), msg.get_srcComponent()) != self.target or int(msg.command) != self.command:
            return NOTHING
        ts, tc = getattr(msg, "target_system", 0), getattr(msg, "target_component", 0)
        if ts not in (0, self.source[0]) or tc not in (0, self.source[1]):
            return NOTHING
        self.heard = True
        r = int(msg.result)
        if r == 5:  # in progress
            self.deadline = now + self.timeouts.default_s
            return Output(handled=True)
        return self._finish(_FROM_MAV_RESULT.get(r, Result.ERROR), "" if r == 0 else MAV_RESULT_NAMES.get(r, str(r)))


class ParamSetOp(RequestOp):
    """PARAM_SET until the vehicle echoes PARAM_VALUE for the parameter (float32 compare)."""

    step = "waiting for PARAM_VALUE"

    def __init__(self, name: str, value: float, target, *, timeouts: Timeouts = Timeouts()):
        super().__init__(target, timeouts)
        self.name, self.value = name, float(value)
        self.label = f"set parameter {name}"

    def _msg(self):
        return self._m.MAVLink_param_set_message(self.target[0], self.target[1], self.name.encode("ascii"),
                                                 self.value, self._m.MAV_PARAM_TYPE_REAL32)

    def receive(self, msg, now: float) -> Output:
        if self.done or msg.get_type() != "PARAM_VALUE" or msg.get_srcSystem() != self.target[0]:
            return NOTHING
        pid = msg.param_id.decode() if isinstance(msg.param_id, bytes) else str(msg.param_id)
        if pid.rstrip("\x00") != self.name:
            return NOTHING
        self.heard = True
        got = float(msg.param_value)
        values = [got]
        if 1 <= int(getattr(msg, "param_type", 9)) <= 6:  # an integer parameter: PX4 echoes its bits in the float
            values.append(float(struct.unpack("<i", struct.pack("<f", got))[0]))
        want = struct.unpack("f", struct.pack("f", self.value))
        if any(struct.unpack("f", struct.pack("f", v)) == want for v in values):
            return self._finish(Result.SUCCESS, "")
        return self._finish(Result.INVALID, f"vehicle kept {self.name} = {values[-1]:g} (asked {self.value:g})")


def arm_op(target, arm: bool = True, **kw) -> CommandClient:
    """MAV_CMD_COMPONENT_ARM_DISARM (400)."""
    return CommandClient(400, (1.0 if arm else 0.0,), target, name="arm" if arm else "disarm", **kw)


def mission_start_op(target, first: int = 0, last: int = 0, **kw) -> CommandClient:
    """MAV_CMD_MISSION_START (300)."""
    return CommandClient(300, (float(first), float(last)), target, name="mission start", **kw)
