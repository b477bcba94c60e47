"""Ground-station operations the bridge does not provide, in its operation style (sans-IO).

:class:`ParamSetOp`: PARAM_SET until the vehicle echoes PARAM_VALUE with the value
(float32 compare), repeated after ``timeouts.default_s`` at most ``timeouts.retries`` times.
It has the interface :class:`mavlink_bridge.link.GroundStation` runs (``start``,
``receive``, ``tick``, ``deadline``, ``label``, ``heard``, ``timeouts``).
"""

from __future__ import annotations

import numpy as np

from mavlink_bridge import dialect
from mavlink_bridge.mission_protocol import NOTHING, Outcome, Output, Result, Timeouts

__all__ = ["ParamSetOp"]


class ParamSetOp:
    def __init__(self, name: str, value: float, target, *, timeouts: Timeouts = Timeouts()):
        self.name, self.value = name, float(value)
        self.target = (int(target[0]), int(target[1]))
        self.timeouts = timeouts
        self.label = f"set parameter {name}"
        self.deadline = None
        self.heard = False
        self.outcome = None
        self.retries = 0
        self._m = dialect.load()

    def _msg(self):
        return self._m.MAVLink_param_set_message(self.target[0], self.target[1], self.name.encode("ascii"),
                                                 self.value, self._m.MAV_PARAM_TYPE_REAL32)

    def start(self, now: float) -> Output:
        self.deadline = now + self.timeouts.default_s
        return Output(send=(self._msg(),))

    def receive(self, msg, now: float) -> Output:
        if self.outcome is not None or msg.get_type() != "PARAM_VALUE" or msg.get_srcSystem() != self.target[0]:
            return NOTHING
        pid = msg.param_id.decode() if isinstance(msg.param_id, bytes) else str(msg.param_id)
        if pid.rstrip("\x00") != self.name:
            return NOTHING
        self.heard = True
        if np.float32(msg.param_value) == np.float32(self.value):
            return self._finish(Result.SUCCESS, "")
        return self._finish(Result.INVALID, f"vehicle kept {self.name} = {msg.param_value:g} (asked {self.value:g})")

    def tick(self, now: float) -> Output:
        if self.outcome is not None or self.deadline is None or now < self.deadline:
            return NOTHING
        if self.retries >= self.timeouts.retries:
            return self._finish(Result.TIMEOUT, f"no PARAM_VALUE after {self.retries} retries")
        self.retries += 1
        self.deadline = now + self.timeouts.default_s
        return Output(send=(self._msg(),))

    def _finish(self, result, detail) -> Output:
        self.deadline = None
        self.outcome = Outcome(self.label, result, "waiting for PARAM_VALUE", detail, heard=self.heard,
                               target=self.target)
        return Output(done=self.outcome, handled=True)
