"""The pre-flight gate on the GCS path: the plan's safety checks plus the home each vehicle reports.

:func:`mavlink_bridge.uploader.upload_plan` -- the one path of `upload`, `run` and `fly` --
calls :func:`planner.safety.check_plan_safe` twice: once before any link is opened (the
plan alone: separation, speed, acceleration, jerk, geofence), then with the homes the
vehicles report (:func:`read_homes`: MAV_CMD_REQUEST_MESSAGE for HOME_POSITION, the way
QGroundControl asks) against ``mavlink.max_home_distance_m``.  Only then is anything of
the plan sent.  A vehicle that reports no home is a problem the user may force through
(a real autopilot without a position fix has none).
"""

from __future__ import annotations

import math

from planner.safety import SafetyProblem

from .command import RequestOp
from .geodesy import Origin, global_to_enu
from .transfer_results import NOTHING, Output, Result, Timeouts

__all__ = ["HomeRequestOp", "read_homes", "MAV_CMD_REQUEST_MESSAGE", "HOME_POSITION_ID"]

MAV_CMD_REQUEST_MESSAGE = 512
HOME_POSITION_ID = 242
_FAILED_ACKS = {2: Result.DENIED, 3: Result.UNSUPPORTED, 4: Result.ERROR}


class HomeRequestOp(RequestOp):
    """MAV_CMD_REQUEST_MESSAGE(HOME_POSITION) until the vehicle's HOME_POSITION (``home``: lat_e7, lon_e7, alt_mm)."""

    step = "waiting for HOME_POSITION"
    label = "read home position"

    def __init__(self, target, *, timeouts: Timeouts = Timeouts()):
        super().__init__(target, timeouts)
        self.home: tuple[int, int, int] | None = None

    def _msg(self):
        return self._m.MAVLink_command_long_message(self.target[0], self.target[1], MAV_CMD_REQUEST_MESSAGE,
                                                    min(self.retries, 255), float(HOME_POSITION_ID), 0, 0, 0, 0, 0, 0)

    def receive(self, msg, now: float) -> Output:
        if self.done or not self._started or msg.get_srcSystem() != self.target[0]:
            return NOTHING
        kind = msg.get_type()
        if kind == "HOME_POSITION":
            self.heard = True
            self.home = (int(msg.latitude), int(msg.longitude), int(msg.altitude))
            return self._finish(Result.SUCCESS, "")
        if kind == "COMMAND_ACK" and int(msg.command) == MAV_CMD_REQUEST_MESSAGE:
            self.heard = True
            r = int(msg.result)
            if r in _FAILED_ACKS:
                return self._finish(_FAILED_ACKS[r], f"MAV_CMD_REQUEST_MESSAGE answered with result {r}")
            return Output(handled=True)
        return NOTHING


def read_homes(gs, names: dict, targets, origin: Origin, *, timeouts: Timeouts = Timeouts(), on_message=None,
               deadline_s: float | None = 30.0, patience_s: float = 0.0):
    """The home of each target as ENU metres around the plan's origin: ({uav: (e, n)}, [SafetyProblem for those
    that answered but reported no home], {uav: message} of those that never answered).  ``names``: uav name ->
    link name on ``gs``.  ``patience_s``: how long to keep asking a vehicle that answers but has no home yet (an
    autopilot that just booted sets its home once its position estimate is good: ArduCopter ~20 s)."""
    import time

    ops = {}

    def factory(t):
        def make():
            op = HomeRequestOp((t.sysid, t.compid), timeouts=timeouts)
            ops[t.name] = op
            return op
        return make

    end = time.monotonic() + patience_s
    pending = list(targets)
    while True:
        gs.run({names[t.name]: [factory(t)] for t in pending}, on_message=on_message, attempts=1, deadline_s=deadline_s)
        waiting = [t for t in pending if ops.get(t.name) is not None and ops[t.name].home is None and ops[t.name].heard]
        if not waiting or time.monotonic() >= end:
            break
        gs.pump(min(2.0, max(0.0, end - time.monotonic())), on_message)
        pending = waiting
    homes, problems, silent = {}, [], {}
    for t in targets:
        op = ops.get(t.name)
        if op is not None and op.home is not None:
            e, n, _ = global_to_enu(op.home[0], op.home[1], op.home[2] / 1000.0 - origin.alt_m, origin)
            homes[t.name] = (float(e), float(n))
        elif op is None or not op.heard:
            silent[t.name] = op.outcome.message() if op is not None and op.outcome is not None else "no answer"
        else:
            why = op.outcome.message() if op is not None and op.outcome is not None else "no answer"
            problems.append(SafetyProblem("home", t.name.capitalize(), 0, 0.0, math.nan, math.nan, "m", ">",
                                          detail=f"reported no home position ({why}); cannot check "
                                                 "mavlink.max_home_distance_m"))
    return homes, problems, silent
