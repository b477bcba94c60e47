"""The mission service, vehicle side: :class:`MissionServer` and mission-item validation.

:class:`MissionServer` is a :class:`~mavlink_bridge.transfer_server.TransferServer` with the
:class:`~mavlink_bridge.transfer_kinds.MissionKind`: it stores missions, fences and rally
points (each independently), checks every received item with
:func:`validate_mission_item` against :data:`DEFAULT_MISSION_COMMANDS` (or the vehicle's own
list), and adds what only missions have -- the current item (MAV_CMD_DO_SET_MISSION_CURRENT,
legacy MISSION_SET_CURRENT, MISSION_CURRENT / MISSION_ITEM_REACHED for telemetry) and, in
ArduPilot's convention, home at seq 0::

    srv = MissionServer(sysid=1, compid=1, home_at_seq0=False, timeouts=Timeouts())
    out = srv.receive(msg, now); out = srv.tick(now)     # see mavlink_bridge.transfer_server
    srv.items(mission_type=0) -> tuple[MissionItem]   (the stored plan)
    srv.current / srv.set_current(seq, now) / srv.mission_current_message(...) /
    srv.item_reached_message(seq) / srv.home_item / srv.set_home(lat_e7, lon_e7, alt_m)

The GCS side of set-current is :meth:`mavlink_bridge.transfer_client.TransferClient.set_current`.
"""

from __future__ import annotations

import math
from typing import Callable

from .items import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_WAYPOINT, MissionItem
from .transfer_kinds import MissionKind, addressed_to, source_of
from .transfer_results import (ACCEPTED, INVALID_PARAM1, INVALID_PARAM2, INVALID_PARAM5_X, INVALID_PARAM6_Y,
                               INVALID_PARAM7, NOTHING, UINT16_MAX, UNSUPPORTED, UNSUPPORTED_FRAME, CurrentSet, Output,
                               Timeouts)
from .transfer_server import TransferServer

__all__ = ["MissionServer", "validate_mission_item", "DEFAULT_MISSION_COMMANDS"]


DEFAULT_MISSION_COMMANDS = frozenset({
    16,   # NAV_WAYPOINT
    17,   # NAV_LOITER_UNLIM
    19,   # NAV_LOITER_TIME
    20,   # NAV_RETURN_TO_LAUNCH
    21,   # NAV_LAND
    22,   # NAV_TAKEOFF
    93,   # NAV_DELAY
    112,  # CONDITION_DELAY
    177,  # DO_JUMP
    178,  # DO_CHANGE_SPEED
    179,  # DO_SET_HOME
})
_FENCE_COMMANDS = frozenset({5000, 5001, 5002, 5003, 5004})
_RALLY_COMMANDS = frozenset({5100})
_NAV_COMMANDS = frozenset({16, 17, 18, 19, 20, 21, 22, 93, 5000, 5001, 5002, 5003, 5004, 5100})


def _finite(*xs) -> bool:
    return all(math.isfinite(x) for x in xs)


def validate_mission_item(item: MissionItem, supported=DEFAULT_MISSION_COMMANDS, max_speed_mps: float | None = None) -> int:
    """The MAV_MISSION_RESULT a vehicle answers for one item (0 = accepted).

    Positional (NAV_*, fence, rally) items need a global frame (0, 3, 5, 6) with lat/lon in
    range and a finite altitude; the emulator does not model terrain (frames 10, 11).
    """
    allowed = {0: supported, 1: _FENCE_COMMANDS, 2: _RALLY_COMMANDS}.get(item.mission_type, frozenset())
    if item.command not in allowed:
        return UNSUPPORTED
    if item.command in _NAV_COMMANDS and item.command not in (20, 93):
        if item.frame not in (0, 3, 5, 6):
            return UNSUPPORTED_FRAME
        if not -900_000_000 <= item.x <= 900_000_000:
            return INVALID_PARAM5_X
        if not -1_800_000_000 <= item.y <= 1_800_000_000:
            return INVALID_PARAM6_Y
        if not _finite(item.z):
            return INVALID_PARAM7
    if item.command == MAV_CMD_NAV_WAYPOINT:
        if not (_finite(item.param1) and item.param1 >= 0):
            return INVALID_PARAM1
        if not (_finite(item.param2) and item.param2 >= 0):
            return INVALID_PARAM2
    if item.command == MAV_CMD_DO_CHANGE_SPEED:
        if item.param1 not in (0.0, 1.0, 2.0, 3.0):
            return INVALID_PARAM1
        sp = item.param2
        if not (_finite(sp) and (sp > 0 or sp in (-1.0, -2.0))):
            return INVALID_PARAM2
        if max_speed_mps is not None and sp > max_speed_mps:
            return INVALID_PARAM2
    return ACCEPTED


class MissionServer(TransferServer):
    """Vehicle side of the mission protocol: missions, fences and rally points, set-current.

    ``home_at_seq0``: ArduPilot convention -- seq 0 of the mission is home; a download
    returns the vehicle's home there (see :meth:`set_home`), whatever was uploaded.
    ``supported_commands``: MAV_CMDs accepted in missions (others -> MAV_MISSION_UNSUPPORTED).
    ``max_speed_mps``: DO_CHANGE_SPEED above it -> MAV_MISSION_INVALID_PARAM2 (None: no check).
    Also answers MAV_CMD_DO_SET_MISSION_CURRENT (COMMAND_LONG/COMMAND_INT) with COMMAND_ACK
    plus MISSION_CURRENT, and the legacy MISSION_SET_CURRENT with MISSION_CURRENT; other
    commands are left to the caller (``handled`` is False).
    """

    def __init__(self, sysid: int, compid: int = 1, *, home_at_seq0: bool = False,
                 supported_commands=DEFAULT_MISSION_COMMANDS, max_speed_mps: float | None = None,
                 max_items: int = 1000, timeouts: Timeouts = Timeouts(), clear_allowed: Callable | None = None):
        super().__init__(MissionKind(), sysid, compid, mission_types=(0, 1, 2),
                         validate=lambda it: validate_mission_item(it, self.supported_commands, self.max_speed_mps),
                         max_items=max_items, timeouts=timeouts, clear_allowed=clear_allowed)
        self.home_at_seq0 = bool(home_at_seq0)
        self.supported_commands = frozenset(supported_commands)
        self.max_speed_mps = max_speed_mps
        self.home_item: MissionItem | None = None
        self.current = 0

    def set_home(self, lat_e7: int, lon_e7: int, alt_amsl_m: float) -> None:
        """The home position a download reports at seq 0 when ``home_at_seq0`` (frame 0, AMSL)."""
        self.home_item = MissionItem(0, 0, MAV_CMD_NAV_WAYPOINT, current=0, autocontinue=1, x=int(lat_e7),
                                     y=int(lon_e7), z=float(alt_amsl_m))

    def items_for_download(self, mission_type: int) -> tuple:
        items = self.items(mission_type)
        if mission_type == 0 and self.home_at_seq0 and items and self.home_item is not None:
            home = self.home_item
            items = (MissionItem(0, home.frame, home.command, items[0].current, 1, home.param1, home.param2,
                                 home.param3, home.param4, home.x, home.y, home.z),) + items[1:]
        return items

    def _on_stored(self, mission_type) -> None:
        if mission_type == 0:
            n = len(self.items(0))
            self.current = 1 if (self.home_at_seq0 and n > 1) else 0
            for listener in getattr(self, "_mission_listeners", ()):
                listener(self.checksum(0))

    def on_mission_stored(self, listener) -> None:
        """Call ``listener(checksum)`` whenever a mission is stored or cleared (0): a paired beam table
        (:meth:`mavlink_bridge.beam_table.BeamTableServer.pair_with`) follows its mission this way."""
        if not hasattr(self, "_mission_listeners"):
            self._mission_listeners = []
        self._mission_listeners.append(listener)

    # --- set current --------------------------------------------------------------------------
    def set_current(self, seq: int, now: float = 0.0, partner: tuple | None = None) -> Output:
        """Make ``seq`` the current item.  Success: MISSION_CURRENT broadcast + CurrentSet event;
        an invalid seq: STATUSTEXT and no change (the spec's failure signal)."""
        n = len(self.items(0))
        if not 0 <= seq < n:
            text = f"set current: seq {seq} invalid, mission has {n} items".encode()[:50]
            return Output(send=(self._m.MAVLink_statustext_message(4, text),))  # MAV_SEVERITY_WARNING
        self.current = int(seq)
        return Output(send=(self.mission_current_message(),), events=(CurrentSet(self.current, partner),))

    def mission_current_message(self, mission_state: int = 0, mission_mode: int = 0):
        """MISSION_CURRENT for telemetry: current seq, total (UINT16_MAX when empty), state, mode."""
        n = len(self.items(0))
        return self._m.MAVLink_mission_current_message(self.current, n if n else UINT16_MAX, mission_state,
                                                       mission_mode)

    def item_reached_message(self, seq: int):
        return self._m.MAVLink_mission_item_reached_message(int(seq))

    def receive(self, msg, now: float) -> Output:
        t = msg.get_type()
        if t in ("COMMAND_LONG", "COMMAND_INT") and msg.command == 224:
            if not addressed_to(msg, self.sysid, self.compid):
                return NOTHING
            return self._do_set_current(msg, now)
        if t == "MISSION_SET_CURRENT":
            if not addressed_to(msg, self.sysid, self.compid):
                return NOTHING
            out = self.set_current(int(msg.seq), now, source_of(msg))
            return Output(out.send, None, (), out.events, True)
        if t == "MISSION_WRITE_PARTIAL_LIST" and addressed_to(msg, self.sysid, self.compid):
            ack = self.kind.ack(self._m, source_of(msg), UNSUPPORTED, mission_type=int(getattr(msg, "mission_type", 0)))
            return Output(send=(ack,), handled=True)
        return super().receive(msg, now)

    def _do_set_current(self, msg, now) -> Output:
        partner = source_of(msg)
        seq = int(msg.param1) if _finite(msg.param1) else -1
        n = len(self.items(0))
        if seq == -1:  # "no change" (only reset jump counters): accept
            ack = self._m.MAVLink_command_ack_message(224, 0, 0, 0, partner[0], partner[1])
            return Output(send=(ack, self.mission_current_message()), handled=True)
        if not 0 <= seq < n:
            ack = self._m.MAVLink_command_ack_message(224, 2, 0, 0, partner[0], partner[1])  # DENIED
            return Output(send=(ack,), handled=True)
        out = self.set_current(seq, now, partner)
        ack = self._m.MAVLink_command_ack_message(224, 0, 0, 0, partner[0], partner[1])
        return Output((ack,) + out.send, None, (), out.events, True)
