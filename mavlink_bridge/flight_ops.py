"""GCS operations around a flight on a real autopilot: wait until it is ready, take off, land, read.

Sans-IO operations for :class:`mavlink_bridge.link.GroundStation` (``start``/``receive``/
``tick``, ``deadline``, ``outcome``, as :class:`~mavlink_bridge.command.CommandClient`):

* :class:`GuidedTakeoffOp` -- the ArduCopter sequence (``../shared/ardupilot-sitl/README.md``):
  GUIDED mode; arm, repeated until the pre-arm checks pass (an autopilot that just booted
  refuses with "PreArm: ..." / "Arm: Need Position Estimate" for tens of seconds) or the
  readiness budget ends; MAV_CMD_NAV_TAKEOFF to the altitude at once (ArduCopter disarms again
  after DISARM_DELAY without a take-off); then wait until the vehicle holds that altitude.  A
  refusal ends it with the autopilot's own words (its last STATUSTEXT).
* :class:`LandOp` -- LAND mode, then wait until the vehicle has disarmed itself on the ground.
* :class:`ParamReadOp` -- PARAM_REQUEST_READ until PARAM_VALUE (the vehicle's own limits and gains).
* :class:`MessageRequestOp` -- MAV_CMD_REQUEST_MESSAGE until that message (GPS_GLOBAL_ORIGIN:
  the origin of the vehicle's local frame, which is its own EKF origin, not the mission's).

Times are the GCS clock; ``clock_rate`` (vehicle seconds per GCS second, the SITL speedup) scales
the budgets that are vehicle time (a climb at 2.5 m/s).
"""

from __future__ import annotations

import math

from . import dialect
from .command import CommandClient, RequestOp
from .transfer_results import NOTHING, Outcome, Output, Result, Timeouts

__all__ = ["GuidedTakeoffOp", "LandOp", "ParamReadOp", "MessageRequestOp", "MAV_CMD_NAV_TAKEOFF", "MAV_CMD_DO_SET_MODE",
           "MAV_CMD_REQUEST_MESSAGE", "GPS_GLOBAL_ORIGIN_ID", "armed"]

MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_REQUEST_MESSAGE = 512
GPS_GLOBAL_ORIGIN_ID = 49
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1


def armed(heartbeat) -> bool:
    return bool(int(heartbeat.base_mode) & MAV_MODE_FLAG_SAFETY_ARMED)


class _Steps:
    """A GCS operation made of steps: each step is a command (a :class:`CommandClient`) or a wait for a
    condition on the vehicle's messages, with its own budget.  Subclasses list the steps in ``_plan`` and
    watch the vehicle in ``_watch`` (called with every message from the target system)."""

    label = "operation"

    def __init__(self, target, *, timeouts: Timeouts = Timeouts(), clock_rate: float = 1.0):
        self.target = (int(target[0]), int(target[1]))
        self.timeouts = timeouts
        self.clock_rate = float(clock_rate)
        self.deadline: float | None = None
        self.heard = False
        self.outcome: Outcome | None = None
        self.statustext: list[str] = []  # what the vehicle said during the operation, in order
        self._m = dialect.load()
        self._steps = list(self._plan())
        self._cmd: CommandClient | None = None
        self._step_end = math.inf
        self._started = False
        self.step = ""

    # --- what a subclass gives ------------------------------------------------------------------
    def _plan(self):  # pragma: no cover - abstract
        """Yield steps: ("command", name, command id, params, retry_for_s) -- a refusal is asked again every second
        for ``retry_for_s`` vehicle seconds -- or ("wait", name, budget_s, cond): ``cond(now)`` True when done, a
        string (the reason) when it can no longer be."""
        raise NotImplementedError

    def _watch(self, msg, now: float) -> None:
        """Note what the vehicle reports (subclasses keep their own state)."""

    # --- sans-IO interface -------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.outcome is not None

    def start(self, now: float) -> Output:
        if self._started:
            return NOTHING
        self._started = True
        return self._next(now)

    def receive(self, msg, now: float) -> Output:
        if self.done or not self._started or msg.get_srcSystem() != self.target[0]:
            return NOTHING
        kind = msg.get_type()
        if kind == "STATUSTEXT":
            text = str(msg.text).rstrip("\x00").strip()
            if text:
                self.statustext = (self.statustext + [text])[-20:]
        if msg.get_srcComponent() == self.target[1]:
            self.heard = True
            self._watch(msg, now)
        if self._cmd is not None and kind == "COMMAND_ACK":
            out = self._cmd.receive(msg, now)
            if out.done is not None:
                return self._command_done(out.done, now)
            return out
        return self._check_wait(now)

    def tick(self, now: float) -> Output:
        if not self._started:
            return self.start(now)
        if self.done:
            return NOTHING
        if self._cmd is not None:
            out = self._cmd.tick(now)
            if out.done is not None:
                res = self._command_done(out.done, now)
                return Output(send=out.send + res.send, done=res.done, handled=True)
            self._set_deadline()
            return out
        if self._retry_at is not None and now >= self._retry_at:
            return self._send_command(now)
        return self._check_wait(now)

    # --- internals --------------------------------------------------------------------------------
    _retry_at: float | None = None
    _current: tuple | None = None

    def _set_deadline(self) -> None:
        d = [self._step_end]
        if self._cmd is not None and self._cmd.deadline is not None:
            d.append(self._cmd.deadline)
        if self._retry_at is not None:
            d.append(self._retry_at)
        if self._current is not None and self._current[0] == "wait":
            d.append(self._poll_at)
        self.deadline = min(d)

    def _next(self, now: float) -> Output:
        self._cmd, self._retry_at = None, None
        if not self._steps:
            return self._finish(Result.SUCCESS, "")
        self._current = self._steps.pop(0)
        kind, self.step = self._current[0], self._current[1]
        if kind == "command":
            until = self._current[4]
            self._step_end = math.inf if until is None else now + until / self.clock_rate
            return self._send_command(now)
        budget_s = self._current[2]
        self._step_end = now + budget_s / self.clock_rate
        self._poll_at = now
        return self._check_wait(now)

    def _send_command(self, now: float) -> Output:
        _, name, command, params, _ = self._current
        self._retry_at = None
        self._cmd = CommandClient(command, params, self.target, name=name, timeouts=self.timeouts)
        out = self._cmd.start(now)
        self._set_deadline()
        return Output(send=out.send, handled=True)

    def _command_done(self, outcome: Outcome, now: float) -> Output:
        self._cmd = None
        if outcome.ok:
            return self._next(now)
        if outcome.result in (Result.DENIED, Result.ERROR, Result.BUSY) and now + 1.0 < self._step_end:
            # refused for now (pre-arm checks): ask again in a second, until the step's budget ends
            self._retry_at = now + 1.0
            self._set_deadline()
            return Output(handled=True)
        said = self._said()
        return self._finish(outcome.result, f"{outcome.operation}: {outcome.result.value}"
                            + (f" ({outcome.detail})" if outcome.detail else "") + (f"; the vehicle said: {said}" if said else ""))

    def _check_wait(self, now: float) -> Output:
        if self._current is None or self._current[0] != "wait":
            return NOTHING
        _, name, budget_s, cond = self._current
        state = cond(now)
        if isinstance(state, str):  # the condition can no longer be met: the reason
            return self._finish(Result.ERROR, f"{name}: {state}")
        if state:
            return self._next(now)
        if now >= self._step_end:
            said = self._said()
            return self._finish(Result.TIMEOUT, f"{name}: not done within {budget_s:g} s"
                                + (f"; the vehicle said: {said}" if said else ""))
        self._poll_at = now + 0.05
        self._set_deadline()
        return NOTHING

    def _said(self) -> str:
        return "; ".join(dict.fromkeys(self.statustext[-3:]))

    def _finish(self, result: Result, detail: str) -> Output:
        self.deadline = None
        self.outcome = Outcome(self.label, result, self.step or "start", detail, heard=self.heard, target=self.target)
        return Output(done=self.outcome, handled=True)


class GuidedTakeoffOp(_Steps):
    """GUIDED, arm (retried until the pre-arm checks pass, within ``ready_s``), take off to ``alt_m`` above
    home and wait until the vehicle holds it within ``tol_m`` (vertical speed < 0.3 m/s).

    ``mode_params``: DO_SET_MODE params 1-3 of the guided mode (``mavlink_bridge.modes``).  ``climb_mps``:
    the expected climb rate, for the climb's budget (ArduCopter's WPNAV_SPEED_UP default: 2.5 m/s)."""

    label = "take-off"

    def __init__(self, target, alt_m: float, *, mode_params, ready_s: float = 120.0, climb_mps: float = 2.5,
                 tol_m: float = 0.5, timeouts: Timeouts = Timeouts(), clock_rate: float = 1.0):
        if not (math.isfinite(alt_m) and alt_m > 1.0):
            raise ValueError(f"alt_m: got {alt_m}; allowed: a finite altitude > 1 m above home")
        self.alt_m, self.mode_params, self.ready_s = float(alt_m), tuple(mode_params), float(ready_s)
        self.climb_mps, self.tol_m = float(climb_mps), float(tol_m)
        self._rel_alt = math.nan
        self._vz = math.nan
        self._armed = True  # armed by the step before the climb; a heartbeat says otherwise
        self._steady_since: float | None = None
        super().__init__(target, timeouts=timeouts, clock_rate=clock_rate)

    def _plan(self):
        yield ("command", "guided mode", MAV_CMD_DO_SET_MODE, self.mode_params, 10.0)
        yield ("command", "arm (pre-arm checks)", MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), self.ready_s)
        yield ("command", "take-off", MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, self.alt_m), 10.0)
        yield ("wait", f"climb to {self.alt_m:g} m", self.alt_m / self.climb_mps * 1.5 + 20.0, self._at_altitude)

    def _watch(self, msg, now: float) -> None:
        kind = msg.get_type()
        if kind == "GLOBAL_POSITION_INT":
            self._rel_alt, self._vz = msg.relative_alt / 1000.0, msg.vz / 100.0
        elif kind == "HEARTBEAT" and self.step.startswith("climb"):  # heartbeats of the climb only
            self._armed = armed(msg)

    def _at_altitude(self, now: float):
        if not self._armed:
            said = self._said()
            return "the vehicle disarmed during the climb" + (f" ({said})" if said else "")
        ok = abs(self._rel_alt - self.alt_m) <= self.tol_m and abs(self._vz) < 0.3
        if not ok:
            self._steady_since = None
            return False
        if self._steady_since is None:
            self._steady_since = now
        return now - self._steady_since >= 1.0 / self.clock_rate


class LandOp(_Steps):
    """LAND mode (``mode_params``), then wait until the vehicle reports itself disarmed (on the ground)."""

    label = "landing"

    def __init__(self, target, height_m: float, *, mode_params, descent_mps: float = 1.0,
                 timeouts: Timeouts = Timeouts(), clock_rate: float = 1.0):
        self.height_m, self.mode_params, self.descent_mps = float(height_m), tuple(mode_params), float(descent_mps)
        self._armed = True
        super().__init__(target, timeouts=timeouts, clock_rate=clock_rate)

    def _plan(self):
        yield ("command", "land mode", MAV_CMD_DO_SET_MODE, self.mode_params, 10.0)
        yield ("wait", "descend and disarm", self.height_m / self.descent_mps + 30.0, lambda now: not self._armed)

    def _watch(self, msg, now: float) -> None:
        if msg.get_type() == "HEARTBEAT":
            self._armed = armed(msg)


class ParamReadOp(RequestOp):
    """PARAM_REQUEST_READ(name) until the vehicle's PARAM_VALUE for it; ``value`` (float) then, or the op fails
    (an autopilot that does not know the parameter stays silent: TIMEOUT)."""

    step = "waiting for PARAM_VALUE"

    def __init__(self, name: str, target, *, timeouts: Timeouts = Timeouts(default_s=0.5, retries=3)):
        super().__init__(target, timeouts)
        self.name = str(name)
        self.label = f"read parameter {name}"
        self.value: float | None = None

    def _msg(self):
        return self._m.MAVLink_param_request_read_message(self.target[0], self.target[1], self.name.encode("ascii"), -1)

    def receive(self, msg, now: float) -> Output:
        if self.done or msg.get_type() != "PARAM_VALUE" or msg.get_srcSystem() != self.target[0]:
            return NOTHING
        pid = msg.param_id.decode() if isinstance(msg.param_id, bytes) else str(msg.param_id)
        if pid.rstrip("\x00") != self.name:
            return NOTHING
        self.heard = True
        self.value = float(msg.param_value)
        return self._finish(Result.SUCCESS, "")


class MessageRequestOp(RequestOp):
    """MAV_CMD_REQUEST_MESSAGE(``message_id``) until a message of ``reply`` type arrives (``message``)."""

    step = "waiting for the requested message"

    def __init__(self, message_id: int, reply: str, target, *, timeouts: Timeouts = Timeouts(default_s=1.0, retries=5)):
        super().__init__(target, timeouts)
        self.message_id, self.reply = int(message_id), str(reply)
        self.label = f"request {reply}"
        self.message = None

    def _msg(self):
        return self._m.MAVLink_command_long_message(self.target[0], self.target[1], MAV_CMD_REQUEST_MESSAGE,
                                                    min(self.retries, 255), float(self.message_id), 0, 0, 0, 0, 0, 0)

    def receive(self, msg, now: float) -> Output:
        if self.done or msg.get_srcSystem() != self.target[0]:
            return NOTHING
        if msg.get_type() == self.reply:
            self.heard = True
            self.message = msg
            return self._finish(Result.SUCCESS, "")
        if msg.get_type() == "COMMAND_ACK" and int(msg.command) == MAV_CMD_REQUEST_MESSAGE:
            self.heard = True
            if int(msg.result) not in (0, 5):
                return self._finish(Result.UNSUPPORTED, f"MAV_CMD_REQUEST_MESSAGE({self.message_id}) answered "
                                                        f"with result {int(msg.result)}")
            return Output(handled=True)
        return NOTHING
