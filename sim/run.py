"""`a2g-isac run`: plan -> two emulated vehicles -> upload and verify -> fly -> check -> report.

Steps (docs/sim.md, "run"):

1. plan the mission with the scheme (planner), write ``plan-<scheme>.json`` and the plan plots;
2. open one GCS socket per UAV on a free loopback port (``udpin:127.0.0.1:0``) and start one
   vehicle process per UAV sending to it (``udpout``), all on one shared simulated clock
   (same ``--clock-epoch``), airborne at the plan's start point, home = the scenario origin;
3. per vehicle, concurrently (:class:`mavlink_bridge.link.GroundStation`): set parameters
   (speed limit, acceleration limit, telemetry rate aligned to dt), upload the mission and
   the beamformer table, download both back and compare (items within degE7 rounding,
   table by CRC32 and entries), arm;
4. choose t0 on the shared clock a little ahead, set SIM_START_T = t0 on both, send
   MISSION_START to both: both leave their start point at exactly t0;
5. record telemetry until both report the mission COMPLETE and t0 + T has passed;
6. :func:`sim.verify.verify` the flight; fly the same vehicles in lockstep with an
   acceleration limit to report what it costs; write ``report.json``, ``gcs.tlog`` (every
   frame the GCS sent or received), ``flown-tracks.png``, ``flown-rates.png``; print the table.

Vehicle processes are stopped on every path out (:class:`sim.procs.VehicleProcesses`).
"""

from __future__ import annotations

import json
import math
import shutil
import socket
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from planner.errors import A2GError

from .procs import RunError  # a step of `run` failed at run time: exit code 1

__all__ = ["run_mission", "fly_over_udp", "RunError"]


def _log(quiet):
    def log(line):
        if not quiet:
            print(line, file=sys.stderr, flush=True)
    return log


def run_mission(args) -> int:
    from planner.cli import atomic_write, check_out_dir, run_schemes, stderr_logger, write_outputs
    from planner.scenario import load_scenario
    from planner.schemes import SCHEMES

    log = _log(args.quiet)
    sc = load_scenario(args.mission)
    if args.scheme not in SCHEMES:
        raise A2GError(f"--scheme: got {args.scheme!r}; allowed: {', '.join(SCHEMES)}")
    if not args.speedup > 0:
        raise A2GError(f"--speedup: got {args.speedup}; allowed: > 0")
    for flag in ("accel_limit", "accel_cost"):
        v = getattr(args, flag)
        if v is not None and not (v >= 0 and math.isfinite(v)):
            raise A2GError(f"--{flag.replace('_', '-')}: got {v}; allowed: a finite number >= 0 (m/s^2)")
    out = Path(args.out or Path("out") / sc.name)
    check_out_dir(out)  # every argument is checked before anything is written
    key = None
    if args.signing_key:
        from mavlink_bridge.signing import load_key

        key = load_key(args.signing_key)
    (plan,) = run_schemes(sc, [args.scheme], stderr_logger(args.quiet))
    write_outputs([plan], out)
    log(f"[run] planned {plan.scheme}: ASR {plan.asr_bps_hz:.4f} bps/Hz; wrote {out}/plan-{plan.scheme}.json")

    accel = float(args.accel_limit or 0.0)
    flight = fly_over_udp(plan, out, speedup=args.speedup, accel_max_mps2=accel, signing_key_file=args.signing_key,
                          signing_key=key, log=log)
    from .verify import FlownBeams, verify

    beams = FlownBeams.from_tables(plan, flight["tables"]["alice"], flight["tables"].get("jack"))
    report = verify(plan, flight["tracks"]["alice"], flight["tracks"].get("jack"), flight["t0_s"], beams,
                    mission_complete=flight["complete"])
    report = report.with_checks(*flight["transfer_checks"])

    cost = None
    if args.accel_cost and args.accel_cost > 0:
        cost = acceleration_cost(plan, float(args.accel_cost), report)
    doc = {"format": "a2g-isac-run-report", "version": 1, "mission": str(args.mission), "scheme": plan.scheme,
           "speedup": args.speedup, "accel_limit_mps2": accel, "t0_s": flight["t0_s"],
           "verification": report.to_dict(), "transfers": flight["transfers"], "links": flight["links"],
           "vehicle_exit_codes": flight["exit_codes"], "acceleration_cost": cost}
    text = json.dumps(_clean(doc), indent=1, allow_nan=False, default=_jsonable) + "\n"
    atomic_write(out / "report.json", lambda t: t.write_text(text))
    from .plots import plot_flown_rates, plot_flown_tracks

    plot_flown_tracks(plan, report, flight["tracks"], out / "flown-tracks.png")
    plot_flown_rates(plan, report, out / "flown-rates.png", cost)
    print(report.table())
    if cost is not None:
        print(f"acceleration limit {cost['accel_mps2']:g} m/s^2 (lockstep model run): ASR {cost['flown_asr_bps_hz']:.4f} "
              f"bps/Hz ({100 * cost['asr_change_rel']:+.2f} %), max slot position error "
              f"{cost['max_slot_position_error_m']:.2f} m, end reached {cost['end_late_s']:+.2f} s late, "
              f"{cost['checks_failed']} checks fail")
    print(f"wrote report.json, plan-{plan.scheme}.json, gcs.tlog, flown-tracks.png, flown-rates.png to {out}/")
    return 0 if report.passed else 1


def _clean(x):
    """Non-finite floats -> None, recursively (JSON has no inf/NaN)."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x


def _jsonable(x):
    if isinstance(x, (np.floating,)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def acceleration_cost(plan, accel_mps2: float, ideal_report=None) -> dict:
    """What an acceleration limit costs: the same vehicles flown in lockstep with MPC_ACC_HOR_MAX = accel."""
    from .lockstep import fly_lockstep
    from .verify import FlownBeams, verify

    f = fly_lockstep(plan, accel_max_mps2=accel_mps2)
    beams = FlownBeams.from_tables(plan, f.tables["alice"], f.tables.get("jack"))
    rep = verify(plan, f.tracks["alice"], f.tracks.get("jack"), f.t0_s, beams, mission_complete=f.complete)
    sc = plan.scenario
    late = []
    for uav, end in (("alice", sc.alice_end_m), ("jack", sc.jack_end_m if plan.jack_m is not None else None)):
        if end is None:
            continue
        tr = f.tracks[uav]
        d = np.linalg.norm(tr.enu_m[:, :2] - end, axis=1)
        # first arrival at the end point in the second half of the mission (start and end may coincide)
        hit = np.flatnonzero((d <= max(sc.acceptance_radius_m, 0.05)) & (tr.t_s >= f.t0_s + 0.5 * sc.t_s))
        late.append(float(tr.t_s[hit[0]] - (f.t0_s + sc.t_s)) if hit.size else math.inf)
    pos_err = max(rep.check(f"slot_position_error_{u}").value for u in f.tracks)
    return {"accel_mps2": accel_mps2, "method": "lockstep model run of the same vehicle code",
            "planned_asr_bps_hz": rep.planned_asr_bps_hz, "flown_asr_bps_hz": rep.flown_asr_bps_hz,
            "asr_change_rel": (rep.flown_asr_bps_hz - rep.planned_asr_bps_hz) / max(abs(rep.planned_asr_bps_hz), 1e-12),
            "ideal_flown_asr_bps_hz": None if ideal_report is None else ideal_report.flown_asr_bps_hz,
            "max_slot_position_error_m": pos_err, "end_late_s": max(late),
            "checks_failed": len(rep.failed), "failed": [c.name for c in rep.failed],
            "flown_rates_bps_hz": rep.flown_rates_bps_hz.tolist()}


def fly_over_udp(plan, out_dir, *, speedup: float = 50.0, accel_max_mps2: float = 0.0, signing_key_file=None,
                 signing_key: bytes | None = None, log=lambda s: None, autopilot_start_margin_wall_s: float = 0.5,
                 telemetry_hz: float = 10.0) -> dict:
    """Steps 2-5 of the module docstring; returns tracks, tables read back, t0, completion, transfer checks."""
    from mavlink_bridge import beam_table, mission
    from mavlink_bridge.command import CommandClient, ParamSetOp, arm_op, mission_start_op
    from mavlink_bridge.geodesy import Origin
    from mavlink_bridge.items import compare_items
    from mavlink_bridge.link import GroundStation, VehicleLink
    from mavlink_bridge.mission_encoding import encode_mission, uav_names
    from mavlink_bridge.signing import Signing

    from .lockstep import aligned_rate_hz, vehicle_config_for
    from .procs import VehicleProcesses, vehicle_command
    from .telemetry import TrackRecorder
    from .verify import Check

    sc = plan.scenario
    out_dir = Path(out_dir)
    uavs = uav_names(plan)
    sysids = {"alice": sc.alice_sysid, "jack": sc.jack_sysid}
    origin = Origin.from_scenario(sc)
    hz = aligned_rate_hz(sc.dt_s, telemetry_hz)
    missions = {u: encode_mission(plan, u) for u in uavs}
    tables = {u: beam_table.table_from_plan(plan, u) for u in uavs}
    signing = Signing(signing_key, 0) if signing_key else None
    tlog_path = out_dir / "gcs.tlog"
    tlog_path.unlink(missing_ok=True)
    links = [VehicleLink(u, "udpin:127.0.0.1:0", sysids[u], 1, signing=signing.with_link_id(i) if signing else None)
             for i, u in enumerate(uavs)]
    for link in links:  # a burst of telemetry at high speedup must not overflow the socket (lost samples)
        try:
            link.transport.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        except (AttributeError, OSError):
            pass
    recs = {u: TrackRecorder(origin, sysids[u]) for u in uavs}
    epoch = time.monotonic()

    def sim_now():
        return (time.monotonic() - epoch) * speedup

    def feed(name, msg):
        recs[name].feed(msg)

    log_dir = tempfile.mkdtemp(prefix="a2g-vehicles-")
    gs = GroundStation(links, tlog=str(tlog_path))
    try:
        with VehicleProcesses(log_dir=log_dir) as procs:
            for link in links:
                u = link.name
                cfg = vehicle_config_for(plan, u)
                cmd = vehicle_command(sysids[u], f"udpout:127.0.0.1:{link.transport.local_port}", speedup=speedup,
                                      clock_epoch=epoch, home=(cfg.home_lat_deg, cfg.home_lon_deg, cfg.home_alt_m),
                                      start=cfg.start_enu_m, home_at_seq0=sc.home_at_seq0,
                                      params={"SIM_TLM_HZ": hz}, signing_key=signing_key_file)
                procs.start(u, cmd)
            log(f"[run] started vehicles {', '.join(f'{u} (sysid {sysids[u]})' for u in uavs)} at {speedup:g}x")
            deadline = time.monotonic() + 20.0
            gs.pump(20.0, feed, until=lambda: all(l.ready for l in links) or not procs.all_alive()
                    or time.monotonic() > deadline)
            procs.check_alive()
            silent = [l.label for l in links if not l.ready]
            if silent:
                raise RunError(f"no heartbeat from {', '.join(silent)} within 20 s (vehicle logs in {log_dir})")

            # -- step 3: parameters, upload, read back, arm --------------------------------------------
            def tgt(u):
                return (sysids[u], 1)
            params = {"MPC_XY_VEL_MAX": sc.v_max_mps * 1.01, "MPC_ACC_HOR_MAX": accel_max_mps2}
            jobs = {u: [*(lambda k=k, v=v, u=u: ParamSetOp(k, v, tgt(u)) for k, v in params.items()),
                        # the GCS verifies from GLOBAL_POSITION_INT; LOCAL_POSITION_NED off halves the traffic
                        lambda u=u: CommandClient(511, (32, -1), tgt(u), name="SET_MESSAGE_INTERVAL"),
                        lambda u=u: mission.upload_op(missions[u], tgt(u)),
                        lambda u=u: beam_table.upload_op(tables[u], tgt(u)),
                        lambda u=u: mission.download_op(tgt(u)),
                        lambda u=u: beam_table.download_op(tgt(u)),
                        lambda u=u: arm_op(tgt(u))] for u in uavs}
            t_up = time.monotonic()
            results = gs.run(jobs, on_message=feed, deadline_s=120.0)
            transfers, checks = {}, []
            read_back = {}
            for u in uavs:
                res = results[u]
                if len(res) != len(jobs[u]) or not res[-1].outcome.ok:
                    bad = res[-1].outcome if res else None
                    raise RunError(f"{u} (sysid {sysids[u]}): " + (bad.message() if bad else "nothing ran"))
                transfers[u] = [{"operation": r.outcome.operation, "attempts": r.attempts,
                                 "elapsed_s": round(r.elapsed_s, 4)} for r in res]
                n_par = len(params) + 1
                dl_items, dl_table = res[n_par + 2].outcome, res[n_par + 3].outcome
                diffs = compare_items(missions[u], list(dl_items.items), skip_seq0=sc.home_at_seq0)
                checks.append(Check(f"mission_readback_{u}", float(len(diffs)), 0.0, "<=", "diffs",
                                    f"{len(missions[u])} items downloaded and compared" + (f": {diffs[:2]}" if diffs else "")))
                entries = tuple(dl_table.items)
                crc = beam_table.table_crc32(entries)
                same = entries == tables[u].entries
                checks.append(Check(f"table_readback_{u}", 0.0 if (crc == tables[u].crc32 and same) else 1.0, 0.0, "<=",
                                    "", f"{len(entries)} entries, CRC32 {crc:08x} (sent {tables[u].crc32:08x})"))
                read_back[u] = beam_table.BeamTable(entries, sc.n_slots, sc.dt_s)
            log(f"[run] uploaded, read back and armed both vehicles in {time.monotonic() - t_up:.2f} s")

            # -- step 4: one shared t0 -----------------------------------------------------------------
            t0 = float(math.ceil(sim_now() + max(2.0, autopilot_start_margin_wall_s * speedup)))
            start_jobs = {u: [lambda u=u: ParamSetOp("SIM_START_T", t0, tgt(u)),
                              lambda u=u: mission_start_op(tgt(u))] for u in uavs}
            res = gs.run(start_jobs, on_message=feed, deadline_s=30.0)
            for u in uavs:
                if len(res[u]) != 2 or not res[u][-1].outcome.ok:
                    raise RunError(f"{u} (sysid {sysids[u]}): " + res[u][-1].outcome.message())
            if sim_now() >= t0:
                raise RunError(f"MISSION_START acknowledged after t0 = {t0:g} s (simulated); lower --speedup")
            log(f"[run] both missions start at t0 = {t0:g} s (simulated; now {sim_now():.2f} s)")

            # -- step 5: fly ---------------------------------------------------------------------------
            t_end = t0 + sc.t_s + sc.dt_s
            wall_budget = (t_end - sim_now()) / speedup + 30.0

            def finished():
                return all(r.complete and r.last_time_s >= t_end for r in recs.values())
            gs.pump(wall_budget, feed, until=finished)
            procs.check_alive()
            if not finished():
                log("[run] warning: not every vehicle reported the mission complete in time")
            exit_codes = procs.stop()
    finally:
        gs.close()
    shutil.rmtree(log_dir, ignore_errors=True)  # kept only when a step failed (the error names it)
    link_stats = {l.name: dict(l.stats) for l in links}
    return {"tracks": {u: recs[u].track() for u in uavs}, "tables": read_back, "t0_s": t0,
            "complete": {u: recs[u].complete for u in uavs}, "transfer_checks": tuple(checks), "transfers": transfers,
            "links": link_stats, "exit_codes": exit_codes}
