"""What the ground station must know about each autopilot: one profile per kind, picked by the HEARTBEAT.

A HEARTBEAT's ``autopilot`` field says what answers: MAV_AUTOPILOT_ARDUPILOTMEGA (3), PX4 (12) or
anything else ("generic": our emulated vehicles claim it by default and follow PX4's rules).
:class:`AutopilotProfile` holds the differences the GCS path needs (``../shared/ardupilot-sitl/
README.md`` for ArduPilot's, measured on ArduCopter 4.5.7):

* **modes** -- the DO_SET_MODE parameters and heartbeat ``custom_mode`` of the offboard mode
  (PX4 OFFBOARD / ArduPilot GUIDED), of holding (PX4 AUTO.LOITER / ArduPilot GUIDED itself: LOITER
  follows the RC sticks, and SITL's default RC input lands the copter) and of landing;
* **mission storage** -- :meth:`AutopilotProfile.stored_item` says what the autopilot gives back for
  an uploaded item, :meth:`~AutopilotProfile.compare_mission` compares a read-back with exactly that
  (ArduCopter: seq 0 is home and rewritten; NAV_WAYPOINT keeps param1 as whole seconds
  (uint16) and returns param2-4 as 0; non-positional commands come back in frame 0; altitudes are
  stored in centimetres, truncated) -- nothing looser;
* **boot** -- whether it boots on the ground and needs a take-off (ArduCopter: GUIDED + NAV_TAKEOFF,
  after the pre-arm checks pass) before it can fly the plan;
* **limits** -- :meth:`~AutopilotProfile.limit_params`: the parameters the plan needs set before it is
  flown (ArduCopter's GUIDED tracking is capped by WPNAV_SPEED, WPNAV_ACCEL, PSC_JERK_XY, ANGLE_MAX; a
  20 m/s plan flies at 10 m/s on the defaults).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .items import GLOBAL_FRAMES, MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, MissionItem, compare_items, f32

__all__ = ["AutopilotProfile", "PROFILES", "profile_for", "ARDUCOPTER_MODES", "MAV_AUTOPILOT_ARDUPILOTMEGA",
           "MAV_AUTOPILOT_PX4", "LimitError"]

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
_CUSTOM = 1.0  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
#: ArduCopter's mode numbers (custom_mode; DO_SET_MODE param2)
ARDUCOPTER_MODES = {"STABILIZE": 0, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9, "BRAKE": 17}
# PX4: custom_mode = main << 16 | sub << 24; DO_SET_MODE param2 = main, param3 = sub
_PX4 = {"OFFBOARD": (6, 0), "AUTO.LOITER": (4, 3), "AUTO.MISSION": (4, 4), "AUTO.LAND": (4, 6)}
#: ArduCopter 4.5 parameter limits (their documented ranges; values outside are refused here, not sent)
ARDUCOPTER_RANGES = {"WPNAV_SPEED": (20.0, 2000.0 * 1.5), "WPNAV_ACCEL": (50.0, 2000.0), "PSC_JERK_XY": (1.0, 50.0),
                     "ANGLE_MAX": (1000.0, 8000.0), "WPNAV_JERK": (1.0, 20.0)}


class LimitError(ValueError):
    """The plan needs more than the autopilot allows (the message names UAV, parameter, value and limit)."""


@dataclass(frozen=True)
class AutopilotProfile:
    """The GCS's view of one autopilot kind (module docstring).  Modes are (DO_SET_MODE params 1-3, custom_mode)."""

    name: str
    offboard_mode: tuple
    hold_mode: tuple
    land_mode: tuple
    home_at_seq0: bool | None  # forced by the autopilot (ArduPilot: True); None = the scenario's setting
    boots_on_ground: bool
    stores_in_cm: bool = False

    # --- missions ---------------------------------------------------------------------------------
    def stored_item(self, item: MissionItem) -> MissionItem:
        """What the autopilot returns on read-back for an uploaded ``item`` (identity for PX4-like storage)."""
        if self.name != "ardupilot":
            return item
        if item.command == MAV_CMD_NAV_WAYPOINT:
            hold = float(min(max(math.floor(item.param1), 0), 65535)) if math.isfinite(item.param1) else 0.0
            item = replace(item, param1=hold, param2=0.0, param3=0.0, param4=0.0)
        elif item.command == MAV_CMD_DO_CHANGE_SPEED:
            item = replace(item, frame=MAV_FRAME_GLOBAL, param4=0.0)
        if item.frame in GLOBAL_FRAMES and item.command == MAV_CMD_NAV_WAYPOINT:
            cm = int(np.float32(item.z) * np.float32(100.0))  # C's float -> int32 conversion truncates
            item = replace(item, z=f32(np.float32(cm) * np.float32(0.01)))
        return item

    def compare_mission(self, uploaded, downloaded, *, skip_seq0: bool) -> list[str]:
        """Differences between what the autopilot should hold after storing ``uploaded`` and ``downloaded``."""
        expected = [self.stored_item(i) for i in uploaded]
        if self.name == "ardupilot":  # stored values are exact (float32 and int32): compare them exactly
            return compare_items(expected, downloaded, skip_seq0=skip_seq0, tol_e7=0, rel=0.0, abs_tol=2e-6)
        return compare_items(expected, downloaded, skip_seq0=skip_seq0)

    def home_at_seq0_for(self, scenario_value: bool) -> bool:
        return scenario_value if self.home_at_seq0 is None else self.home_at_seq0

    # --- limits -------------------------------------------------------------------------------------
    def limit_params(self, uav: str, *, v_max_mps: float, a_max_mps2: float | None, j_max_mps3: float | None,
                     lean_deg: float, mission_j_mps3: float | None = None) -> dict:
        """The parameters (name -> value, the autopilot's units) the plan needs before it is flown, or {}.

        ArduCopter: WPNAV_SPEED (cm/s) 10 % above the fastest setpoint, WPNAV_ACCEL (cm/s^2, the
        correction the position controller may add) twice the plan's a_max (at least the default
        250), PSC_JERK_XY (m/s^3) twice j_max (at least the default 5), ANGLE_MAX (cdeg) the lean the
        streamed accelerations need plus 5 degrees (at least the default 3000), and for AUTO's own
        navigator (mission mode) WPNAV_JERK (m/s^3) the plan's j_max (default 1).  Raises
        :class:`LimitError` when a value is beyond what ArduCopter accepts."""
        if self.name != "ardupilot":
            return {}
        want = {"WPNAV_SPEED": math.ceil(v_max_mps * 110.0),
                "WPNAV_ACCEL": max(250.0, math.ceil(200.0 * (a_max_mps2 or 2.5))),
                "PSC_JERK_XY": max(5.0, math.ceil(2.0 * (j_max_mps3 or 2.5))),
                "ANGLE_MAX": max(3000.0, 100.0 * math.ceil(lean_deg + 5.0)),
                "WPNAV_JERK": min(20.0, max(1.0, float(mission_j_mps3 or 1.0)))}
        for name, value in want.items():
            lo, hi = ARDUCOPTER_RANGES[name]
            if value > hi:
                raise LimitError(f"{uav}: the plan needs {name} = {value:g} but ArduCopter allows at most {hi:g} "
                                 f"(lower uav.v_max_mps / a_max_mps2 / j_max_mps3 of the mission)")
        return {k: float(v) for k, v in want.items()}


def _px4(name):
    main, sub = _PX4[name]
    return ((_CUSTOM, float(main), float(sub)), (main << 16) | (sub << 24))


def _ap(name):
    n = ARDUCOPTER_MODES[name]
    return ((_CUSTOM, float(n), 0.0), n)


PROFILES = {
    "generic": AutopilotProfile("generic", _px4("OFFBOARD"), _px4("AUTO.LOITER"), _px4("AUTO.LAND"), None, False),
    "px4": AutopilotProfile("px4", _px4("OFFBOARD"), _px4("AUTO.LOITER"), _px4("AUTO.LAND"), None, False),
    "ardupilot": AutopilotProfile("ardupilot", _ap("GUIDED"), _ap("GUIDED"), _ap("LAND"), True, True, True),
}


def profile_for(autopilot: int | str) -> AutopilotProfile:
    """The profile of a HEARTBEAT's ``autopilot`` value (3 ArduPilot, 12 PX4, else generic) or of its name."""
    if isinstance(autopilot, str):
        return PROFILES[autopilot]
    return PROFILES[{MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot", MAV_AUTOPILOT_PX4: "px4"}.get(int(autopilot), "generic")]
