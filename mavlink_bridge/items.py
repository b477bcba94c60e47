"""Mission items as plain values: :class:`MissionItem` mirrors MISSION_ITEM_INT.

Floats (``param1..4``, ``z``) are stored rounded to float32, as the wire carries them, so
an item equals itself after a pack/unpack round trip (NaN compares equal in
:meth:`MissionItem.same_as`).  ``x``/``y`` are int32 degE7 in global frames.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, replace

import numpy as np

__all__ = ["MissionItem", "compare_items", "f32", "MAV_FRAME_GLOBAL", "MAV_FRAME_GLOBAL_RELATIVE_ALT",
           "MAV_FRAME_MISSION", "MAV_FRAME_GLOBAL_INT", "MAV_FRAME_GLOBAL_RELATIVE_ALT_INT", "GLOBAL_FRAMES",
           "RELATIVE_ALT_FRAMES", "MAV_CMD_NAV_WAYPOINT", "MAV_CMD_DO_CHANGE_SPEED", "MAV_MISSION_TYPE_MISSION",
           "MAV_MISSION_TYPE_FENCE", "MAV_MISSION_TYPE_RALLY", "MAV_MISSION_TYPE_ALL"]

MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_FRAME_GLOBAL_TERRAIN_ALT = 10
MAV_FRAME_GLOBAL_TERRAIN_ALT_INT = 11
GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})
RELATIVE_ALT_FRAMES = frozenset({3, 6})  # 6 is the superseded _INT synonym of 3

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_DO_CHANGE_SPEED = 178

MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_TYPE_FENCE = 1
MAV_MISSION_TYPE_RALLY = 2
MAV_MISSION_TYPE_ALL = 255

_PACK = struct.Struct("<HBHBBffffiifB")


def f32(x) -> float:
    """Round to the nearest float32 (what a MAVLink float field carries)."""
    return float(np.float32(x))


@dataclass(frozen=True, eq=False)
class MissionItem:
    """One mission item (the fields of MISSION_ITEM_INT except the target ids).

    Equality is exact field by field with NaN equal to NaN (NaN is a meaningful value in
    MAVLink params, e.g. "keep yaw"); use :meth:`same_as` for wire tolerances.
    """

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = MAV_MISSION_TYPE_MISSION

    def __post_init__(self):
        for name in ("param1", "param2", "param3", "param4", "z"):
            object.__setattr__(self, name, f32(getattr(self, name)))
        for name in ("seq", "frame", "command", "current", "autocontinue", "x", "y", "mission_type"):
            object.__setattr__(self, name, int(getattr(self, name)))

    def _key(self) -> tuple:
        return tuple(None if isinstance(v, float) and math.isnan(v) else v for v in
                     (self.seq, self.frame, self.command, self.current, self.autocontinue, self.param1, self.param2,
                      self.param3, self.param4, self.x, self.y, self.z, self.mission_type))

    def __eq__(self, other) -> bool:
        if not isinstance(other, MissionItem):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    # --- wire --------------------------------------------------------------------------------
    def to_message(self, mav_module, target_system: int, target_component: int):
        """MISSION_ITEM_INT addressed to (target_system, target_component)."""
        return mav_module.MAVLink_mission_item_int_message(
            target_system, target_component, self.seq, self.frame, self.command, self.current, self.autocontinue,
            self.param1, self.param2, self.param3, self.param4, self.x, self.y, self.z, self.mission_type)

    @classmethod
    def from_message(cls, msg) -> "MissionItem":
        """From MISSION_ITEM_INT, or the deprecated float MISSION_ITEM (global x/y converted to degE7)."""
        x, y = msg.x, msg.y
        if msg.get_type() == "MISSION_ITEM":
            if msg.frame in GLOBAL_FRAMES:
                x, y = int(round(x * 1e7)), int(round(y * 1e7))
            else:
                x, y = int(round(x * 1e4)), int(round(y * 1e4))
        return cls(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2,
                   msg.param3, msg.param4, x, y, msg.z, getattr(msg, "mission_type", 0))

    def packed(self) -> bytes:
        """Canonical bytes of the item (for checksums / opaque ids)."""
        return _PACK.pack(self.seq, self.frame, self.command, self.current, self.autocontinue, self.param1,
                          self.param2, self.param3, self.param4, self.x, self.y, self.z, self.mission_type)

    def with_seq(self, seq: int) -> "MissionItem":
        return replace(self, seq=seq)

    # --- comparison --------------------------------------------------------------------------
    def differences(self, other: "MissionItem", tol_e7: int = 1, rel: float = 1e-6, abs_tol: float = 1e-6) -> list[str]:
        """Fields that differ beyond tolerance: degE7 +-tol_e7, floats rel/abs, frames 3 ~ 6, 0 ~ 5."""
        out = []
        for name in ("seq", "command", "autocontinue", "mission_type"):
            if getattr(self, name) != getattr(other, name):
                out.append(f"{name} {getattr(self, name)} != {getattr(other, name)}")
        if _frame_class(self.frame) != _frame_class(other.frame):
            out.append(f"frame {self.frame} != {other.frame}")
        for name in ("x", "y"):
            if abs(getattr(self, name) - getattr(other, name)) > tol_e7:
                out.append(f"{name} {getattr(self, name)} != {getattr(other, name)}")
        for name in ("param1", "param2", "param3", "param4", "z"):
            a, b = getattr(self, name), getattr(other, name)
            if math.isnan(a) and math.isnan(b):
                continue
            if not math.isclose(a, b, rel_tol=rel, abs_tol=abs_tol):
                out.append(f"{name} {a!r} != {b!r}")
        return out

    def same_as(self, other: "MissionItem", **tol) -> bool:
        return not self.differences(other, **tol)


def _frame_class(frame: int) -> int:
    return {5: 0, 6: 3, 11: 10}.get(frame, frame)


def compare_items(expected, actual, skip_seq0: bool = False, **tol) -> list[str]:
    """Human-readable differences between two item lists (empty = identical within tolerance).

    ``skip_seq0``: ignore item 0 (ArduPilot-style home, which the vehicle rewrites).
    ``current`` is not compared (vehicles keep their own current item).
    """
    diffs = []
    if len(expected) != len(actual):
        diffs.append(f"count {len(expected)} != {len(actual)}")
    for a, b in zip(expected, actual):
        if skip_seq0 and a.seq == 0:
            continue
        d = a.differences(b, **tol)
        if d:
            diffs.append(f"seq {a.seq}: " + ", ".join(d))
    return diffs
