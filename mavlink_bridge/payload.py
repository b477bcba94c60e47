"""The payload component: the part of a UAV that owns the antenna array and its beamformer table, sans-IO.

On a real UAV the autopilot (component 1) flies and a companion computer drives the array.
:class:`PayloadCore` is that computer's MAVLink component (``compid`` 191,
MAV_COMP_ID_ONBOARD_COMPUTER, by default), with two sides:

- **GCS side** (our own messages, the a2g-isac dialect): HEARTBEAT at 1 Hz
  (MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID); the beam-table protocol
  (:class:`~mavlink_bridge.beam_table.BeamTableServer`; a table is current as soon as it is
  stored -- the payload does not hold the mission -- and keeps the ``mission_crc32`` and
  ``plan_id`` it came with, which a download reports); A2G_BEAM_SCHEDULE, answered at once
  with A2G_BEAM_STATUS (also sent at 1 Hz); its log over LOG_*
  (:class:`~mavlink_bridge.log_server.LogServer`); TIMESYNC requests, answered with its estimate
  of the *autopilot's* clock (the payload lives on that clock); MAV_CMD_REQUEST_MESSAGE for
  A2G_BEAM_STATUS or HEARTBEAT, any other command addressed to it MAV_RESULT_UNSUPPORTED.
- **Autopilot side** (common dialect only -- ArduPilot drops frames it does not know, see
  :data:`A2G_MSG_IDS`): TIMESYNC requests every second (:class:`~mavlink_bridge.timesync.ClockTracker`:
  the best round trip of the last 8 wins) and answers to the autopilot's own; SET_MESSAGE_INTERVAL
  for GLOBAL_POSITION_INT (10 Hz) and SYSTEM_TIME (1 Hz), repeated while a stream stays silent;
  HEARTBEAT (``heartbeat_to_autopilot``).  It keeps the latest GLOBAL_POSITION_INT
  (:attr:`PayloadCore.position`) and the autopilot's UNIX time from SYSTEM_TIME.

In-process (an emulator playing both components) the autopilot's clock is given directly:
``PayloadCore(..., autopilot_clock=f)``, ``f(now) -> autopilot boot time [s]``; no TIMESYNC is sent,
and the position comes through :meth:`PayloadCore.set_position` (or GLOBAL_POSITION_INT frames from
``(sysid, 1)``).  Whatever the core sends goes out with the payload's own source ids ``(sysid, compid)``.

**Slot rule.** With a schedule (plan id, t0, dt, N) and the autopilot's boot clock t, slot n
(1..N) applies while t - t0 lies in ((n-1) dt, n dt], none (-1) before and after
(:func:`slot_at`): the payload switches to slot n just after t0 + (n-1) dt, so at t0 + n dt --
where the planner evaluates slot n -- slot n is on.  Slots only move forward: a clock update that
moves the estimate back across a boundary does not re-apply the earlier slot.  A schedule must name the current table's
plan id, slot length and slot count (else MAV_RESULT_DENIED, the reason in a STATUSTEXT just
before the STATUS) and needs the clock (else MAV_RESULT_TEMPORARILY_REJECTED); plan id 0
cancels it.  A table replaced by one that no longer matches cancels the schedule, and so does a
jump of the autopilot's clock (a reboot: its t0 was on the old clock).

**Log** (DataFlash, :mod:`.dataflash`; :data:`LOG_FORMATS`; TimeUS is the autopilot's boot
clock in us, 0 before the first clock sync): BEAM (every switch, and a schedule accepted or
cancelled: TimeUS, Slot, Plan, T0US), PCLK (every TIMESYNC reply: TimeUS, OffsUS = autopilot
minus payload clock, RttUS of the best sample), PPOS (every GLOBAL_POSITION_INT: TimeUS =
its time_boot_ms, Lat, Lng, Alt AMSL m), PSCH (every schedule request and its result), PTBL
(a table stored or cleared), MSG (text).  It is log 1 of the LOG protocol.

API::

    core = PayloadCore(sysid, compid=191)              # or autopilot_clock=f for in-process use
    out = core.receive(msg, now, side="gcs")           # or side="autopilot"
    out = core.tick(now)                               # at core.deadline at the latest
    out.send -> to the GCS side; out.to_autopilot -> to the autopilot; out.events -> SlotApplied,
    and the table server's Stored / Cleared / Aborted
    core.slot, core.schedule, core.table, core.position, core.autopilot_us(now), core.log_bytes()

``now`` is the payload's own monotonic clock in seconds (any origin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import dialect
from .beam_table import BeamTable, BeamTableServer
from .dataflash import DataFlashWriter
from .log_formats import PAYLOAD_FORMATS
from .log_server import LogServer
from .timesync import ClockTracker
from .transfer_results import Cleared, Output, Stored, Timeouts

__all__ = ["DEFAULT_COMPID", "AUTOPILOT_COMPID", "A2G_MSG_IDS", "FLAG_CLOCK_SYNCED", "FLAG_TABLE_PRESENT",
           "FLAG_SCHEDULE_ACTIVE", "STREAMS", "LOG_FORMATS", "LOG_ID", "slot_at", "Schedule", "AutopilotPosition",
           "SlotApplied", "PayloadOutput", "PayloadCore"]

DEFAULT_COMPID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
AUTOPILOT_COMPID = 1  # MAV_COMP_ID_AUTOPILOT1
A2G_MSG_IDS = frozenset(dialect.MSG_IDS.values())  # never sent towards the autopilot
FLAG_CLOCK_SYNCED, FLAG_TABLE_PRESENT, FLAG_SCHEDULE_ACTIVE = 1, 2, 4  # A2G_BEAM_STATUS_FLAGS
# streams asked of the autopilot: message name -> (message id, interval us)
STREAMS = {"GLOBAL_POSITION_INT": (33, 100_000), "SYSTEM_TIME": (2, 1_000_000)}
STREAM_SILENT_S = 3.0  # a stream not heard this long is asked for again (at most this often)
LOG_ID = 1
STATUSTEXT_CHARS = 50

LOG_FORMATS = PAYLOAD_FORMATS  # the one schema of the messages we write (log_formats; docs/flight-log.md)


def slot_at(autopilot_us, t0_us, slot_us, n_slots):
    """Slot applied at autopilot time ``autopilot_us`` (integer us; scalars or arrays): n in 1..N while
    ``autopilot_us - t0_us`` lies in ((n-1) slot_us, n slot_us], else -1."""
    tau = np.asarray(autopilot_us, dtype=np.int64) - np.int64(t0_us)
    inside = (tau > 0) & (tau <= np.int64(n_slots) * np.int64(slot_us))
    slot = np.where(inside, -(-tau // np.int64(slot_us)), -1)
    return int(slot) if slot.ndim == 0 else slot


@dataclass(frozen=True)
class Schedule:
    """An accepted A2G_BEAM_SCHEDULE: plan id, slot-clock start on the autopilot's boot clock, dt, N (us)."""

    plan_id: int
    t0_us: int
    slot_us: int
    n_slots: int

    @property
    def end_us(self) -> int:
        return self.t0_us + self.n_slots * self.slot_us

    def slot_at(self, autopilot_us: int) -> int:
        return slot_at(autopilot_us, self.t0_us, self.slot_us, self.n_slots)

    def next_switch_us(self, autopilot_us: int) -> int | None:
        """First microsecond after ``autopilot_us`` at which another slot applies (None: no more switches)."""
        slot = self.slot_at(autopilot_us)
        if slot == -1:
            return self.t0_us + 1 if autopilot_us <= self.t0_us else None
        return self.t0_us + slot * self.slot_us + 1


@dataclass(frozen=True)
class AutopilotPosition:
    """The autopilot's latest GLOBAL_POSITION_INT: its time_boot_ms, degrees, metres AMSL / above home, m/s NED."""

    time_boot_ms: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    relative_alt_m: float
    vel_ned_mps: tuple


@dataclass(frozen=True)
class SlotApplied:
    """Event: from ``autopilot_us`` on, ``slot`` (-1: none) of plan ``plan_id`` is applied."""

    autopilot_us: int
    slot: int
    plan_id: int
    t0_us: int


@dataclass(frozen=True)
class PayloadOutput(Output):
    """:class:`~mavlink_bridge.transfer_results.Output` plus ``to_autopilot``: the messages for the autopilot
    link (common dialect only; ``send`` goes to the GCS side)."""

    to_autopilot: tuple = ()

    def __post_init__(self):
        bad = [m.get_type() for m in self.to_autopilot if m.get_msgId() in A2G_MSG_IDS]
        if bad:
            raise ValueError(f"to_autopilot: {bad}; allowed: common-dialect messages only (the autopilot drops A2G_*)")

    def __add__(self, other: Output) -> "PayloadOutput":
        base = Output.__add__(self, other)
        return PayloadOutput(base.send, base.done, base.progress, base.events, base.handled,
                             self.to_autopilot + getattr(other, "to_autopilot", ()))


NOTHING = PayloadOutput()


def _addressed_to(msg, sysid: int, compid: int) -> bool:
    return getattr(msg, "target_system", 0) in (0, sysid) and getattr(msg, "target_component", 0) in (0, compid)


class PayloadCore:
    """The payload component (module docstring).

    ``sysid``: the vehicle's system id (the autopilot is ``(sysid, autopilot_compid)``).
    ``autopilot_clock(now) -> s``: the autopilot's boot clock in-process (no TIMESYNC); ``clock_rate``:
    autopilot seconds per payload second (1 on a real vehicle; an emulator's speedup), used by the
    TIMESYNC map and to time the next switch.  ``timeouts``: the table server's.  ``streams``:
    {message name: (id, interval us)} asked of the autopilot.  ``heartbeat_to_autopilot``: also
    heartbeat on the autopilot side (a companion's usual courtesy; ArduPilot routes it on to its
    other links).  ``label``: first MSG of the log.
    """

    def __init__(self, sysid: int, compid: int = DEFAULT_COMPID, *, autopilot_compid: int = AUTOPILOT_COMPID,
                 autopilot_clock: Callable[[float], float] | None = None, clock_rate: float = 1.0,
                 timeouts: Timeouts = Timeouts(), max_entries: int = 4096, heartbeat_s: float = 1.0,
                 status_s: float = 1.0, streams: dict = STREAMS, heartbeat_to_autopilot: bool = True,
                 label: str | None = None):
        if not 1 <= int(sysid) <= 255 or not 1 <= int(compid) <= 255 or int(compid) == int(autopilot_compid):
            raise ValueError(f"sysid {sysid}, compid {compid}; allowed: 1..255, compid other than the autopilot's "
                             f"({autopilot_compid})")
        if not (clock_rate > 0 and math.isfinite(clock_rate)):
            raise ValueError(f"clock_rate: got {clock_rate}; allowed: finite > 0")
        self.sysid, self.compid, self.autopilot = int(sysid), int(compid), (int(sysid), int(autopilot_compid))
        self.clock_rate = float(clock_rate)
        self._clock_fn = autopilot_clock
        # a simulated autopilot clock (a SITL at --speedup R > 1) wanders by a fraction of its rate when its machine
        # is busy: then the freshest sample is the best (drift 1 % of R); a real one keeps the best round trip of
        # the last 2 s (8 samples, 0.25 s apart).  Only a jump of half a second (a reboot; a SITL even at 1x
        # follows its machine by milliseconds) resets the window and cancels a schedule
        sim = abs(clock_rate - 1.0) > 1e-9
        self.tracker = None if autopilot_clock is not None else ClockTracker(
            self.autopilot, rate=clock_rate, drift=0.01 * clock_rate if sim else 1e-4, slack_s=0.5, interval_s=0.25)
        self.tables = BeamTableServer(self.sysid, self.compid, max_entries=max_entries, timeouts=timeouts)
        self.logs = LogServer(self.sysid, self.compid, self._log_provider)
        self.log = DataFlashWriter(LOG_FORMATS)
        self.heartbeat_s, self.status_s = float(heartbeat_s), float(status_s)
        self.streams = dict(streams)
        self.heartbeat_to_autopilot = bool(heartbeat_to_autopilot)
        self.schedule: Schedule | None = None
        self.slot = -1
        self.result = 0  # MAV_RESULT of the last schedule request
        self.position: AutopilotPosition | None = None
        self.autopilot_unix_s: float | None = None  # the autopilot's UNIX time, from SYSTEM_TIME (None: not yet)
        self.heard_autopilot = False
        self.stats = {"schedules": 0, "denied": 0, "switches": 0, "positions": 0}
        self._m = dialect.load()
        self._next = {"heartbeat": -math.inf, "status": -math.inf}
        self._stream_heard = {name: -math.inf for name in self.streams}
        self._stream_asked = {name: -math.inf for name in self.streams}
        self._start_s: float | None = None
        self._log_utc_s = 0
        self._clock_logged = False
        self._switch_at: float | None = None  # payload time of the next slot switch
        self.log.write("MSG", 0, label or f"a2g-isac payload sysid {self.sysid} compid {self.compid}")

    # --- state -----------------------------------------------------------------------------------
    @property
    def table(self) -> BeamTable | None:
        return self.tables.table

    @property
    def plan_id(self) -> int:
        return self.tables.plan_id

    @property
    def synced(self) -> bool:
        return self._clock_fn is not None or (self.tracker is not None and self.tracker.clock is not None)

    @property
    def clock_rtt_us(self) -> int:
        """Round trip of the best TIMESYNC sample (0: none, or the clock is in-process)."""
        rtt = None if self.tracker is None else self.tracker.rtt_s
        return 0 if rtt is None else min(int(round(rtt * 1e6)), 0xFFFFFFFF)

    def autopilot_us(self, now: float) -> int | None:
        """The autopilot's boot clock at payload time ``now`` (us), None before the first clock sync."""
        if self._clock_fn is not None:
            return int(round(float(self._clock_fn(now)) * 1e6))
        clock = self.tracker.clock
        return None if clock is None else int(round(clock.vehicle_s(now) * 1e6))

    def schedule_active(self, now: float) -> bool:
        t = self.autopilot_us(now)
        return self.schedule is not None and t is not None and t <= self.schedule.end_us

    @property
    def deadline(self) -> float | None:
        """When :meth:`tick` next has work (payload time)."""
        times = [*self._next.values(), self.tables.deadline, self.logs.deadline, self._switch_at]
        if self.tracker is not None:
            times.append(self.tracker.next_request_s)
        times += [max(self._stream_asked[n], self._stream_heard[n]) + STREAM_SILENT_S for n in self.streams]
        times = [t for t in times if t is not None]
        return min(times) if times else None

    def log_bytes(self) -> bytes:
        return self.log.to_bytes()

    def status_message(self, now: float):
        t = self.autopilot_us(now)
        flags = ((FLAG_CLOCK_SYNCED if self.synced else 0) | (FLAG_TABLE_PRESENT if self.table is not None else 0)
                 | (FLAG_SCHEDULE_ACTIVE if self.schedule_active(now) else 0))
        return self._m.MAVLink_a2g_beam_status_message(
            self.plan_id, self.schedule.t0_us if self.schedule else 0, max(t or 0, 0), self.slot, self.result,
            self.clock_rtt_us, flags)

    def heartbeat_message(self):
        m = self._m
        return m.MAVLink_heartbeat_message(m.MAV_TYPE_ONBOARD_CONTROLLER, m.MAV_AUTOPILOT_INVALID, 0, 0,
                                           m.MAV_STATE_ACTIVE, 3)

    # --- entry points ----------------------------------------------------------------------------
    def receive(self, msg, now: float, side: str = "gcs") -> PayloadOutput:
        """One decoded message from the GCS side or the autopilot side (the caller knows which link it came on)."""
        if side not in ("gcs", "autopilot"):
            raise ValueError(f"side: got {side!r}; allowed: 'gcs', 'autopilot'")
        self._started(now)
        out = self._from_gcs(msg, now) if side == "gcs" else self._from_autopilot(msg, now)
        return out + self._advance(now)

    def tick(self, now: float) -> PayloadOutput:
        self._started(now)
        out = self._periodic(now)
        out = out + self._wrap(self.tables.tick(now), now) + self._wrap(self.logs.tick(now), now)
        return out + self._advance(now)

    # --- GCS side --------------------------------------------------------------------------------
    def _from_gcs(self, msg, now: float) -> PayloadOutput:
        for server in (self.tables, self.logs):
            out = server.receive(msg, now)
            if out.handled:
                return self._wrap(out, now)
        t = msg.get_type()
        if t == "A2G_BEAM_SCHEDULE" and _addressed_to(msg, self.sysid, self.compid):
            return self._on_schedule(msg, now)
        if t == "TIMESYNC" and int(msg.tc1) == 0:  # a GCS measuring our clock: the autopilot's, as we know it
            ap = self.autopilot_us(now)
            if ap is None:
                return NOTHING
            return PayloadOutput(send=(self._m.MAVLink_timesync_message(ap * 1000, int(msg.ts1)),), handled=True)
        if t in ("COMMAND_LONG", "COMMAND_INT") and (msg.target_system, msg.target_component) == (self.sysid, self.compid):
            return self._on_command(msg, now)
        return NOTHING

    def _on_command(self, msg, now: float) -> PayloadOutput:
        m = self._m
        replies = {dialect.MSG_IDS["A2G_BEAM_STATUS"]: lambda: self.status_message(now),
                   m.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat_message}
        command = int(msg.command)
        reply = replies.get(int(msg.param1)) if command == m.MAV_CMD_REQUEST_MESSAGE else None
        result = m.MAV_RESULT_ACCEPTED if reply is not None else m.MAV_RESULT_UNSUPPORTED
        ack = m.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        return PayloadOutput(send=(ack,) + ((reply(),) if reply is not None else ()), handled=True)

    def _on_schedule(self, msg, now: float) -> PayloadOutput:
        m = self._m
        req = Schedule(int(msg.plan_id), int(msg.t0_us), int(msg.slot_us), int(msg.n_slots))
        result, reason = self._judge(req)
        t = self.autopilot_us(now)
        self.stats["schedules"] += 1
        self.log.write("PSCH", max(t or 0, 0), req.plan_id, req.t0_us, req.slot_us, req.n_slots, result)
        self.result = result
        events = ()
        if result != m.MAV_RESULT_ACCEPTED:
            self.stats["denied"] += 1
            self._message(t, reason)
        elif req.plan_id == 0:
            events = self._cancel(t, "schedule cancelled by the GCS")
        elif req != self.schedule:
            self.schedule = req
            self.slot = req.slot_at(t)
            self._write_beam(t)
            events = (SlotApplied(t, self.slot, req.plan_id, req.t0_us),)
        send = ()
        if reason:
            send = (m.MAVLink_statustext_message(m.MAV_SEVERITY_WARNING, reason[:STATUSTEXT_CHARS].encode("ascii")),)
        return PayloadOutput(send=send + (self.status_message(now),), events=events, handled=True)

    def _judge(self, req: Schedule) -> tuple[int, str]:
        """(MAV_RESULT, reason) for a schedule request; the reason fits one STATUSTEXT (50 characters)."""
        m = self._m
        if req.plan_id == 0:
            return m.MAV_RESULT_ACCEPTED, ""
        meta = self.tables.meta(0)
        if self.table is None:
            return m.MAV_RESULT_DENIED, "schedule denied: no beam table"
        if req.plan_id != self.plan_id:
            return m.MAV_RESULT_DENIED, f"schedule denied: plan {req.plan_id:08x}, table has {self.plan_id:08x}"
        if req.slot_us == 0 or req.slot_us != int(meta.get("slot_us", 0)):
            return m.MAV_RESULT_DENIED, f"schedule denied: slot_us {req.slot_us}, table {int(meta.get('slot_us', 0))}"
        if req.n_slots == 0 or req.n_slots != int(meta.get("n_slots", 0)):
            return m.MAV_RESULT_DENIED, f"schedule denied: n_slots {req.n_slots}, table {int(meta.get('n_slots', 0))}"
        if not self.synced:
            return m.MAV_RESULT_TEMPORARILY_REJECTED, "schedule rejected: no clock sync with autopilot"
        return m.MAV_RESULT_ACCEPTED, ""

    def _cancel(self, t: int | None, why: str) -> tuple:
        if self.schedule is None:
            return ()
        self.schedule = None
        self.slot = -1
        self._switch_at = None
        self._write_beam(t)
        self._message(t, why)
        return (SlotApplied(max(t or 0, 0), -1, self.plan_id, 0),)

    def _wrap(self, out: Output, now: float) -> PayloadOutput:
        """A server's output, plus what its table events change (a replaced table ends a schedule it no longer fits)."""
        events = tuple(out.events)
        for ev in out.events:
            if isinstance(ev, (Stored, Cleared)) and ev.service == "beam table":
                events += self._table_changed(now)
        return PayloadOutput(out.send, out.done, out.progress, events, out.handled)

    def _table_changed(self, now: float) -> tuple:
        t = self.autopilot_us(now)
        meta, table = self.tables.meta(0), self.table
        n = len(table.entries) if table is not None else 0
        self.log.write("PTBL", max(t or 0, 0), self.plan_id, int(meta.get("mission_crc32", 0) or 0) if n else 0,
                       self.tables.crc32, n, int(meta.get("n_slots", 0)) if n else 0,
                       int(meta.get("slot_us", 0)) if n else 0)
        s = self.schedule
        if s is not None and (table is None or self._judge(s)[0] == self._m.MAV_RESULT_DENIED):
            return self._cancel(t, "schedule cancelled: the table was replaced")
        return ()

    # --- autopilot side --------------------------------------------------------------------------
    def _from_autopilot(self, msg, now: float) -> PayloadOutput:
        if (msg.get_srcSystem(), msg.get_srcComponent()) != self.autopilot:
            return NOTHING  # another component behind the autopilot's link, or a GCS it routes
        self.heard_autopilot = True
        t = msg.get_type()
        if t in self._stream_heard:
            self._stream_heard[t] = now
        if t == "TIMESYNC":
            return self._on_timesync(msg, now)
        if t == "GLOBAL_POSITION_INT":
            self._on_position(msg)
            return PayloadOutput(handled=True)
        if t == "SYSTEM_TIME":
            if int(msg.time_unix_usec) > 0:
                self.autopilot_unix_s = int(msg.time_unix_usec) / 1e6
                if not self._log_utc_s:  # the log's date: when it started, on the autopilot's UNIX clock
                    self._log_utc_s = int(self.autopilot_unix_s - (now - self._start_s))
            return PayloadOutput(handled=True)
        return NOTHING

    def _on_timesync(self, msg, now: float) -> PayloadOutput:
        if int(msg.tc1) == 0:  # the autopilot measuring us: our own clock
            return PayloadOutput(to_autopilot=(self._m.MAVLink_timesync_message(int(round(now * 1e9)), int(msg.ts1)),),
                                 handled=True)
        resets = self.tracker.stats["resets"] if self.tracker is not None else 0
        if self.tracker is None or self.tracker.receive(msg, now) is None:
            return NOTHING
        was_synced, self._clock_logged = self._clock_logged, True
        self._write_clock(now)
        if not was_synced:
            self._message(self.autopilot_us(now), f"clock synced, rtt {self.clock_rtt_us} us")
        events = ()
        if self.tracker.stats["resets"] != resets:  # the autopilot rebooted: a t0 on its old clock means nothing now
            events = self._cancel(self.autopilot_us(now), "schedule cancelled: the autopilot's clock jumped")
        return PayloadOutput(events=events, handled=True)

    def _on_position(self, msg) -> None:
        self.set_position(AutopilotPosition(int(msg.time_boot_ms), int(msg.lat) / 1e7, int(msg.lon) / 1e7,
                                            int(msg.alt) / 1e3, int(msg.relative_alt) / 1e3,
                                            (int(msg.vx) / 100, int(msg.vy) / 100, int(msg.vz) / 100)))

    def set_position(self, pos: AutopilotPosition) -> None:
        """The autopilot's position now (from its GLOBAL_POSITION_INT; in-process, from the emulator directly)."""
        self.position = pos
        self.stats["positions"] += 1
        self.log.write("PPOS", pos.time_boot_ms * 1000, pos.lat_deg, pos.lon_deg, pos.alt_m)

    # --- time ------------------------------------------------------------------------------------
    def _started(self, now: float) -> None:
        if self._start_s is None:
            self._start_s = now
            if self._clock_fn is not None:  # in-process: the map is fixed from the start
                self._clock_logged = True
                self._write_clock(now)

    def _periodic(self, now: float) -> PayloadOutput:
        m = self._m
        gcs, ap = [], []
        if now >= self._next["heartbeat"]:
            self._next["heartbeat"] = now + self.heartbeat_s
            gcs.append(self.heartbeat_message())
            if self.heartbeat_to_autopilot:
                ap.append(self.heartbeat_message())
        if now >= self._next["status"]:
            self._next["status"] = now + self.status_s
            gcs.append(self.status_message(now))
        if self.tracker is not None:
            req = self.tracker.request(now)
            if req is not None:
                ap.append(req)
        for name, (msg_id, interval_us) in self.streams.items():
            if now - max(self._stream_heard[name], self._stream_asked[name]) >= STREAM_SILENT_S:
                self._stream_asked[name] = now  # silent since start, since it was asked for, or since the autopilot rebooted
                ap.append(m.MAVLink_command_long_message(*self.autopilot, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                         msg_id, interval_us, 0, 0, 0, 0, 0))
        return PayloadOutput(send=tuple(gcs), to_autopilot=tuple(ap))

    def _advance(self, now: float) -> PayloadOutput:
        """Apply the slot the schedule gives for now; time the next switch."""
        s = self.schedule
        t = self.autopilot_us(now)
        if s is None or t is None:
            self._switch_at = None
            return NOTHING
        events = ()
        slot = s.slot_at(t)
        if self.slot >= 1 and t <= s.end_us and (slot == -1 or slot < self.slot):
            slot = self.slot  # a new clock sample moved the estimate back a little: never apply an earlier slot again
        if slot != self.slot:
            self.slot = slot
            self.stats["switches"] += 1
            self._write_beam(t)
            events = (SlotApplied(t, slot, s.plan_id, s.t0_us),)
        nxt = s.next_switch_us(t)
        self._switch_at = None if nxt is None else now + (nxt - t) / 1e6 / self.clock_rate
        return PayloadOutput(events=events)

    # --- log -------------------------------------------------------------------------------------
    def _write_beam(self, t: int | None) -> None:
        s = self.schedule
        self.log.write("BEAM", max(t or 0, 0), self.slot, s.plan_id if s else self.plan_id, s.t0_us if s else 0)

    def _write_clock(self, now: float) -> None:
        t = self.autopilot_us(now)
        offset_us = t - int(round(now * 1e6))
        self.log.write("PCLK", max(t, 0), offset_us, self.clock_rtt_us)

    def _message(self, t: int | None, text: str) -> None:
        self.log.write("MSG", max(t or 0, 0), text[:64])

    def _log_provider(self):
        return [(LOG_ID, self._log_utc_s, self.log.to_bytes())]

