"""`a2g-isac vehicle`, `a2g-isac run` and `a2g-isac fly`, registered into the top-level CLI (:mod:`sim.cli`)."""

from __future__ import annotations

import argparse
import logging
import math
import sys

from planner.errors import A2GError

__all__ = ["register", "cmd_vehicle", "cmd_run", "cmd_fly", "parse_triple"]


def register(sub) -> None:
    v = sub.add_parser(
        "vehicle", help="run one emulated MAVLink vehicle (SITL-style) until stopped",
        description="An emulated quadrotor autopilot on one MAVLink 2 link: heartbeat, commands, mission and "
                    "beamformer-table protocols, parameters, telemetry; flies its stored mission with a point-mass "
                    "model on a simulated clock.  Stop it with Ctrl-C or SIGTERM.  See docs/sim.md.")
    v.add_argument("--sysid", type=int, required=True, help="MAVLink system id (1..254); component id is 1")
    v.add_argument("--connect", "--listen", dest="connect", required=True, metavar="CONN",
                   help="pymavlink connection string: udpout:HOST:PORT (send to a GCS), udpin:HOST:PORT (listen), "
                        "tcp:HOST:PORT, tcpin:HOST:PORT")
    v.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing key file (32 raw bytes or 64 hex digits): "
                   "then only signed commands, missions, tables and parameters are obeyed")
    v.add_argument("--signing-passphrase", metavar="TEXT", help="signing key = SHA-256 of TEXT (MAVProxy convention)")
    v.add_argument("--signing-state", metavar="FILE",
                   help="where signing timestamps persist across restarts, so replayed frames are refused "
                        "(docs/mavlink.md, Signing); default with --signing-key: KEYFILE.sysidN.state beside the key; "
                        "with --signing-passphrase: none (memory only); 'none': memory only")
    v.add_argument("--speedup", type=float, default=1.0, help="simulated time runs this many times faster (default 1)")
    v.add_argument("--autopilot", choices=("generic", "px4", "ardupilot"), default="generic",
                   help="autopilot type the heartbeat claims and whose mode numbers it uses (default generic = PX4 "
                        "encoding)")
    v.add_argument("--home", type=parse_triple, metavar="LAT,LON,ALT", default=(-35.363261, 149.165230, 584.0),
                   help="home position: degrees, degrees, metres (ellipsoid); default ArduPilot SITL's CMAC")
    v.add_argument("--start", type=parse_triple, metavar="E,N,U", default=(0.0, 0.0, 0.0),
                   help="position at boot in metres east, north, up of home (U > 0: airborne); default 0,0,0")
    v.add_argument("--home-at-seq0", action="store_true", help="ArduPilot mission convention: seq 0 is home")
    v.add_argument("--telemetry-hz", type=float, default=None,
                   help="position telemetry rate in simulated time (parameter SIM_TLM_HZ, default 10)")
    v.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="initial parameter value, repeatable (e.g. MPC_ACC_HOR_MAX=5)")
    v.add_argument("--clock-epoch", type=float, default=None, help=argparse.SUPPRESS)  # shared simulated clock (run)
    v.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    v.set_defaults(func=cmd_vehicle)

    r = sub.add_parser(
        "run", help="plan, start two emulated vehicles, upload, fly, verify from the onboard logs and report",
        description="Plan MISSION.yaml, start one emulated vehicle per UAV on free loopback ports, upload and verify "
                    "missions and beamformer tables, arm, align clocks with TIMESYNC, fly from one shared t0 -- "
                    "streaming the plan's reference as offboard setpoints (default) or letting the vehicles fly the "
                    "stored mission -- download both onboard flight logs, verify the flight against the plan with the "
                    "planner's model and write report.json, plan-<scheme>.json, gcs.tlog and PNG plots to OUT/.  "
                    "Exit 0 only if every check passes; 1 if a check fails (a failsafe included).  See docs/sim.md.")
    r.add_argument("mission", help="mission YAML file")
    r.add_argument("-o", "--out", default=None, help="output directory (default out/<mission name>)")
    r.add_argument("--scheme", default="fast", help="planning scheme (default fast; proposed is the paper's method)")
    _flight_args(r)
    r.add_argument("--dynamics", default="multirotor", choices=DYNAMICS_CHOICES,
                   help="vehicle dynamics (SIM_DYNAMICS): multirotor = PX4-like jerk-limited navigator and position "
                        "controller (default); ideal = the paper's point mass; arducopter = ArduCopter's position "
                        "controller and SITL airframe as calibrated (docs/ardupilot.md), the reference pre-compensated "
                        "for it")
    r.add_argument("--speedup", type=float, default=None,
                   help="simulated-time speedup of the vehicles (default: 1 for offboard -- real time, 50 ms of wall "
                        "time per setpoint period, so a busy machine cannot break the stream -- and 50 for mission)")
    r.add_argument("--accel-limit", type=float, default=None, metavar="A",
                   help="set the vehicles' MPC_ACC_HOR_MAX [m/s^2] (default: the vehicle's own)")
    r.add_argument("--other-mode-cost", action=argparse.BooleanOptionalAction, default=True,
                   help="also fly the other control mode in the lockstep model and report what it costs (default on)")
    r.add_argument("--signing-key", metavar="FILE", help="sign the links to both vehicles with this key")
    r.add_argument("--autopilot", default="emulator", choices=("emulator", "ardupilot"),
                   help="emulator = our emulated vehicles (default); ardupilot = two ArduCopter SITL copters started "
                        "here (their own binary: --sitl or $A2G_ARDUPILOT_SITL) plus two payload components; see "
                        "docs/ardupilot.md")
    r.add_argument("--sitl", metavar="PATH", help="the ArduCopter SITL binary (--autopilot ardupilot; default "
                                                  "$A2G_ARDUPILOT_SITL)")
    r.set_defaults(func=cmd_run)

    f = sub.add_parser(
        "fly", help="fly an uploaded plan on any MAVLink vehicles and verify it (same code as run)",
        description="Fly PLAN.json on vehicles that already hold it (`a2g-isac upload`): read missions and tables back "
                    "and compare, arm, TIMESYNC, stream the reference as offboard setpoints (or start the missions) "
                    "from one shared t0, download the onboard logs, verify and write report.json to OUT/.  "
                    "Connection strings as for upload.  See docs/sim.md.")
    f.add_argument("plan", metavar="PLAN.json", help="plan file written by `a2g-isac plan` or `run`")
    f.add_argument("--alice", required=True, metavar="CONN", help="Alice's connection, e.g. udpout:127.0.0.1:14551")
    f.add_argument("--jack", metavar="CONN", help="Jack's connection (required unless the plan is single-UAV)")
    f.add_argument("-o", "--out", default=None, help="output directory (default out/<mission name>-fly)")
    _flight_args(f)
    f.add_argument("--clock-rate", type=float, default=1.0, metavar="R",
                   help="vehicle seconds per wall second (1 for real vehicles; an emulated vehicle's --speedup)")
    key = f.add_mutually_exclusive_group()
    key.add_argument("--signing-key", metavar="FILE", help="sign with this 32-byte key (raw or 64 hex digits)")
    key.add_argument("--signing-passphrase", metavar="TEXT", help="sign with SHA-256(TEXT) as the key")
    f.add_argument("--home-at-seq0", action=argparse.BooleanOptionalAction, default=None,
                   help="mission read-back convention (default: the plan's mavlink.home_at_seq0; ArduPilot always "
                        "keeps home at seq 0)")
    f.add_argument("--alice-payload", metavar="CONN", help="Alice's payload component (the beam table) on its own "
                   "link, e.g. udpin:127.0.0.1:14600 (default: on Alice's link, through a router or our emulator)")
    f.add_argument("--jack-payload", metavar="CONN", help="Jack's payload component on its own link")
    f.set_defaults(func=cmd_fly)


CONTROL_CHOICES = ("offboard", "mission")
# an emulated vehicle's clock at most this many times real time (faster, its catch-up steps pile up without bound)
MAX_SPEEDUP = 1000.0
MAX_START_M = 1.0e5
DYNAMICS_CHOICES = ("multirotor", "ideal", "arducopter")


def _flight_args(p) -> None:
    p.add_argument("--control", default="offboard", choices=CONTROL_CHOICES,
                   help="offboard = stream the plan's reference as SET_POSITION_TARGET_LOCAL_NED at 20 Hz (PX4 "
                        "OFFBOARD / ArduPilot GUIDED; default); mission = the vehicles fly the stored timed mission")
    p.add_argument("--setpoint-rate", type=float, default=20.0, metavar="HZ",
                   help="offboard setpoint rate in the vehicle's time (default 20 Hz; PX4 needs > 2 Hz)")
    p.add_argument("--drop-setpoints", type=float, default=0.0, metavar="F",
                   help="fault injection: drop this fraction of setpoint datagrams (seeded; offboard only)")
    p.add_argument("--cut-stream", default=None, metavar="AT[:FOR]",
                   help="fault injection: stop sending setpoints AT s after t0 for FOR s (default: for good); "
                        "longer than COM_OF_LOSS_T makes the vehicle fail safe to hold and the run fail")
    p.add_argument("--force", action="store_true",
                   help="fly a plan the pre-flight gate refuses (separation, speed, acceleration, jerk, geofence, home "
                        "distance); never one whose UAVs come closer than 5 m or with non-finite data")
    p.add_argument("--end", default="land", choices=("land", "hold"),
                   help="vehicles that take off (ArduCopter): land at the end (default; their logs are served only "
                        "when disarmed) or hold at the landing spots")
    p.add_argument("--airframe", default=None, metavar="NAME",
                   help="airframe model the reference is pre-compensated for (planner.tracking.AIRFRAMES: "
                        "arducopter-sitl, ideal; default arducopter-sitl for ArduPilot vehicles, none otherwise)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


def parse_triple(text: str) -> tuple[float, float, float]:
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"got {text!r}; allowed: three comma-separated finite numbers")
    return vals


_CONNECT_KINDS = ("udpin", "udpout", "udp", "tcp", "tcpin")


def check_connect(text: str) -> str:
    """Validate a vehicle connection string before any socket is opened."""
    allowed = "udpout:HOST:PORT, udpin:HOST:PORT, udp:HOST:PORT, tcp:HOST:PORT or tcpin:HOST:PORT (port 1..65535)"
    kind, sep, rest = text.partition(":")
    if not sep or kind not in _CONNECT_KINDS:
        raise A2GError(f"--connect: got {text!r}; allowed: {allowed}")
    rest = rest[2:] if rest.startswith("//") else rest
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise A2GError(f"--connect: got {text!r}; allowed: {allowed}")
    return text


def _params(pairs) -> dict:
    from .params import PARAMS

    known = {d.name for d in PARAMS}
    out = {}
    for p in pairs:
        name, sep, value = p.partition("=")
        if not sep or name not in known:
            raise A2GError(f"--param: got {p!r}; allowed: NAME=VALUE with NAME one of {', '.join(sorted(known))}")
        try:
            out[name] = float(value)
        except ValueError:
            raise A2GError(f"--param {name}: got {value!r}; allowed: a number") from None
    return out


def cmd_vehicle(args: argparse.Namespace) -> int:
    import math
    import os
    import signal

    from mavlink_bridge import dialect
    from mavlink_bridge.signing import resolve_key

    from .endpoint import EndpointOptions, run_endpoint
    from .params import ParamServer
    from .vehicle import Vehicle, VehicleConfig

    logging.basicConfig(level=getattr(logging, args.log_level), stream=sys.stderr,
                        format=f"vehicle {args.sysid}: %(levelname)s %(message)s")
    if not 1 <= args.sysid <= 254:
        raise A2GError(f"--sysid: got {args.sysid}; allowed: 1..254")
    check_connect(args.connect)
    if not 0 < args.speedup <= MAX_SPEEDUP:
        raise A2GError(f"--speedup: got {args.speedup}; allowed: > 0 and <= {MAX_SPEEDUP:g}")
    lat, lon, alt = args.home
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and -1000 <= alt <= 10000):
        raise A2GError(f"--home: got {lat:g},{lon:g},{alt:g}; allowed: latitude in [-90, 90] deg, longitude in "
                       "[-180, 180] deg, altitude in [-1000, 10000] m")
    if not all(abs(v) <= MAX_START_M for v in args.start):
        raise A2GError(f"--start: got {','.join(f'{v:g}' for v in args.start)}; allowed: metres within "
                       f"+-{MAX_START_M:g} of home")
    params = _params(args.param)
    if args.telemetry_hz is not None:
        params["SIM_TLM_HZ"] = args.telemetry_hz
    probe = ParamServer()
    for k, val in params.items():
        if not probe.set(k, val):
            d = probe.definition(k)
            raise A2GError(f"--param {k}: got {val:g}; allowed: {d.lo:g}..{d.hi:g}")
    key = resolve_key(args.signing_key, args.signing_passphrase)
    state = _signing_state(args, key)
    lat, lon, alt = args.home
    cfg = VehicleConfig(sysid=args.sysid, autopilot=args.autopilot, home_lat_deg=lat, home_lon_deg=lon, home_alt_m=alt,
                        start_enu_m=args.start, home_at_seq0=args.home_at_seq0, params=params, speedup=args.speedup)
    import time

    epoch = time.monotonic() if args.clock_epoch is None else args.clock_epoch
    clock_now = (time.monotonic() - epoch) * args.speedup
    vehicle = Vehicle(cfg, dialect.load(), sim_now=clock_now, wall_now=time.monotonic())
    try:
        def ready(conn):
            print(f"vehicle {args.sysid} ready on {args.connect}", file=sys.stderr, flush=True)

        counters = run_endpoint(vehicle, EndpointOptions(args.connect, args.speedup, epoch, key, state), ready=ready)
    except A2GError:  # e.g. a signing state file that cannot be written (SigningError is also a ValueError)
        raise
    except (OSError, ValueError, OverflowError) as e:
        raise A2GError(f"--connect: got {args.connect!r}; allowed: an address this machine can open "
                       f"({getattr(e, 'strerror', None) or e})") from None
    if counters.get("signal") == signal.SIGTERM:
        # the loop has stopped and closed its socket: skip the interpreter's teardown (~0.3 s freeing the
        # generated MAVLink modules, longer on a loaded machine) so a SIGTERM'ed vehicle is gone at once
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    return 0


def _signing_state(args, key) -> str | None:
    """The vehicle's signing state file: --signing-state, else beside --signing-key, else none."""
    from mavlink_bridge.signing import vehicle_state_file

    if args.signing_state is not None:
        if key is None:
            raise A2GError("--signing-state: needs --signing-key or --signing-passphrase")
        return None if args.signing_state.lower() == "none" else args.signing_state
    if args.signing_key is not None:
        return str(vehicle_state_file(args.signing_key, args.sysid))
    return None


def cmd_run(args: argparse.Namespace) -> int:
    from .run import run_mission

    return run_mission(args)


def cmd_fly(args: argparse.Namespace) -> int:
    from .run import fly_mission

    return fly_mission(args)
