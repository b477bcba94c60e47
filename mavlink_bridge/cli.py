"""`a2g-isac upload`, `a2g-isac export` and `a2g-isac payload`, registered into the top-level CLI (:mod:`sim.cli`).

Exit codes: 0 done; 1 an upload or verify failed on a vehicle (the report names the
vehicle and the step), or a step of the payload process failed at run time; 2 a user error
(bad plan file, connection string, key file, argument), one line.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from planner.errors import A2GError

__all__ = ["register", "cmd_upload", "cmd_export", "cmd_payload"]


def register(sub) -> None:
    p = sub.add_parser(
        "upload", help="upload a plan's missions and beamformer tables to the vehicles, then verify",
        description="Upload PLAN.json to Alice and Jack concurrently over MAVLink 2 (missions as timed "
                    "MISSION_ITEM_INT lists, beamformer tables in the a2g-isac dialect), then download both "
                    "back and compare (degE7 tolerance, table CRC32). Connection strings as pymavlink: "
                    "udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT. System ids come from the plan's "
                    "scenario (mavlink.alice_sysid / jack_sysid). See docs/mavlink.md.")
    p.add_argument("plan", metavar="PLAN.json", help="plan file written by `a2g-isac plan`")
    p.add_argument("--alice", required=True, metavar="CONN", help="Alice's connection, e.g. udpout:127.0.0.1:14551")
    p.add_argument("--jack", metavar="CONN", help="Jack's connection (required unless the plan is single-UAV)")
    key = p.add_mutually_exclusive_group()
    key.add_argument("--signing-key", metavar="FILE", help="sign with this 32-byte key (raw or 64 hex digits); "
                                                          "unsigned replies are then rejected")
    key.add_argument("--signing-passphrase", metavar="TEXT", help="sign with SHA-256(TEXT) as the key")
    p.add_argument("--home-at-seq0", action=argparse.BooleanOptionalAction, default=None,
                   help="put home at mission seq 0 (ArduPilot) or not (PX4); default: the plan's "
                        "mavlink.home_at_seq0")
    p.add_argument("--timeout", type=float, default=1.5, metavar="S",
                   help="per-step timeout (default 1.5 s, spec): the wait until the link's round trip has been "
                        "measured, then the upper bound of the adaptive waits (see docs/mavlink.md, 'Lossy links')")
    p.add_argument("--item-timeout", type=float, default=0.25, metavar="S",
                   help="timeout of item waits (default 0.25 s, spec): the same, for item requests")
    p.add_argument("--retries", type=int, default=5, metavar="N",
                   help="retries per step (default 5, spec); on a measured link a step also waits out the spec's "
                        "budget, (N + 1) x the timeout without progress, before it gives up")
    p.add_argument("--tlog", metavar="FILE", help="append the GCS traffic to this .tlog")
    p.add_argument("--force", action="store_true",
                   help="send a plan the pre-flight gate refuses (separation, speed, acceleration, jerk, geofence, "
                        "home distance); never one whose UAVs come closer than 5 m or with non-finite data")
    p.add_argument("--alice-payload", metavar="CONN", help="Alice's payload component (it takes the beam table) on "
                   "its own link (default: on Alice's link, through a router or our emulator)")
    p.add_argument("--jack-payload", metavar="CONN", help="Jack's payload component on its own link")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_upload)

    e = sub.add_parser(
        "export", help="write each UAV's mission as a QGroundControl .plan or QGC WPL 110 file",
        description="Encode PLAN.json's missions (the items `upload` sends) and write one file per UAV: "
                    "<scenario>-<scheme>-<uav>.plan (QGroundControl, with the scenario's geofence) or .waypoints "
                    "(QGC WPL 110, Mission Planner / MAVProxy `wp load`). Scenario and scheme names are made safe "
                    "for file names ([A-Za-z0-9._-], no '..', no leading dot). All files are written or none; "
                    "exit 2 on a user error, 1 when writing fails at run time.")
    e.add_argument("plan", metavar="PLAN.json", help="plan file written by `a2g-isac plan`")
    e.add_argument("--format", required=True, choices=("qgc-plan", "wpl"), help="file format")
    e.add_argument("-o", "--out", required=True, metavar="DIR", help="output directory (created if missing)")
    e.add_argument("--home-at-seq0", action=argparse.BooleanOptionalAction, default=None,
                   help="ArduPilot-style home at seq 0 (default: the plan's mavlink.home_at_seq0)")
    e.set_defaults(func=cmd_export)

    pl = sub.add_parser(
        "payload", help="run a UAV's payload component (antenna array, beamformer table) until stopped",
        description="The MAVLink component that owns a UAV's beamformer table (component id 191, "
                    "MAV_COMP_ID_ONBOARD_COMPUTER, by default): it serves the table protocol and A2G_BEAM_SCHEDULE on "
                    "the GCS link, keeps the autopilot's boot clock by TIMESYNC and its position by GLOBAL_POSITION_INT "
                    "on the autopilot link (common dialect only), switches to slot n just after t0 + (n-1) dt on the "
                    "autopilot's clock and logs what it applied in a DataFlash log the GCS downloads over LOG_*. It "
                    "forwards nothing between the links. Give the same connection for both to use one link through a "
                    "router. Stop it with Ctrl-C or SIGTERM (exit 0). See docs/mavlink.md, 'Payload component'.")
    pl.add_argument("--sysid", type=int, required=True, help="the vehicle's MAVLink system id (1..254)")
    pl.add_argument("--compid", type=int, default=191,
                    help="the payload's component id (default 191, MAV_COMP_ID_ONBOARD_COMPUTER; 2..255)")
    pl.add_argument("--connect", required=True, metavar="CONN",
                    help="GCS-side link: udpin:HOST:PORT (listen), udpout:HOST:PORT, tcp:HOST:PORT")
    pl.add_argument("--autopilot", required=True, metavar="CONN",
                    help="autopilot-side link, e.g. tcp:127.0.0.1:5762 (an ArduCopter SITL's serial port), udpin:, "
                         "udpout:; the same string as --connect: one link through a router")
    pl.add_argument("--signing-key", metavar="FILE",
                    help="sign the GCS link with this 32-byte key (raw or 64 hex digits); timestamps persist in "
                         "FILE.sysidN.compidC.state")
    pl.add_argument("--log-dir", metavar="DIR", help="also keep the DataFlash log in DIR (payload-sysidN-K.BIN)")
    pl.add_argument("--clock-rate", type=float, default=1.0, metavar="R",
                    help="autopilot seconds per wall second (default 1; an ArduPilot SITL started with --speedup R)")
    pl.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    pl.set_defaults(func=cmd_payload)


def _err(cmd: str, e: Exception) -> int:
    from planner.errors import error_lines

    for line in error_lines(cmd, e):
        print(line, file=sys.stderr)
    return 2


def cmd_upload(args) -> int:
    from planner.plan import load_plan

    from .mission_protocol import Timeouts
    from .signing import Signing, resolve_key
    from .uploader import UploadError, plan_targets, upload_plan

    try:
        if args.timeout <= 0 or args.item_timeout <= 0 or args.retries < 0:
            raise A2GError("--timeout and --item-timeout must be > 0 and --retries >= 0")
        plan = load_plan(args.plan)
        key = resolve_key(args.signing_key, args.signing_passphrase)
        # with a key file, the GCS's stream timestamps and signing clock persist beside it (KEYFILE.gcs.state),
        # so frames captured from an earlier session cannot be replayed to this ground station either
        state = f"{args.signing_key}.gcs.state" if args.signing_key else None
        signing = Signing(key, state_file=state) if key is not None else None
        targets = plan_targets(plan, args.alice, args.jack, args.home_at_seq0)
        pay = {"alice": args.alice_payload, "jack": args.jack_payload}
        targets = [dataclasses.replace(t, payload_connection=pay.get(t.name)) for t in targets]
        if plan.jack_m is None and args.jack and not args.quiet:
            print(f"note: plan {plan.scheme!r} is single-UAV; --jack ignored", file=sys.stderr)
        timeouts = Timeouts(args.timeout, args.item_timeout, args.retries)
        progress, on_result = _reporters(args.quiet)
        try:
            report = upload_plan(plan, targets, signing=signing, timeouts=timeouts, progress=progress,
                                 on_result=on_result, tlog=args.tlog, force=args.force)
        except UploadError as e:
            _end_progress(args.quiet)
            for line in e.report.lines():
                print(line, file=sys.stderr)
            return 1
    except A2GError as e:
        return _err("upload", e)
    _end_progress(args.quiet)
    for line in report.lines():
        print(line)
    return 0


_tty = {"open": False}


def _reporters(quiet: bool):
    if quiet:
        return None, None
    tty = sys.stderr.isatty()

    def progress(name, p):
        if tty:
            print(f"\r{name}: {p.operation} {p.done}/{p.total}   ", end="", file=sys.stderr, flush=True)
            _tty["open"] = True

    def on_result(name, res):
        if _tty["open"]:
            print(file=sys.stderr)
            _tty["open"] = False
        o = res.outcome
        again = f", {res.attempts} attempts" if res.attempts > 1 else ""
        status = "ok" if o.ok else "FAILED"
        print(f"{name}: {o.operation} {status} ({res.elapsed_s:.2f} s{again})", file=sys.stderr, flush=True)

    return progress, on_result


def _end_progress(quiet: bool) -> None:
    if _tty["open"] and not quiet:
        print(file=sys.stderr)
        _tty["open"] = False


def cmd_export(args) -> int:
    from planner.plan import load_plan

    from .files import export_plan_files

    try:
        plan = load_plan(args.plan)
        paths = export_plan_files(plan, args.out, args.format, home_at_seq0=args.home_at_seq0)
    except A2GError as e:
        # all files or none: nothing is left behind; 2 a user error, 1 a failure at run time (disk full)
        _err("export", e)
        return int(getattr(e, "exit_code", 2))
    for p in paths:
        print(p)
    return 0


def cmd_payload(args) -> int:
    import logging
    import os
    import signal
    from pathlib import Path

    from .link import parse_connection
    from .payload_process import PayloadOptions, run_payload, signing_state_file
    from .signing import resolve_key

    logging.basicConfig(level=getattr(logging, args.log_level), stream=sys.stderr,
                        format=f"payload {args.sysid}/{args.compid}: %(levelname)s %(message)s")
    if not 1 <= args.sysid <= 254:
        raise A2GError(f"--sysid: got {args.sysid}; allowed: 1..254")
    if not 2 <= args.compid <= 255:
        raise A2GError(f"--compid: got {args.compid}; allowed: 2..255 (1 is the autopilot)")
    for flag, conn in (("--connect", args.connect), ("--autopilot", args.autopilot)):
        try:
            parse_connection(conn)
        except A2GError as e:
            raise A2GError(f"{flag}: {e}") from None
    if not 0 < args.clock_rate <= 1000:
        raise A2GError(f"--clock-rate: got {args.clock_rate:g}; allowed: > 0 and <= 1000")
    if args.log_dir is not None and Path(args.log_dir).exists() and not Path(args.log_dir).is_dir():
        raise A2GError(f"--log-dir: {args.log_dir!r} exists and is not a directory")
    key = resolve_key(args.signing_key)
    state = str(signing_state_file(args.signing_key, args.sysid, args.compid)) if args.signing_key else None
    opts = PayloadOptions(args.sysid, args.connect, args.autopilot, args.compid, key, state, args.log_dir,
                          args.clock_rate)

    def ready(core, links):
        print(f"payload {args.sysid}/{args.compid} ready: GCS link {args.connect}, autopilot link {args.autopilot}",
              file=sys.stderr, flush=True)

    counters = run_payload(opts, ready=ready)
    logging.getLogger(__name__).info("stopped: %s", counters)
    if counters.get("signal") == signal.SIGTERM:
        # the links are closed and the log is written: skip the interpreter's teardown, so a SIGTERM'ed
        # payload is gone at once (as the emulated vehicle)
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    return 0
