"""The GCS path from a plan to a :class:`sim.verify.Flight`: :func:`fly_plan` and its :class:`FlyOptions`.

Used by both commands of :mod:`sim.run` (``run``: emulated vehicles, with upload; ``fly``:
any MAVLink endpoints, read back only).  It drives the bridge's uploader
(:func:`mavlink_bridge.uploader.upload_plan`) and command, TIMESYNC, offboard and log
operations over one :class:`mavlink_bridge.link.GroundStation`, and returns the frozen
flight for :func:`sim.verify.verify_flight`; failures raise :class:`sim.procs.RunError`.

:func:`fly_plan`, on one ground station, per vehicle concurrently (docs/sim.md, "run"):

1. wait for each vehicle's heartbeat (its autopilot type picks the mode numbers);
2. upload mission and beamformer table (``run``) and read both back and compare (both):
   the table is what the vehicles apply per slot, the mission is the mission-mode flight
   plan and, in offboard control, the fallback and the record;
3. arm; TIMESYNC each vehicle (offset and round trip reported; the alignment error --
   against the known shared clock in ``run``, rtt/2 otherwise -- must be < 10 ms);
4. pick a shared t0 on the vehicles' clocks far enough ahead for the pre-stream;
5. **offboard**: stream both references (:class:`mavlink_bridge.offboard.OffboardStreamer`,
   20 Hz of vehicle time: pre-stream, OFFBOARD, stream to t0 + T + 1 s, hold);
   **mission**: SIM_START_T = t0 and MISSION_START on both, wait until both report
   COMPLETE after t0 + T;
6. download each vehicle's onboard flight log (LOG_* protocol,
   :class:`mavlink_bridge.log_client.LogFetchOp`; a DataFlash ``.BIN``, ours or
   ArduPilot's) and read it relative to the mission's origin (:mod:`sim.flightlog`):
   verification uses the log (the true state where it has one); the live telemetry is
   progress display and an informational gap statistic.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

from .procs import RunError

__all__ = ["fly_plan", "FlyOptions", "telemetry_rate", "TIMESYNC_LIMIT_S", "TELEMETRY_WALL_HZ", "HEARTBEAT_WAIT_S"]

TELEMETRY_WALL_HZ = 25.0  # per stream: live telemetry is display only, it must not load a busy machine
TIMESYNC_LIMIT_S = 0.010
MAV_CMD_SET_MESSAGE_INTERVAL = 511
HEARTBEAT_WAIT_S = 60.0


def _quick():
    from mavlink_bridge.mission_protocol import Timeouts

    return Timeouts(0.5, 0.25, 3)
_AUTOPILOT_NAMES = {3: "ardupilot", 12: "px4"}  # MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4; else generic


@dataclass(frozen=True)
class FlyOptions:
    """How :func:`fly_plan` flies (see the module docstring).

    ``clock_rate``: vehicle seconds per GCS second (the vehicles' speedup; 1 for real
    vehicles).  ``true_clock``: the vehicles' clock if known (``run``: the shared simulated
    clock), to report TIMESYNC's error.  ``drop_fraction``/``seed``, ``cut_at_s``/``cut_for_s``:
    fault injection into the setpoint stream (tests).  ``dynamics``: recorded in the flight.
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


def _setpoint_lead(autopilot: str, opts) -> float | None:
    """How far ahead each setpoint samples the reference: half a period (the streamer's default) only
    for a vehicle that holds a setpoint until the next (PX4); an ArduPilot GUIDED target, and the ideal
    point mass, move on with the setpoint's own velocity, so a lead would count twice."""
    return 0.0 if autopilot == "ardupilot" or opts.dynamics == "ideal" else None


def _autopilot(msg) -> str:
    return _AUTOPILOT_NAMES.get(int(msg.autopilot), "generic")


def fly_plan(plan, gs, targets, opts: FlyOptions, *, upload: bool, on_message=None, log=lambda s: None,
             check_alive=lambda: None):
    """Fly ``plan`` on the vehicles behind ``gs`` (links named by UAV).

    Returns (:class:`sim.verify.Flight`, info) -- info: per-vehicle transfers, the
    autopilot type each heartbeat claims, link statistics.

    ``targets``: :class:`mavlink_bridge.uploader.VehicleTarget` per UAV.  ``upload``: upload
    mission and table first (``run``); otherwise only read back and compare (``fly``).
    ``check_alive()``: raises if a vehicle process died (``run``).  Raises :class:`RunError`.
    """
    from mavlink_bridge.command import CommandClient, ParamSetOp, arm_op, mission_start_op
    from mavlink_bridge.geodesy import Origin
    from mavlink_bridge.timesync import TimesyncOp
    from mavlink_bridge.uploader import upload_plan

    from .telemetry import TrackRecorder
    from .verify_types import Check, Flight

    sc = plan.scenario
    targets = {t.name: t for t in targets}
    uavs = tuple(targets)
    origin = Origin.from_scenario(sc)
    recs = {u: TrackRecorder(origin, targets[u].sysid) for u in uavs}
    autopilot: dict[str, str] = {}
    boot_seen: dict[str, tuple] = {}  # uav -> (GCS receive time, time_boot_ms s) of the last position sample

    def feed(name, msg):
        if name in recs:
            recs[name].feed(msg)
            if msg.get_srcSystem() == targets[name].sysid:
                kind = msg.get_type()
                if kind == "HEARTBEAT":
                    autopilot.setdefault(name, _autopilot(msg))
                elif kind == "GLOBAL_POSITION_INT":
                    boot_seen[name] = (time.monotonic(), msg.time_boot_ms / 1000.0)
        if on_message is not None:
            on_message(name, msg)

    def tgt(u):
        return (targets[u].sysid, targets[u].compid)

    def run_jobs(jobs, what, *, attempts=3, deadline_s=60.0):
        res = gs.run(jobs, on_message=feed, attempts=attempts, deadline_s=deadline_s)
        check_alive()
        for u in jobs:
            r = res[u]
            if len(r) != len(jobs[u]) or not r[-1].outcome.ok:
                raise RunError(f"{targets[u].label}: {what}: " + (r[-1].outcome.message() if r else "nothing ran"))
        return res

    # -- 1. heartbeats ----------------------------------------------------------------------------
    # a vehicle process needs a few seconds to start (imports) on a busy machine: wait up to 60 s
    end = time.monotonic() + HEARTBEAT_WAIT_S
    gs.pump(HEARTBEAT_WAIT_S, feed, until=lambda: len(autopilot) == len(uavs) or time.monotonic() > end)
    check_alive()
    silent = [targets[u].label for u in uavs if u not in autopilot]
    if silent:
        why = "; ".join(filter(None, (gs.links[u].diagnosis() for u in uavs if u not in autopilot)))
        raise RunError(f"no heartbeat from {', '.join(silent)} within {HEARTBEAT_WAIT_S:g} s" + (f" ({why})" if why else ""))

    # -- 2. upload (run) and read back (both) ----------------------------------------------------
    t_up = time.monotonic()
    hz = telemetry_rate(sc.dt_s, opts.telemetry_hz, opts.clock_rate)
    # GLOBAL_POSITION_INT at a rate whose interval divides dt; LOCAL_POSITION_NED off halves the traffic
    # (best effort: a vehicle that refuses keeps its own rates; the log, not telemetry, is verified)
    gs.run({u: [lambda u=u: CommandClient(MAV_CMD_SET_MESSAGE_INTERVAL, (33, 1e6 / hz), tgt(u),
                                          name="SET_MESSAGE_INTERVAL"),
                lambda u=u: CommandClient(MAV_CMD_SET_MESSAGE_INTERVAL, (32, -1), tgt(u), name="SET_MESSAGE_INTERVAL")]
            for u in uavs}, on_message=feed, deadline_s=20.0)
    check_alive()
    report = upload_plan(plan, targets.values(), gs=gs, upload=upload, verify=True, on_message=feed,
                         raise_on_error=False, deadline_s=120.0, force=opts.force)
    for p in report.forced:
        log(f"[fly] warning: flying despite (--force): {p.line()}")
    check_alive()
    checks = []
    bad = [e for v in report.vehicles for e in v.errors]
    if bad:  # a vehicle that does not hold this very plan is never flown
        hint = "" if upload else " (upload the plan first: a2g-isac upload)"
        raise RunError("; ".join(bad) + hint)
    for v in report.vehicles:
        u = v.target.name
        mis = [m for m in v.mismatches if "mission verify" in m]
        tab = [m for m in v.mismatches if "beam table verify" in m]
        checks.append(Check(f"mission_readback_{u}", float(len(mis)), 0.0, "<=", "diffs",
                            f"{v.mission_items} items downloaded and compared" + (f": {mis[0]}" if mis else "")))
        checks.append(Check(f"table_readback_{u}", float(len(tab)), 0.0, "<=", "",
                            f"{len(v.downloaded_table.entries)} entries, CRC32 {v.downloaded_table.crc32:08x} "
                            f"(plan {v.table_crc32:08x})"))
    tables = {v.target.name: v.downloaded_table for v in report.vehicles}
    transfers = {v.target.name: [{"operation": j.outcome.operation, "attempts": j.attempts,
                                  "elapsed_s": round(j.elapsed_s, 4)} for j in v.jobs] for v in report.vehicles}
    log(f"[fly] {'uploaded, ' if upload else ''}read back and compared missions and tables in "
        f"{time.monotonic() - t_up:.2f} s")

    # -- 3. arm, TIMESYNC -------------------------------------------------------------------------
    run_jobs({u: [lambda u=u: arm_op(tgt(u))] for u in uavs}, "arm")
    ts_ops = {}

    def ts_factory(u):
        def make():
            ts_ops[u] = TimesyncOp(tgt(u), samples=opts.timesync_samples, rate=opts.clock_rate)
            return ts_ops[u]
        return make
    run_jobs({u: [ts_factory(u)] for u in uavs}, "TIMESYNC")
    clocks, timesync = {}, {}
    for u in uavs:
        res = ts_ops[u].result
        clocks[u] = res.clock
        d = res.to_dict()
        if opts.true_clock is not None:
            d["error_s"] = res.offset_s - opts.true_clock.offset_s
            value, how = abs(d["error_s"]), "measured offset - true offset (shared simulated clock)"
        else:
            value, how = res.uncertainty_s, "rtt / 2 (bound on the offset's error)"
        # the TIMESYNC clock must be the clock of time_boot_ms (what setpoints and the log use)
        if u in boot_seen:
            t_rx, boot_s = boot_seen[u]
            d["time_boot_disagreement_s"] = res.clock.vehicle_s(t_rx) - boot_s
            slack = 0.5 * opts.clock_rate + 2.0 / hz
            if abs(d["time_boot_disagreement_s"]) > slack:
                raise RunError(f"{targets[u].label}: TIMESYNC says vehicle time {res.clock.vehicle_s(t_rx):.3f} s when "
                               f"its telemetry said time_boot_ms = {boot_s:.3f} s: its TIMESYNC replies are not on "
                               "its boot clock, so no setpoint or start time could be placed")
        timesync[u] = d
        checks.append(Check(f"timesync_{u}", value, TIMESYNC_LIMIT_S, "<=", "s",
                            f"{how}; offset {res.offset_s:.6f} s, rtt {1e3 * res.rtt_s:.3f} ms"))
        log(f"[fly] {u}: TIMESYNC offset {res.offset_s:+.6f} s, rtt {1e3 * res.rtt_s:.3f} ms"
            + (f", error {1e3 * d['error_s']:+.3f} ms" if "error_s" in d else ""))

    # -- 4. shared t0 -------------------------------------------------------------------------------
    ref_u = uavs[0]
    lead_s = opts.prestream_s + 1.0 if opts.control == "offboard" else 2.0  # vehicle seconds
    t_gcs = time.monotonic() + opts.start_margin_wall_s + lead_s / opts.clock_rate
    t0_ref = float(math.ceil(clocks[ref_u].vehicle_s(t_gcs) * 10.0) / 10.0)
    t0 = {u: clocks[u].vehicle_s(clocks[ref_u].gcs_s(t0_ref)) for u in uavs}
    t_end_ref = t0_ref + sc.t_s
    log(f"[fly] t0 = {t0_ref:.3f} s on {ref_u}'s clock ({opts.control} control, {opts.clock_rate:g}x)")

    # -- 5. fly -----------------------------------------------------------------------------------------
    streams = {}
    complete = {}
    # SIM_START_T (the emulator's scheduled start): the mission starts there, and the beam-table slot
    # clock starts there in both controls (slot n applied in ((n-1) dt, n dt] after t0)
    if opts.control == "offboard":
        res = gs.run({u: [lambda u=u: ParamSetOp("SIM_START_T", t0[u], tgt(u), timeouts=_quick())] for u in uavs},
                     on_message=feed, attempts=1, deadline_s=10.0)
        for u in uavs:
            if not (res[u] and res[u][-1].outcome.ok):
                log(f"[fly] {u}: SIM_START_T not set (not an emulated vehicle?): its beam slots start with OFFBOARD")
    if opts.control == "offboard":
        from mavlink_bridge.offboard import OffboardStreamer

        ops = {}

        def stream_factory(u):
            def make():
                ops[u] = OffboardStreamer(
                    plan.reference(u), tgt(u), t0[u], clocks[u], duration_s=sc.t_s, rate_hz=opts.rate_hz,
                    prestream_s=opts.prestream_s, tail_s=opts.tail_s, autopilot=autopilot[u], frame=opts.frame,
                    origin=origin, drop_fraction=opts.drop_fraction, seed=opts.seed + targets[u].sysid,
                    cut_at_s=opts.cut_at_s, cut_for_s=opts.cut_for_s, lead_s=_setpoint_lead(autopilot[u], opts))
                return ops[u]
            return make
        budget = opts.start_margin_wall_s + (lead_s + sc.t_s + opts.tail_s) / opts.clock_rate + 30.0
        res = gs.run({u: [stream_factory(u)] for u in uavs}, on_message=feed, attempts=1, deadline_s=budget)
        check_alive()
        for u in uavs:
            streams[u] = ops[u].report.to_dict()
            r = res[u][-1].outcome if res[u] else None
            if r is None or not r.ok:
                raise RunError(f"{targets[u].label}: {r.message() if r else 'offboard stream did not run'}")
            s = ops[u].report
            log(f"[fly] {u}: {s.sent} setpoints ({s.dropped} dropped, {s.cut} cut), max gap "
                f"{1e3 * s.max_gap_s:.0f} ms" + (", LEFT OFFBOARD (failsafe)" if s.failsafe else ""))
    else:
        run_jobs({u: [lambda u=u: ParamSetOp("SIM_START_T", t0[u], tgt(u)),
                      lambda u=u: mission_start_op(tgt(u))] for u in uavs}, "mission start")
        now_ref = clocks[ref_u].vehicle_s(time.monotonic())
        if now_ref >= t0_ref:
            raise RunError(f"MISSION_START acknowledged after t0 = {t0_ref:g} s (vehicle clock); lower --speedup")
        t_end = {u: t0[u] + sc.t_s + sc.dt_s for u in uavs}

        def finished():
            return all(recs[u].complete and recs[u].last_time_s >= t_end[u] for u in uavs)
        wall = (t_end_ref - now_ref) / opts.clock_rate + 30.0
        gs.pump(wall, feed, until=finished)
        check_alive()
        complete = {u: recs[u].complete for u in uavs}
        if not finished():
            log("[fly] warning: not every vehicle reported the mission complete in time")
        gs.pump(2.0 / max(opts.clock_rate, 1.0), feed)  # let the log cover t0 + T + dt

    # -- 6. onboard logs ----------------------------------------------------------------------------------
    logs, raw_logs = {}, {}
    if opts.download_logs:
        logs, raw_logs = _download_logs(gs, uavs, tgt, feed, log, check_alive, origin)
    shift = {u: t0_ref - t0[u] for u in uavs}  # onto the reference vehicle's clock
    telemetry = {u: _shift_track(recs[u].track(), shift[u]) for u in uavs}
    if logs and all(logs.get(u) is not None for u in uavs):
        logs = {u: dataclasses.replace(logs[u], t_s=logs[u].t_s + shift[u]) if shift[u] else logs[u] for u in uavs}
        tracks, source = {u: logs[u].track() for u in uavs}, "onboard log"
    else:
        if opts.require_logs:
            missing = [targets[u].label for u in uavs if logs.get(u) is None]
            raise RunError(f"downloading the onboard logs: none from {', '.join(missing)} (verification needs the "
                           "vehicles' own logs; the live telemetry may have gaps)")
        tracks, source = telemetry, "telemetry"
        if opts.download_logs:
            log("[fly] warning: no onboard logs; verifying from the live telemetry")
    return Flight(opts.control, opts.dynamics, t0_ref, tracks, source, tables, complete=complete, telemetry=telemetry,
                  logs=logs, streams=streams, timesync=timesync, offboard_mode=_offboard_log_code(),
                  checks=tuple(checks)), {"transfers": transfers, "autopilot": autopilot,
                                          "links": {u: dict(gs.links[u].stats) for u in uavs},
                                          "log_bytes": raw_logs}


def _aligned_rate(dt_s: float, hz: float) -> float:
    k = max(1, round(dt_s * hz))
    return k / dt_s


def telemetry_rate(dt_s: float, hz: float, clock_rate: float) -> float:
    """Live position telemetry rate [Hz of vehicle time]: near ``hz``, at most TELEMETRY_WALL_HZ of wall time,
    and a whole number of samples per slot (so samples fall on slot times)."""
    return _aligned_rate(dt_s, min(hz, TELEMETRY_WALL_HZ / clock_rate))


def _shift_track(track, shift_s: float):
    if not shift_s:
        return track
    from .verify_types import FlownTrack

    return FlownTrack(track.t_s + shift_s, track.enu_m, track.vel_mps)


def _offboard_log_code():
    """The onboard log's mode code of the offboard mode (sim.modes), or None if this build has none."""
    try:
        from . import modes
    except ImportError:  # pragma: no cover
        return None
    for name in ("LOG_MODE_CODES", "MODE_CODES", "BEHAVIOUR_CODES"):
        table = getattr(modes, name, None)
        if isinstance(table, dict):
            for k in ("offboard", "OFFBOARD"):
                if k in table:
                    return int(table[k])
    code = getattr(modes, "OFFBOARD_CODE", None)
    return None if code is None else int(code)


def _download_logs(gs, uavs, tgt, feed, log, check_alive, origin=None) -> dict:
    """Each vehicle's newest onboard log over the LOG_* protocol, read relative to ``origin`` (None where
    unavailable or unreadable: the error is logged)."""
    try:
        from mavlink_bridge.log_client import LogFetchOp

        from .flightlog import FlightLogError, read_flight_log
    except ImportError as e:  # the log service is not in this build
        log(f"[fly] onboard logs unavailable ({e})")
        return {}, {}
    t = time.monotonic()
    res = gs.run({u: [lambda u=u: LogFetchOp(tgt(u))] for u in uavs}, on_message=feed, deadline_s=120.0)
    check_alive()
    out, raw = {}, {}
    for u in uavs:
        o = res[u][-1].outcome if res[u] else None
        if o is None or not o.ok:
            log(f"[fly] {u}: onboard log download failed: {o.message() if o else 'nothing ran'}")
            out[u] = None
            continue
        raw[u] = o.data
        try:
            out[u] = read_flight_log(o.data, origin)
        except FlightLogError as e:
            log(f"[fly] {u}: {e}")
            out[u] = None
    got = [u for u in uavs if out.get(u) is not None]
    if got:
        size = sum(len(raw[u]) for u in got)
        log(f"[fly] downloaded {len(got)} onboard log(s), {size / 1024:.0f} KiB, in {time.monotonic() - t:.2f} s")
    return out, raw
