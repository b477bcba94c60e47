"""The emulated vehicle: an autopilot's MAVLink behaviour around the kinematic model, sans-IO.

:class:`Vehicle` takes decoded messages in (``receive(msg, sim_now, wall_now)``) and the
passage of time (``tick(sim_now, wall_now)``) and returns the messages to send.  It owns
no socket and reads no clock: :mod:`sim.endpoint` is the I/O loop, and tests drive it in
lockstep with made-up times.  Two clocks:

* **simulated time** (seconds since boot; runs ``speedup`` times faster than the wall
  clock): flight, position telemetry and its stream intervals, ``time_boot_ms``;
* **wall time**: HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE and MISSION_CURRENT at 1 Hz
  and HOME_POSITION every 5 s (so a ground station's link-loss timer works at any speedup),
  and the mission and table protocols' timeouts (the ground station retries in wall time).

The mission and beamformer-table transfers and the log protocol are the bridge's
vehicle-side machines (:mod:`mavlink_bridge`), not a copy; this module only stores what
they accept and flies it.  What the vehicle answers, and how, is documented in docs/sim.md.

**Frame**: positions are metres of the local-level frame of :mod:`sim.local_frame` (east/
north of home, z = height above home: a far waypoint is never a line through the earth).

**Flight model** (parameter SIM_DYNAMICS): 0 = the ideal point mass of
:mod:`sim.kinematics` (the paper's model, the default), 1 = the multirotor of
:mod:`sim.multirotor` (jerk-limited mission navigator, cascaded offboard position
controller, braking hold).  Changing it mid-flight keeps position and velocity.

**Offboard** (mode behaviour ``offboard``: PX4 OFFBOARD, ArduPilot GUIDED): setpoints,
the PX4 stream rule and the loss failsafes are in :mod:`sim.vehicle_offboard`.

**Rate limits** (:mod:`sim.vehicle_messages`): a stream at most 50 Hz of wall time, all at most
200 messages per wall second, late instants dropped; a call handles at most
:data:`MAX_SIM_EVENTS_PER_CALL` events.  The 1 Hz heartbeat group is never shed and comes first.

**TIMESYNC**: a request (tc1 = 0) is answered with tc1 = the vehicle's own clock (simulated
time since boot, ns) and ts1 echoed, so a ground station aligns its reference time with the
clock that ``time_boot_ms`` and the flight use.

**Onboard log** (:mod:`sim.flightlog`: a DataFlash ``.BIN`` log, the format ArduPilot
writes, served by :class:`mavlink_bridge.log_server.LogServer` on LOG_REQUEST_LIST/DATA/END,
wall-clock pacing like the other servers): log 1 from boot, then a new log at every arming
(PX4's SDLOG_MODE "from arming", ArduPilot's per-arm logs; the last :data:`LOGS_KEPT` are
offered, the newest has the highest id), each with the state at every
:data:`LOG_PERIOD_S` grid point of simulated time (the flight is stepped exactly to each
grid point): true position and velocity (SIM2), the estimate (POS; today the truth),
the behaviour code (:data:`sim.modes.LOG_MODE_CODES`; 3 = failsafe hold, 4 = geofence
hold), current mission seq, beam-table slot in use and the crashed and
outside-the-geofence flags (A2GV), MODE and ARM where they change, the parameters at the
start and PARM where one is set (docs/flight-log.md).  The
slot in use is n (1..N, the table's slot numbers) while the time since the *slot clock
start* lies in ((n-1) dt, n dt] (dt = the table's slot length; so at t0 + n dt it is n, the
instant the verifier samples slot n), -1 outside or without a table.  The slot clock
starts when the mission starts (mission mode) or at SIM_START_T when that is set (> 0),
else on entering OFFBOARD/GUIDED.

**Layout.** :class:`Vehicle` here holds the configuration, the two clocks, ``tick`` /
``receive`` / dispatch and the onboard log; it mixes in three classes that hold the rest
and work on the same attributes (plain methods, no state of their own):

* :class:`sim.vehicle_offboard.OffboardMixin`: offboard/guided setpoints and failsafes;
* :class:`sim.vehicle_commands.CommandsMixin`: COMMAND_LONG/INT handlers, mode changes,
  mission start, stream intervals, parameter changes and mission/table storage;
* :class:`sim.vehicle_safety.SafetyMixin`: mission feasibility at start (MIS_DIST_1WP, the
  geofence), the ground (never below it; a hard contact is a crash) and the geofence;
* :class:`sim.vehicle_messages.MessagesMixin`: the messages the vehicle builds (HEARTBEAT,
  telemetry, STATUSTEXT, ...), the stream-rate limits and the fast local -> global conversion.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace

import numpy as np

from . import multirotor as mr
from .kinematics import FlightState, Limits, Route, fast_replace, step
from .local_frame import LocalFrame
from .modes import (CONVENTIONS, HOLD, LOG_FAILSAFE_HOLD, LOG_FENCE_HOLD, LOG_MODE_CODES, MISSION, OFFBOARD,
                    dataflash_mode)
from .params import ParamServer, param_name
from .vehicle_commands import ARM_FORCE_MAGIC, CommandsMixin
from .vehicle_messages import STREAMABLE, MessagesMixin, TelemetryBudget, _Stream, clamp_interval
from .vehicle_offboard import OFFBOARD_STREAM_MAX_GAP_S, OFFBOARD_STREAM_MIN_S, OffboardMixin
from .vehicle_safety import SafetyMixin

PAYLOAD_COMPID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER (mavlink_bridge.uploader.PAYLOAD_COMPID)

__all__ = ["VehicleConfig", "Vehicle", "STREAMABLE", "ARM_FORCE_MAGIC", "OFFBOARD_STREAM_MIN_S",
           "OFFBOARD_STREAM_MAX_GAP_S", "LOG_PERIOD_S", "LOG_ID", "LOGS_KEPT", "MAX_SIM_EVENTS_PER_CALL"]

log = logging.getLogger(__name__)

HEARTBEAT_PERIOD_S = 1.0  # wall
HOME_PERIOD_S = 5.0  # wall
LOG_PERIOD_S = 0.02  # onboard log grid (50 Hz, simulated time)
LOG_ID = 1  # the boot log; each arming starts log LOG_ID + k
LOGS_KEPT = 8  # finished logs offered besides the current one (older ones are dropped)
MAX_SIM_EVENTS_PER_CALL = 2000  # simulated-time events one tick/receive handles; the rest next call


@dataclass(frozen=True)
class VehicleConfig:
    """How one emulated vehicle is set up (the `a2g-isac vehicle` command line).

    ``home_lat_deg/home_lon_deg/home_alt_m``: home (= the local frame's origin; ``alt`` is
    the ellipsoidal height of the ground, the scenario's origin altitude).  ``start_enu_m``:
    where the vehicle is at boot, ENU metres from home (``z > 0``: airborne, hovering).
    ``home_at_seq0``: ArduPilot's mission convention (seq 0 is home, not flown).
    ``speedup``: simulated seconds per wall second (the endpoint's clock); the stream-rate
    limits are wall-clock limits (:func:`sim.vehicle_messages.clamp_interval`).
    """

    sysid: int
    compid: int = 1
    autopilot: str = "generic"
    home_lat_deg: float = -35.363261
    home_lon_deg: float = 149.165230
    home_alt_m: float = 584.0
    start_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    home_at_seq0: bool = False
    params: dict = field(default_factory=dict)
    speedup: float = 1.0

    def __post_init__(self):
        if not (math.isfinite(self.speedup) and self.speedup > 0):
            raise ValueError(f"speedup: got {self.speedup}; allowed: a finite number > 0")
        if not 1 <= int(self.sysid) <= 254:
            raise ValueError(f"sysid: got {self.sysid}; allowed: 1..254")
        if self.autopilot not in CONVENTIONS:
            raise ValueError(f"autopilot: got {self.autopilot!r}; allowed: {', '.join(CONVENTIONS)}")


class Vehicle(OffboardMixin, CommandsMixin, SafetyMixin, MessagesMixin):
    """One emulated autopilot (see the module docstring).

    ``mav``: the generated dialect module (message classes and constants).
    ``mission_server`` / ``table_server``: the bridge's vehicle-side machines
    (:class:`mavlink_bridge.mission_protocol.MissionServer` and the beamformer-table
    server; sans-IO, ``receive(msg, now)`` / ``tick(now)`` returning an ``Output`` with
    messages and ``Stored``/``Cleared``/``CurrentSet`` events); built here by default.
    A stored fence (mission_type 1) becomes the vehicle's geofence (:mod:`sim.vehicle_safety`).
    """

    def __init__(self, config: VehicleConfig, mav, mission_server=None, table_server=None,
                 sim_now: float = 0.0, wall_now: float = 0.0):
        from mavlink_bridge.geodesy import Origin
        from mavlink_bridge.vehicle_side import VehicleProtocols

        self.cfg = config
        self.m = mav
        self.conv = CONVENTIONS[config.autopilot]
        self.origin = Origin(config.home_lat_deg, config.home_lon_deg, config.home_alt_m)
        self.frame = LocalFrame(config.home_lat_deg, config.home_lon_deg, config.home_alt_m)
        self.params = ParamServer({"MAV_SYS_ID": config.sysid, **config.params})
        self._init_safety()  # crash state, geofence (sim.vehicle_safety)
        self.mode = self.conv.by_name(self.conv.default)
        self.armed = False
        self._dynamics = int(self.params["SIM_DYNAMICS"])
        self._mrp = mr.MultirotorParams.from_params(self.params)
        start = tuple(float(c) for c in config.start_enu_m)
        self.flight = FlightState(sim_now, start) if self._dynamics == 0 else mr.RotorState(sim_now, start)
        self.route = Route()
        self.items: list = []  # mavlink_bridge.items.MissionItem, as stored
        self.mission_id = 0  # opaque id of the stored mission (0 = none)
        self.started = False  # the mission has been started (MISSION_START or mode AUTO while armed)
        self.start_at: float | None = None  # pending scheduled start (simulated time)
        self.reached: list[tuple[int, float]] = []  # (seq, simulated time) of every waypoint reached
        # the bridge's vehicle-side bundle (missions, beam tables, onboard logs); tests may inject machines
        self.protocols = VehicleProtocols(config.sysid, config.compid, home_at_seq0=config.home_at_seq0,
                                          log_provider=self.logs, table_compid=PAYLOAD_COMPID)
        self.protocols.mission.set_home(self.origin.lat_e7, self.origin.lon_e7, self.origin.alt_m)
        self.mission_server = self.protocols.mission if mission_server is None else mission_server
        # the payload component (191: the beam table, its slot schedule, its beam log) is the bridge's PayloadCore on
        # this vehicle's own clock: this process plays both components, the GCS addresses them apart
        from mavlink_bridge.payload import PayloadCore

        self._clock_pair = (wall_now, sim_now)
        self.payload = PayloadCore(config.sysid, PAYLOAD_COMPID, autopilot_clock=self._sim_at, clock_rate=config.speedup,
                                   streams={}, heartbeat_to_autopilot=False,
                                   label=f"a2g-isac emulated payload sysid {config.sysid}")
        if table_server is not None:  # tests inject machines
            self.payload.tables = table_server
        self.table_server = self.payload.tables
        if hasattr(self.table_server, "pair_with"):  # in one process, a mission and its table become current together
            self.table_server.pair_with(self.mission_server)
        self.current_seq = 0
        self.tables: tuple = ()
        self._table_slots = (0, 0.0)  # (n_slots, slot length s) of the stored table
        self.stats = {"received": 0, "bad": 0, "ignored": 0, "errors": 0, "setpoints": 0, "setpoints_rejected": 0,
                      "telemetry_dropped": 0, "telemetry_shed": 0, "lagging": 0}
        # offboard
        self.setpoint: mr.Setpoint | None = None  # the target in use (offboard behaviour)
        self._sp_last_t: float | None = None  # arrival of the latest accepted setpoint (simulated)
        self._sp_stream_start_t: float | None = None  # first setpoint of the current unbroken stream
        self._guided_timed_out = False
        self.failsafes: list[tuple[float, str]] = []  # (simulated time, "offboard_loss" | "guided_timeout")
        self._failsafe_hold = False
        self._slot_t0: float | None = None  # beam-slot clock start (module docstring)
        # onboard log
        self.flightlog = self._new_recorder()
        self.log_id = LOG_ID
        self._old_logs: list[tuple[int, bytes]] = []  # finished logs (id, bytes), oldest first
        self.log_server = self.protocols.log
        self._log_start_s = math.ceil(sim_now / LOG_PERIOD_S - 1e-9) * LOG_PERIOD_S
        interval_s = clamp_interval(1.0 / self.params["SIM_TLM_HZ"], config.speedup)
        self.streams = {name: _Stream.starting_at(sim_now, interval_s) for name in STREAMABLE}
        self.budget = TelemetryBudget()  # all streams together, wall time (sim.vehicle_messages)
        self._next_wall = {"heartbeat": wall_now, "home": wall_now}
        self._sim_now = self._sim_target = sim_now
        self._gcs: tuple[int, int] | None = None

    # ------------------------------------------------------------------ state queries
    @property
    def current_seq(self) -> int:
        """The current mission item (kept in the mission server, which also answers set-current)."""
        return self.mission_server.current

    @current_seq.setter
    def current_seq(self, seq: int) -> None:
        self.mission_server.current = int(seq)

    @property
    def sim_now(self) -> float:
        return self._sim_now

    @property
    def behind(self) -> bool:
        """The event cap left the vehicle's clock behind the latest time it was given (catching up)."""
        return self._sim_now < self._sim_target - 1e-9

    @property
    def limits(self) -> Limits:
        p = self.params
        return Limits(p["MPC_XY_VEL_MAX"], p["MPC_XY_CRUISE"], p["MPC_ACC_HOR_MAX"], p["MPC_LAND_SPEED"])

    @property
    def executing(self) -> bool:
        return self.armed and self.mode.behaviour == MISSION and self.started and self.flight.active

    @property
    def landed(self) -> bool:
        return self.flight.pos_m[2] <= 0.05 and not np.any(self.flight.vel_mps)

    @property
    def dynamics(self) -> str:
        """The flight model in use: "ideal" (SIM_DYNAMICS 0), "multirotor" (1) or "arducopter" (2)."""
        return {0: "ideal", 1: "multirotor"}.get(self._dynamics, "arducopter")

    @property
    def log_mode_code(self) -> int:
        """The mode as the onboard log stores it (:data:`sim.modes.LOG_MODE_CODES`, 3/4 = failsafe/geofence hold)."""
        if self._failsafe_hold and self.mode.behaviour == HOLD:
            return LOG_FAILSAFE_HOLD
        if self._fence_hold and self.mode.behaviour == HOLD:
            return LOG_FENCE_HOLD
        return LOG_MODE_CODES[self.mode.behaviour]

    def _sim_at(self, wall: float) -> float:
        """The vehicle's simulated time at wall time ``wall`` (the payload's autopilot clock)."""
        w0, s0 = self._clock_pair
        return s0 + (wall - w0) * self.cfg.speedup

    def beam_slot_at(self, t_s: float) -> int:
        """The beam-table slot in use at simulated time ``t_s`` (module docstring), -1 for none: the payload's
        schedule (A2G_BEAM_SCHEDULE) when it has one, else the slot clock of SIM_START_T / the mission / OFFBOARD."""
        sched = self.payload.schedule
        if sched is not None:
            return int(sched.slot_at(int(round(t_s * 1e6))))
        n_slots, slot_s = self._table_slots
        if self._slot_t0 is None or n_slots <= 0 or slot_s <= 0:
            return -1
        n = math.ceil((t_s - self._slot_t0) / slot_s - 1e-9)
        return n if 1 <= n <= n_slots else -1

    # ------------------------------------------------------------------ time
    def next_sim_event(self) -> float:
        """The next simulated time at which :meth:`tick` has something to do."""
        times = [s.next_t for s in self.streams.values()]
        if self.start_at is not None:
            times.append(self.start_at)
        times.append(self._offboard_deadline())
        if self.flightlog is not None:
            times.append(self._log_due())
        return min(times)

    def next_wall_event(self) -> float:
        d = self.payload.deadline
        return min(min(self._next_wall.values()), self.next_server_deadline(), math.inf if d is None else d)

    def tick(self, sim_now: float, wall_now: float) -> list:
        """Advance to ``sim_now``: fly, emit the telemetry that fell due, run the periodic wall-clock messages.

        The 1 Hz heartbeat group comes first in the list; the work is bounded
        (:data:`MAX_SIM_EVENTS_PER_CALL`; stream instants too far behind are dropped).
        """
        flown: list = []
        self._run_until(sim_now, wall_now, flown)
        out: list = []
        if wall_now >= self._next_wall["heartbeat"]:
            self._next_wall["heartbeat"] = wall_now + HEARTBEAT_PERIOD_S
            out += [self._heartbeat(), self._sys_status(), self._extended_sys_state(), self._mission_current()]
            if self.fence.present:
                out.append(self._fence_status())
        if wall_now >= self._next_wall["home"]:
            self._next_wall["home"] = wall_now + HOME_PERIOD_S
            out.append(self._home_position())
        out += flown
        for srv in self._servers():
            out += self._server_output(srv.tick(wall_now), srv)
        out += self._payload_out(self.payload.tick(wall_now))
        return out

    def advance(self, sim_now: float, wall_now: float) -> list:
        """Fly to ``sim_now``; what fell due on the way (telemetry, mission events; no wall-clock work).
        Before ``receive(msg, self.sim_now, ...)`` it leaves ``receive`` returning the replies only."""
        out: list = []
        self._run_until(sim_now, wall_now, out)
        return out

    def _run_until(self, sim_now: float, wall_now: float, out: list) -> None:
        """Fly to ``sim_now``, stopping exactly at every simulated-time event on the way (in time order).

        At most :data:`MAX_SIM_EVENTS_PER_CALL` events: after a stall the vehicle's clock
        lags (:attr:`behind`) and catches up over the next calls (flight and onboard log stay exact).
        """
        self._sim_target = max(self._sim_target, sim_now)
        self._clock_pair = (wall_now, sim_now)
        self._drop_missed_telemetry(sim_now)
        for _ in range(MAX_SIM_EVENTS_PER_CALL):
            t = self.next_sim_event()
            if t > sim_now:
                break
            self._advance_to(t, out)
            if self.start_at is not None and self.start_at <= t:
                self.start_at = None
                self._begin_mission(out)
            if self._offboard_deadline() <= t + 1e-12:
                self._offboard_timeout(t, out)
            if self.flightlog is not None and self._log_due() <= t + 1e-9:
                self._record(t)
            for name, s in self.streams.items():
                if s.next_t <= t + 1e-9:
                    if self.budget.take(wall_now):
                        out.append(self._telemetry(name))
                    else:
                        self.stats["telemetry_shed"] += 1
                    s.k += 1
        else:  # the event cap: the rest next call
            self.stats["lagging"] += 1
            return
        self._advance_to(sim_now, out)

    def _servers(self):
        return [srv for srv in (self.mission_server, self.log_server) if srv is not None]

    def _payload_out(self, res) -> list:
        """The payload component's output: its messages leave as component 191 (:func:`dialect.from_component`);
        its table events update what the vehicle flies with."""
        from mavlink_bridge.dialect import from_component

        self._server_output(type(res)(events=res.events), None)
        return [from_component(m, self.payload.compid) for m in res.send]

    def _for_payload(self, msg) -> bool:
        return getattr(msg, "target_component", None) == self.payload.compid or msg.get_type().startswith("A2G_")

    def _server_output(self, res, srv=None) -> list:
        """Apply a bridge machine's events; its MISSION_CURRENT is replaced by ours (with the mission state)."""
        from mavlink_bridge.mission_protocol import Cleared, CurrentSet, Stored

        extra = []
        for ev in res.events:
            if isinstance(ev, Stored) and ev.service == "mission" and ev.mission_type == 0:
                self.store_mission(ev.items)
                self.mission_id = ev.checksum
                self._refresh_tables()  # the paired table became current with it, or was dropped
                extra.append(self._statustext(self.m.MAV_SEVERITY_INFO, f"Mission stored: {len(ev.items)} items"))
            elif isinstance(ev, Cleared) and ev.service == "mission" and ev.mission_type == 0:
                self.store_mission(())
                self.mission_id = 0
                self._refresh_tables()
            elif isinstance(ev, Stored) and ev.service not in ("mission", "fence", "rally"):
                self._refresh_tables()  # a staged table (waiting for its mission) is not current yet
            elif isinstance(ev, Cleared) and ev.service not in ("mission", "fence", "rally"):
                self.store_tables(())
            elif isinstance(ev, CurrentSet):
                self.current_seq = ev.seq
                if self.started:
                    self._begin_mission([])
            elif isinstance(ev, (Stored, Cleared)) and ev.service == "mission" and ev.mission_type == 1:
                self.store_fence(ev.items if isinstance(ev, Stored) else ())
                if isinstance(ev, Stored):
                    self._status(extra, self.m.MAV_SEVERITY_INFO, f"Geofence stored: {len(self.fence.zones)} zones")
                for err in self.fence.errors:
                    self._status(extra, self.m.MAV_SEVERITY_ERROR, f"Geofence invalid: {err}")
        return [self._mission_current() if msg.get_type() == "MISSION_CURRENT" else msg for msg in res.send] + extra

    def _refresh_tables(self) -> None:
        table = getattr(self.table_server, "table", None)
        self.store_tables(table if table is not None else ())

    def next_server_deadline(self) -> float:
        ds = [srv.deadline for srv in self._servers() if srv.deadline is not None]
        return min(ds) if ds else math.inf

    def _advance_to(self, t: float, out: list) -> None:
        if t <= self._sim_now:
            return
        dt = t - self._sim_now
        running = self.executing
        events = ()
        offboard = self.armed and self.mode.behaviour == OFFBOARD
        if not running and not offboard and not any(self.flight.vel_mps) and (
                self._dynamics == 0 or (self.flight.leg is None and not any(self.flight.acc_mps2))):
            fl = fast_replace(self.flight, t_s=t)  # hovering at rest: only time passes
        elif self._dynamics == 0:
            if running:
                fl, events = step(self.flight, dt, self.route, self.limits)
            elif offboard:
                fl = mr.ideal_offboard_step(self.flight, dt, self.setpoint)
            else:  # not flying the mission (disarmed, hold mode, not started): hover; keep the mission position
                fl, _ = step(replace(self.flight, active=False), dt, Route(), self.limits)
                fl = replace(fl, active=self.flight.active)
        elif running:
            fl, events = mr.mission_step(self.flight, dt, self.route, self._mrp)
        elif offboard and self._dynamics == 2:
            from planner.tracking import ARDUCOPTER_SITL

            from .position_control import arducopter_offboard_step

            fl = arducopter_offboard_step(self.flight, dt, self.setpoint, ARDUCOPTER_SITL, self._mrp)
        elif offboard:
            fl = mr.offboard_step(self.flight, dt, self.setpoint, self._mrp)
        else:
            fl = mr.hold_step(self.flight, dt, self._mrp)
        fl = self._ground_contact(self.flight, fl, out)  # never below the ground; a hard contact is a crash
        self.flight = fl
        self._sim_now = t
        for ev in events:
            self.reached.append((ev.seq, ev.t_s))
            out.append(self.m.MAVLink_mission_item_reached_message(ev.seq))
        if running:
            new_seq = self._seq_of_index(fl.index)
            changed = new_seq != self.current_seq or events
            self.current_seq = new_seq
            if fl.finished:
                self.started = False
                out.append(self._statustext(self.m.MAV_SEVERITY_INFO, "Mission finished"))
            if changed or fl.finished:
                out.append(self._mission_current())
        self._check_fence(t, out)

    # ------------------------------------------------------------------ onboard log
    def _log_due(self) -> float:
        return max(self.flightlog.next_due_s, self._log_start_s)

    def _record(self, t: float) -> None:
        self.flightlog.record(t, self.flight.pos_m, self.flight.vel_mps, self.log_mode_code,
                              max(0, min(int(self.current_seq), 65535)), self.beam_slot_at(t), self.armed,
                              self.crashed, self._fence_out, dataflash_mode=dataflash_mode(self.conv, self.mode))

    def _new_recorder(self):
        """An onboard log recorder with the vehicle's home, parameters and mode convention."""
        from .flightlog import FlightLogRecorder

        cfg, p = self.cfg, self.params
        params = [(n, p[n], float(p.definition(n).default)) for n in p.names()]
        return FlightLogRecorder(LOG_PERIOD_S, sysid=cfg.sysid, compid=cfg.compid, home_lat_deg=cfg.home_lat_deg,
                                 home_lon_deg=cfg.home_lon_deg, home_alt_m=cfg.home_alt_m,
                                 label=f"sysid {cfg.sysid}", params=params, convention=cfg.autopilot)

    def logs(self) -> list:
        """What the log server offers: [(id, time_utc_s, bytes)], the finished logs and the current one (0 = no UTC)."""
        if self.flightlog is None:
            return []
        return [(i, 0, data) for i, data in self._old_logs] + [(self.log_id, 0, self.flightlog.to_bytes())]

    def _new_log(self) -> None:
        """Close the current log and start the next one at the next grid point (at arming)."""
        if self.flightlog is None:
            return
        self._old_logs = (self._old_logs + [(self.log_id, self.flightlog.to_bytes())])[-LOGS_KEPT:]
        self.log_id += 1
        self.flightlog = self._new_recorder()
        self._log_start_s = math.ceil(self._sim_now / LOG_PERIOD_S - 1e-9) * LOG_PERIOD_S

    # ------------------------------------------------------------------ receive
    def receive(self, msg, sim_now: float, wall_now: float) -> list:
        """Handle one decoded message at ``sim_now``; returns the replies.  Never raises."""
        out: list = []
        self._run_until(sim_now, wall_now, out)
        self.stats["received"] += 1
        try:
            out += self._dispatch(msg, wall_now)
        except Exception:  # noqa: BLE001 - a bad message must never stop the vehicle
            self.stats["errors"] += 1
            log.exception("error handling %s; ignored", msg.get_type() if hasattr(msg, "get_type") else msg)
        return out

    def _for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.cfg.sysid) and tc in (0, self.cfg.compid)

    def _dispatch(self, msg, wall_now: float) -> list:
        t = msg.get_type()
        if t == "BAD_DATA" or t.startswith("UNKNOWN_"):
            self.stats["bad"] += 1
            return []
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if self._for_payload(msg):
            return self._payload_out(self.payload.receive(msg, wall_now, "gcs"))
        if t == "HEARTBEAT":
            if msg.type == self.m.MAV_TYPE_GCS:
                self._gcs = src
            return []
        for srv in self._servers():
            res = srv.receive(msg, wall_now)
            if res.handled or res.send or res.events:
                return self._server_output(res, srv)
        if not self._for_us(msg):
            return []
        if t in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
            if msg.target_system != self.cfg.sysid or msg.target_component not in (0, self.cfg.compid):
                return []  # setpoints must name this vehicle (no broadcast)
            return self._on_setpoint(msg)
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            return self._command(msg, src)
        if t.startswith("PARAM_"):
            name = param_name(msg.param_id) if t == "PARAM_SET" else ""
            before = self.params[name] if name in self.params.names() else None
            out = self.params.handle(msg)
            if t == "PARAM_SET":
                self._params_changed()
                if self.flightlog is not None and before is not None and self.params[name] != before:
                    self.flightlog.param(self._sim_now, name, self.params[name], self.params.definition(name).default)
            return out
        if t == "SET_MODE":
            mode = self.conv.from_custom_mode(int(msg.custom_mode))
            extra: list = []
            if mode is not None:
                self._set_mode(mode, extra)
            return extra
        if t == "REQUEST_DATA_STREAM":  # legacy (ArduPilot GCSs): position streams on at the requested rate
            return self._on_request_data_stream(msg)
        if t == "TIMESYNC" and msg.tc1 == 0:  # reply with the vehicle's own clock (simulated ns since boot)
            return [self.m.MAVLink_timesync_message(int(round(self._sim_now * 1e9)), msg.ts1)]
        self.stats["ignored"] += 1
        return []
