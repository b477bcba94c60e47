"""No datagram wedges the emulated vehicle: stream rates clamped in wall-clock terms, a telemetry
budget, bounded work per call, a bounded set of udpin peers, SIGTERM within a second.

The sans-IO tests drive ``Vehicle`` on made-up clocks; the UDP tests use 127.0.0.1 only, with
vehicles in threads (``run_endpoint``) or as ``python -m sim.cli vehicle`` processes that are
always stopped; every loop is bounded in time.
"""

import contextlib
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from mavlink_bridge import dialect
from mavlink_bridge.signing import Signing
from sim.endpoint import MAX_PEERS, PEER_IDLE_S, EndpointOptions, PeerSet, run_endpoint
from sim.vehicle import MAX_SIM_EVENTS_PER_CALL, LOG_PERIOD_S, Vehicle, VehicleConfig
from sim.vehicle_messages import STREAM_MAX_WALL_HZ, TLM_BUDGET_WALL_HZ, TLM_BURST, clamp_interval

m = dialect.load()
ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
KEY = bytes(range(7, 39))
GPI, LPN = 33, 32  # GLOBAL_POSITION_INT, LOCAL_POSITION_NED


# ------------------------------------------------------------------------------ sans-IO helpers
class Wire:
    """A GCS (255/190) and a vehicle over packed frames; ``step`` advances wall time, simulated time x speedup."""

    def __init__(self, vehicle, clock_rate=None):
        self.v = vehicle
        self.rate = vehicle.cfg.speedup if clock_rate is None else clock_rate  # simulated s per wall s
        self.gcs, self.veh = dialect.codec(255, 190), dialect.codec(vehicle.cfg.sysid, 1)
        self.wall = self.sim = 0.0
        self.inbox = []

    def _deliver(self, msgs):
        for msg in msgs:
            self.inbox += dialect.parse(self.gcs, dialect.pack(self.veh, msg))

    def send(self, msg):
        for got in dialect.parse(self.veh, dialect.pack(self.gcs, msg)):
            self._deliver(self.v.receive(got, self.sim, self.wall))

    def step(self, dt_wall=0.01, n=1):
        for _ in range(n):
            self.wall += dt_wall
            self.sim += dt_wall * self.rate
            self._deliver(self.v.tick(self.sim, self.wall))

    def take(self, type_, component=None):
        """Messages of ``type_`` from the autopilot (component 1; the vehicle's payload component is 191), or from
        ``component``; A2G_* messages from any component."""
        comp = component if component is not None else (None if type_.startswith("A2G_") else 1)

        def match(x):
            return x.get_type() == type_ and (comp is None or x.get_srcComponent() == comp)
        out = [x for x in self.inbox if match(x)]
        self.inbox = [x for x in self.inbox if not match(x)]
        return out

    def command(self, cmd, *params):
        p = list(params) + [0.0] * (7 - len(params))
        self.send(m.MAVLink_command_long_message(self.v.cfg.sysid, 1, cmd, 0, *p))
        acks = self.take("COMMAND_ACK")
        assert len(acks) == 1 and acks[0].command == cmd
        return acks[0].result

    def interval_us(self, msg_id):
        assert self.command(m.MAV_CMD_GET_MESSAGE_INTERVAL, msg_id) == m.MAV_RESULT_ACCEPTED
        return self.take("MESSAGE_INTERVAL")[-1].interval_us


def _vehicle(speedup=1.0, **params):
    return Vehicle(VehicleConfig(sysid=1, start_enu_m=(0.0, 0.0, 30.0), params=params, speedup=speedup), m)


# ------------------------------------------------------------------------------ rates
def test_clamp_interval_is_the_smallest_whole_multiple_of_the_request_within_50_hz_of_wall_time():
    assert clamp_interval(0.1, 1.0) == 0.1  # 10 Hz: as asked
    assert clamp_interval(0.1, 50.0) == pytest.approx(1.0)  # 10 Hz x 50 = 500 Hz wall -> every 10th
    assert clamp_interval(0.02, 1.0) == 0.02  # exactly 50 Hz
    tiny = 1.0 / 65535
    got = clamp_interval(tiny, 1.0)
    assert got >= 1.0 / STREAM_MAX_WALL_HZ - 1e-12 and got < 1.0 / STREAM_MAX_WALL_HZ + tiny
    assert got / tiny == pytest.approx(round(got / tiny), abs=1e-6)  # a whole multiple: a slot grid stays a grid
    assert clamp_interval(1e-6, 0.001) == pytest.approx(1e-3)  # the 1 ms simulated floor at slow speedups


def test_set_message_interval_at_1_ms_is_accepted_clamped_and_reported():
    w = Wire(_vehicle())
    assert w.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, GPI, 1000) == m.MAV_RESULT_ACCEPTED
    assert [x.interval_us for x in w.take("MESSAGE_INTERVAL")] == [20_000]  # said at once, after the ACK
    assert w.interval_us(GPI) == 20_000
    w.take("GLOBAL_POSITION_INT")
    w.step(0.01, 100)  # 1 s of wall time
    assert 49 <= len(w.take("GLOBAL_POSITION_INT")) <= 51
    # a rate within the limit is taken as asked, without a MESSAGE_INTERVAL
    assert w.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, GPI, 40_000) == m.MAV_RESULT_ACCEPTED
    assert w.take("MESSAGE_INTERVAL") == [] and w.interval_us(GPI) == 40_000
    # values the spec does not define are refused
    for bad in (-2, -0.5, float("nan"), float("inf")):
        assert w.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, GPI, bad) == m.MAV_RESULT_DENIED
    assert w.interval_us(GPI) == 40_000


def test_at_speedup_50_the_1_ms_request_becomes_one_simulated_second():
    w = Wire(_vehicle(speedup=50.0))
    assert w.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, GPI, 1000) == m.MAV_RESULT_ACCEPTED
    assert w.interval_us(GPI) == 1_000_000  # 1 s simulated = 20 ms of wall time
    w.take("GLOBAL_POSITION_INT")
    w.step(0.01, 100)  # 1 s of wall time, 50 s simulated
    assert 49 <= len(w.take("GLOBAL_POSITION_INT")) <= 51


def test_request_data_stream_at_65535_hz_is_clamped_on_both_position_streams():
    w = Wire(_vehicle())
    w.send(m.MAVLink_request_data_stream_message(1, 1, 0, 65535, 1))
    for msg_id in (GPI, LPN):
        us = w.interval_us(msg_id)
        assert 20_000 <= us <= 20_016  # a whole multiple of 1/65535 s
    w.inbox.clear()
    w.step(0.01, 300)  # 3 s
    assert 2 * 3 * 49 <= len(w.take("GLOBAL_POSITION_INT")) + len(w.take("LOCAL_POSITION_NED")) <= 2 * 3 * 51
    assert len(w.take("HEARTBEAT")) >= 3


def test_sim_tlm_hz_200_at_speedup_50_streams_at_most_50_hz_of_wall_time():
    w = Wire(_vehicle(speedup=50.0, SIM_TLM_HZ=200.0))
    assert w.interval_us(GPI) == w.interval_us(LPN) == 1_000_000  # 200 Hz x 50 -> every 200th instant
    w.send(m.MAVLink_param_set_message(1, 1, b"SIM_TLM_HZ", 20.0, m.MAV_PARAM_TYPE_REAL32))
    assert w.take("PARAM_VALUE")[0].param_value == 20.0  # the parameter keeps what was set ...
    assert w.interval_us(GPI) == 1_000_000  # ... the stream what the limit allows
    w.send(m.MAVLink_param_set_message(1, 1, b"SIM_TLM_HZ", 0.5, m.MAV_PARAM_TYPE_REAL32))
    assert w.interval_us(GPI) == 2_000_000  # slower than the limit: as set


def test_set_speedup_reapplies_the_limits():
    v = _vehicle()
    assert v.streams["GLOBAL_POSITION_INT"].interval_s == pytest.approx(0.1)
    v.set_speedup(50.0)
    assert v.cfg.speedup == 50.0 and v.streams["GLOBAL_POSITION_INT"].interval_s == pytest.approx(1.0)


# ------------------------------------------------------------------------------ bounded work, budget, priority
def test_a_clock_jump_sends_no_backlog_and_each_call_is_bounded_while_the_log_stays_complete():
    v = _vehicle(SIM_TLM_HZ=50.0)
    v.tick(0.01, 0.01)
    jump = 3 * MAX_SIM_EVENTS_PER_CALL * LOG_PERIOD_S  # three calls' worth of onboard-log grid points
    calls = []
    for _ in range(20):  # bounded: it catches up in a few calls
        t0 = time.perf_counter()
        out = v.tick(jump, jump)
        calls.append((time.perf_counter() - t0, out))
        if not v.behind:
            break
    assert not v.behind and v.sim_now == pytest.approx(jump)
    assert 3 <= len(calls) <= 5 and v.stats["lagging"] >= 2
    telemetry = [x for _, out in calls for x in out if x.get_type() in ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED")]
    assert 0 < len(telemetry) <= 2 * (0.25 * 50 + 1)  # per stream the last 0.25 s before the jump's end only
    assert v.stats["telemetry_dropped"] > 2 * 50 * jump * 0.9
    assert max(dt for dt, _ in calls) < 5.0  # generous: a bounded chunk, not the whole jump
    log = v.flightlog.snapshot()
    assert len(log.t_s) == pytest.approx(jump / LOG_PERIOD_S, abs=3)  # every 20 ms grid point recorded
    assert max(b - a for a, b in zip(log.t_s[:-1], log.t_s[1:])) <= LOG_PERIOD_S + 1e-6


def test_the_budget_sheds_telemetry_beyond_200_per_wall_second_and_never_a_heartbeat():
    v = _vehicle(SIM_TLM_HZ=50.0)  # configured for speedup 1 ...
    w = Wire(v, clock_rate=40.0)  # ... but its clock runs 40 times faster: 4000 stream instants per wall second
    w.step(0.01, 200)  # 2 s of wall time
    sent = len(w.take("GLOBAL_POSITION_INT")) + len(w.take("LOCAL_POSITION_NED"))
    assert sent <= TLM_BUDGET_WALL_HZ * 2 + TLM_BURST + 1
    assert v.stats["telemetry_shed"] > 0
    assert 2 <= len(w.take("HEARTBEAT")) <= 3


def test_heartbeats_come_first_in_a_tick():
    v = _vehicle(SIM_TLM_HZ=50.0)
    out = v.tick(0.5, 0.5)
    types = [x.get_type() for x in out]
    assert types[0] == "HEARTBEAT" and "GLOBAL_POSITION_INT" in types
    assert types.index("GLOBAL_POSITION_INT") > types.index("SYS_STATUS")


# ------------------------------------------------------------------------------ peers (sans-IO)
def test_the_peer_set_is_bounded_keeps_live_peers_and_expires_idle_ones():
    peers = PeerSet(max_peers=3, idle_s=5.0)
    assert all(peers.heard(("127.0.0.1", p), 0.0) for p in (1, 2, 3))
    assert not peers.heard(("127.0.0.1", 4), 1.0)  # full: a live peer is never displaced
    assert peers.refused == 1 and ("127.0.0.1", 4) not in peers
    assert peers.heard(("127.0.0.1", 1), 4.0)  # refreshed
    assert peers.live(5.5) == [("127.0.0.1", 1)]  # 2 and 3 silent for more than 5 s
    assert peers.expired == 2 and peers.heard(("127.0.0.1", 4), 5.5) and len(peers) == 2
    assert peers.live(100.0) == [] and peers.most == 3
    assert (MAX_PEERS, PEER_IDLE_S) == (8, 10.0)
    with pytest.raises(ValueError):
        PeerSet(0, 1.0)


# ------------------------------------------------------------------------------ UDP helpers
class Gcs:
    """A raw UDP ground station (255/190) talking to one vehicle; ``pump`` keeps it a live peer."""

    def __init__(self, port, signing=None, sysid=255):
        self.dest = ("127.0.0.1", port)
        self.mav = dialect.codec(sysid, 190, signing)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)

    def frame(self, msg):
        return dialect.pack(self.mav, msg)

    def send(self, msg):
        self.sock.sendto(self.frame(msg), self.dest)

    def heartbeat(self):
        self.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))

    def pump(self, seconds, heartbeat_s=0.3):
        """Receive for ``seconds`` of wall time, heartbeating; returns the messages."""
        got, end, next_hb = [], time.monotonic() + seconds, 0.0
        while True:
            now = time.monotonic()
            if now >= end:
                return got
            if now >= next_hb:
                self.heartbeat()
                next_hb = now + heartbeat_s
            r, _, _ = select.select([self.sock], [], [], min(0.02, end - now))
            for _ in range(1000 if r else 0):
                try:
                    data = self.sock.recv(65535)
                except BlockingIOError:
                    break
                got += [x for x in dialect.parse(self.mav, data) if not dialect.is_bad(x)]

    def close(self):
        self.sock.close()


def _count(msgs, type_, sysid=None):
    return sum(1 for x in msgs if x.get_type() == type_ and (sysid is None or x.get_srcSystem() == sysid))


def _drain(sock) -> int:
    n = 0
    for _ in range(100_000):
        try:
            sock.recv(65535)
        except (BlockingIOError, ConnectionRefusedError):
            return n
        n += 1
    return n


@contextlib.contextmanager
def endpoint_thread(vehicle, opts):
    """``run_endpoint`` in a thread; yields (port, counters); always stopped."""
    stop, opened, port, counters = threading.Event(), threading.Event(), [], {}

    def ready(conn):
        port.append(conn.port.getsockname()[1])
        opened.set()

    th = threading.Thread(target=lambda: counters.update(run_endpoint(vehicle, opts, stop, ready)), daemon=True)
    th.start()
    try:
        assert opened.wait(5.0), "vehicle did not open its socket"
        yield port[0], counters
    finally:
        stop.set()
        th.join(5.0)
        assert not th.is_alive()


def _free_udp_port():
    with contextlib.closing(socket.socket(socket.AF_INET, socket.SOCK_DGRAM)) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def vehicle_process(sysid, *extra):
    """`python -m sim.cli vehicle` on udpin:127.0.0.1:<free port>; yields (process, port); always stopped."""
    port = _free_udp_port()
    p = subprocess.Popen([PY, "-m", "sim.cli", "vehicle", "--sysid", str(sysid), "--connect", f"udpin:127.0.0.1:{port}",
                          "--log-level", "WARNING", *extra], cwd=ROOT, stdin=subprocess.DEVNULL,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        buf, end = b"", time.monotonic() + 60.0
        while b"ready" not in buf and time.monotonic() < end and p.poll() is None:
            r, _, _ = select.select([p.stderr], [], [], 0.2)
            if r:
                buf += os.read(p.stderr.fileno(), 4096)
        assert b"ready" in buf, f"vehicle did not start: {buf[-400:]!r}"
        yield p, port
    finally:
        if p.poll() is None:
            p.kill()
        p.wait(10)
        p.stderr.close()


@pytest.fixture(scope="module")
def plan(case1):
    from planner.schemes import get_scheme

    return get_scheme("fhf").plan(case1)


# ------------------------------------------------------------------------------ UDP
@pytest.mark.parametrize("flood", ["request_data_stream_65535_hz", "sim_tlm_hz_200_at_speedup_50"])
def test_a_flooded_vehicle_keeps_its_heartbeat_and_answers_an_upload(plan, flood):
    from mavlink_bridge.uploader import VehicleTarget, upload_plan

    sc = plan.scenario
    extra = [f"--home={sc.origin_lat_deg},{sc.origin_lon_deg},{sc.origin_alt_m}"]
    if flood == "sim_tlm_hz_200_at_speedup_50":
        extra += ["--speedup", "50", "--telemetry-hz", "200"]
    with vehicle_process(sc.alice_sysid, *extra) as (_, pa), vehicle_process(sc.jack_sysid, *extra) as (_, pj):
        gcs = {sc.alice_sysid: Gcs(pa), sc.jack_sysid: Gcs(pj)}
        try:
            for sysid, g in gcs.items():
                g.heartbeat()
                if flood == "request_data_stream_65535_hz":
                    g.send(m.MAVLink_request_data_stream_message(sysid, 1, 0, 65535, 1))
            got = {sysid: [] for sysid in gcs}
            end = time.monotonic() + 3.0
            while time.monotonic() < end:  # 3 s of wall time, both links pumped
                for sysid, g in gcs.items():
                    got[sysid] += g.pump(0.1)
            for sysid, msgs in got.items():
                assert _count(msgs, "HEARTBEAT", sysid) >= 2
                assert 0 < _count(msgs, "GLOBAL_POSITION_INT", sysid) <= 3.5 * STREAM_MAX_WALL_HZ + 10
            targets = [VehicleTarget("alice", f"udpout:127.0.0.1:{pa}", sc.alice_sysid),
                       VehicleTarget("jack", f"udpout:127.0.0.1:{pj}", sc.jack_sysid)]
            report = upload_plan(plan, targets, raise_on_error=False, deadline_s=90.0)
            assert report.ok, report.lines()
        finally:
            for g in gcs.values():
                g.close()


def test_two_thousand_senders_leave_the_peer_set_bounded_and_expiring_and_a_real_gcs_served():
    idle = 1.5  # short for the test; the default is PEER_IDLE_S
    v = Vehicle(VehicleConfig(sysid=1), m, sim_now=0.0, wall_now=time.monotonic())
    with endpoint_thread(v, EndpointOptions("udpin:127.0.0.1:0", peer_idle_s=idle)) as (port, counters):
        gcs = Gcs(port)
        senders = []
        try:
            assert _count(gcs.pump(1.2), "HEARTBEAT") >= 1
            frame = Gcs(port, sysid=200).frame(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, 8, 0, 0, 4, 3))
            for batch in range(20):  # 2000 sockets, one datagram each, in batches the vehicle can read
                for _ in range(100):
                    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    s.bind(("127.0.0.1", 0))
                    s.setblocking(False)
                    s.sendto(frame, ("127.0.0.1", port))
                    senders.append(s)
                gcs.pump(0.03)
            got = gcs.pump(1.0)
            answered = [s for s in senders if _drain(s) > 0]
            assert len(answered) <= MAX_PEERS - 1  # the GCS holds one place
            assert _count(got, "HEARTBEAT") >= 1
            got = gcs.pump(idle + 1.0)  # the senders fall silent and expire; the GCS does not
            assert _count(got, "HEARTBEAT") >= 2
            for s in senders:
                _drain(s)
            gcs.send(m.MAVLink_command_long_message(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0))
            got = gcs.pump(1.2)
            assert sum(_drain(s) for s in senders) == 0  # nothing for anyone who went quiet
            assert _count(got, "COMMAND_ACK") == 1 and _count(got, "AUTOPILOT_VERSION") == 1
            assert _count(got, "HEARTBEAT") >= 1
        finally:
            gcs.close()
            for s in senders:
                s.close()
    assert counters["peers_most"] <= MAX_PEERS
    assert counters["peers_refused"] >= 1000  # most of the 2000 (the kernel may drop some datagrams)
    assert counters["peers_expired"] >= len(answered) and counters["peers"] <= 1


def test_a_signed_udpin_vehicle_answers_only_senders_whose_signature_checked_out():
    v = Vehicle(VehicleConfig(sysid=1), m, sim_now=0.0, wall_now=time.monotonic())
    with endpoint_thread(v, EndpointOptions("udpin:127.0.0.1:0", signing_key=KEY)) as (port, counters):
        unsigned, wrong, signed = Gcs(port, sysid=201), Gcs(port, Signing(bytes(32)), 202), Gcs(port, Signing(KEY, 1))
        try:
            for g in (unsigned, wrong):
                g.heartbeat()  # a HEARTBEAT passes the signing policy unsigned, so it reaches the vehicle ...
                g.send(m.MAVLink_command_long_message(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0))
            got = signed.pump(2.0)
            assert _count(got, "HEARTBEAT") >= 1 and all(x.get_signed() for x in got)
            signed.send(m.MAVLink_command_long_message(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0))
            assert _count(signed.pump(0.5), "COMMAND_ACK") == 1
            assert _drain(unsigned.sock) == 0 and _drain(wrong.sock) == 0  # ... but makes no peer; commands dropped
        finally:
            for g in (unsigned, wrong, signed):
                g.close()
    assert counters["peers_most"] == 1 and counters["rejected_signature"] >= 2


def test_a_vehicle_process_under_a_telemetry_flood_exits_within_1_s_of_sigterm():
    with vehicle_process(1, "--speedup", "50", "--telemetry-hz", "200") as (p, port):
        gcs = Gcs(port)
        stop = threading.Event()

        def flood():  # requests whose answers are 36 PARAM_VALUEs each, as fast as we can, until stopped
            frame = gcs.frame(m.MAVLink_param_request_list_message(1, 1))
            end = time.monotonic() + 20.0
            while not stop.is_set() and time.monotonic() < end:
                for _ in range(50):
                    try:
                        gcs.sock.sendto(frame, gcs.dest)
                    except OSError:
                        pass
                _drain(gcs.sock)
                time.sleep(0.001)

        try:
            gcs.send(m.MAVLink_request_data_stream_message(1, 1, 0, 65535, 1))
            th = threading.Thread(target=flood, daemon=True)
            th.start()
            time.sleep(1.5)
            assert p.poll() is None
            t0 = time.monotonic()
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=1.0)
            except subprocess.TimeoutExpired:
                pass
            elapsed = time.monotonic() - t0
            assert p.poll() is not None, "still running 1 s after SIGTERM"
            assert elapsed < 1.0 and p.returncode in (0, 128 + signal.SIGTERM)
        finally:
            stop.set()
            th.join(5.0)
            gcs.close()
