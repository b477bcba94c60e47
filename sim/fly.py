"""The GCS path from a plan to a :class:`sim.verify.Flight`: :func:`fly_plan` and its :class:`FlyOptions`.

Used by both commands of :mod:`sim.run` (``run``: vehicles we start, with upload; ``fly``: any
MAVLink endpoints, read back only).  It drives the bridge's uploader
(:func:`mavlink_bridge.uploader.upload_plan`) and command, TIMESYNC, offboard, flight and log
operations over one :class:`mavlink_bridge.link.GroundStation`, and returns the frozen flight for
:func:`sim.verify.verify_flight`; failures raise :class:`sim.procs.RunError` naming the vehicle and
the step.  What differs per autopilot comes from its profile (:mod:`mavlink_bridge.autopilots`,
picked by each HEARTBEAT's ``autopilot`` field).

:func:`fly_plan`, on one ground station, per vehicle concurrently (docs/sim.md, "run"):

1. wait for each vehicle's heartbeat (its autopilot type picks the profile);
2. upload mission (autopilot) and beamformer table (payload component) (``run``) and read both
   back and compare with what that autopilot stores (both);
3. vehicles that boot on the ground (ArduCopter, :mod:`sim.fly_guided`): their local frame's origin,
   the limits the plan needs (set and read back), take-off, and the legs to the start and back;
4. TIMESYNC each vehicle (offset and round trip reported; the alignment error must be < 10 ms) and
   pick a shared t0 on the vehicles' clocks far enough ahead for the pre-stream (and the legs);
5. **offboard**: stream every vehicle's reference (:class:`mavlink_bridge.offboard.OffboardStreamer`,
   20 Hz of vehicle time, converted to each vehicle's own local frame; for an airframe with a model
   the plan's reference pre-compensated, :func:`planner.tracking.compensate`);
   **mission**: start both missions at t0 and wait until both report COMPLETE after t0 + T;
6. land the vehicles that boot on the ground (their logs are served only when disarmed);
7. download each vehicle's onboard flight log (LOG_* protocol) and read it (:mod:`sim.flightlog`):
   verification uses the log; the live telemetry is progress display and an informational gap statistic.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import math
import time
from dataclasses import dataclass

import numpy as np

from .procs import RunError

__all__ = ["fly_plan", "FlyOptions", "telemetry_rate", "TIMESYNC_LIMIT_S", "TELEMETRY_WALL_HZ", "HEARTBEAT_WAIT_S"]

TELEMETRY_WALL_HZ = 25.0  # per stream: live telemetry is display only, it must not load a busy machine
TIMESYNC_LIMIT_S = 0.010
MAV_CMD_SET_MESSAGE_INTERVAL = 511
HEARTBEAT_WAIT_S = 60.0


@dataclass(frozen=True)
class FlyOptions:
    """How :func:`fly_plan` flies (see the module docstring).

    ``clock_rate``: vehicle seconds per GCS second (the vehicles' speedup; 1 for real
    vehicles).  ``true_clock``: the vehicles' clock if known (``run``: the shared simulated
    clock), to report TIMESYNC's error.  ``drop_fraction``/``seed``, ``cut_at_s``/``cut_for_s``:
    fault injection into the setpoint stream (tests).  ``dynamics``: recorded in the flight.
    ``airframes``: {uav: planner.tracking.Airframe} to pre-compensate the reference for (None: per
    profile, :data:`planner.tracking.AIRFRAMES` ``arducopter-sitl`` for ArduPilot, none otherwise).
    ``end``: "land" or "hold" at the end (vehicles that boot on the ground).
    """

    control: str = "offboard"
    clock_rate: float = 1.0
    true_clock: object = None  # mavlink_bridge.timesync.ClockMap
    rate_hz: float = 20.0
    prestream_s: float = 1.5
    tail_s: float = 1.0
    drop_fraction: float = 0.0
    seed: int = 0
    cut_at_s: float | None = None
    cut_for_s: float = math.inf
    timesync_samples: int = 10
    start_margin_wall_s: float = 1.0
    frame: str = "local_ned"
    dynamics: str | None = None
    download_logs: bool = True
    require_logs: bool = False  # `run` (emulated vehicles, which always log): no log is a failed step, not a fallback
    telemetry_hz: float = 10.0
    force: bool = False  # send a plan the pre-flight gate refuses (planner.safety.check_plan_safe)
    airframes: dict | None = None
    end: str = "land"


def _setpoint_lead(profile: str, opts) -> float | None:
    """How far ahead each setpoint samples the reference: half a period (the streamer's default) only
    for a vehicle that holds a setpoint until the next (PX4); an ArduPilot GUIDED target, and the ideal
    point mass, move on with the setpoint's own velocity, so a lead would count twice."""
    return 0.0 if profile == "ardupilot" or opts.dynamics in ("ideal", "arducopter") else None


def fly_plan(plan, gs, targets, opts: FlyOptions, *, upload: bool, on_message=None, log=lambda s: None,
             check_alive=lambda: None):
    """Fly ``plan`` on the vehicles behind ``gs`` (links named by UAV; a payload on its own link as
    ``<uav>/payload``).  Returns (:class:`sim.verify.Flight`, info) -- info: per-vehicle transfers, the
    autopilot type each heartbeat claims, link statistics, what was flown around the mission.

    ``targets``: :class:`mavlink_bridge.uploader.VehicleTarget` per UAV.  ``upload``: upload
    mission and table first (``run``); otherwise only read back and compare (``fly``).
    ``check_alive()``: raises if a vehicle process died (``run``).  Raises :class:`RunError`.
    """
    from . import fly_guided as g
    from . import fly_logs as fl

    s = _Session(plan, gs, targets, opts, on_message, log, check_alive)
    s.wait_heartbeats()
    origins = s.wait_positions() if s.ground else {}  # an autopilot that just booted has no home for a while
    s.request_telemetry()
    checks, tables, transfers = s.upload_and_read_back(upload)
    ground = g.prepare(s, origins) if s.ground else None
    s.arm_airborne()
    refs, frames, approach = s.references(ground)  # before TIMESYNC: the compensation takes seconds
    clocks, timesync, sync_checks = s.timesync()
    checks += sync_checks
    t0_ref, t0 = s.pick_t0(clocks, approach)
    streams, complete = {}, {}
    s.schedule_beams(t0, tables)  # the payloads switch beams on their slot clocks in either control mode
    if opts.control == "offboard":
        streams = s.stream(refs, frames, t0, clocks, approach)
    elif ground is not None:  # ArduCopter in AUTO: the legs streamed, the mission flown by its own navigator
        complete, streams = g.fly_mission_auto(s, refs, frames, t0, t0_ref, clocks, approach, ground)
    else:
        complete = s.fly_mission(t0, t0_ref, clocks)
    if ground is not None:
        g.finish(s, ground)
    logs, raw_logs = fl.download_logs(s, t0) if opts.download_logs else ({}, {})
    tracks, telemetry, logs, source = fl.tracks(s, logs, t0, t0_ref)
    checks += fl.truth_checks(logs, t0_ref, plan.scenario.t_s)
    from .verify_types import Flight

    info = {"transfers": transfers, "autopilot": dict(s.autopilot), "log_bytes": raw_logs,
            "links": {name: dict(link.stats) for name, link in gs.links.items()}}
    if ground is not None:
        info["ground"] = {**ground.to_dict(), "approach": approach.to_dict() if approach is not None else None}
    dynamics = opts.dynamics or ("ArduCopter" if set(s.autopilot.values()) == {"ardupilot"} else None)
    return Flight(opts.control, dynamics, t0_ref, tracks, source, tables, complete=complete, telemetry=telemetry,
                  logs=logs, streams=streams, timesync=timesync, offboard_mode=_offboard_log_code(),
                  checks=tuple(checks)), info




class _Session:
    """One flight's GCS state: the plan, the links, what each vehicle said (see :func:`fly_plan`)."""

    def __init__(self, plan, gs, targets, opts, on_message, log, check_alive):
        from mavlink_bridge.geodesy import Origin

        from .telemetry import TrackRecorder

        self.plan, self.sc, self.gs, self.opts = plan, plan.scenario, gs, opts
        self.targets = {t.name: t for t in targets}
        self.uavs = tuple(self.targets)
        self.origin = Origin.from_scenario(self.sc)
        self.recs = {u: TrackRecorder(self.origin, self.targets[u].sysid) for u in self.uavs}
        self.autopilot: dict[str, str] = {}
        self.boot_seen: dict[str, tuple] = {}  # uav -> (GCS receive time, time_boot_ms s) of the last position
        self.position: dict[str, object] = {}  # uav -> latest GLOBAL_POSITION_INT
        self._on_message, self.log, self._check_alive = on_message, log, check_alive

    # --- plumbing ---------------------------------------------------------------------------------
    def feed(self, name, msg):
        u = name.split("/")[0]
        if u in self.recs:
            self.recs[u].feed(msg)
            if msg.get_srcSystem() == self.targets[u].sysid and msg.get_srcComponent() == self.targets[u].compid:
                kind = msg.get_type()
                if kind == "HEARTBEAT":
                    self.autopilot.setdefault(u, _autopilot_name(msg))
                elif kind == "GLOBAL_POSITION_INT":
                    self.boot_seen[u] = (time.monotonic(), msg.time_boot_ms / 1000.0)
                    self.position[u] = msg
        if self._on_message is not None:
            self._on_message(name, msg)

    def check_alive(self):
        self._check_alive()

    def tgt(self, u):
        return (self.targets[u].sysid, self.targets[u].compid)

    def ptgt(self, u):
        return (self.targets[u].sysid, self.targets[u].payload_compid)

    def plink(self, u):
        from mavlink_bridge.uploader import PAYLOAD_SUFFIX

        return u + PAYLOAD_SUFFIX if self.targets[u].payload_connection else u

    def profile(self, u):
        return self.targets[u].profile

    @property
    def ground(self) -> tuple:
        return tuple(u for u in self.uavs if self.profile(u).boots_on_ground)

    def run_jobs(self, jobs, what, *, attempts=3, deadline_s=60.0):
        res = self.gs.run(jobs, on_message=self.feed, attempts=attempts, deadline_s=deadline_s)
        self.check_alive()
        for name in jobs:
            r = res[name]
            u = name.split("/")[0]
            who = self.targets[u].payload_label if "/" in name else self.targets[u].label
            if len(r) != len(jobs[name]) or not r[-1].outcome.ok:
                raise RunError(f"{who}: {what}: " + (r[-1].outcome.message() if r else "nothing ran"))
        return res

    # --- 1. heartbeats -----------------------------------------------------------------------------
    def wait_heartbeats(self) -> None:
        """Every vehicle's heartbeat within HEARTBEAT_WAIT_S (a vehicle process needs a few seconds to start);
        each target then carries the profile its autopilot field names (and that autopilot's seq-0 rule)."""
        end = time.monotonic() + HEARTBEAT_WAIT_S
        self.gs.pump(HEARTBEAT_WAIT_S, self.feed, until=lambda: len(self.autopilot) == len(self.uavs) or time.monotonic() > end)
        self.check_alive()
        silent = [self.targets[u].label for u in self.uavs if u not in self.autopilot]
        if silent:
            why = "; ".join(filter(None, (self.gs.links[u].diagnosis() for u in self.uavs if u not in self.autopilot)))
            raise RunError(f"no heartbeat from {', '.join(silent)} within {HEARTBEAT_WAIT_S:g} s" + (f" ({why})" if why else ""))
        for u in self.uavs:
            t = self.targets[u]
            prof = _profile(self.autopilot[u])
            self.targets[u] = dataclasses.replace(t, autopilot=prof.name, home_at_seq0=prof.home_at_seq0_for(t.home_at_seq0))

    def request_telemetry(self) -> None:
        """GLOBAL_POSITION_INT at a rate whose interval divides dt; LOCAL_POSITION_NED off halves the traffic
        (best effort: a vehicle that refuses keeps its own rates; the log, not telemetry, is verified)."""
        from mavlink_bridge.command import CommandClient

        hz = telemetry_rate(self.sc.dt_s, self.opts.telemetry_hz, self.opts.clock_rate)
        self.gs.run({u: [lambda u=u: CommandClient(MAV_CMD_SET_MESSAGE_INTERVAL, (33, 1e6 / hz), self.tgt(u),
                                                   name="SET_MESSAGE_INTERVAL"),
                         lambda u=u: CommandClient(MAV_CMD_SET_MESSAGE_INTERVAL, (32, -1), self.tgt(u),
                                                   name="SET_MESSAGE_INTERVAL")]
                     for u in self.uavs}, on_message=self.feed, deadline_s=20.0)
        self.check_alive()

    # --- 2. upload and read back -------------------------------------------------------------------
    def upload_and_read_back(self, upload: bool):
        from mavlink_bridge.uploader import upload_plan

        from .verify_types import Check

        t_up = time.monotonic()
        report = upload_plan(self.plan, self.targets.values(), gs=self.gs, upload=upload, verify=True,
                             on_message=self.feed, raise_on_error=False, deadline_s=120.0, force=self.opts.force,
                             detect_autopilot=False)
        for p in report.forced:
            self.log(f"[fly] warning: flying despite (--force): {p.line()}")
        self.check_alive()
        bad = [e for v in report.vehicles for e in v.errors]
        if bad:  # a vehicle that does not hold this very plan is never flown
            raise RunError("; ".join(bad) + ("" if upload else " (upload the plan first: a2g-isac upload)"))
        checks = []
        for v in report.vehicles:
            u = v.target.name
            checks.append(Check(f"mission_readback_{u}", 0.0, 0.0, "<=", "diffs",
                                f"{v.mission_items} items downloaded and compared as {v.target.autopilot} stores them"))
            checks.append(Check(f"table_readback_{u}", 0.0, 0.0, "<=", "",
                                f"{len(v.downloaded_table.entries)} entries from the payload component, CRC32 "
                                f"{v.downloaded_table.crc32:08x} (plan {v.table_crc32:08x})"))
        tables = {v.target.name: v.downloaded_table for v in report.vehicles}
        transfers = {v.target.name: [{"operation": j.outcome.operation, "attempts": j.attempts,
                                      "elapsed_s": round(j.elapsed_s, 4)} for j in v.jobs] for v in report.vehicles}
        self.log(f"[fly] {'uploaded, ' if upload else ''}read back and compared missions and tables in "
                 f"{time.monotonic() - t_up:.2f} s")
        return checks, tables, transfers

    # --- 3. vehicles that boot on the ground ---------------------------------------------------------
    def wait_positions(self) -> dict:
        """{uav: Origin} of the local frames of the vehicles that boot on the ground, once their estimators have a
        position (GPS_GLOBAL_ORIGIN; ArduCopter SITL: ~20 s after boot, longer on a busy machine) -- before the
        upload, whose gate reads their homes."""
        from . import fly_guided as g

        self.log("[fly] waiting for " + ", ".join(self.targets[u].label for u in self.ground) + " to have a position")
        return g.local_origins(self, self.ground)

    def arm_airborne(self) -> None:
        """Arm the vehicles that start in the air (our emulated ones hover at the start point); the others armed
        for their take-off."""
        from mavlink_bridge.command import arm_op

        airborne = [u for u in self.uavs if not self.profile(u).boots_on_ground]
        if airborne:
            self.run_jobs({u: [lambda u=u: arm_op(self.tgt(u))] for u in airborne}, "arm")

    def _airframes(self, uavs) -> dict:
        from planner.tracking import AIRFRAMES

        given = self.opts.airframes or {}
        return {u: given.get(u) or AIRFRAMES["arducopter-sitl" if self.profile(u).name == "ardupilot" else "ideal"]
                for u in uavs}

    def _position_enu(self, u, wait_s: float = 10.0):
        """Where ``u`` is now (its latest GLOBAL_POSITION_INT), mission ENU (z above the mission's origin)."""
        from mavlink_bridge.geodesy import geodetic2enu

        t_ask = time.monotonic()
        self.gs.pump(wait_s, self.feed, until=lambda: u in self.position and self.boot_seen[u][0] > t_ask)
        if u not in self.position:
            raise RunError(f"{self.targets[u].label}: no GLOBAL_POSITION_INT within {wait_s:g} s")
        m = self.position[u]
        e, n, up = geodetic2enu(m.lat / 1e7, m.lon / 1e7, m.alt / 1000.0, self.origin)
        return (float(e), float(n), float(up))

    # --- 4. clocks and t0 ----------------------------------------------------------------------------
    def timesync(self):
        from mavlink_bridge.timesync import TimesyncOp

        from .verify_types import Check

        ops = {}

        def factory(u):
            def make():
                ops[u] = TimesyncOp(self.tgt(u), samples=self.opts.timesync_samples, rate=self.opts.clock_rate)
                return ops[u]
            return make
        self.run_jobs({u: [factory(u)] for u in self.uavs}, "TIMESYNC")
        hz = telemetry_rate(self.sc.dt_s, self.opts.telemetry_hz, self.opts.clock_rate)
        clocks, timesync, checks = {}, {}, []
        for u in self.uavs:
            res = ops[u].result
            clocks[u] = res.clock
            d = res.to_dict()
            if self.opts.true_clock is not None:
                d["error_s"] = res.offset_s - self.opts.true_clock.offset_s
                value, how = abs(d["error_s"]), "measured offset - true offset (shared simulated clock)"
            else:
                value, how = res.uncertainty_s, "rtt / 2 (bound on the offset's error)"
            if u in self.boot_seen:  # the TIMESYNC clock must be the clock of time_boot_ms (setpoints, the log)
                t_rx, boot_s = self.boot_seen[u]
                d["time_boot_disagreement_s"] = res.clock.vehicle_s(t_rx) - boot_s
                if abs(d["time_boot_disagreement_s"]) > 0.5 * self.opts.clock_rate + 2.0 / hz:
                    raise RunError(f"{self.targets[u].label}: TIMESYNC says vehicle time {res.clock.vehicle_s(t_rx):.3f} s "
                                   f"when its telemetry said time_boot_ms = {boot_s:.3f} s: its TIMESYNC replies are not "
                                   "on its boot clock, so no setpoint or start time could be placed")
            timesync[u] = d
            checks.append(Check(f"timesync_{u}", value, TIMESYNC_LIMIT_S, "<=", "s",
                                f"{how}; offset {res.offset_s:.6f} s, rtt {1e3 * res.rtt_s:.3f} ms"))
            self.log(f"[fly] {u}: TIMESYNC offset {res.offset_s:+.6f} s, rtt {1e3 * res.rtt_s:.3f} ms"
                     + (f", error {1e3 * d['error_s']:+.3f} ms" if "error_s" in d else ""))
        return clocks, timesync, checks

    def references(self, ground):
        """{uav: what is streamed} (the plan's reference, compensated where an airframe model applies, inside
        the legs around the mission for vehicles that boot on the ground), {uav: frame map}, the approach."""
        from . import fly_guided as g

        refs, frames = {}, {}
        for u in self.uavs:
            refs[u] = (ground.compensated.get(u) if ground is not None else None) or self._compensated_airborne(u)
            frames[u] = None if ground is None or u not in ground.origins else g.frame_map(self.origin, ground.origins[u])
        approach = None
        if ground is not None:
            from planner.transit import TRANSIT_LIMITS

            lim = (min(TRANSIT_LIMITS[0], self.sc.v_max_mps), min(TRANSIT_LIMITS[1], self.sc.a_max_mps2 or TRANSIT_LIMITS[1]),
                   min(TRANSIT_LIMITS[2], self.sc.j_max_mps3 or TRANSIT_LIMITS[2]))
            landing = {u: g.landing_spot(self, u, ground) for u in self.uavs}
            approach = g.approach(self.plan, refs, ground.hover, landing, limits=lim)
            refs = approach.timelines
            self.log(f"[fly] legs around the mission: from t0 {approach.start_s:+.1f} s to t0 + {approach.end_s:.1f} s, "
                     f"{approach.order}, closest approach {approach.min_separation_m:.1f} m")
        return refs, frames, approach

    def _compensated_airborne(self, u):
        """The plan's reference of a vehicle that starts in the air, compensated for an airframe given in the options
        (our emulator's ArduPilot profile, `run --dynamics arducopter`), else as planned."""
        af = (self.opts.airframes or {}).get(u)
        ref = self.plan.reference(u)
        if af is None or af.name == "ideal":
            return ref
        from planner.tracking import compensate

        comp = compensate(ref, af)
        self.log(f"[fly] {u}: reference pre-compensated for airframe {af.name}: the model's largest error "
                 f"{comp.uncompensated_error_m:.2f} -> {comp.predicted_error_m:.2f} m")
        return comp

    def pick_t0(self, clocks, approach):
        ref_u = self.uavs[0]
        before = 0.0 if approach is None else -approach.start_s
        lead_s = (self.opts.prestream_s + 1.0 if self.opts.control == "offboard" else 2.0) + before  # vehicle seconds
        t_gcs = time.monotonic() + self.opts.start_margin_wall_s + lead_s / self.opts.clock_rate
        t0_ref = float(math.ceil(clocks[ref_u].vehicle_s(t_gcs) * 10.0) / 10.0)
        t0 = {u: clocks[u].vehicle_s(clocks[ref_u].gcs_s(t0_ref)) for u in self.uavs}
        self.log(f"[fly] t0 = {t0_ref:.3f} s on {ref_u}'s clock ({self.opts.control} control, {self.opts.clock_rate:g}x)")
        return t0_ref, t0

    # --- 5. fly ----------------------------------------------------------------------------------------
    def schedule_beams(self, t0, tables) -> None:
        """Start each payload component's slot clock at t0 on its autopilot's clock (A2G_BEAM_SCHEDULE, acknowledged
        by an A2G_BEAM_STATUS): on its own link or on the autopilot's (our emulator plays both components)."""
        from mavlink_bridge.payload_client import ScheduleOp

        self.run_jobs({self.plink(u): [lambda u=u: ScheduleOp(self.ptgt(u), tables[u].plan_id, t0[u], self.sc.dt_s,
                                                              self.sc.n_slots)] for u in self.uavs},
                      "scheduling the beam table's slots at t0")

    def stream(self, refs, frames, t0, clocks, approach, *, duration_s: float | None = None,
               tail_s: float | None = None) -> dict:
        from mavlink_bridge.offboard import OffboardStreamer

        ops = {}
        end_s = duration_s if duration_s is not None else (self.sc.t_s if approach is None else approach.end_s)
        tail = self.opts.tail_s if tail_s is None else tail_s

        def factory(u):
            def make():
                ops[u] = OffboardStreamer(
                    refs[u], self.tgt(u), t0[u], clocks[u], duration_s=end_s, rate_hz=self.opts.rate_hz,
                    prestream_s=self.opts.prestream_s, tail_s=tail, autopilot=self.autopilot[u],
                    frame=self.opts.frame, origin=self.origin, drop_fraction=self.opts.drop_fraction,
                    seed=self.opts.seed + self.targets[u].sysid, cut_at_s=self.opts.cut_at_s, cut_for_s=self.opts.cut_for_s,
                    lead_s=_setpoint_lead(self.autopilot[u], self.opts), to_local=frames.get(u),
                    resync_s=0.2 if self.profile(u).boots_on_ground else None)
                return ops[u]
            return make
        first = min((getattr(r, "start_s", 0.0) for r in refs.values()), default=0.0)
        lead_s = self.opts.prestream_s + 1.0 - min(first, 0.0 if approach is None else approach.start_s)
        budget = self.opts.start_margin_wall_s + (lead_s + end_s + tail) / self.opts.clock_rate + 30.0
        with _no_gc_pauses():
            res = self.gs.run({u: [factory(u)] for u in self.uavs}, on_message=self.feed, attempts=1, deadline_s=budget)
        self.check_alive()
        streams = {}
        for u in self.uavs:
            streams[u] = ops[u].report.to_dict()
            r = res[u][-1].outcome if res[u] else None
            if r is None or not r.ok:
                raise RunError(f"{self.targets[u].label}: {r.message() if r else 'offboard stream did not run'}")
            st = ops[u].report
            self.log(f"[fly] {u}: {st.sent} setpoints ({st.dropped} dropped, {st.cut} cut), max gap "
                     f"{1e3 * st.max_gap_s:.0f} ms" + (", LEFT OFFBOARD (failsafe)" if st.failsafe else "")
                     + (f"; clock kept by {st.clock_resyncs} TIMESYNCs (rate {st.clock_rate:.4f}, largest correction "
                        f"{1e3 * st.clock_max_step_s:.1f} ms)" if st.clock_resyncs else ""))
        return streams

    def fly_mission(self, t0, t0_ref, clocks) -> dict:
        from mavlink_bridge.command import ParamSetOp, mission_start_op

        ref_u = self.uavs[0]
        self.run_jobs({u: [lambda u=u: ParamSetOp("SIM_START_T", t0[u], self.tgt(u)),
                           lambda u=u: mission_start_op(self.tgt(u))] for u in self.uavs}, "mission start")
        now_ref = clocks[ref_u].vehicle_s(time.monotonic())
        if now_ref >= t0_ref:
            raise RunError(f"MISSION_START acknowledged after t0 = {t0_ref:g} s (vehicle clock); lower --speedup")
        t_end = {u: t0[u] + self.sc.t_s + self.sc.dt_s for u in self.uavs}

        def finished():
            return all(self.recs[u].complete and self.recs[u].last_time_s >= t_end[u] for u in self.uavs)
        self.gs.pump((t0_ref + self.sc.t_s - now_ref) / self.opts.clock_rate + 30.0, self.feed, until=finished)
        self.check_alive()
        if not finished():
            self.log("[fly] warning: not every vehicle reported the mission complete in time")
        self.gs.pump(2.0 / max(self.opts.clock_rate, 1.0), self.feed)  # let the log cover t0 + T + dt
        return {u: self.recs[u].complete for u in self.uavs}

    # --- 7. logs -------------------------------------------------------------------------------------




def _profile(name: str):
    from mavlink_bridge.autopilots import profile_for

    return profile_for(name)


def _autopilot_name(msg) -> str:
    return {3: "ardupilot", 12: "px4"}.get(int(msg.autopilot), "generic")


def _aligned_rate(dt_s: float, hz: float) -> float:
    k = max(1, round(dt_s * hz))
    return k / dt_s


def telemetry_rate(dt_s: float, hz: float, clock_rate: float) -> float:
    """Live position telemetry rate [Hz of vehicle time]: near ``hz``, at most TELEMETRY_WALL_HZ of wall time,
    and a whole number of samples per slot (so samples fall on slot times)."""
    return _aligned_rate(dt_s, min(hz, TELEMETRY_WALL_HZ / clock_rate))




def _offboard_log_code():
    """The onboard log's mode code of the offboard mode."""
    from .modes import LOG_MODE_CODES, OFFBOARD

    return int(LOG_MODE_CODES[OFFBOARD])


@contextlib.contextmanager
def _no_gc_pauses():
    """No cyclic garbage collection while setpoints stream: a full collection of the GCS's heap took up to
    0.2 s (measured on ArduCopter SITL flights), a gap that an autopilot bridges by extrapolating its last
    setpoint -- at --speedup 4 that was 0.9 s of vehicle time and slots 2.5 m off.  What is allocated meanwhile is
    freed by reference counting; the cycles wait for the collection afterwards."""
    gc.collect()
    gc.freeze()
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()
        gc.unfreeze()
