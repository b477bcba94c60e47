"""The command protocol, GCS side: COMMAND_LONG with retries, COMMAND_ACK results.

:class:`CommandClient` is a sans-IO operation like
:class:`~mavlink_bridge.transfer_client.TransferClient` (``start``/``receive``/``tick``,
``deadline``, ``outcome``), so :class:`mavlink_bridge.link.GroundStation` runs it next to
transfers.  A lost command or ACK is repeated after ``timeouts.default_s`` with the
``confirmation`` field incremented, at most ``timeouts.retries`` times; MAV_RESULT_IN_PROGRESS
keeps waiting.  Helpers build the usual commands (arm, mission start, set mode).
:class:`ParamSetOp` is the same request/reply pattern for PARAM_SET -> PARAM_VALUE.

On a measured link (an :class:`~mavlink_bridge.transfer_results.RttEstimator` bound by
:class:`~mavlink_bridge.link.GroundStation`) a :class:`RequestOp` whose reply is immediate
(:class:`ParamSetOp`, the pre-flight home request; not :class:`CommandClient`, whose ACK
follows the command's execution) repeats its request after the
estimator's RTO (at most ``default_s``) instead of ``default_s``, gives up only after
``retries`` retries *and* the spec's budget, (retries + 1) x ``default_s``, and times the
first reply to a request sent once (Karn's rule); before the first sample it runs the spec's
timers exactly.
"""

from __future__ import annotations

import enum
import functools
import struct

from planner.errors import A2GError

from . import dialect
from .transfer_results import GCS_COMPID, GCS_SYSID, NOTHING, Outcome, Output, Result, RttEstimator, Timeouts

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

    RTT (see the module doc): :meth:`bind_rtt` attaches the link's estimator to ops that use this
    class's retry loop (subclasses with their own ``tick``, the log transfers, keep their timers).
    The first message a subclass's ``receive`` marks as heard is the reply to the request: it is
    timed when the request went out once (``receive`` is wrapped for that, see ``__init_subclass__``).
    """

    step = "waiting for a reply"
    times_by_rtt = True  # False: the reply's delay is not the link's (a COMMAND_ACK comes after the command ran)

    def __init__(self, target, timeouts: Timeouts):
        self.target = (int(target[0]), int(target[1]))
        self.timeouts = timeouts
        self.deadline: float | None = None
        self.retries = 0
        self.heard = False
        self.outcome: Outcome | None = None
        self.rtt: RttEstimator | None = None
        self._started = False
        self._sent_at = 0.0  # first send of the request (also where the spec's budget starts)
        self._timed = False  # the reply has been timed (or could not be)
        self._m = dialect.load()

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        inner = cls.__dict__.get("receive")
        if inner is None or getattr(inner, "_times_reply", False):
            return

        @functools.wraps(inner)
        def receive(self, msg, now):
            out = inner(self, msg, now)
            self._time_reply(now)
            return out

        receive._times_reply = True
        cls.receive = receive

    @property
    def done(self) -> bool:
        return self.outcome is not None

    def bind_rtt(self, rtt: RttEstimator | None) -> None:
        """Time this op with the link's estimator (only ops that use RequestOp's own retry loop and whose
        reply comes as soon as the request arrives)."""
        if self.times_by_rtt and type(self).tick is RequestOp.tick:
            self.rtt = rtt

    def _msg(self):  # pragma: no cover - abstract
        raise NotImplementedError

    # --- timing ---------------------------------------------------------------------------------
    @property
    def _measured(self) -> bool:
        return self.rtt is not None and self.rtt.known

    def _request_wait_s(self) -> float:
        if not self._measured:
            return self.timeouts.default_s
        return self.rtt.rto(self.timeouts.default_s, self.retries - self.timeouts.retries)

    def _time_reply(self, now: float) -> None:
        """Karn's rule: the first reply is a sample only if the request went out once."""
        if getattr(self, "rtt", None) is None or self._timed or not (self.heard and self._started):
            return
        self._timed = True
        if self.retries == 0:
            self.rtt.sample(now - self._sent_at)

    def start(self, now: float) -> Output:
        if self._started:
            return NOTHING
        self._started = True
        self._sent_at = now
        self.deadline = now + self._request_wait_s()
        return Output(send=(self._msg(),))

    def tick(self, now: float) -> Output:
        if not self._started:
            return self.start(now)
        if self.done or now < self.deadline:
            return NOTHING
        budget = (self.timeouts.retries + 1) * self.timeouts.default_s
        if self.retries >= self.timeouts.retries and (not self._measured or now >= self._sent_at + budget - 1e-9):
            if not self._measured:
                return self._finish(Result.TIMEOUT, f"gave up after {self.timeouts.retries} retries, "
                                                    f"{self.timeouts.default_s:g} s each")
            return self._finish(Result.TIMEOUT, f"gave up after {self.retries} retries in {now - self._sent_at:.1f} s "
                                                f"with timeouts adapted to the link's round trip; the spec's budget is "
                                                f"{budget:g} s")
        self.retries += 1
        if self.rtt is not None:
            self.rtt.retransmitted()
        self.deadline = now + self._request_wait_s()
        if self._measured and self.retries >= self.timeouts.retries and now < self._sent_at + budget < self.deadline:
            self.deadline = self._sent_at + budget  # the last wait ends at the spec's budget
        return Output(send=(self._msg(),))

    def _finish(self, result, detail) -> Output:
        self.deadline = None
        self.outcome = Outcome(self.label, result, self.step, detail, heard=self.heard, target=self.target)
        return Output(done=self.outcome, handled=True)


class CommandClient(RequestOp):
    """One COMMAND_LONG to one vehicle, until its COMMAND_ACK.

    Keeps the spec's fixed timers on any link: the ACK comes once the command has been carried
    out (arming checks, a mode change), which the link's round trip does not predict, and a
    repeated action command is not always harmless on a real autopilot."""

    step = "waiting for COMMAND_ACK"
    times_by_rtt = False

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
