"""How each service spells its transfer messages, and who a message is from and for.

Both transfer machines (:class:`~mavlink_bridge.transfer_client.TransferClient`,
:class:`~mavlink_bridge.transfer_server.TransferServer`) are written against a :class:`Kind`:
it classifies an incoming message into a role ("count", "request", "item", "ack",
"request_list", "clear"), builds the outgoing ones, reads items and computes the plan's
checksum.  :class:`MissionKind` spells the MISSION_* messages for one mission_type
(:data:`MISSION`, :data:`FENCE`, :data:`RALLY`);
:class:`mavlink_bridge.beam_table.TableKind` spells the beamformer-table messages, so the
table transfer runs on the same machines.

:func:`source_of` and :func:`addressed_to` read a message's source and target ids; both
machines use them to ignore traffic that is not theirs.
"""

from __future__ import annotations

import zlib

from .items import (GLOBAL_FRAMES, MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_RALLY,
                    MissionItem)

__all__ = ["Kind", "MissionKind", "MISSION", "FENCE", "RALLY", "source_of", "addressed_to"]


class Kind:
    """How one service spells the transfer messages.  Subclasses: :class:`MissionKind`,
    :class:`mavlink_bridge.beam_table.TableKind`.

    ``classify(msg)`` -> (role, mission_type) with role in {"count", "request", "item", "ack",
    "request_list", "clear"} or None when the message is not this service's.
    """

    service = "?"
    names = {"count": "COUNT", "request": "REQUEST", "item": "ITEM", "ack": "ACK", "request_list": "REQUEST_LIST",
             "clear": "CLEAR_ALL"}

    def classify(self, msg):  # pragma: no cover - abstract
        raise NotImplementedError

    def checksum(self, items) -> int:
        crc = 0
        for it in items:
            crc = zlib.crc32(it.packed(), crc)
        return crc & 0xFFFFFFFF

    def item_seq(self, item) -> int:
        return item.seq


class MissionKind(Kind):
    """MISSION_* messages for one mission_type (0 mission, 1 fence, 2 rally)."""

    service = "mission"
    names = {"count": "MISSION_COUNT", "request": "MISSION_REQUEST_INT", "item": "MISSION_ITEM_INT",
             "ack": "MISSION_ACK", "request_list": "MISSION_REQUEST_LIST", "clear": "MISSION_CLEAR_ALL"}
    _ROLES = {"MISSION_COUNT": "count", "MISSION_REQUEST_INT": "request", "MISSION_REQUEST": "request",
              "MISSION_ITEM_INT": "item", "MISSION_ITEM": "item", "MISSION_ACK": "ack",
              "MISSION_REQUEST_LIST": "request_list", "MISSION_CLEAR_ALL": "clear"}

    def __init__(self, mission_type: int = MAV_MISSION_TYPE_MISSION):
        self.mission_type = mission_type
        self.service = {0: "mission", 1: "fence", 2: "rally"}.get(mission_type, f"mission type {mission_type}")

    def classify(self, msg):
        role = self._ROLES.get(msg.get_type())
        if role is None:
            return None
        return role, int(getattr(msg, "mission_type", 0))

    # builders: (mav module, target, ...)
    def count(self, m, tgt, n, checksum=0, meta=None, mission_type=None):
        return m.MAVLink_mission_count_message(tgt[0], tgt[1], n, self._mt(mission_type))

    def request(self, m, tgt, seq, mission_type=None, legacy=False):
        cls = m.MAVLink_mission_request_message if legacy else m.MAVLink_mission_request_int_message
        return cls(tgt[0], tgt[1], seq, self._mt(mission_type))

    def item(self, m, tgt, item, legacy=False):
        if legacy:  # deprecated float MISSION_ITEM, answered only to MISSION_REQUEST
            gl = item.frame in GLOBAL_FRAMES
            x, y = (item.x / 1e7, item.y / 1e7) if gl else (item.x / 1e4, item.y / 1e4)
            return m.MAVLink_mission_item_message(tgt[0], tgt[1], item.seq, item.frame, item.command, item.current,
                                                  item.autocontinue, item.param1, item.param2, item.param3,
                                                  item.param4, x, y, item.z, item.mission_type)
        return item.to_message(m, tgt[0], tgt[1])

    def ack(self, m, tgt, code, count=0, checksum=0, mission_type=None):
        return m.MAVLink_mission_ack_message(tgt[0], tgt[1], code, self._mt(mission_type))

    def request_list(self, m, tgt, mission_type=None):
        return m.MAVLink_mission_request_list_message(tgt[0], tgt[1], self._mt(mission_type))

    def clear(self, m, tgt, mission_type=None):
        return m.MAVLink_mission_clear_all_message(tgt[0], tgt[1], self._mt(mission_type))

    # readers
    def parse_item(self, msg):
        return MissionItem.from_message(msg)

    def count_of(self, msg):
        return int(msg.count), 0, {}

    def ack_code(self, msg) -> int:
        return int(msg.type)

    def ack_checksum(self, msg) -> int:
        return 0

    def is_legacy(self, msg) -> bool:
        return msg.get_type() in ("MISSION_REQUEST", "MISSION_ITEM")

    def _mt(self, mission_type):
        return self.mission_type if mission_type is None else mission_type


MISSION = MissionKind(MAV_MISSION_TYPE_MISSION)
FENCE = MissionKind(MAV_MISSION_TYPE_FENCE)
RALLY = MissionKind(MAV_MISSION_TYPE_RALLY)


def source_of(msg) -> tuple:
    return (msg.get_srcSystem(), msg.get_srcComponent())


def addressed_to(msg, sysid: int, compid: int) -> bool:
    ts = getattr(msg, "target_system", 0)
    tc = getattr(msg, "target_component", 0)
    return ts in (0, sysid) and tc in (0, compid)
