"""Flight modes and how the heartbeat encodes them, per autopilot convention (DESIGN "MAVLink").

Ground stations read ``custom_mode`` by the autopilot type the heartbeat claims, so the
emulator follows one real autopilot's conventions per claim:

* ``generic`` (MAV_AUTOPILOT_GENERIC, the default) and ``px4`` (MAV_AUTOPILOT_PX4): PX4's
  encoding, ``custom_mode = main_mode << 16 | sub_mode << 24``; DO_SET_MODE carries
  param2 = main mode, param3 = sub mode (AUTO = 4, sub-mode MISSION = 4, LOITER = 3;
  OFFBOARD = 6, no sub mode).
* ``ardupilot`` (MAV_AUTOPILOT_ARDUPILOTMEGA): ArduCopter's mode numbers in ``custom_mode``
  and DO_SET_MODE param2 (AUTO = 3, GUIDED = 4, LOITER = 5, BRAKE = 17, POSHOLD = 16).

The vehicle knows three behaviours: ``hold`` (hover where it is), ``mission`` (execute the
stored mission) and ``offboard`` (track the SET_POSITION_TARGET_* setpoints a ground
station streams: PX4 OFFBOARD, ArduPilot GUIDED); every mode name below maps to one of them.
The rules for entering and leaving offboard differ per convention (sim/vehicle.py).

The onboard flight log stores the mode as a small integer, :data:`LOG_MODE_CODES`:
0 = hold (AUTO.LOITER, POSCTL; ArduPilot LOITER, POSHOLD, BRAKE), 1 = mission
(AUTO.MISSION; AUTO), 2 = offboard (OFFBOARD; GUIDED), 3 = failsafe hold (the hold mode
entered by the offboard-loss failsafe, until the next mode change), 4 = geofence hold (the
mode :attr:`Convention.brake` entered by a geofence breach with FENCE_ACTION 4, until the
next mode change).

The DataFlash log's ``MODE`` message (:func:`dataflash_mode`) carries two numbers: ``Mode``,
ArduCopter's number of the mode (the numbering DataFlash tools name modes by: AUTO.MISSION
-> AUTO 3, OFFBOARD -> GUIDED 4, AUTO.LOITER -> LOITER 5, POSCTL -> POSHOLD 16), and
``ModeNum``, the autopilot's own number: ArduCopter's under the ``ardupilot`` convention, PX4's
``vehicle_status.nav_state`` otherwise (POSCTL 2, AUTO_MISSION 3, AUTO_LOITER 4, OFFBOARD 14;
PX4 msg/VehicleStatus.msg).
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["Mode", "Convention", "CONVENTIONS", "MISSION", "HOLD", "OFFBOARD", "LOG_MODE_CODES",
           "LOG_FAILSAFE_HOLD", "LOG_FENCE_HOLD", "dataflash_mode", "PX4_NAV_STATE", "COPTER_EQUIVALENT"]

MISSION, HOLD, OFFBOARD = "mission", "hold", "offboard"
LOG_MODE_CODES = {HOLD: 0, MISSION: 1, OFFBOARD: 2}
LOG_FAILSAFE_HOLD = 3
LOG_FENCE_HOLD = 4


@dataclass(frozen=True)
class Mode:
    name: str
    behaviour: str  # MISSION, HOLD or OFFBOARD
    custom_mode: int  # as the heartbeat carries it
    base_flags: int  # MAV_MODE_FLAG_* other than CUSTOM_MODE_ENABLED and SAFETY_ARMED


_AUTO_FLAGS = mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
_POS_FLAGS = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
_GUIDED_FLAGS = mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED


def _px4(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


@dataclass(frozen=True)
class Convention:
    """One autopilot's mode numbering: ``autopilot`` is the MAV_AUTOPILOT value the heartbeat sends.

    ``brake``: the hold mode a geofence breach switches to (PX4 AUTO.LOITER, ArduPilot BRAKE).
    """

    name: str
    autopilot: int
    modes: tuple[Mode, ...]
    default: str  # the mode at boot
    brake: str = "AUTO.LOITER"

    def by_name(self, name: str) -> Mode:
        return next(m for m in self.modes if m.name == name)

    def from_custom_mode(self, custom_mode: int) -> Mode | None:
        """The mode a SET_MODE message's custom_mode names (None if unknown)."""
        for m in self.modes:
            if m.custom_mode == custom_mode:
                return m
        if self.name != "ardupilot":  # PX4: a main mode without a sub mode means its default sub mode
            for m in self.modes:
                if m.custom_mode & 0x00FF0000 == custom_mode & 0x00FF0000 and custom_mode >> 24 == 0 and m.name.endswith("LOITER"):
                    return m
        return None

    def from_do_set_mode(self, param2: float, param3: float) -> Mode | None:
        """The mode MAV_CMD_DO_SET_MODE names (param1 carries CUSTOM_MODE_ENABLED)."""
        if self.name == "ardupilot":
            return self.from_custom_mode(int(param2))
        return self.from_custom_mode(_px4(int(param2), int(param3)))


_PX4_MODES = (
    Mode("POSCTL", HOLD, _px4(3), _POS_FLAGS),
    Mode("AUTO.LOITER", HOLD, _px4(4, 3), _AUTO_FLAGS),
    Mode("AUTO.MISSION", MISSION, _px4(4, 4), _AUTO_FLAGS),
    Mode("OFFBOARD", OFFBOARD, _px4(6), _AUTO_FLAGS),
)

CONVENTIONS: dict[str, Convention] = {
    "generic": Convention("generic", mavlink.MAV_AUTOPILOT_GENERIC, _PX4_MODES, "AUTO.LOITER"),
    "px4": Convention("px4", mavlink.MAV_AUTOPILOT_PX4, _PX4_MODES, "AUTO.LOITER"),
    "ardupilot": Convention("ardupilot", mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, (
        Mode("AUTO", MISSION, 3, _AUTO_FLAGS),
        Mode("GUIDED", OFFBOARD, 4, _GUIDED_FLAGS),
        Mode("LOITER", HOLD, 5, _POS_FLAGS),
        Mode("POSHOLD", HOLD, 16, _POS_FLAGS),
        Mode("BRAKE", HOLD, 17, _GUIDED_FLAGS),
    ), "LOITER", "BRAKE"),
}


#: PX4 ``vehicle_status.nav_state`` of the PX4 modes (PX4 msg/VehicleStatus.msg)
PX4_NAV_STATE = {"POSCTL": 2, "AUTO.MISSION": 3, "AUTO.LOITER": 4, "OFFBOARD": 14}
#: ArduCopter's number for the mode that does what each PX4 mode does (what DataFlash tools display)
COPTER_EQUIVALENT = {"POSCTL": 16, "AUTO.MISSION": 3, "AUTO.LOITER": 5, "OFFBOARD": 4}


def dataflash_mode(conv: Convention, mode: Mode) -> tuple[int, int]:
    """(``Mode``, ``ModeNum``) of a DataFlash MODE message for ``mode`` (module docstring)."""
    if conv.name == "ardupilot":
        return mode.custom_mode, mode.custom_mode
    return COPTER_EQUIVALENT[mode.name], PX4_NAV_STATE[mode.name]
