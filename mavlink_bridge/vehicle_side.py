"""Everything a vehicle needs from the bridge, behind one object (stable API, used by ``sim``).

:class:`VehicleProtocols` bundles the vehicle-side machines -- missions/fences/rally
(:class:`~mavlink_bridge.mission_server.MissionServer`), beamformer tables
(:class:`~mavlink_bridge.beam_table.BeamTableServer`) and, given a ``log_provider``, the
onboard logs (:class:`~mavlink_bridge.log_server.LogServer`) -- and a codec helper.  It is
sans-IO like them: the emulated vehicle owns the socket and the clock.

Typical loop of an emulated vehicle::

    from mavlink_bridge import dialect
    from mavlink_bridge.vehicle_side import VehicleProtocols
    from mavlink_bridge.signing import Signing, VEHICLE_ALLOW_UNSIGNED

    sign = Signing(key, allow_unsigned=VEHICLE_ALLOW_UNSIGNED) if key else None
    mav = dialect.codec(sysid, 1, signing=sign)            # MAVLink 2, robust parsing
    proto = VehicleProtocols(sysid, 1, home_at_seq0=False)
    proto.mission.set_home(lat_e7, lon_e7, alt_amsl_m)
    ...
    for msg in dialect.parse(mav, datagram):               # never raises on garbage
        if dialect.is_bad(msg): log(msg); continue          # incl. rejected signatures
        out = proto.receive(msg, now)
        for reply in out.send: sock.sendto(dialect.pack(mav, reply), peer)
        for ev in out.events: ...                           # Stored / Cleared / CurrentSet / Aborted
        if not out.handled: handle heartbeat / commands / params yourself
    out = proto.tick(now)                                   # every loop iteration (>= 20 Hz)

    proto.mission.items()        -> tuple[MissionItem]   stored mission (seq 0 = home if home_at_seq0)
    proto.mission.current        -> current seq;  proto.mission.set_current(seq, now) -> Output
    proto.mission.mission_current_message() / item_reached_message(seq)  for telemetry
    proto.table.table            -> BeamTable | None     (entries, crc32, n_slots, slot_s, beams(), covariance())
    decode the stored mission into a timed track with
    mavlink_bridge.mission_encoding.decode_mission(items, origin, home_at_seq0=...)

Replies are addressed to the requester's system and component; a transfer from a second
partner while one is running is answered MAV_MISSION_DENIED.
"""

from __future__ import annotations

from .beam_table import BeamTableServer
from .log_server import LogServer
from .mission_server import DEFAULT_MISSION_COMMANDS, MissionServer
from .transfer_results import Output, Timeouts

__all__ = ["VehicleProtocols"]


class VehicleProtocols:
    """Mission + beamformer-table servers of one vehicle (sysid, compid)."""

    def __init__(self, sysid: int, compid: int = 1, *, home_at_seq0: bool = False, timeouts: Timeouts = Timeouts(),
                 supported_commands=DEFAULT_MISSION_COMMANDS, max_speed_mps: float | None = None,
                 max_mission_items: int = 1000, max_table_entries: int = 4096, clear_allowed=None,
                 log_provider=None, table_compid: int | None = None):
        self.sysid, self.compid = int(sysid), int(compid)
        self.mission = MissionServer(sysid, compid, home_at_seq0=home_at_seq0, supported_commands=supported_commands,
                                     max_speed_mps=max_speed_mps, max_items=max_mission_items, timeouts=timeouts,
                                     clear_allowed=clear_allowed)
        # the beam table belongs to the payload component (``table_compid``, e.g. 191) when one process plays both
        self.table = BeamTableServer(sysid, compid if table_compid is None else table_compid, max_entries=max_table_entries,
                                     timeouts=timeouts,
                                     clear_allowed=clear_allowed)
        self.log = None if log_provider is None else LogServer(sysid, compid, log_provider)

    @property
    def servers(self) -> tuple:
        """The machines, in the order messages are offered to them."""
        return tuple(s for s in (self.mission, self.table, self.log) if s is not None)

    def receive(self, msg, now: float) -> Output:
        out = self.mission.receive(msg, now)
        if out.handled:
            return out
        out = self.table.receive(msg, now)
        if out.handled or self.log is None:
            return out
        return self.log.receive(msg, now)

    def tick(self, now: float) -> Output:
        out = self.mission.tick(now) + self.table.tick(now)
        return out if self.log is None else out + self.log.tick(now)

    @property
    def busy(self) -> bool:
        return self.mission.busy or self.table.busy or bool(self.log is not None and self.log.busy)
