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

**Flight model** (parameter SIM_DYNAMICS): 0 = the ideal point mass of
:mod:`sim.kinematics` (the paper's model, the default), 1 = the multirotor of
:mod:`sim.multirotor` (jerk-limited mission navigator, cascaded offboard position
controller, braking hold).  Changing it mid-flight keeps position and velocity.

**Offboard** (mode behaviour ``offboard``: PX4 OFFBOARD = main mode 6, ArduPilot GUIDED = 4).
Setpoints are SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED: origin home, x north, y
east, z down; converted to ENU) or SET_POSITION_TARGET_GLOBAL_INT (frames GLOBAL_INT: alt
above mean sea level = the home altitude's datum, GLOBAL_RELATIVE_ALT_INT: alt above home;
converted with :mod:`mavlink_bridge.geodesy`; velocities/accelerations NED), addressed to
this system and component (0 = broadcast).  ``type_mask`` bits (POSITION_TARGET_TYPEMASK_*,
a set bit means "ignore") select components one by one; an axis with nothing set keeps
the position it had when the setpoint arrived; FORCE_SET accelerations and yaw are
ignored.  A used component that is not finite, another frame, or a setpoint with
nothing usable is dropped and counted (``stats["setpoints_rejected"]``).  Setpoints are
used the moment they arrive and, PX4-style, *held* unchanged until the next one (no
extrapolation: a GCS streaming a moving reference at rate f sees a lag of about v / (2 f)
unless it leads the reference by half a period); with the ArduPilot convention the target
advances with its own velocity and acceleration between messages (ArduPilot's
``input_pos_vel_accel``).  Rules:

* PX4 (``generic``/``px4``): setpoints are accepted in every mode.  Switching to OFFBOARD
  (DO_SET_MODE or SET_MODE) is DENIED, with a STATUSTEXT, unless an unbroken stream (gaps
  < :data:`OFFBOARD_STREAM_MAX_GAP_S`, i.e. > 2 Hz) has lasted at least
  :data:`OFFBOARD_STREAM_MIN_S` and its last setpoint is recent.  In OFFBOARD, no setpoint
  for COM_OF_LOSS_T (simulated time) triggers the offboard-loss failsafe (COM_OBL_RC_ACT =
  5, Hold): AUTO.LOITER, braking to a hover, STATUSTEXT "Offboard lost: failsafe hold",
  a HEARTBEAT at once, an entry in :attr:`Vehicle.failsafes`, and log mode code 3.
* ArduPilot (``ardupilot``): GUIDED may be entered at any time (it holds position until a
  target arrives); setpoints outside GUIDED are ignored.  After GUID_TIMEOUT without a
  setpoint the velocity and acceleration targets are dropped: a position target is held
  where it had got to, a velocity-only target brakes to a stop (the mode stays GUIDED;
  recorded in :attr:`Vehicle.failsafes` as ``guided_timeout``).

**TIMESYNC**: a request (tc1 = 0) is answered with tc1 = the vehicle's own clock (simulated
time since boot, ns) and ts1 echoed, so a ground station aligns its reference time with the
clock that ``time_boot_ms`` and the flight use.

**Onboard log** (:mod:`sim.flightlog`, served by
:class:`mavlink_bridge.log_protocol.LogServer` on LOG_REQUEST_LIST/DATA/END, wall-clock
pacing like the other servers): log 1 from boot, then a new log at every arming (PX4's
SDLOG_MODE "from arming", ArduPilot's per-arm logs; the last :data:`LOGS_KEPT` are
offered, the newest has the highest id), each with the *true* state at every
:data:`LOG_PERIOD_S` grid point of simulated time (the flight is stepped exactly to each
grid point): position, velocity, mode code (:data:`sim.modes.LOG_MODE_CODES`; 3 =
failsafe hold), current mission seq, beam-table slot in use and the armed flag.  The
slot in use is n (1..N, the table's slot numbers) while the time since the *slot clock
start* lies in ((n-1) dt, n dt] (dt = the table's slot length; so at t0 + n dt it is n, the
instant the verifier samples slot n), -1 outside or without a table.  The slot clock
starts when the mission starts (mission mode) or at SIM_START_T when that is set (> 0),
else on entering OFFBOARD/GUIDED.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace

import numpy as np

from . import multirotor as mr
from .kinematics import FlightState, Limits, Route, compile_route, fast_replace, step
from .modes import CONVENTIONS, HOLD, LOG_FAILSAFE_HOLD, LOG_MODE_CODES, MISSION, OFFBOARD
from .params import ParamServer

__all__ = ["VehicleConfig", "Vehicle", "STREAMABLE", "ARM_FORCE_MAGIC", "OFFBOARD_STREAM_MIN_S",
           "OFFBOARD_STREAM_MAX_GAP_S", "LOG_PERIOD_S", "LOG_ID", "LOGS_KEPT"]

log = logging.getLogger(__name__)

ARM_FORCE_MAGIC = 21196  # param2 of COMPONENT_ARM_DISARM that forces (PX4 and ArduPilot)
HEARTBEAT_PERIOD_S = 1.0  # wall
HOME_PERIOD_S = 5.0  # wall
OFFBOARD_STREAM_MIN_S = 0.95  # PX4: "about 1 s" of setpoints before OFFBOARD is allowed (first to last of the stream)
OFFBOARD_STREAM_MAX_GAP_S = 0.5  # a longer gap breaks the stream (PX4 wants > 2 Hz)
LOG_PERIOD_S = 0.02  # onboard log grid (50 Hz, simulated time)
LOG_ID = 1  # the boot log; each arming starts log LOG_ID + k
LOGS_KEPT = 8  # finished logs offered besides the current one (older ones are dropped)

# messages whose interval SET_MESSAGE_INTERVAL may change (simulated-time streams)
STREAMABLE = {"GLOBAL_POSITION_INT": 33, "LOCAL_POSITION_NED": 32}
# messages REQUEST_MESSAGE can produce
_REQUESTABLE = {0: "HEARTBEAT", 1: "SYS_STATUS", 32: "LOCAL_POSITION_NED", 33: "GLOBAL_POSITION_INT",
                42: "MISSION_CURRENT", 148: "AUTOPILOT_VERSION", 242: "HOME_POSITION", 245: "EXTENDED_SYS_STATE"}


@dataclass(frozen=True)
class VehicleConfig:
    """How one emulated vehicle is set up (the `a2g-isac vehicle` command line).

    ``home_lat_deg/home_lon_deg/home_alt_m``: home (= the local frame's origin; ``alt`` is
    the ellipsoidal height of the ground, the scenario's origin altitude).  ``start_enu_m``:
    where the vehicle is at boot, ENU metres from home (``z > 0``: airborne, hovering).
    ``home_at_seq0``: ArduPilot's mission convention (seq 0 is home, not flown).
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

    def __post_init__(self):
        if not 1 <= int(self.sysid) <= 254:
            raise ValueError(f"sysid: got {self.sysid}; allowed: 1..254")
        if self.autopilot not in CONVENTIONS:
            raise ValueError(f"autopilot: got {self.autopilot!r}; allowed: {', '.join(CONVENTIONS)}")


@dataclass
class _Stream:
    """A simulated-time stream: emitted at k * interval_s (a grid, so samples fall on slot times)."""

    interval_s: float | None  # None: disabled
    k: int = 0
    custom: bool = False  # set by SET_MESSAGE_INTERVAL (SIM_TLM_HZ no longer applies)

    @classmethod
    def starting_at(cls, t: float, interval_s: float | None, custom: bool = False) -> "_Stream":
        if interval_s is None:
            return cls(None, 0, custom)
        return cls(interval_s, math.ceil(t / interval_s - 1e-9), custom)

    @property
    def next_t(self) -> float:
        return math.inf if self.interval_s is None else self.k * self.interval_s


class Vehicle:
    """One emulated autopilot (see the module docstring).

    ``mav``: the generated dialect module (message classes and constants).
    ``mission_server`` / ``table_server``: the bridge's vehicle-side machines
    (:class:`mavlink_bridge.mission_protocol.MissionServer` and the beamformer-table
    server; sans-IO, ``receive(msg, now)`` / ``tick(now)`` returning an ``Output`` with
    messages and ``Stored``/``Cleared``/``CurrentSet`` events); built here by default.
    """

    def __init__(self, config: VehicleConfig, mav, mission_server=None, table_server=None,
                 sim_now: float = 0.0, wall_now: float = 0.0):
        from mavlink_bridge.geodesy import Origin
        from mavlink_bridge.vehicle_side import VehicleProtocols

        self.cfg = config
        self.m = mav
        self.conv = CONVENTIONS[config.autopilot]
        self.origin = Origin(config.home_lat_deg, config.home_lon_deg, config.home_alt_m)
        self._geo = _geo_frame(config.home_lat_deg, config.home_lon_deg, config.home_alt_m)
        self.params = ParamServer({"MAV_SYS_ID": config.sysid, **config.params})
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
                                          log_provider=self.logs)
        self.protocols.mission.set_home(self.origin.lat_e7, self.origin.lon_e7, self.origin.alt_m)
        self.mission_server = self.protocols.mission if mission_server is None else mission_server
        self.table_server = self.protocols.table if table_server is None else table_server
        self.current_seq = 0
        self.tables: tuple = ()
        self._table_slots = (0, 0.0)  # (n_slots, slot length s) of the stored table
        self.stats = {"received": 0, "bad": 0, "ignored": 0, "errors": 0, "setpoints": 0, "setpoints_rejected": 0}
        # offboard
        self.setpoint: mr.Setpoint | None = None  # the target in use (offboard behaviour)
        self._sp_last_t: float | None = None  # arrival of the latest accepted setpoint (simulated)
        self._sp_stream_start_t: float | None = None  # first setpoint of the current unbroken stream
        self._guided_timed_out = False
        self.failsafes: list[tuple[float, str]] = []  # (simulated time, "offboard_loss" | "guided_timeout")
        self._failsafe_hold = False
        self._slot_t0: float | None = None  # beam-slot clock start (module docstring)
        # onboard log
        self.flightlog = _default_recorder(config)
        self.log_id = LOG_ID
        self._old_logs: list[tuple[int, bytes]] = []  # finished logs (id, bytes), oldest first
        self.log_server = self.protocols.log
        self._log_start_s = math.ceil(sim_now / LOG_PERIOD_S - 1e-9) * LOG_PERIOD_S
        hz = self.params["SIM_TLM_HZ"]
        self.streams = {name: _Stream.starting_at(sim_now, 1.0 / hz) for name in STREAMABLE}
        self._next_wall = {"heartbeat": wall_now, "home": wall_now}
        self._sim_now = sim_now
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
    def limits(self) -> Limits:
        p = self.params
        return Limits(p["MPC_XY_VEL_MAX"], p["MPC_XY_CRUISE"], p["MPC_ACC_HOR_MAX"])

    @property
    def executing(self) -> bool:
        return self.armed and self.mode.behaviour == MISSION and self.started and self.flight.active

    @property
    def landed(self) -> bool:
        return self.flight.pos_m[2] <= 0.05 and not np.any(self.flight.vel_mps)

    @property
    def dynamics(self) -> str:
        """The flight model in use: "ideal" (SIM_DYNAMICS 0) or "multirotor" (1)."""
        return "ideal" if self._dynamics == 0 else "multirotor"

    @property
    def log_mode_code(self) -> int:
        """The mode as the onboard log stores it (:data:`sim.modes.LOG_MODE_CODES`, 3 = failsafe hold)."""
        if self._failsafe_hold and self.mode.behaviour == HOLD:
            return LOG_FAILSAFE_HOLD
        return LOG_MODE_CODES[self.mode.behaviour]

    def beam_slot_at(self, t_s: float) -> int:
        """The beam-table slot in use at simulated time ``t_s`` (module docstring), -1 for none."""
        n_slots, slot_s = self._table_slots
        if self._slot_t0 is None or n_slots <= 0 or slot_s <= 0:
            return -1
        n = math.ceil((t_s - self._slot_t0) / slot_s - 1e-9)
        return n if 1 <= n <= n_slots else -1

    @property
    def offboard_stream_ok(self) -> bool:
        """PX4's condition for entering OFFBOARD: a recent, unbroken setpoint stream of about a second."""
        if self._sp_last_t is None or self._sp_stream_start_t is None:
            return False
        return (self._sim_now - self._sp_last_t < OFFBOARD_STREAM_MAX_GAP_S
                and self._sp_last_t - self._sp_stream_start_t >= OFFBOARD_STREAM_MIN_S - 1e-9)

    def position_global(self):
        """(lat_e7, lon_e7, alt_msl_m, alt_rel_m) of the current position.

        A scalar pure-math version of :func:`mavlink_bridge.geodesy.enu_to_global` (the
        telemetry hot path: pymap3d costs ~0.5 ms per scalar call); the tests cross-check
        the two to well below the degE7 resolution.
        """
        e, n, u = self.flight.pos_m
        lat, lon, h = _enu_to_geodetic(e, n, u, self._geo)
        rel = h - self.origin.alt_m
        return round(lat * 1e7), round(lon * 1e7), h, rel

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
        return min(min(self._next_wall.values()), self.next_server_deadline())

    def tick(self, sim_now: float, wall_now: float) -> list:
        """Advance to ``sim_now``: fly, emit the telemetry that fell due, run the periodic wall-clock messages."""
        out: list = []
        self._run_until(sim_now, out)
        if wall_now >= self._next_wall["heartbeat"]:
            self._next_wall["heartbeat"] = wall_now + HEARTBEAT_PERIOD_S
            out += [self._heartbeat(), self._sys_status(), self._extended_sys_state(), self._mission_current()]
        if wall_now >= self._next_wall["home"]:
            self._next_wall["home"] = wall_now + HOME_PERIOD_S
            out.append(self._home_position())
        for srv in self._servers():
            out += self._server_output(srv.tick(wall_now))
        return out

    def _run_until(self, sim_now: float, out: list) -> None:
        """Fly to ``sim_now``, stopping exactly at every simulated-time event on the way (in time order)."""
        for _ in range(10_000_000):  # bounded: each pass handles the events due at one time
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
                    out.append(self._telemetry(name))
                    s.k += 1
        self._advance_to(sim_now, out)

    def _servers(self):
        return [srv for srv in (self.mission_server, self.table_server, self.log_server) if srv is not None]

    def _server_output(self, res) -> list:
        """Apply a bridge machine's events; its MISSION_CURRENT is replaced by ours (with the mission state)."""
        from mavlink_bridge.mission_protocol import Cleared, CurrentSet, Stored

        extra = []
        for ev in res.events:
            if isinstance(ev, Stored) and ev.service == "mission" and ev.mission_type == 0:
                self.store_mission(ev.items)
                self.mission_id = ev.checksum
                extra.append(self._statustext(self.m.MAV_SEVERITY_INFO, f"Mission stored: {len(ev.items)} items"))
            elif isinstance(ev, Cleared) and ev.service == "mission" and ev.mission_type == 0:
                self.store_mission(())
                self.mission_id = 0
            elif isinstance(ev, Stored) and ev.service not in ("mission", "fence", "rally"):
                table = getattr(self.table_server, "table", None)
                self.store_tables(table if table is not None else ev.items)
            elif isinstance(ev, Cleared) and ev.service not in ("mission", "fence", "rally"):
                self.store_tables(())
            elif isinstance(ev, CurrentSet):
                self.current_seq = ev.seq
                if self.started:
                    self._begin_mission([])
        return [self._mission_current() if msg.get_type() == "MISSION_CURRENT" else msg for msg in res.send] + extra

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
        elif offboard:
            fl = mr.offboard_step(self.flight, dt, self.setpoint, self._mrp)
        else:
            fl = mr.hold_step(self.flight, dt, self._mrp)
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

    # ------------------------------------------------------------------ offboard
    def _offboard_deadline(self) -> float:
        """When the setpoint stream times out in the current mode (inf: nothing to time out)."""
        if self.mode.behaviour != OFFBOARD or self._sp_last_t is None:
            return math.inf
        if self.conv.name == "ardupilot":
            if self.setpoint is None or self._guided_timed_out:
                return math.inf
            return self._sp_last_t + self.params["GUID_TIMEOUT"]
        return self._sp_last_t + self.params["COM_OF_LOSS_T"]

    def _offboard_timeout(self, t: float, out: list) -> None:
        m = self.m
        if self.conv.name == "ardupilot":  # GUIDED: drop velocity/acceleration targets
            self._guided_timed_out = True
            sp = self.setpoint
            if sp is not None and sp.has_position:
                pos, _, _ = sp.at(t)
                self.setpoint = mr.Setpoint(t, tuple(p if math.isfinite(p) else c for p, c in zip(pos, self.flight.pos_m)))
            else:
                self.setpoint = None
            self.failsafes.append((t, "guided_timeout"))
            out.append(self._statustext(m.MAV_SEVERITY_WARNING, "Guided: setpoint timeout, stopping"))
            return
        self.mode = self.conv.by_name("AUTO.LOITER")
        self._failsafe_hold = True
        self.failsafes.append((t, "offboard_loss"))
        out.append(self._statustext(m.MAV_SEVERITY_CRITICAL, "Offboard lost: failsafe hold"))
        out.append(self._heartbeat())

    def _on_setpoint(self, msg) -> list:
        """SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT (module docstring)."""
        self.stats["setpoints"] += 1
        if self.conv.name == "ardupilot" and self.mode.behaviour != OFFBOARD:
            self.stats["ignored"] += 1  # ArduPilot only takes targets in GUIDED
            return []
        sp = self._parse_setpoint(msg)
        if sp is None:
            self.stats["setpoints_rejected"] += 1
            return []
        now = self._sim_now
        if self._sp_last_t is None or now - self._sp_last_t >= OFFBOARD_STREAM_MAX_GAP_S:
            self._sp_stream_start_t = now
        self._sp_last_t = now
        self._guided_timed_out = False
        self.setpoint = sp
        return []

    def _parse_setpoint(self, msg) -> "mr.Setpoint | None":
        from mavlink_bridge.geodesy import global_to_enu

        m = self.m
        mask, frame = int(msg.type_mask), int(msg.coordinate_frame)
        use = [not mask & bit for bit in (m.POSITION_TARGET_TYPEMASK_X_IGNORE, m.POSITION_TARGET_TYPEMASK_Y_IGNORE,
                                          m.POSITION_TARGET_TYPEMASK_Z_IGNORE, m.POSITION_TARGET_TYPEMASK_VX_IGNORE,
                                          m.POSITION_TARGET_TYPEMASK_VY_IGNORE, m.POSITION_TARGET_TYPEMASK_VZ_IGNORE,
                                          m.POSITION_TARGET_TYPEMASK_AX_IGNORE, m.POSITION_TARGET_TYPEMASK_AY_IGNORE,
                                          m.POSITION_TARGET_TYPEMASK_AZ_IGNORE)]
        if mask & m.POSITION_TARGET_TYPEMASK_FORCE_SET:
            use[6:9] = [False, False, False]
        nan = math.nan
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            if frame != m.MAV_FRAME_LOCAL_NED:
                return None
            ned = [float(msg.x), float(msg.y), float(msg.z)]
        else:
            if frame not in (m.MAV_FRAME_GLOBAL_INT, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) or use[0] != use[1]:
                return None
            alt = float(msg.alt)
            if use[2] and not math.isfinite(alt):
                return None
            alt_rel = alt - self.origin.alt_m if frame == m.MAV_FRAME_GLOBAL_INT else alt
            if use[0]:
                e, n, u = (float(c) for c in global_to_enu(msg.lat_int, msg.lon_int, alt_rel if use[2] else 0.0, self.origin))
            else:
                e = n = nan
                u = alt_rel
            ned = [n, e, -u]
        vals = ned + [float(msg.vx), float(msg.vy), float(msg.vz), float(msg.afx), float(msg.afy), float(msg.afz)]
        if any(u_ and not math.isfinite(v) for u_, v in zip(use, vals)):
            return None
        if not any(use):
            return None
        vals = [v if u_ else nan for u_, v in zip(use, vals)]

        def enu(i):  # NED triple at i -> ENU
            return (vals[i + 1], vals[i], -vals[i + 2] if math.isfinite(vals[i + 2]) else nan)

        pos, vel, acc = list(enu(0)), enu(3), enu(6)
        for k in range(3):  # an axis with nothing to track keeps where it is
            if not (math.isfinite(pos[k]) or math.isfinite(vel[k]) or math.isfinite(acc[k])):
                pos[k] = float(self.flight.pos_m[k])
        return mr.Setpoint(self._sim_now, tuple(pos), vel, acc, extrapolate=self.conv.name == "ardupilot")

    # ------------------------------------------------------------------ onboard log
    def _log_due(self) -> float:
        return max(self.flightlog.next_due_s, self._log_start_s)

    def _record(self, t: float) -> None:
        self.flightlog.record(t, self.flight.pos_m, self.flight.vel_mps, self.log_mode_code,
                              max(0, min(int(self.current_seq), 65535)), self.beam_slot_at(t), self.armed)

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
        self.flightlog = _default_recorder(self.cfg)
        self._log_start_s = math.ceil(self._sim_now / LOG_PERIOD_S - 1e-9) * LOG_PERIOD_S

    # ------------------------------------------------------------------ receive
    def receive(self, msg, sim_now: float, wall_now: float) -> list:
        """Handle one decoded message at ``sim_now``; returns the replies.  Never raises."""
        out: list = []
        self._run_until(sim_now, out)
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
        if t == "HEARTBEAT":
            if msg.type == self.m.MAV_TYPE_GCS:
                self._gcs = src
            return []
        for srv in self._servers():
            res = srv.receive(msg, wall_now)
            if res.handled or res.send or res.events:
                return self._server_output(res)
        if not self._for_us(msg):
            return []
        if t in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
            if msg.target_system != self.cfg.sysid or msg.target_component not in (0, self.cfg.compid):
                return []  # setpoints must name this vehicle (no broadcast)
            return self._on_setpoint(msg)
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            return self._command(msg, src)
        if t.startswith("PARAM_"):
            out = self.params.handle(msg)
            if t == "PARAM_SET":
                self._params_changed()
            return out
        if t == "SET_MODE":
            mode = self.conv.from_custom_mode(int(msg.custom_mode))
            extra: list = []
            if mode is not None:
                self._set_mode(mode, extra)
            return extra
        if t == "REQUEST_DATA_STREAM":  # legacy (ArduPilot GCSs): position streams on at the requested rate
            if msg.start_stop and msg.req_message_rate > 0:
                for name in STREAMABLE:
                    self._set_interval(name, 1.0 / msg.req_message_rate)
            return []
        if t == "TIMESYNC" and msg.tc1 == 0:  # reply with the vehicle's own clock (simulated ns since boot)
            return [self.m.MAVLink_timesync_message(int(round(self._sim_now * 1e9)), msg.ts1)]
        self.stats["ignored"] += 1
        return []

    # ------------------------------------------------------------------ commands
    def _command(self, msg, src) -> list:
        m = self.m
        cmd = int(msg.command)
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        extra: list = []
        handler = {
            m.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            m.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            m.MAV_CMD_MISSION_START: self._cmd_mission_start,
            m.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            m.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_interval,
            m.MAV_CMD_GET_MESSAGE_INTERVAL: self._cmd_get_interval,
            m.MAV_CMD_GET_HOME_POSITION: lambda p, extra: (extra.append(self._home_position()), m.MAV_RESULT_ACCEPTED)[1],
            m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda p, extra: (extra.append(self._autopilot_version()), m.MAV_RESULT_ACCEPTED)[1],
        }.get(cmd)
        result = m.MAV_RESULT_UNSUPPORTED if handler is None else handler(p, extra)
        ack = m.MAVLink_command_ack_message(cmd, result, 0, 0, src[0], src[1])
        return [ack] + extra

    def _cmd_arm(self, p, extra) -> int:
        m = self.m
        if p[0] == 1:
            if not self.armed:
                self._new_log()
                self.armed = True
                extra.append(self._statustext(m.MAV_SEVERITY_INFO, "Armed"))
                if self.mode.behaviour == MISSION and self.items:
                    self._request_start(self.current_seq, extra)
            return m.MAV_RESULT_ACCEPTED
        if p[0] == 0:
            if self.armed and not self.landed and int(p[1]) != ARM_FORCE_MAGIC:
                extra.append(self._statustext(m.MAV_SEVERITY_WARNING, "Disarm refused: not landed"))
                return m.MAV_RESULT_DENIED
            self.armed = False
            self.started = False
            self.start_at = None
            return m.MAV_RESULT_ACCEPTED
        return m.MAV_RESULT_DENIED

    def _cmd_set_mode(self, p, extra) -> int:
        if not int(p[0]) & self.m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return self.m.MAV_RESULT_DENIED
        mode = self.conv.from_do_set_mode(p[1], p[2])
        if mode is None:
            return self.m.MAV_RESULT_DENIED
        return self.m.MAV_RESULT_ACCEPTED if self._set_mode(mode, extra) else self.m.MAV_RESULT_DENIED

    def _set_mode(self, mode, extra) -> bool:
        """Change mode (DO_SET_MODE, SET_MODE); False if refused (PX4: OFFBOARD without a setpoint stream)."""
        changed = mode != self.mode
        if changed and mode.behaviour == OFFBOARD:
            if self.conv.name != "ardupilot" and not self.offboard_stream_ok:
                extra.append(self._statustext(self.m.MAV_SEVERITY_CRITICAL, "Offboard denied: no setpoint stream"))
                return False
            if self.conv.name == "ardupilot":  # GUIDED holds where it is until a target arrives
                self.setpoint, self._guided_timed_out = None, False
            t_sched = self.params["SIM_START_T"]
            self._slot_t0 = t_sched if t_sched > 0 else self._sim_now
        self.mode = mode
        if changed:
            self._failsafe_hold = False
            extra.append(self._heartbeat())
        if mode.behaviour == MISSION and self.armed and self.items and not self.started:
            self._request_start(self.current_seq, extra)
        if mode.behaviour == HOLD:
            self.start_at = None
        return True

    def _cmd_mission_start(self, p, extra) -> int:
        m = self.m
        if not self.items:
            extra.append(self._statustext(m.MAV_SEVERITY_WARNING, "Mission start refused: no mission"))
            return m.MAV_RESULT_DENIED
        if not self.armed:
            extra.append(self._statustext(m.MAV_SEVERITY_WARNING, "Mission start refused: not armed"))
            return m.MAV_RESULT_DENIED
        first = int(p[0]) if _finite(p[0]) and p[0] > 0 else self._first_seq()
        if first >= len(self.items):
            return m.MAV_RESULT_DENIED
        self.mode = self._mission_mode()
        self._failsafe_hold = False
        self.current_seq = first
        self._request_start(first, extra)
        extra.append(self._heartbeat())
        return m.MAV_RESULT_ACCEPTED

    def _request_start(self, seq: int, extra) -> None:
        """Start at ``seq`` now, or at the scheduled time SIM_START_T if that is still ahead."""
        self.current_seq = max(seq, self._first_seq())
        t_sched = self.params["SIM_START_T"]
        if t_sched > self._sim_now + 1e-9:
            self.start_at = round(t_sched, 3)  # ms grid: time_boot_ms resolution
            extra.append(self._statustext(self.m.MAV_SEVERITY_INFO, f"Mission start scheduled at t={self.start_at:.3f} s"))
        else:
            self._begin_mission(extra)

    def _begin_mission(self, out) -> None:
        idx = self.route.index_of_seq(self.current_seq)
        if idx is None:  # current seq is not flown (home at seq 0): the next flown item
            idx = next((i for i, a in enumerate(self.route.actions) if a.seq > self.current_seq), len(self.route.actions))
        self.flight = self.flight.start(self.route, idx)
        self.started = True
        self._slot_t0 = self._sim_now
        out.append(self._statustext(self.m.MAV_SEVERITY_INFO, f"Mission started at item {self.current_seq}"))
        out.append(self._mission_current())

    def _cmd_request_message(self, p, extra) -> int:
        name = _REQUESTABLE.get(int(p[0]) if _finite(p[0]) else -1)
        if name is None:
            return self.m.MAV_RESULT_UNSUPPORTED
        extra.append(self._build(name))
        return self.m.MAV_RESULT_ACCEPTED

    def _cmd_set_interval(self, p, extra) -> int:
        msg_id, interval_us = int(p[0]) if _finite(p[0]) else -1, p[1]
        name = next((n for n, i in STREAMABLE.items() if i == msg_id), None)
        if name is None or not _finite(interval_us):
            return self.m.MAV_RESULT_UNSUPPORTED if name is None else self.m.MAV_RESULT_DENIED
        if interval_us == -1:
            self._set_interval(name, None)
        elif interval_us == 0:
            self._set_interval(name, 1.0 / self.params["SIM_TLM_HZ"], custom=False)
        elif interval_us > 0:
            self._set_interval(name, max(interval_us * 1e-6, 1e-3))
        else:
            return self.m.MAV_RESULT_DENIED
        return self.m.MAV_RESULT_ACCEPTED

    def _cmd_get_interval(self, p, extra) -> int:
        msg_id = int(p[0]) if _finite(p[0]) else -1
        name = next((n for n, i in STREAMABLE.items() if i == msg_id), None)
        if name is None:
            return self.m.MAV_RESULT_UNSUPPORTED
        s = self.streams[name]
        extra.append(self.m.MAVLink_message_interval_message(msg_id, -1 if s.interval_s is None else int(round(s.interval_s * 1e6))))
        return self.m.MAV_RESULT_ACCEPTED

    def _set_interval(self, name: str, interval_s: float | None, custom: bool = True) -> None:
        self.streams[name] = _Stream.starting_at(self._sim_now + 1e-9, interval_s, custom)

    def _params_changed(self) -> None:
        self._mrp = mr.MultirotorParams.from_params(self.params)
        dyn = int(self.params["SIM_DYNAMICS"])
        if dyn != self._dynamics:  # switch flight model, keeping position, velocity and mission progress
            fl = self.flight
            if dyn == 0:
                self.flight = FlightState(fl.t_s, fl.pos_m, fl.vel_mps, fl.active, fl.index, fl.speed_mps, fl.hold_left_s,
                                          fl.finished, fl.pos_m)
            else:
                self.flight = replace(mr.RotorState.from_flight(fl), active=fl.active, hold_left_s=fl.hold_left_s)
            self._dynamics = dyn
        hz = self.params["SIM_TLM_HZ"]
        for name, s in self.streams.items():
            if not s.custom and s.interval_s != 1.0 / hz:
                self._set_interval(name, 1.0 / hz, custom=False)

    # ------------------------------------------------------------------ mission storage (called by sim.services)
    def store_mission(self, items) -> None:
        """A mission upload (or clear) was accepted by the mission server: fly this from now on."""
        from mavlink_bridge.geodesy import global_to_enu
        from mavlink_bridge.items import RELATIVE_ALT_FRAMES, GLOBAL_FRAMES

        self.items = list(items)
        enu = []
        for it in self.items:
            pos = None
            if it.frame in GLOBAL_FRAMES and not (it.x == 0 and it.y == 0):
                alt_rel = it.z if it.frame in RELATIVE_ALT_FRAMES else it.z - self.origin.alt_m
                e, n, u = global_to_enu(it.x, it.y, alt_rel, self.origin)
                pos = (float(e), float(n), float(u))
            enu.append(_Positioned(it, pos))
        self.route = compile_route(enu, home_enu_m=(0.0, 0.0, 0.0), default_radius_m=self.params["NAV_ACC_RAD"],
                                   skip_seq0=self.cfg.home_at_seq0)
        self.started = False
        self.start_at = None
        self.flight = replace(self.flight, active=False, finished=False)
        self.current_seq = self._first_seq() if self.items else 0

    def store_tables(self, tables) -> None:
        """A beamformer table was stored (or cleared): a ``BeamTable`` (entries, n_slots, slot_s) or its entries."""
        entries = tuple(getattr(tables, "entries", tables))
        self.tables = entries
        n_slots = int(getattr(tables, "n_slots", 0)) or max((int(e.slot) for e in entries), default=0)
        self._table_slots = (n_slots, float(getattr(tables, "slot_s", 0.0)))

    def _first_seq(self) -> int:
        return 1 if self.cfg.home_at_seq0 and len(self.items) > 1 else 0

    def _seq_of_index(self, index: int) -> int:
        acts = self.route.actions
        if index < len(acts):
            return acts[index].seq
        return len(self.items) - 1 if self.items else 0

    def _mission_mode(self):
        return next(md for md in self.conv.modes if md.behaviour == MISSION)

    # ------------------------------------------------------------------ messages
    def _build(self, name: str):
        return {"HEARTBEAT": self._heartbeat, "SYS_STATUS": self._sys_status, "HOME_POSITION": self._home_position,
                "GLOBAL_POSITION_INT": lambda: self._telemetry("GLOBAL_POSITION_INT"),
                "LOCAL_POSITION_NED": lambda: self._telemetry("LOCAL_POSITION_NED"),
                "MISSION_CURRENT": self._mission_current, "AUTOPILOT_VERSION": self._autopilot_version,
                "EXTENDED_SYS_STATE": self._extended_sys_state}[name]()

    def _heartbeat(self):
        m = self.m
        base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | self.mode.base_flags | (m.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        status = m.MAV_STATE_ACTIVE if self.armed else m.MAV_STATE_STANDBY
        return m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, self.conv.autopilot, base, self.mode.custom_mode, status, 3)

    def _sys_status(self):
        m = self.m
        sensors = (m.MAV_SYS_STATUS_SENSOR_3D_GYRO | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL | m.MAV_SYS_STATUS_SENSOR_3D_MAG
                   | m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | m.MAV_SYS_STATUS_SENSOR_GPS)
        health = sensors | m.MAV_SYS_STATUS_GEOFENCE  # no fence present; healthy so GCSs report no breach
        return m.MAVLink_sys_status_message(sensors, sensors, health, 100, 16800, 500, 100, 0, 0, 0, 0, 0, 0)

    def _extended_sys_state(self):
        m = self.m
        if self.landed:
            landed = m.MAV_LANDED_STATE_ON_GROUND
        else:
            landed = m.MAV_LANDED_STATE_IN_AIR
        return m.MAVLink_extended_sys_state_message(m.MAV_VTOL_STATE_MC, landed)

    def _home_position(self):
        o = self.origin
        return self.m.MAVLink_home_position_message(o.lat_e7, o.lon_e7, int(round(o.alt_m * 1000)), 0.0, 0.0, 0.0,
                                                    [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(self._sim_now * 1e6))

    def _autopilot_version(self):
        m = self.m
        caps = (m.MAV_PROTOCOL_CAPABILITY_MISSION_INT | m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE | m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | m.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT * 0)
        return m.MAVLink_autopilot_version_message(caps, 1 << 24, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                                   self.cfg.sysid)

    def _mission_current(self):
        m = self.m
        if not self.items:
            state = m.MISSION_STATE_NO_MISSION
        elif self.flight.finished and not self.flight.active:
            state = m.MISSION_STATE_COMPLETE
        elif self.started and self.executing:
            state = m.MISSION_STATE_ACTIVE
        elif self.started:
            state = m.MISSION_STATE_PAUSED
        else:
            state = m.MISSION_STATE_NOT_STARTED
        in_mission = 1 if self.mode.behaviour == MISSION else 2
        # pymavlink 2.4.50's common.xml has no mission_id/opaque_id extensions yet
        return m.MAVLink_mission_current_message(self.current_seq, len(self.items), state, in_mission)

    def _telemetry(self, name: str):
        m = self.m
        e, n, u = self.flight.pos_m
        ve, vn, vu = self.flight.vel_mps
        t_ms = int(round(self._sim_now * 1000))
        if name == "LOCAL_POSITION_NED":
            return m.MAVLink_local_position_ned_message(t_ms, n, e, -u, vn, ve, -vu)
        lat, lon, alt_msl, alt_rel = self.position_global()
        hdg = int(round(math.degrees(math.atan2(ve, vn)) % 360 * 100)) if (ve or vn) else 65535
        return m.MAVLink_global_position_int_message(t_ms, lat, lon, int(round(alt_msl * 1000)), int(round(alt_rel * 1000)),
                                                     int(round(vn * 100)), int(round(ve * 100)), int(round(-vu * 100)), hdg)

    def _statustext(self, severity: int, text: str):
        return self.m.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50])


def _default_recorder(config: VehicleConfig):
    """The onboard log recorder (its log is served by the bridge's LogServer in ``Vehicle.protocols``)."""
    from .flightlog import FlightLogRecorder

    return FlightLogRecorder(LOG_PERIOD_S, sysid=config.sysid, compid=config.compid, home_lat_deg=config.home_lat_deg,
                             home_lon_deg=config.home_lon_deg, home_alt_m=config.home_alt_m,
                             label=f"a2g-isac sysid {config.sysid}")


@dataclass(frozen=True)
class _Positioned:
    """A stored mission item with its position converted to local ENU (what kinematics needs)."""

    item: object
    pos_m: tuple | None

    def __getattr__(self, name):
        return getattr(self.item, name)


_WGS84_A = 6378137.0
_WGS84_F = 1.0 / 298.257223563
_WGS84_E2 = _WGS84_F * (2.0 - _WGS84_F)


def _geo_frame(lat_deg: float, lon_deg: float, h_m: float) -> tuple:
    """Origin of the local ENU frame: its ECEF position and the trigonometry of its latitude/longitude."""
    phi, lam = math.radians(lat_deg), math.radians(lon_deg)
    sp, cp, sl, cl = math.sin(phi), math.cos(phi), math.sin(lam), math.cos(lam)
    n = _WGS84_A / math.sqrt(1.0 - _WGS84_E2 * sp * sp)
    return ((n + h_m) * cp * cl, (n + h_m) * cp * sl, (n * (1.0 - _WGS84_E2) + h_m) * sp, sp, cp, sl, cl)


def _enu_to_geodetic(e: float, n: float, u: float, geo: tuple) -> tuple[float, float, float]:
    """ENU metres around ``geo`` -> (lat_deg, lon_deg, ellipsoidal height m), WGS-84 (ENU -> ECEF -> geodetic)."""
    x0, y0, z0, sp, cp, sl, cl = geo
    x = x0 - sl * e - sp * cl * n + cp * cl * u
    y = y0 + cl * e - sp * sl * n + cp * sl * u
    z = z0 + cp * n + sp * u
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1.0 - _WGS84_E2))
    h = 0.0
    for _ in range(8):  # fixed-point iteration; converges to < 1e-12 rad within a few passes near the surface
        s = math.sin(lat)
        nn = _WGS84_A / math.sqrt(1.0 - _WGS84_E2 * s * s)
        h = p / math.cos(lat) - nn if abs(lat) < 1.5 else z / s - nn * (1.0 - _WGS84_E2)
        lat = math.atan2(z, p * (1.0 - _WGS84_E2 * nn / (nn + h)))
    return math.degrees(lat), math.degrees(lon), h


def _finite(x) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False
