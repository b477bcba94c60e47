"""The payload's beam log, read: which beam-table slot the antenna applied from when (docs/flight-log.md).

The payload component (the part of a UAV that owns the antenna array) records every beam
switch in its own DataFlash log (:data:`mavlink_bridge.log_formats.PAYLOAD_FORMATS`):
``BEAM`` (TimeUS: the autopilot's boot clock at the switch, µs; Slot applied from then
on, -1 none; Plan: the plan id; T0US: the slot clock's t0 on the autopilot's clock) and
``PCLK`` (TimeUS, OffsUS, RttUS: its estimate of the autopilot's clock).
:func:`read_beam_log` reads it with the same DFReader path as the flight logs into a frozen
:class:`BeamLog`, which :func:`sim.verify.beam_slot_check` checks like a flight log's
``beam_slot`` column (both answer :meth:`slot_at`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from mavlink_bridge.dataflash_read import DataFlashReadError, read_dataflash

from .flightlog_read import first_text
from .flightlog_types import FlightLogError, readonly

__all__ = ["BeamLog", "read_beam_log"]


@dataclass(frozen=True, eq=False)
class BeamLog:
    """Beam switches as the payload logged them (read-only numpy arrays, time order).

    ``switch_s`` (S,) s on the autopilot's boot clock; ``slot`` (S,) int16 applied from
    then on (-1 none); ``plan_id`` (S,) uint32; ``t0_s`` (S,) the slot clock's t0 (s, the
    autopilot's clock) in force.  ``clock_s`` / ``clock_offset_s`` / ``clock_rtt_s``
    (C,): the payload's PCLK records (s).  ``label``: the log's first text message.
    """

    switch_s: np.ndarray
    slot: np.ndarray
    plan_id: np.ndarray
    t0_s: np.ndarray
    clock_s: np.ndarray
    clock_offset_s: np.ndarray
    clock_rtt_s: np.ndarray
    label: str = ""

    def __len__(self) -> int:
        return len(self.switch_s)

    def __repr__(self) -> str:
        span = f", {self.switch_s[0]:.3f}..{self.switch_s[-1]:.3f} s" if len(self) else ""
        return f"BeamLog({self.label!r}: {len(self)} switches{span}, {len(self.clock_s)} clock records)"

    def slot_at(self, times_s) -> np.ndarray:
        """The slot applied at each of ``times_s`` (autopilot clock, s): the latest switch at or before it, -1 before
        the first."""
        t = np.asarray(times_s, dtype=float)
        i = np.searchsorted(self.switch_s, t, side="right") - 1
        return np.where(i >= 0, self.slot[np.maximum(i, 0)] if len(self) else -1, -1).astype(int)

    def shifted(self, offset_s: float) -> "BeamLog":
        """The same log with every time moved by ``offset_s`` (onto another vehicle's clock, as fly does)."""
        return dataclasses.replace(self, switch_s=readonly(self.switch_s + offset_s),
                                   t0_s=readonly(self.t0_s + offset_s),
                                   clock_s=readonly(self.clock_s + offset_s))


def read_beam_log(data: bytes) -> BeamLog:
    """DataFlash bytes of a payload's log -> :class:`BeamLog`; raises :class:`sim.flightlog.FlightLogError`."""
    try:
        lt = read_dataflash(data, ("BEAM", "PCLK", "MSG"))
    except DataFlashReadError as e:
        raise FlightLogError(f"beam log: {e}") from None
    if "BEAM" not in lt.formats:
        raise FlightLogError("beam log: no BEAM format declared (not a payload's beam log); its messages: "
                             f"{', '.join(sorted(lt.formats)) or 'none'}")
    b = _columns(lt, "BEAM", ("TimeUS", "Slot", "Plan", "T0US"))
    c = _columns(lt, "PCLK", ("TimeUS", "OffsUS", "RttUS"))
    switch = b["TimeUS"].astype(float) / 1e6
    order = np.argsort(switch, kind="stable")
    clock = c["TimeUS"].astype(float) / 1e6
    corder = np.argsort(clock, kind="stable")
    return BeamLog(switch_s=readonly(switch[order]), slot=readonly(b["Slot"][order].astype(np.int16)),
                   plan_id=readonly(b["Plan"][order].astype(np.uint32)),
                   t0_s=readonly(b["T0US"][order].astype(float) / 1e6), clock_s=readonly(clock[corder]),
                   clock_offset_s=readonly(c["OffsUS"][corder].astype(float) / 1e6),
                   clock_rtt_s=readonly(c["RttUS"][corder].astype(float) / 1e6),
                   label=first_text(lt, "MSG", "Message"))


def _columns(lt, name: str, columns) -> dict:
    """The numeric columns of ``name`` (empty arrays when the log has none of it)."""
    have = lt.formats.get(name)
    if have is not None:
        for col in columns:
            if col not in have:
                raise FlightLogError(f"beam log: {name} has no column {col!r} (its columns: {', '.join(have)})")
    if not lt.has(name):
        return {col: np.zeros(0) for col in columns}
    t = lt[name]
    for col in columns:
        if t[col].dtype == object:
            raise FlightLogError(f"beam log: {name}.{col} is text, not a number")
    return t
