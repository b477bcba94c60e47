"""Loopback UDP (127.0.0.1 only) against the emulated vehicles of :mod:`sim`: upload and verify
a case-1 plan to both, through a 20 % lossy relay, with a vehicle gone, and with signing.

Every vehicle and relay runs in a thread that the fixture stops; every loop is bounded in
time.  Short protocol timeouts are injected on both sides (no sleeps), so the spec's
retry logic runs at test speed: GCS/vehicle steps of 0.2 s, item waits of 0.05 s, 5 retries.
"""

import contextlib
import random
import select
import socket
import threading
import time

import pytest

from mavlink_bridge import dialect
from mavlink_bridge.beam_table import BeamTableServer, table_from_plan
from mavlink_bridge.mission_encoding import encode_mission
from mavlink_bridge.mission_protocol import MissionServer, Timeouts
from mavlink_bridge.signing import Signing
from mavlink_bridge.uploader import UploadError, VehicleTarget, upload_plan

FAST = Timeouts(default_s=0.2, item_s=0.05, retries=5)
KEY = bytes(range(100, 132))


@pytest.fixture(scope="module")
def plan(case1):
    from planner.schemes import get_scheme

    return get_scheme("fhf").plan(case1)


class SimVehicle:
    """sim's emulated vehicle (sim.vehicle.Vehicle + sim.endpoint.run_endpoint) on udpin:127.0.0.1:<free port>."""

    def __init__(self, sysid, scenario, *, key=None, home_at_seq0=False, timeouts=FAST):
        from sim.endpoint import EndpointOptions, run_endpoint
        from sim.vehicle import Vehicle, VehicleConfig

        cfg = VehicleConfig(sysid=sysid, home_lat_deg=scenario.origin_lat_deg, home_lon_deg=scenario.origin_lon_deg,
                            home_alt_m=scenario.origin_alt_m, home_at_seq0=home_at_seq0)
        ms = MissionServer(sysid, 1, home_at_seq0=home_at_seq0, timeouts=timeouts)
        ms.set_home(int(round(scenario.origin_lat_deg * 1e7)), int(round(scenario.origin_lon_deg * 1e7)),
                    scenario.origin_alt_m)
        ts = BeamTableServer(sysid, 191, timeouts=timeouts)
        self.vehicle = Vehicle(cfg, dialect.load(), mission_server=ms, table_server=ts, sim_now=0.0,
                               wall_now=time.monotonic())
        self.stop = threading.Event()
        opened = threading.Event()
        self.port = None

        def ready(conn):
            self.port = conn.port.getsockname()[1]
            opened.set()

        self.counters = {}
        self.thread = threading.Thread(
            target=lambda: self.counters.update(run_endpoint(self.vehicle, EndpointOptions(
                "udpin:127.0.0.1:0", signing_key=key), self.stop, ready)), daemon=True)
        self.thread.start()
        assert opened.wait(5.0), "vehicle did not open its socket"

    @property
    def conn(self):
        return f"udpout:127.0.0.1:{self.port}"

    def close(self):
        self.stop.set()
        self.thread.join(5.0)
        assert not self.thread.is_alive()


class LossyRelay:
    """GCS <-> relay <-> vehicle; drops each datagram with probability ``loss`` (seeded)."""

    def __init__(self, vehicle_port, loss=0.2, seed=1):
        self.rng = random.Random(seed)
        self.loss = loss
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.vehicle = ("127.0.0.1", vehicle_port)
        self.gcs = None
        self.stats = {"forwarded": 0, "dropped": 0}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    @property
    def conn(self):
        return f"udpout:127.0.0.1:{self.front.getsockname()[1]}"

    def _run(self):
        while not self.stop.is_set():
            r, _, _ = select.select([self.front, self.back], [], [], 0.05)
            for s in r:
                data, addr = s.recvfrom(65535)
                if s is self.front:
                    self.gcs, out, dest = addr, self.back, self.vehicle
                else:
                    out, dest = self.front, self.gcs
                if dest is None:
                    continue
                if self.rng.random() < self.loss:
                    self.stats["dropped"] += 1
                    continue
                self.stats["forwarded"] += 1
                out.sendto(data, dest)

    def close(self):
        self.stop.set()
        self.thread.join(5.0)
        self.front.close()
        self.back.close()


@pytest.fixture
def fleet(plan):
    """Factory of vehicles/relays that are always stopped after the test."""
    made = []

    def vehicle(sysid, **kw):
        v = SimVehicle(sysid, plan.scenario, **kw)
        made.append(v)
        return v

    def relay(port, **kw):
        r = LossyRelay(port, **kw)
        made.append(r)
        return r

    yield vehicle, relay
    for thing in reversed(made):
        thing.close()


def _targets(sc, alice, jack, home_at_seq0=False):
    return [VehicleTarget("alice", alice, sc.alice_sysid, 1, home_at_seq0),
            VehicleTarget("jack", jack, sc.jack_sysid, 1, home_at_seq0)]


def _free_udp_port():
    with contextlib.closing(socket.socket(socket.AF_INET, socket.SOCK_DGRAM)) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("home_at_seq0", [False, True])
def test_case1_plan_uploads_to_both_vehicles_and_verifies(plan, fleet, tmp_path, home_at_seq0):
    vehicle, _ = fleet
    sc = plan.scenario
    alice, jack = vehicle(sc.alice_sysid, home_at_seq0=home_at_seq0), vehicle(sc.jack_sysid, home_at_seq0=home_at_seq0)
    tlog = tmp_path / "gcs.tlog"
    seen = []
    t0 = time.monotonic()
    report = upload_plan(plan, _targets(sc, alice.conn, jack.conn, home_at_seq0), timeouts=FAST, tlog=str(tlog),
                         progress=lambda name, p: seen.append((name, p.operation, p.done, p.total)))
    elapsed = time.monotonic() - t0
    assert report.ok and elapsed < 5.0, report.lines()
    for v, uav in ((alice, "alice"), (jack, "jack")):
        items = encode_mission(plan, uav, home_at_seq0=home_at_seq0)
        stored = v.vehicle.mission_server.items()
        assert stored == items  # stored exactly as sent (the download compare is within degE7 rounding)
        assert v.vehicle.table_server.crc32 == table_from_plan(plan, uav).crc32
    rep = {r.target.name: r for r in report.vehicles}
    # the table first (staged on the vehicle), then the mission, which makes both current at once
    assert [j.outcome.operation for j in rep["alice"].jobs] == ["beam table upload", "mission upload",
                                                                "mission download", "beam table download"]
    ids = {alice.vehicle.table_server.plan_id, jack.vehicle.table_server.plan_id}
    assert len(ids) == 1 and 0 not in ids and rep["alice"].plan_id == rep["jack"].plan_id == ids.pop()
    assert ("Alice (sysid 1)", "mission upload", rep["alice"].mission_items, rep["alice"].mission_items) in seen
    # the .tlog is pymavlink-readable and holds our dialect's messages
    from pymavlink import mavutil

    before = mavutil.current_dialect
    try:
        dialect.register_with_mavutil()
        log = mavutil.mavlink_connection(str(tlog), dialect="a2g_isac")
        kinds = set()
        for _ in range(5000):
            m = log.recv_match()
            if m is None:
                break
            kinds.add(m.get_type())
        log.close()
    finally:
        mavutil.set_dialect(before)
    assert {"MISSION_ITEM_INT", "A2G_BEAM_TABLE_ENTRY", "A2G_BEAM_TABLE_ACK", "HEARTBEAT"} <= kinds


def test_twenty_percent_datagram_drop_still_uploads_and_verifies(plan, fleet):
    vehicle, relay = fleet
    sc = plan.scenario
    alice, jack = vehicle(sc.alice_sysid), vehicle(sc.jack_sysid)
    ra, rj = relay(alice.port, loss=0.2, seed=11), relay(jack.port, loss=0.2, seed=12)
    t0 = time.monotonic()
    report = upload_plan(plan, _targets(sc, ra.conn, rj.conn), timeouts=FAST)
    elapsed = time.monotonic() - t0
    assert report.ok, report.lines()
    assert ra.stats["dropped"] > 20 and rj.stats["dropped"] > 20
    for v, uav in ((alice, "alice"), (jack, "jack")):
        assert v.vehicle.mission_server.items() == encode_mission(plan, uav)
        assert v.vehicle.table_server.table.entries == table_from_plan(plan, uav).entries
    assert elapsed < 30.0


def test_vehicle_gone_fails_within_the_retry_budget_naming_vehicle_and_step(plan, fleet):
    vehicle, _ = fleet
    sc = plan.scenario
    alice = vehicle(sc.alice_sysid)
    t0 = time.monotonic()
    with pytest.raises(UploadError) as e:
        upload_plan(plan, _targets(sc, alice.conn, f"udpout:127.0.0.1:{_free_udp_port()}"), timeouts=FAST)
    elapsed = time.monotonic() - t0
    assert elapsed < FAST.budget_s() + 1.0  # (5 + 1) x 0.2 s, no repeat: the vehicle never answered
    text = str(e.value)
    # the pre-flight gate asks both vehicles for their home first; a silent one stops everything, so the
    # two never hold different plans
    assert "Jack (sysid 2)" in text and "read home position failed" in text and "nothing was sent to any vehicle" in text
    assert "waiting for HOME_POSITION" in text and "5 retries" in text
    ok = {v.target.name: v.ok for v in e.value.report.vehicles}
    assert ok == {"alice": True, "jack": False}
    assert alice.vehicle.mission_server.items() == ()  # Alice got nothing
    assert "nothing sent" in "\n".join(e.value.report.lines())


def test_keyed_vehicle_rejects_unsigned_upload_and_accepts_signed(plan, fleet):
    vehicle, _ = fleet
    sc = plan.scenario
    alice, jack = vehicle(sc.alice_sysid, key=KEY), vehicle(sc.jack_sysid, key=KEY)
    with pytest.raises(UploadError) as e:
        upload_plan(plan, _targets(sc, alice.conn, jack.conn), timeouts=FAST)
    assert "Alice (sysid 1)" in str(e.value) and "Jack (sysid 2)" in str(e.value)
    assert alice.vehicle.mission_server.items() == ()
    with pytest.raises(UploadError):
        upload_plan(plan, _targets(sc, alice.conn, jack.conn), timeouts=FAST, signing=Signing(bytes(32)))
    report = upload_plan(plan, _targets(sc, alice.conn, jack.conn), timeouts=FAST, signing=Signing(KEY))
    assert report.ok, report.lines()
    assert alice.vehicle.mission_server.items() == encode_mission(plan, "alice")


def test_keyed_gcs_rejects_an_unsigned_vehicle(plan, fleet):
    vehicle, _ = fleet
    sc = plan.scenario
    alice, jack = vehicle(sc.alice_sysid), vehicle(sc.jack_sysid)
    with pytest.raises(UploadError) as e:
        upload_plan(plan, _targets(sc, alice.conn, jack.conn), timeouts=FAST, signing=Signing(KEY))
    assert "no answer" in str(e.value)


def test_cli_upload_and_failure_exit_codes(plan, fleet, tmp_path, capsys):
    from sim.cli import main

    vehicle, _ = fleet
    sc = plan.scenario
    path = tmp_path / "plan.json"
    path.write_text(plan.to_json())
    alice, jack = vehicle(sc.alice_sysid), vehicle(sc.jack_sysid)
    fast = ["--timeout", "0.2", "--item-timeout", "0.05"]
    assert main(["upload", str(path), "--alice", alice.conn, "--jack", jack.conn, "--quiet"] + fast) == 0
    out = capsys.readouterr().out
    assert "Alice (sysid 1)" in out and "verified" in out and "Jack (sysid 2)" in out
    gone = f"udpout:127.0.0.1:{_free_udp_port()}"
    assert main(["upload", str(path), "--alice", alice.conn, "--jack", gone] + fast) == 1
    err = capsys.readouterr().err
    assert "Jack (sysid 2): read home position failed at step" in err and "Traceback" not in err
    key = tmp_path / "key"
    key.write_bytes(b"short")
    assert main(["upload", str(path), "--alice", alice.conn, "--jack", jack.conn, "--signing-key", str(key)]) == 2
    assert main(["upload", str(path), "--alice", alice.conn]) == 2
    assert "give --jack" in capsys.readouterr().err


def _free_tcp_port():
    with contextlib.closing(socket.socket(socket.AF_INET, socket.SOCK_STREAM)) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class OutboundVehicle(SimVehicle):
    """A sim vehicle that connects out (udpout / tcpin) instead of listening on a free UDP port."""

    def __init__(self, sysid, scenario, connect, timeouts=FAST):
        from sim.endpoint import EndpointOptions, run_endpoint
        from sim.vehicle import Vehicle, VehicleConfig

        cfg = VehicleConfig(sysid=sysid, home_lat_deg=scenario.origin_lat_deg, home_lon_deg=scenario.origin_lon_deg,
                            home_alt_m=scenario.origin_alt_m)
        self.vehicle = Vehicle(cfg, dialect.load(), mission_server=MissionServer(sysid, 1, timeouts=timeouts),
                               table_server=BeamTableServer(sysid, 191, timeouts=timeouts), sim_now=0.0,
                               wall_now=time.monotonic())
        self.stop = threading.Event()
        self.counters = {}
        self.thread = threading.Thread(target=lambda: self.counters.update(run_endpoint(
            self.vehicle, EndpointOptions(connect), self.stop)), daemon=True)
        self.thread.start()


@pytest.mark.parametrize("transport", ["udpin", "tcp"])
def test_gcs_listening_on_udp_and_tcp_connections_work_too(plan, transport):
    sc = plan.scenario
    slow = Timeouts(default_s=0.5, item_s=0.05, retries=5)  # udpin waits for the vehicle's 1 Hz heartbeat
    vehicles, targets = [], []
    try:
        for name, sysid in (("alice", sc.alice_sysid), ("jack", sc.jack_sysid)):
            if transport == "udpin":
                port = _free_udp_port()
                vehicles.append(OutboundVehicle(sysid, sc, f"udpout:127.0.0.1:{port}", slow))
                targets.append(VehicleTarget(name, f"udpin:127.0.0.1:{port}", sysid))
            else:
                port = _free_tcp_port()
                vehicles.append(OutboundVehicle(sysid, sc, f"tcpin:127.0.0.1:{port}", slow))  # link retries connect
                targets.append(VehicleTarget(name, f"tcp:127.0.0.1:{port}", sysid))
        report = upload_plan(plan, targets, timeouts=slow)
        assert report.ok, report.lines()
        assert vehicles[1].vehicle.mission_server.items() == encode_mission(plan, "jack")
    finally:
        for v in vehicles:
            v.close()
