"""Ground-station side of the telemetry: received messages -> a :class:`sim.verify.FlownTrack` per vehicle.

Positions come from GLOBAL_POSITION_INT (absolute lat/lon degE7 and altitude above home in
mm, so they do not depend on where a vehicle put its local origin), converted to the
local-level frame around the scenario's origin (:mod:`sim.local_frame`: lat/lon projected
around the origin, up = ``relative_alt``, the height above home real autopilots report);
velocities from its vx/vy/vz
(cm/s, north/east/down).  Times are the vehicles' ``time_boot_ms`` (simulated time).
The recorder also keeps what a GCS learns from MISSION_CURRENT / MISSION_ITEM_REACHED.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["TrackRecorder"]


@dataclass
class TrackRecorder:
    """Collects one vehicle's telemetry (feed it every message from that system id)."""

    origin: object  # mavlink_bridge.geodesy.Origin
    sysid: int
    _t: list = field(default_factory=list)
    _lat: list = field(default_factory=list)
    _lon: list = field(default_factory=list)
    _alt: list = field(default_factory=list)
    _vel: list = field(default_factory=list)
    reached: list = field(default_factory=list)  # seqs in the order reported
    mission_state: int = 0
    mission_seq: int = 0
    mission_total: int = 0
    last_time_s: float = float("nan")
    armed: bool = False

    def feed(self, msg) -> None:
        if msg.get_srcSystem() != self.sysid:
            return
        t = msg.get_type()
        if t == "GLOBAL_POSITION_INT":
            self._t.append(msg.time_boot_ms / 1000.0)
            self._lat.append(msg.lat)
            self._lon.append(msg.lon)
            self._alt.append(msg.relative_alt / 1000.0)
            self._vel.append((msg.vy / 100.0, msg.vx / 100.0, -msg.vz / 100.0))  # NED cm/s -> ENU m/s
            self.last_time_s = msg.time_boot_ms / 1000.0
        elif t == "MISSION_CURRENT":
            self.mission_seq, self.mission_total, self.mission_state = msg.seq, msg.total, msg.mission_state
        elif t == "MISSION_ITEM_REACHED":
            self.reached.append(int(msg.seq))
        elif t == "HEARTBEAT":
            self.armed = bool(msg.base_mode & 128)  # MAV_MODE_FLAG_SAFETY_ARMED

    @property
    def complete(self) -> bool:
        return self.mission_state == 5  # MISSION_STATE_COMPLETE

    def __len__(self) -> int:
        return len(self._t)

    def track(self):
        from .local_frame import LocalFrame
        from .verify_types import FlownTrack

        if not self._t:
            return FlownTrack(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))
        frame = LocalFrame(self.origin.lat_deg, self.origin.lon_deg, self.origin.alt_m)
        e, n = frame.to_local(np.array(self._lat, dtype=np.int64) / 1e7, np.array(self._lon, dtype=np.int64) / 1e7)
        return FlownTrack(np.array(self._t), np.stack([e, n, np.array(self._alt, dtype=float)], axis=-1),
                          np.array(self._vel))
