"""An onboard flight log as read back: :class:`FlightLog` (frozen, numpy columns) and :class:`FlightLogError`.

One type for every vehicle's log -- our emulator's and ArduPilot's DataFlash logs alike
(:func:`sim.flightlog.read_flight_log` builds it; docs/flight-log.md).  Units: seconds
since the autopilot's boot; ENU metres relative to :attr:`FlightLog.origin`; ENU m/s.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from planner.errors import A2GError

__all__ = ["FlightLogError", "FlightLog", "AUTOPILOT_EMULATOR", "AUTOPILOT_ARDUPILOT", "readonly"]

AUTOPILOT_EMULATOR = "a2g-isac emulator"
AUTOPILOT_ARDUPILOT = "ardupilot"


class FlightLogError(A2GError, ValueError):
    """Bytes that are not a readable onboard log (flight or beam log); the message names what is wrong."""


@dataclass(frozen=True, eq=False)
class FlightLog:
    """A flight log on one time base: read-only numpy columns (one row per sample) and what the log says of itself.

    Columns (K rows): ``t_s`` s since boot; ``pos_m`` (K, 3) ENU m relative to
    :attr:`origin`, from the ``source`` track ("truth": the simulator's state, ArduPilot
    SITL's SIM2 or our emulator's; "estimate": the autopilot's POS); ``vel_mps`` (K, 3) ENU
    m/s of the same source; ``mode`` (K,) uint8, the behaviour codes of
    :data:`sim.modes.LOG_MODE_CODES` (0 hold, 1 mission, 2 offboard; 3 failsafe hold, 4
    geofence hold); ``seq`` (K,) int32 current mission item (-1 unknown); ``beam_slot``
    (K,) int16 beam-table slot applied (-1 none or not logged); ``armed``, ``crashed``,
    ``fence_breach`` (K,) bool.  ``truth_pos_m`` / ``estimate_pos_m`` (K, 3) or None: both
    tracks where the log has them, on ``t_s`` (the estimate interpolated, NaN outside
    its span).

    ``autopilot``: :data:`AUTOPILOT_EMULATOR` or :data:`AUTOPILOT_ARDUPILOT`; ``origin``
    (:class:`mavlink_bridge.geodesy.Origin` or None: a log without a home); ``home``: the
    log's home (ORGN); ``period_s``: median sample period; ``sysid`` (0 unknown);
    ``label``: the log's first text message; ``dropped_messages``: what the logger says
    it dropped (DSF.Dp).  ``beams``: the vehicle's payload beam log (:class:`sim.beamlog.BeamLog`)
    when the ground station downloaded one (``fly`` attaches it); :meth:`slot_at` then answers
    from it, not from ``beam_slot``.
    """

    t_s: np.ndarray
    pos_m: np.ndarray
    vel_mps: np.ndarray
    mode: np.ndarray
    seq: np.ndarray
    beam_slot: np.ndarray
    armed: np.ndarray
    crashed: np.ndarray
    fence_breach: np.ndarray
    truth_pos_m: np.ndarray | None = None
    estimate_pos_m: np.ndarray | None = None
    source: str = "truth"
    autopilot: str = AUTOPILOT_EMULATOR
    origin: object = None
    home: object = None
    period_s: float = math.nan
    sysid: int = 0
    label: str = ""
    dropped_messages: int = 0
    beams: object = None

    def __len__(self) -> int:
        return len(self.t_s)

    def __repr__(self) -> str:
        span = f"t {self.t_s[0]:.3f}..{self.t_s[-1]:.3f} s" if len(self) else "empty"
        rate = f" at {1.0 / self.period_s:g} Hz" if self.period_s > 0 else ""
        drop = f", {self.dropped_messages} messages dropped" if self.dropped_messages else ""
        return (f"FlightLog({self.autopilot} {self.label!r}, sysid {self.sysid}: {len(self)} {self.source} "
                f"samples{rate}, {span}{drop})")

    def track(self):
        """The log as a :class:`sim.verify.FlownTrack` (what :func:`sim.verify.verify` takes)."""
        from .verify_types import FlownTrack  # lazy: verify_types imports the planner

        return FlownTrack(self.t_s, self.pos_m, self.vel_mps)

    def window(self, t_lo_s: float, t_hi_s: float) -> "FlightLog":
        """The rows with ``t_lo_s <= t_s <= t_hi_s`` (same header fields)."""
        lo = int(np.searchsorted(self.t_s, t_lo_s, side="left"))
        hi = int(np.searchsorted(self.t_s, t_hi_s, side="right"))
        cols = {f: getattr(self, f)[lo:hi] for f in COLUMNS if getattr(self, f) is not None}
        return dataclasses.replace(self, **cols)

    def window_rows(self, keep) -> "FlightLog":
        """The rows where ``keep`` (bool, one per row) is true (same header fields)."""
        keep = np.asarray(keep, dtype=bool)
        if keep.all():
            return self
        cols = {f: getattr(self, f)[keep] for f in COLUMNS if getattr(self, f) is not None}
        return dataclasses.replace(self, **cols)

    def shifted(self, offset_s: float) -> "FlightLog":
        """The same log with its times (and its beam log's) moved by ``offset_s`` (onto another vehicle's clock)."""
        if not offset_s:
            return self
        beams = self.beams.shifted(offset_s) if self.beams is not None else None
        return dataclasses.replace(self, t_s=readonly(self.t_s + offset_s), beams=beams)

    def slot_at(self, times_s) -> np.ndarray:
        """The beam-table slot applied at ``times_s`` (int array): from :attr:`beams` when attached, else the
        latest row at or before each time (-1 before the log; the last row's after it), as
        :meth:`sim.beamlog.BeamLog.slot_at` answers."""
        if self.beams is not None:
            return self.beams.slot_at(times_s)
        t = np.asarray(times_s, dtype=float)
        i = np.searchsorted(self.t_s, t, side="right") - 1
        return np.where(i >= 0, np.asarray(self.beam_slot)[np.clip(i, 0, max(len(self) - 1, 0))], -1).astype(int) \
            if len(self) else np.full(t.shape, -1, dtype=int)


COLUMNS = ("t_s", "pos_m", "vel_mps", "mode", "seq", "beam_slot", "armed", "crashed", "fence_breach", "truth_pos_m",
           "estimate_pos_m")


def readonly(a) -> np.ndarray:
    """``a`` as a contiguous numpy array that refuses writes (the columns of the read-back logs)."""
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a
