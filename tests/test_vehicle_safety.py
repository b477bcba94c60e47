"""The emulated vehicle is honest about safety: far first waypoints, altitude above home, the ground, bad commands.

Sans-IO through real MAVLink 2 frames (the Wire below, a made-up clock); the geofence
tests are in tests/test_vehicle_geofence.py, the UDP loopback ones at the end of both.
"""

import dataclasses
import math
import os
import threading
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mavlink_bridge import dialect
from mavlink_bridge.items import MissionItem
from mavlink_bridge.mission_protocol import MISSION, TransferClient
from sim.local_frame import LocalFrame
from sim.vehicle import Vehicle, VehicleConfig

m = dialect.load()
NAN, INF = math.nan, math.inf
HOME = (-35.363261, 149.165230, 584.0)


class Wire:
    """A GCS (255/190) and a vehicle connected by packed frames; time advances only in step()."""

    def __init__(self, vehicle, t=0.0):
        self.v = vehicle
        self.gcs = dialect.codec(255, 190)
        self.veh = dialect.codec(vehicle.cfg.sysid, 1)
        self.t = t
        self.inbox = []

    def _deliver(self, msgs):
        for msg in msgs:
            self.inbox += dialect.parse(self.gcs, dialect.pack(self.veh, msg))

    def send(self, msg):
        for got in dialect.parse(self.veh, dialect.pack(self.gcs, msg)):
            self._deliver(self.v.receive(got, self.t, self.t))

    def step(self, dt=0.02, n=1):
        for _ in range(n):
            self.t += dt
            self._deliver(self.v.tick(self.t, self.t))

    def take(self, type_):
        out = [x for x in self.inbox if x.get_type() == type_]
        self.inbox = [x for x in self.inbox if x.get_type() != type_]
        return out

    def texts(self):
        return statustexts(self.take("STATUSTEXT"))

    def command(self, cmd, *params):
        p = list(params) + [0.0] * (7 - len(params))
        self.send(m.MAVLink_command_long_message(self.v.cfg.sysid, 1, cmd, 0, *p))
        acks = self.take("COMMAND_ACK")
        assert len(acks) == 1 and acks[0].command == cmd
        return acks[0].result

    def upload(self, items, kind=MISSION):
        op = TransferClient.upload(kind, items, (self.v.cfg.sysid, 1))
        out = op.start(self.t)
        kept = []  # what the vehicle says besides the transfer (STATUSTEXT, ...) stays in the inbox
        for _ in range(10_000):  # bounded
            for s in out.send:
                self.send(s)
            if out.done is not None:
                assert out.done.ok, out.done
                self.inbox = kept + self.inbox
                return
            replies, self.inbox = self.inbox, []
            kept += [r for r in replies if not r.get_type().startswith("MISSION")]
            out = op.tick(self.t)
            for r in replies:
                out = out + op.receive(r, self.t)
            if out.done is None and not out.send:
                self.step(0.01)
        raise AssertionError("upload did not finish")


def statustexts(msgs):
    """(severity, text) of STATUSTEXT messages, MAVLink 2 chunks (same non-zero id) joined."""
    out, chunks = [], {}
    for s in msgs:
        text = s.text if isinstance(s.text, str) else s.text.decode()
        if s.id == 0:
            out.append((s.severity, text))
            continue
        chunks.setdefault(s.id, []).append((s.chunk_seq, s.severity, text))
        if len(text) < 50:
            parts = sorted(chunks.pop(s.id))
            out.append((parts[0][1], "".join(p[2] for p in parts)))
    return out


def vehicle(start=(0.0, 0.0, 30.0), **params):
    return Vehicle(VehicleConfig(sysid=1, start_enu_m=start, params=params), m)


def waypoint(seq, v, e, n, alt, frame=m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=m.MAV_CMD_NAV_WAYPOINT, **kw):
    lat, lon = v.frame.to_global(e, n)
    return MissionItem(seq, frame, command, x=round(lat * 1e7), y=round(lon * 1e7), z=alt, **kw)


def far_mission(v, north_m=16_000_000.0, alt=30.0):
    return [waypoint(0, v, 0.0, north_m, alt)]


# ------------------------------------------------------------------------------ MIS_DIST_1WP
def test_mission_start_is_refused_when_the_first_waypoint_is_too_far():
    w = Wire(vehicle())
    w.upload(far_mission(w.v))
    w.texts()
    assert w.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    w.texts()
    assert w.command(m.MAV_CMD_MISSION_START) == m.MAV_RESULT_DENIED
    (sev, text), = w.texts()
    assert sev == m.MAV_SEVERITY_CRITICAL
    assert text == "Mission rejected: first waypoint too far away: 16000.0 km > 900 m"
    assert not w.v.started and w.v.mode.name == "AUTO.LOITER"
    w.step(0.02, 100)
    assert w.v.flight.pos_m == (0.0, 0.0, 30.0)  # it did not move


def test_the_mission_mode_and_arming_in_it_are_refused_the_same_way():
    w = Wire(vehicle())
    w.upload(far_mission(w.v, north_m=1500.0))
    w.texts()
    auto_mission = (m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 4)
    assert w.command(m.MAV_CMD_DO_SET_MODE, *auto_mission) == m.MAV_RESULT_ACCEPTED  # disarmed: nothing starts
    assert w.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_DENIED  # arming would start it
    assert w.texts()[-1][1] == "Mission rejected: first waypoint too far away: 1500.0 m > 900 m"
    assert not w.v.armed
    assert w.command(m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3) == m.MAV_RESULT_ACCEPTED
    assert w.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    assert w.command(m.MAV_CMD_DO_SET_MODE, *auto_mission) == m.MAV_RESULT_DENIED
    assert w.v.mode.name == "AUTO.LOITER" and "first waypoint too far away" in w.texts()[-1][1]
    w.send(m.MAVLink_param_set_message(1, 1, b"MIS_DIST_1WP", 2000.0, m.MAV_PARAM_TYPE_REAL32))
    assert w.command(m.MAV_CMD_DO_SET_MODE, *auto_mission) == m.MAV_RESULT_ACCEPTED and w.v.started


def test_ardupilot_auto_is_refused_too():
    v = Vehicle(VehicleConfig(sysid=3, autopilot="ardupilot", start_enu_m=(0, 0, 30)), m)
    w = Wire(v)
    w.upload(far_mission(v))
    assert w.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    assert w.command(m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3) == m.MAV_RESULT_DENIED
    assert v.mode.name == "LOITER"


@pytest.mark.parametrize("name", ["case1", "case2", "case1-flyable", "case2-flyable"])
def test_the_shipped_missions_start_under_the_default_MIS_DIST_1WP(name):
    """The first waypoint of a shipped mission is its start point: checked from home (the farthest the
    vehicle can be when `a2g-isac run` starts it, which boots it *at* the start point)."""
    from pathlib import Path

    from mavlink_bridge.geodesy import Origin
    from mavlink_bridge.mission_encoding import encode_track
    from planner.scenario import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[1] / "missions" / f"{name}.yaml")
    home = (sc.origin_lat_deg, sc.origin_lon_deg, sc.origin_alt_m)
    for start, end, h in ((sc.alice_start_m, sc.alice_end_m, sc.h_a_m), (sc.jack_start_m, sc.jack_end_m, sc.h_j_m)):
        items = encode_track(np.array([start, end], dtype=float), h, Origin(*home), sc.t_s, v_max_mps=sc.v_max_mps)
        v = Vehicle(VehicleConfig(sysid=1, home_lat_deg=home[0], home_lon_deg=home[1], home_alt_m=home[2],
                                  start_enu_m=(0.0, 0.0, h)), m)
        v.store_mission(items)
        first = next(a for a in v.route.actions if a.pos_m is not None)
        assert math.hypot(*first.pos_m[:2]) <= v.params["MIS_DIST_1WP"]
        w = Wire(v)
        assert w.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
        assert w.command(m.MAV_CMD_MISSION_START) == m.MAV_RESULT_ACCEPTED and v.started


# ------------------------------------------------------------------------------ altitude above home
@pytest.mark.parametrize("dynamics", [0, 1])
def test_a_waypoint_thousands_of_km_away_keeps_the_commanded_relative_altitude(dynamics):
    w = Wire(vehicle(MIS_DIST_1WP=0, SIM_DYNAMICS=dynamics))
    w.upload([waypoint(0, w.v, 3_000_000.0, 4_000_000.0, 30.0)])
    assert w.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    assert w.command(m.MAV_CMD_MISSION_START) == m.MAV_RESULT_ACCEPTED
    w.step(0.05, 200)  # 10 s
    log = w.v.flightlog.snapshot()
    assert np.max(np.abs(log.pos_m[:, 2] - 30.0)) < 0.01
    assert np.linalg.norm(log.pos_m[-1, :2]) > 20.0  # it is on its way
    rel = [p.relative_alt for p in w.take("GLOBAL_POSITION_INT")]
    assert rel and max(abs(r - 30_000) for r in rel) <= 10  # mm
    assert not w.v.crashed


def test_amsl_and_relative_frames_mean_the_same_height_above_home():
    v = vehicle()
    rel = waypoint(0, v, 2_000_000.0, 0.0, 40.0)
    amsl = dataclasses.replace(rel, seq=1, frame=m.MAV_FRAME_GLOBAL_INT, z=HOME[2] + 40.0)
    legacy = dataclasses.replace(rel, seq=2, frame=m.MAV_FRAME_GLOBAL_RELATIVE_ALT)
    v.store_mission([rel, amsl, legacy])
    zs = [a.pos_m[2] for a in v.route.actions]
    assert zs == pytest.approx([40.0, 40.0, 40.0], abs=1e-4)  # float32 altitudes
    assert v.route.actions[0].pos_m[0] == pytest.approx(2_000_000.0, abs=0.01)


def test_the_local_frame_is_the_tangent_plane_near_home_and_equidistant_far_away():
    import pymap3d
    import pymap3d.vincenty as vincenty

    f = LocalFrame(*HOME)
    rng = np.random.default_rng(3)
    near = rng.uniform(-1000, 1000, size=(50, 2))
    lat, lon, _ = pymap3d.enu2geodetic(near[:, 0], near[:, 1], 0.0, *HOME)  # up to 1.4 km from home
    e, n = f.to_local(lat, lon)
    ee, nn, _ = pymap3d.geodetic2enu(lat, lon, HOME[2], *HOME)  # tangent plane ENU at home's height
    assert np.max(np.hypot(e - ee, n - nn)) < 2e-5
    for d in (1e3, 1e5, 1e6, 5e6, 1.6e7):  # far: distance from home = the geodesic's to the flattening
        for az in (0.0, 1.0, 2.5, 4.0):
            la, lo = f.to_global(d * math.sin(az), d * math.cos(az))
            back = f.to_local(la, lo)
            assert math.hypot(back[0] - d * math.sin(az), back[1] - d * math.cos(az)) < 1e-6  # exact inverse
            geo = float(vincenty.vdist(HOME[0], HOME[1], la, lo)[0])
            assert abs(geo - d) / d < 5e-3
    va, vo = f.to_local(np.array([HOME[0], -30.0]), np.array([HOME[1], 100.0]))  # vectorised == scalar
    assert (va[0], vo[0]) == (0.0, 0.0) and (va[1], vo[1]) == pytest.approx(f.to_local(-30.0, 100.0), abs=1e-9)


def test_telemetry_and_the_ground_station_track_use_the_same_frame():
    from mavlink_bridge.geodesy import Origin
    from sim.telemetry import TrackRecorder

    w = Wire(vehicle(start=(5_000_000.0, -120.0, 77.0)))
    w.step(0.1)
    rec = TrackRecorder(Origin(*HOME), 1)
    for msg in w.take("GLOBAL_POSITION_INT"):
        rec.feed(msg)
    tr = rec.track()
    assert tr.enu_m[-1] == pytest.approx((5_000_000.0, -120.0, 77.0), abs=0.02)  # degE7 is ~1 cm


# ------------------------------------------------------------------------------ the ground
def descend_in_offboard(v, vz_down_mps, seconds):
    """Stream a velocity-only setpoint (down at ``vz_down_mps``), switch to OFFBOARD, fly ``seconds``."""
    w = Wire(v)
    assert w.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    vel_only = 0b110111000111
    for k in range(int(seconds / 0.02)):
        w.send(m.MAVLink_set_position_target_local_ned_message(0, 1, 1, m.MAV_FRAME_LOCAL_NED, vel_only, 0, 0, 0,
                                                                0.0, 0.0, vz_down_mps, 0, 0, 0, 0, 0))
        if k == 60:
            assert w.command(m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6) == m.MAV_RESULT_ACCEPTED
        w.step(0.02)
    return w


@pytest.mark.parametrize("dynamics", [0, 1])
def test_hitting_the_ground_fast_is_a_crash_and_the_vehicle_stays_down(dynamics):
    v = vehicle(start=(0.0, 0.0, 10.0), SIM_DYNAMICS=dynamics, MPC_Z_VEL_MAX_DN=5.0, MPC_ACC_DOWN_MAX=10.0)
    w = descend_in_offboard(v, 5.0, 6.0)
    crash = [t for s, t in w.texts() if t.startswith("Crash detected")]
    assert len(crash) == 1 and "descending at" in crash[0], crash
    assert v.crashed and not v.armed and v.flight.pos_m[2] == 0.0 and [k for _, k in v.failsafes] == ["crash"]
    t_crash = v.crash[0]
    assert 1.2 + 10.0 / 5.0 - 0.1 < t_crash < 1.2 + 10.0 / 5.0 + 1.5
    assert w.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_DENIED
    assert w.texts()[-1][1] == "Arming denied: crashed"
    log = v.flightlog.snapshot()
    assert np.min(log.pos_m[:, 2]) >= 0.0
    first = int(np.argmax(log.crashed))
    assert log.crashed[first:].all() and not log.crashed[:first].any()
    assert t_crash - 1e-6 <= log.t_s[first] <= t_crash + 0.02 + 1e-6
    assert not log.armed[log.crashed].any()
    w.step(0.02, 50)
    assert v.flight.pos_m[2] == 0.0


@pytest.mark.parametrize("dynamics", [0, 1])
def test_a_gentle_offboard_descent_is_a_landing(dynamics):
    v = vehicle(start=(0.0, 0.0, 3.0), SIM_DYNAMICS=dynamics)
    w = descend_in_offboard(v, 1.0, 6.0)
    assert not v.crashed and v.armed and v.flight.pos_m[2] == 0.0
    assert any(t.startswith("Landing detected") for _, t in w.texts())


@pytest.mark.parametrize("dynamics", [0, 1])
def test_nav_land_lands_gently_after_flying_there_at_altitude(dynamics):
    v = vehicle(SIM_DYNAMICS=dynamics)
    w = Wire(v)
    w.upload([waypoint(0, v, 30.0, 0.0, 30.0), waypoint(1, v, 60.0, 10.0, 0.0, command=m.MAV_CMD_NAV_LAND)])
    assert w.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    assert w.command(m.MAV_CMD_MISSION_START) == m.MAV_RESULT_ACCEPTED
    w.step(0.05, 1400)  # 70 s: ~30 s of flight, 30 m down at <= 0.7 m/s
    assert not v.crashed and v.armed and v.landed
    assert v.flight.pos_m[:2] == pytest.approx((60.0, 10.0), abs=0.1 if dynamics else 0.01)  # degE7
    assert [x.seq for x in w.take("MISSION_ITEM_REACHED")] == [0, 1]  # the approach reports nothing
    log = v.flightlog.snapshot()
    assert np.min(log.pos_m[:, 2]) >= 0.0 and np.max(-log.vel_mps[:, 2]) <= 0.7 + 1e-6
    descending = log.pos_m[:, 2] < 29.0
    assert np.all(np.hypot(log.vel_mps[descending, 0], log.vel_mps[descending, 1]) < 0.05)  # straight down


def test_flying_into_the_ground_is_a_crash_and_the_start_warns_of_it():
    v = vehicle()
    w = Wire(v)
    w.upload([waypoint(0, v, 300.0, 0.0, -10.0)])
    assert w.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    w.texts()
    assert w.command(m.MAV_CMD_MISSION_START) == m.MAV_RESULT_ACCEPTED
    assert ("Warning: waypoint 0 below home" in [t for _, t in w.texts()])
    w.step(0.05, 1400)
    assert v.crashed and v.flight.pos_m[2] == 0.0
    assert v.crash[1].startswith("Crash detected: flew into the ground at 5.0 m/s")
    assert v.flight.pos_m[0] == pytest.approx(30.0 / 40.0 * 300.0, abs=0.1)  # where the slope meets the ground


def test_verify_flight_fails_on_a_crash_naming_the_vehicle_and_the_time(case1):
    from planner.schemes import get_scheme
    from sim.lockstep import fly_lockstep
    from sim.verify import Flight, verify_flight

    plan = get_scheme("fhf").plan(case1)
    f = fly_lockstep(plan)
    flight = Flight("mission", "ideal", f.t0_s, f.tracks, f.source, f.tables, complete=f.complete, logs=f.logs)
    rep = verify_flight(plan, flight)
    assert rep.passed, rep.table()
    assert rep.check("no_crash_alice").passed and rep.check("geofence_jack").passed
    log = f.logs["jack"]
    k = int(np.searchsorted(log.t_s, f.t0_s + 4.0))
    crashed, outside = np.array(log.crashed), np.array(log.fence_breach)
    crashed[k:] = True
    outside[k - 10:k] = True
    bad = dataclasses.replace(flight, logs={**f.logs, "jack": dataclasses.replace(log, crashed=crashed,
                                                                                 fence_breach=outside)})
    rep = verify_flight(plan, bad)
    assert not rep.passed
    c, g = rep.check("no_crash_jack"), rep.check("geofence_jack")
    assert not c.passed and "jack crashed at t = 5.00 s (t0 +4.00 s)" in c.detail
    assert not g.passed and g.value == pytest.approx(0.2) and "jack breached its geofence at t = 4.80 s" in g.detail
    assert "no_crash_jack" in rep.table() and "CRASH: jack" in rep.table()


# ------------------------------------------------------------------------------ every command is answered
_FLOATS = st.one_of(st.floats(width=32), st.sampled_from([NAN, INF, -INF, 3.4e38, -3.4e38, 0.0, 1.0, -1.0, 4.0,
                                                          6.0, 21196.0, 2.0 ** 24, 1e9]))
_KNOWN = [m.MAV_CMD_COMPONENT_ARM_DISARM, m.MAV_CMD_DO_SET_MODE, m.MAV_CMD_MISSION_START,
          m.MAV_CMD_REQUEST_MESSAGE, m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAV_CMD_GET_MESSAGE_INTERVAL,
          m.MAV_CMD_GET_HOME_POSITION, m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, m.MAV_CMD_DO_SET_MISSION_CURRENT]
_ANSWERS = {m.MAV_RESULT_ACCEPTED, m.MAV_RESULT_DENIED, m.MAV_RESULT_UNSUPPORTED}


def _gcs(msg):
    msg._header = m.MAVLink_header(msg.id, srcSystem=255, srcComponent=190)
    return msg


@settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(cmd=st.one_of(st.sampled_from(_KNOWN), st.integers(0, 65535)), p=st.lists(_FLOATS, min_size=7, max_size=7),
       as_int=st.booleans(), armed=st.booleans(), dynamics=st.sampled_from([0, 1]))
def test_every_command_gets_exactly_one_ack_whatever_its_parameters(cmd, p, as_int, armed, dynamics):
    from sim.vehicle_commands import PARAM_RULES

    v = vehicle(SIM_DYNAMICS=dynamics)
    v.store_mission([waypoint(0, v, 10.0, 0.0, 30.0), waypoint(1, v, 20.0, 5.0, 30.0)])
    v.armed = armed
    if as_int:
        xy = [int(c) if math.isfinite(c) and abs(c) < 2 ** 31 else 0 for c in p[4:6]]
        msg = m.MAVLink_command_int_message(1, 1, m.MAV_FRAME_GLOBAL, cmd, 0, 0, *p[:4], *xy, p[6])
    else:
        msg = m.MAVLink_command_long_message(1, 1, cmd, 0, *p)
    out = v.receive(_gcs(msg), 0.0, 0.0)
    acks = [x for x in out if x.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1 and acks[0].command == cmd and (acks[0].target_system, acks[0].target_component) == (255, 190)
    assert acks[0].result in _ANSWERS and v.stats["errors"] == 0
    if cmd not in _KNOWN:
        assert acks[0].result == m.MAV_RESULT_UNSUPPORTED
    rules = PARAM_RULES.get(cmd, ())
    if any(not math.isfinite(p[i]) and not (math.isnan(p[i]) and nan_ok) for i, _, _, _, nan_ok in rules):
        assert acks[0].result == m.MAV_RESULT_DENIED
    v.tick(1.0, 1.0)  # and it flies on


def test_do_set_mode_with_nan_over_udp_is_denied_once():
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    from sim.endpoint import EndpointOptions, run_endpoint

    v = vehicle()
    stop, opened, port = threading.Event(), threading.Event(), []

    def ready(conn):
        port.append(conn.port.getsockname()[1])
        opened.set()

    th = threading.Thread(target=run_endpoint, args=(v, EndpointOptions("udpin:127.0.0.1:0"), stop, ready), daemon=True)
    th.start()
    gcs = None
    try:
        assert opened.wait(5.0), "vehicle did not open its socket"
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port[0]}", source_system=255, source_component=190,
                                         dialect="common")
        gcs.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        gcs.mav.command_long_send(1, 1, m.MAV_CMD_DO_SET_MODE, 0, NAN, NAN, NAN, NAN, NAN, NAN, NAN)
        gcs.mav.command_long_send(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, 1, 0, 0, 0, 0, 0, 0)  # a marker behind it
        acks = []
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not any(a.command == m.MAV_CMD_REQUEST_MESSAGE for a in acks):
            msg = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
            if msg is not None:
                acks.append(msg)
        assert [(a.command, a.result) for a in acks] == [(m.MAV_CMD_DO_SET_MODE, m.MAV_RESULT_DENIED),
                                                          (m.MAV_CMD_REQUEST_MESSAGE, m.MAV_RESULT_ACCEPTED)]
        assert v.stats["errors"] == 0 and v.mode.name == "AUTO.LOITER"
    finally:
        stop.set()
        th.join(5.0)
        if gcs is not None:
            gcs.close()
    assert not th.is_alive()
