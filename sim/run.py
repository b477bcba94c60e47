"""`a2g-isac run` and `a2g-isac fly`: one GCS path from a plan to a verified flight.

``run`` = plan + start two emulated vehicles + :func:`fly_plan` (upload) + verify + report;
``fly`` = :func:`fly_plan` (no upload: the vehicles already hold the plan, which is read
back and compared) against any MAVLink endpoints + verify + report.  Both use the bridge's
uploader (:func:`mavlink_bridge.uploader.upload_plan`), its connection layer
(:class:`mavlink_bridge.link.GroundStation`) and return one :class:`sim.verify.Flight`.

The GCS path itself -- :func:`fly_plan` and its :class:`FlyOptions`, against any MAVLink
endpoints -- is :mod:`sim.fly` (re-exported here).  This module holds the two commands
(:func:`run_mission`, :func:`fly_mission`): argument checks, starting the emulated vehicles
(``_fly_emulated``), verification, the other control mode's cost (:func:`other_mode_cost`)
and the report (``_finish``: report.json, onboard logs, plots, the printed table).

Vehicle processes of ``run`` are stopped on every path out (:class:`sim.procs.VehicleProcesses`).
"""

from __future__ import annotations

import dataclasses
import inspect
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

from .fly import TIMESYNC_LIMIT_S, FlyOptions, _offboard_log_code, fly_plan, telemetry_rate
from .procs import RunError  # a step of `run` failed at run time: exit code 1

MAX_SPEEDUP = 1000.0  # as sim.cli_commands: the emulated vehicles' clock at most this many times real time

__all__ = ["run_mission", "fly_mission", "fly_plan", "FlyOptions", "RunError", "CONTROLS", "DYNAMICS",
           "DEFAULT_SPEEDUP", "other_mode_cost", "TIMESYNC_LIMIT_S"]

CONTROLS = ("offboard", "mission")
DYNAMICS = ("multirotor", "ideal", "arducopter")
# offboard: 1x real time -- the setpoint stream has 50 ms of wall time per period, so a 7-30 ms
# scheduling hiccup of a busy machine costs nothing.  Mission: the vehicle flies its stored
# mission on its own simulated clock and the log is recorded on that clock, so it can run fast.
DEFAULT_SPEEDUP = {"offboard": 1.0, "mission": 10.0}


def _log(quiet):
    def log(line):
        if not quiet:
            print(line, file=sys.stderr, flush=True)
    return log



# --- what the other control mode would cost ----------------------------------------------------------
def other_mode_cost(plan, control: str, dynamics: str, flown_report=None) -> dict:
    """The other control mode, flown by the lockstep model (``sim.lockstep.fly_lockstep``) with the same dynamics."""
    from . import lockstep
    from .verify import Flight, Tolerances, verify_flight

    other = "mission" if control == "offboard" else "offboard"
    params = inspect.signature(lockstep.fly_lockstep).parameters
    if "control" not in params or "dynamics" not in params:
        return {"control": other, "dynamics": dynamics, "available": False,
                "message": "sim.lockstep.fly_lockstep has no control=/dynamics= in this build: the other mode's "
                           "cost is not computed"}
    kw = {}
    if "params" in params:  # the same airframe as the UDP flight
        kw["params"] = {"MPC_XY_VEL_MAX": plan.scenario.v_max_mps * 1.01, **airframe_params(plan.scenario, dynamics)}
    f = lockstep.fly_lockstep(plan, control=other, dynamics=dynamics, **kw)
    flight = f if isinstance(f, Flight) else Flight(
        other, dynamics, f.t0_s, f.tracks, getattr(f, "source", "lockstep"), f.tables,
        complete=getattr(f, "complete", {}) or {}, logs=getattr(f, "logs", {}) or {},
        streams=getattr(f, "streams", {}) or {}, offboard_mode=_offboard_log_code())
    tol = Tolerances(position_m=0.5, asr_rel=0.005) if other == "offboard" else Tolerances()
    rep = verify_flight(plan, dataclasses.replace(flight, control=other, checks=()), tol)
    sc = plan.scenario
    pos_err = max(rep.check(f"slot_position_error_{u}").value for u in flight.tracks)
    terr = [v for v in rep.timing_errors_s.values()]
    t_err = max((float(np.nanmax(np.abs(x))) for x in terr if np.any(np.isfinite(x))), default=math.nan)
    return {"control": other, "dynamics": dynamics, "available": True,
            "method": "lockstep model run of the same vehicle code",
            "planned_asr_bps_hz": rep.planned_asr_bps_hz, "flown_asr_bps_hz": rep.flown_asr_bps_hz,
            "asr_change_rel": (rep.flown_asr_bps_hz - rep.planned_asr_bps_hz) / max(abs(rep.planned_asr_bps_hz), 1e-12),
            "this_mode_flown_asr_bps_hz": None if flown_report is None else flown_report.flown_asr_bps_hz,
            "max_slot_position_error_m": pos_err, "max_slot_timing_error_s": t_err, "dt_s": sc.dt_s,
            "passed": rep.passed, "checks_failed": len(rep.failed), "failed": [c.name for c in rep.failed],
            "flown_rates_bps_hz": rep.flown_rates_bps_hz.tolist()}


# --- run ----------------------------------------------------------------------------------------------
def _check_common(args) -> None:
    if args.control not in CONTROLS:
        raise A2GError(f"--control: got {args.control!r}; allowed: {', '.join(CONTROLS)}")
    drop = getattr(args, "drop_setpoints", 0.0) or 0.0
    if not 0.0 <= drop < 1.0:
        raise A2GError(f"--drop-setpoints: got {drop}; allowed: 0 <= F < 1")
    if (drop or getattr(args, "cut_stream", None)) and args.control != "offboard":
        raise A2GError("--drop-setpoints / --cut-stream: only with --control offboard")
    rate = getattr(args, "setpoint_rate", 20.0)
    if not (math.isfinite(rate) and 2.0 < rate <= 200.0):
        raise A2GError(f"--setpoint-rate: got {rate}; allowed: 2 < HZ <= 200 (PX4 wants > 2 Hz)")


def _parse_cut(text):
    if text is None:
        return None, math.inf
    at, sep, length = str(text).partition(":")
    try:
        at_s, for_s = float(at), (float(length) if sep else math.inf)
    except ValueError:
        at_s = for_s = math.nan
    if not (math.isfinite(at_s) and at_s >= 0 and for_s > 0):
        raise A2GError(f"--cut-stream: got {text!r}; allowed: AT[:FOR] seconds after t0 (AT >= 0, FOR > 0)")
    return at_s, for_s


def run_mission(args) -> int:
    from planner.outputs import atomic_write, check_out_dir, run_schemes, stderr_logger, write_outputs
    from planner.scenario import load_scenario
    from planner.schemes import SCHEMES

    log = _log(args.quiet)
    sc = load_scenario(args.mission)
    if args.scheme not in SCHEMES:
        raise A2GError(f"--scheme: got {args.scheme!r}; allowed: {', '.join(SCHEMES)}")
    _check_common(args)
    if args.dynamics not in DYNAMICS:
        raise A2GError(f"--dynamics: got {args.dynamics!r}; allowed: {', '.join(DYNAMICS)}")
    speedup = DEFAULT_SPEEDUP[args.control] if args.speedup is None else args.speedup
    if not 0 < speedup <= MAX_SPEEDUP:
        raise A2GError(f"--speedup: got {args.speedup}; allowed: > 0 and <= {MAX_SPEEDUP:g}")
    v = args.accel_limit
    if v is not None and not (v >= 0 and math.isfinite(v)):
        raise A2GError(f"--accel-limit: got {v}; allowed: a finite number >= 0 (m/s^2)")
    cut_at, cut_for = _parse_cut(getattr(args, "cut_stream", None))
    dyn_param = _dynamics_param(args.dynamics)
    if getattr(args, "autopilot", "emulator") == "ardupilot":
        from .sitl import find_sitl

        find_sitl(args.sitl)  # a missing binary is a user error, before anything is planned or written
    from planner.outputs import safe_basename

    out = Path(args.out or Path("out") / safe_basename(sc.name, "mission"))  # a name like ../../x stays in out/
    check_out_dir(out)  # every argument is checked before anything is written
    key = None
    if args.signing_key:
        from mavlink_bridge.signing import load_key

        key = load_key(args.signing_key)
    t_wall = time.monotonic()
    (plan,) = run_schemes(sc, [args.scheme], stderr_logger(args.quiet))
    from planner.safety import check_plan_safe

    force = bool(getattr(args, "force", False))
    # before any vehicle starts (upload_plan checks again, with homes) and before anything is written:
    # a refused plan (exit 2) leaves nothing in OUT/
    for p in check_plan_safe(plan, force=force):
        log(f"[run] warning: flying despite (--force): {p.line()}")
    write_outputs([plan], out)
    log(f"[run] planned {plan.scheme}: ASR {plan.asr_bps_hz:.4f} bps/Hz; wrote {out}/plan-{plan.scheme}.json")

    opts = FlyOptions(control=args.control, clock_rate=speedup, dynamics=args.dynamics, rate_hz=args.setpoint_rate,
                      require_logs=True, force=force, airframes=_airframes(args, plan),
                      drop_fraction=float(getattr(args, "drop_setpoints", 0.0) or 0.0), cut_at_s=cut_at,
                      cut_for_s=cut_for)
    if getattr(args, "autopilot", "emulator") == "ardupilot":
        opts = dataclasses.replace(opts, require_logs=True, end=getattr(args, "end", "land"),
                                   airframes=_airframes(args, plan))
        flight, info = _fly_sitl(plan, out, opts, sitl_path=args.sitl, speedup=speedup, log=log)
    else:
        flight, info = _fly_emulated(plan, out, opts, speedup=speedup, vehicle_params=dyn_param,
                                     accel_max_mps2=args.accel_limit, signing_key_file=args.signing_key, signing_key=key,
                                     log=log)
    from .verify import verify_flight

    report = verify_flight(plan, flight, _tolerances(flight, info))
    cost = None
    if getattr(args, "other_mode_cost", True) and getattr(args, "autopilot", "emulator") != "ardupilot":
        log(f"[run] lockstep model run of {'mission' if args.control == 'offboard' else 'offboard'} control ...")
        cost = other_mode_cost(plan, args.control, args.dynamics, report)
    meta = {"mission": str(args.mission), "speedup": speedup, "accel_limit_mps2": args.accel_limit,
            "vehicle_exit_codes": info.pop("exit_codes"), "wall_time_s": None}
    meta["wall_time_s"] = round(time.monotonic() - t_wall, 3)
    return _finish(plan, flight, report, cost, out, meta, info, atomic_write)


def _dynamics_param(dynamics: str) -> dict:
    """SIM_DYNAMICS for the vehicle's --param (0 ideal, 1 multirotor), if this build's vehicle has it."""
    from .params import PARAMS

    if any(d.name == "SIM_DYNAMICS" for d in PARAMS):
        return {"SIM_DYNAMICS": {"ideal": 0, "multirotor": 1, "arducopter": 2}[dynamics]}
    if dynamics != "ideal":
        raise A2GError(f"--dynamics {dynamics}: this build's emulated vehicle has no SIM_DYNAMICS parameter "
                       "(only the ideal point mass); use --dynamics ideal")
    return {}


# the airframe is tuned for the plan: its offboard controller needs headroom above the reference's
# own acceleration and jerk to correct errors (PX4 defaults 5 m/s^2 and 8 m/s^3 otherwise)
AIRFRAME_MARGIN = {"MPC_ACC_HOR_MAX": (2.0, 5.0), "MPC_JERK_MAX": (4.0, 8.0)}


def airframe_params(sc, dynamics: str | None) -> dict:
    """Multirotor limits for a plan with ``uav.a_max_mps2`` / ``j_max_mps3``: the mission navigator at the plan's
    limits, the offboard controller at max(PX4 default, margin x plan limit)."""
    if dynamics != "multirotor":
        return {}
    out = {}
    # the mission navigator flies at the plan's limits (PX4 MPC_ACC_HOR / MPC_JERK_AUTO)
    if getattr(sc, "a_max_mps2", None) is not None:
        out["MPC_ACC_HOR"] = float(sc.a_max_mps2)
    if getattr(sc, "j_max_mps3", None) is not None:
        out["MPC_JERK_AUTO"] = float(sc.j_max_mps3)
    for name, limit in (("MPC_ACC_HOR_MAX", getattr(sc, "a_max_mps2", None)),
                        ("MPC_JERK_MAX", getattr(sc, "j_max_mps3", None))):
        factor, default = AIRFRAME_MARGIN[name]
        out[name] = default if limit is None else max(default, factor * float(limit))
    return out


def _fly_emulated(plan, out_dir, opts: FlyOptions, *, speedup: float, vehicle_params: dict, accel_max_mps2,
                  signing_key_file, signing_key, log):
    """Start one emulated vehicle per UAV on loopback (one shared simulated clock) and :func:`fly_plan` them."""
    from mavlink_bridge.link import GroundStation
    from mavlink_bridge.signing import Signing
    from mavlink_bridge.timesync import ClockMap
    from mavlink_bridge.uploader import VehicleTarget, open_links

    from .lockstep import vehicle_config_for
    from .procs import VehicleProcesses, vehicle_command

    sc = plan.scenario
    uavs = plan.uavs if hasattr(plan, "uavs") else (("alice", "jack") if plan.jack_m is not None else ("alice",))
    sysids = {"alice": sc.alice_sysid, "jack": sc.jack_sysid}
    targets = [VehicleTarget(u, "udpin:127.0.0.1:0", sysids[u], 1, sc.home_at_seq0) for u in uavs]
    signing = Signing(signing_key, 0) if signing_key else None
    tlog_path = Path(out_dir) / "gcs.tlog"
    tlog_path.unlink(missing_ok=True)
    links = open_links(targets, signing=signing, name=lambda t: t.name)
    for link in links:  # a burst of telemetry at high speedup must not overflow the socket
        try:
            link.transport.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        except (AttributeError, OSError):
            pass
    epoch = time.monotonic()
    opts = dataclasses.replace(opts, true_clock=ClockMap(-epoch * speedup, speedup))
    hz = telemetry_rate(sc.dt_s, opts.telemetry_hz, opts.clock_rate)
    params = {"SIM_TLM_HZ": hz, "MPC_XY_VEL_MAX": sc.v_max_mps * 1.01, **vehicle_params,
              **airframe_params(sc, opts.dynamics)}
    if accel_max_mps2 is not None:
        params["MPC_ACC_HOR_MAX"] = accel_max_mps2
    log_dir = tempfile.mkdtemp(prefix="a2g-vehicles-")
    gs = GroundStation(links, tlog=str(tlog_path))
    try:
        with VehicleProcesses(log_dir=log_dir) as procs:
            for link in links:
                u = link.name
                cfg = vehicle_config_for(plan, u)
                cmd = vehicle_command(sysids[u], f"udpout:127.0.0.1:{link.transport.local_port}", speedup=speedup,
                                      clock_epoch=epoch, home=(cfg.home_lat_deg, cfg.home_lon_deg, cfg.home_alt_m),
                                      start=cfg.start_enu_m, home_at_seq0=sc.home_at_seq0, params=params,
                                      signing_key=signing_key_file)
                procs.start(u, cmd)
            log(f"[run] started vehicles {', '.join(f'{u} (sysid {sysids[u]})' for u in uavs)} at {speedup:g}x, "
                f"{opts.dynamics} dynamics, {opts.control} control")
            flight, info = fly_plan(plan, gs, targets, opts, upload=True, log=log, check_alive=procs.check_alive)
            info["exit_codes"] = procs.stop()
    finally:
        gs.close()
    shutil.rmtree(log_dir, ignore_errors=True)  # kept only when a step failed (the error names it)
    return flight, info


def _tolerances(flight, info):
    """ArduPilot's (docs/ardupilot.md) for offboard flights on ArduCopter, else verify_flight's own."""
    from .verify_types import ARDUPILOT_TOLERANCES

    if flight.control == "offboard" and "ardupilot" in (info.get("autopilot") or {}).values():
        return ARDUPILOT_TOLERANCES
    return None


def _airframes(args, plan):
    """{uav: Airframe} from --airframe (None: the profile's default)."""
    name = getattr(args, "airframe", None)
    if name is None and getattr(args, "dynamics", None) == "arducopter" and getattr(args, "autopilot", "emulator") != "ardupilot":
        name = "arducopter-sitl"  # the emulator's ArduPilot profile: the GCS compensates as for ArduCopter itself
    if name is None:
        return None
    from planner.tracking import AIRFRAMES

    if name not in AIRFRAMES:
        raise A2GError(f"--airframe: got {name!r}; allowed: {', '.join(AIRFRAMES)}")
    return {u: AIRFRAMES[name] for u in ("alice", "jack")}


def _fly_sitl(plan, out_dir, opts: FlyOptions, *, sitl_path, speedup: float, log):
    """Start one ArduCopter SITL copter per UAV at its launch spot and its payload component, and :func:`fly_plan`
    them (docs/ardupilot.md).  Working directories (eeprom, DataFlash logs, console output) stay in OUT/sitl-<uav>."""
    from mavlink_bridge.geodesy import Origin, enu2geodetic
    from mavlink_bridge.link import GroundStation
    from mavlink_bridge.uploader import PAYLOAD_SUFFIX, VehicleTarget, open_links

    from .fly_guided import launch_spots
    from .procs import VehicleProcesses, payload_command
    from .sitl import SitlCopter, defaults_for, find_sitl, free_instance, sitl_command

    binary = find_sitl(sitl_path)
    defaults = defaults_for(binary)
    sc = plan.scenario
    uavs = ("alice", "jack") if plan.jack_m is not None else ("alice",)
    sysids = {"alice": sc.alice_sysid, "jack": sc.jack_sysid}
    origin = Origin.from_scenario(sc)
    spots = launch_spots(plan, uavs)
    targets = [VehicleTarget(u, "udpin:127.0.0.1:0", sysids[u], 1, True, payload_connection="udpin:127.0.0.1:0",
                             autopilot="ardupilot") for u in uavs]
    links = open_links(targets, name=lambda t: t.name)
    by_name = {link.name: link for link in links}
    opts = dataclasses.replace(opts, clock_rate=speedup)
    tlog_path = Path(out_dir) / "gcs.tlog"
    tlog_path.unlink(missing_ok=True)
    gs = GroundStation(links, tlog=str(tlog_path))
    used = []
    try:
        with VehicleProcesses() as procs:
            for u in uavs:
                inst = free_instance(skip=used)
                used.append(inst)
                lat, lon, _ = enu2geodetic(spots[u][0], spots[u][1], 0.0, origin)
                copter = SitlCopter(u, sysids[u], inst, (float(lat), float(lon), origin.alt_m, 0.0),
                                    Path(out_dir) / f"sitl-{u}", by_name[u].transport.local_port, speedup)
                procs.start(f"ArduCopter SITL {u}", sitl_command(binary, defaults, copter), cwd=copter.workdir,
                            log_path=str(copter.workdir / "arducopter.log"))
                procs.start(f"payload {u}", payload_command(
                    sysids[u], f"udpout:127.0.0.1:{by_name[u + PAYLOAD_SUFFIX].transport.local_port}",
                    copter.payload_connection, log_dir=str(copter.workdir), clock_rate=speedup),
                    log_path=str(copter.workdir / "payload.log"))
            log(f"[run] started ArduCopter SITL ({binary.name}, {speedup:g}x) and a payload component for "
                + ", ".join(f"{u} (sysid {sysids[u]}, launch ({spots[u][0]:.0f}, {spots[u][1]:.0f}) m)" for u in uavs))
            flight, info = fly_plan(plan, gs, targets, opts, upload=True, log=log, check_alive=procs.check_alive)
            info["exit_codes"] = procs.stop()
    finally:
        gs.close()
    return flight, info


def _finish(plan, flight, report, cost, out: Path, meta: dict, info: dict, atomic_write) -> int:
    """report.json, the onboard logs (flightlog-<uav>.BIN; a payload's beamlog-<uav>.BIN), plots, the printed table;
    exit code 0 (all pass) or 1."""
    written = []
    for u, data in (info.pop("log_bytes", None) or {}).items():
        name = f"beamlog-{u.removesuffix('-payload')}.BIN" if u.endswith("-payload") else f"flightlog-{u}.BIN"
        atomic_write(out / name, lambda t, data=data: t.write_bytes(data))
        written.append(name)
    failsafe = {c.name.removeprefix("offboard_held_"): c.detail for c in report.checks
                if c.name.startswith("offboard_held_") and not c.passed}
    doc = {"format": "a2g-isac-run-report", "version": 2, "scheme": plan.scheme, "control": flight.control,
           "dynamics": flight.dynamics, "verified_from": flight.source, "t0_s": flight.t0_s, **meta,
           "passed": report.passed, "failsafe": failsafe or None,
           "failed": [c.name for c in report.failed],
           "planned_vs_flown": _planned_vs_flown(plan, report),
           "timesync": flight.timesync, "offboard_streams": flight.streams or None,
           "verification": report.to_dict(), "other_mode_cost": cost, **info}
    text = json.dumps(_clean(doc), indent=1, allow_nan=False, default=_jsonable) + "\n"
    atomic_write(out / "report.json", lambda t: t.write_text(text))
    from .plots import plot_flown_rates, plot_flown_tracks

    plot_flown_tracks(plan, report, flight.tracks, out / "flown-tracks.png", source=flight.source)
    plot_flown_rates(plan, report, out / "flown-rates.png", cost)
    print(report.table())
    pvf = doc["planned_vs_flown"]
    print(f"{flight.control} control, {flight.dynamics or 'unknown'} dynamics, verified from the {flight.source}: "
          f"max slot position error {pvf['max_slot_position_error_m']:.3f} m, max timing error "
          f"{pvf['max_slot_timing_error_s'] * 1e3:.1f} ms")
    for u, d in flight.timesync.items():
        print(f"TIMESYNC {u}: offset {d['offset_s']:+.6f} s, rtt {1e3 * d['rtt_s']:.3f} ms"
              + (f", error {1e3 * d['error_s']:+.3f} ms" if d.get("error_s") is not None else ""))
    for u, why in failsafe.items():
        print(f"FAILSAFE {u}: {why}")
    if cost is not None:
        if cost.get("available"):
            print(f"{cost['control']} control instead ({cost['dynamics']} dynamics, lockstep model run): ASR "
                  f"{cost['flown_asr_bps_hz']:.4f} bps/Hz ({100 * cost['asr_change_rel']:+.2f} % vs planned), max slot "
                  f"position error {cost['max_slot_position_error_m']:.2f} m, max timing error "
                  f"{cost['max_slot_timing_error_s']:.2f} s, {cost['checks_failed']} checks fail")
        else:
            print(f"{cost['control']} control instead: {cost['message']}")
    print(f"wrote report.json, plan-{plan.scheme}.json, gcs.tlog, {', '.join(written + [''])}flown-tracks.png, "
          f"flown-rates.png to {out}/")
    return 0 if report.passed else 1


def _planned_vs_flown(plan, report) -> dict:
    pos = [report.check(f"slot_position_error_{u}").value for u in ("alice", "jack")
           if any(c.name == f"slot_position_error_{u}" for c in report.checks)]
    terr = [x for x in report.timing_errors_s.values() if np.any(np.isfinite(x))]
    return {"planned_asr_bps_hz": report.planned_asr_bps_hz, "flown_asr_bps_hz": report.flown_asr_bps_hz,
            "asr_rel_error": report.asr_rel_error, "max_slot_position_error_m": max(pos),
            "max_slot_timing_error_s": max((float(np.nanmax(np.abs(x))) for x in terr), default=math.nan)}


# --- fly ----------------------------------------------------------------------------------------------
def fly_mission(args) -> int:
    """`a2g-isac fly PLAN.json --alice CONN --jack CONN --control offboard|mission`: see :func:`fly_plan`."""
    from planner.outputs import atomic_write, check_out_dir
    from planner.plan import load_plan

    from mavlink_bridge.link import GroundStation
    from mavlink_bridge.signing import Signing, resolve_key
    from mavlink_bridge.uploader import check_plan_targets, open_links, plan_targets

    from .verify import verify_flight

    log = _log(args.quiet)
    _check_common(args)
    if not 0 < args.clock_rate <= MAX_SPEEDUP:
        raise A2GError(f"--clock-rate: got {args.clock_rate}; allowed: > 0 and <= {MAX_SPEEDUP:g}")
    cut_at, cut_for = _parse_cut(getattr(args, "cut_stream", None))
    plan = load_plan(args.plan)
    sc = plan.scenario
    targets = plan_targets(plan, args.alice, args.jack, args.home_at_seq0)
    payloads = {"alice": getattr(args, "alice_payload", None), "jack": getattr(args, "jack_payload", None)}
    targets = [dataclasses.replace(t, payload_connection=payloads.get(t.name)) for t in targets]
    check_plan_targets(plan, targets)
    from planner.safety import check_plan_safe

    check_plan_safe(plan, force=bool(getattr(args, "force", False)))  # before anything (again with homes in fly_plan)
    from planner.outputs import safe_basename

    out = Path(args.out or Path("out") / f"{safe_basename(sc.name, 'mission')}-fly")
    check_out_dir(out)
    key = resolve_key(args.signing_key, getattr(args, "signing_passphrase", None))
    out.mkdir(parents=True, exist_ok=True)
    t_wall = time.monotonic()
    opts = FlyOptions(control=args.control, clock_rate=args.clock_rate, rate_hz=args.setpoint_rate,
                      drop_fraction=float(getattr(args, "drop_setpoints", 0.0) or 0.0), cut_at_s=cut_at,
                      cut_for_s=cut_for, force=bool(getattr(args, "force", False)), end=getattr(args, "end", "land"),
                      airframes=_airframes(args, plan))
    state = f"{args.signing_key}.gcs.state" if args.signing_key else None  # as `upload` (docs/mavlink.md, Signing)
    links = open_links(targets, signing=Signing(key, state_file=state) if key is not None else None,
                       name=lambda t: t.name)
    tlog = out / "gcs.tlog"
    tlog.unlink(missing_ok=True)
    with GroundStation(links, tlog=str(tlog)) as gs:
        flight, info = fly_plan(plan, gs, targets, opts, upload=False, log=log)
    report = verify_flight(plan, flight, _tolerances(flight, info))
    meta = {"plan": str(args.plan), "clock_rate": args.clock_rate, "wall_time_s": round(time.monotonic() - t_wall, 3)}
    return _finish(plan, flight, report, None, out, meta, info, atomic_write)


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
        return _clean(x.tolist())
    return str(x)
