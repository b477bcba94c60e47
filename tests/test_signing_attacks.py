"""MAVLink 2 signing under attack: a forged frame that poisons the stream table, and signed
frames replayed to a restarted vehicle (docs/mavlink.md, "Signing").

Layers: the sans-IO check on hand-built frames (good, bad signature, old timestamp, new stream
inside / outside the window), the state and its file, the codecs of both sides, then UDP
loopback (127.0.0.1 only) against sim's emulated vehicle in threads, and one vehicle process.
Every loop and wait is bounded in time; every vehicle, relay and process is stopped.
"""

import json
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from mavlink_bridge import dialect, signing_state
from mavlink_bridge.mission_protocol import MissionServer, Timeouts
from mavlink_bridge.signing import (PERSISTED_NEW_STREAM_WINDOW_S, SPEC_NEW_STREAM_WINDOW_S, VEHICLE_ALLOW_UNSIGNED,
                                    Signing, SigningError, timestamp_from_unix, vehicle_state_file)
from mavlink_bridge.signing_check import (MAX_TIMESTAMP, TICKS_PER_S, SigningState, Snapshot, Verdict,
                                          signature_block, verify)
from mavlink_bridge.signing_state import StateFile, read_state, write_state

M = dialect.load()
KEY = bytes(range(100, 132))
OTHER_KEY = bytes(32)
FAST = Timeouts(default_s=0.2, item_s=0.05, retries=5)
T0 = timestamp_from_unix(1.8e9)  # a fixed signing time for the pure tests
POISON_TS = (1 << 48) - 2
HB = (0, struct.pack("<IBBBBB", 0, 6, 8, 0, 4, 3), 50)  # HEARTBEAT: id, payload (GCS, INVALID, ACTIVE), crc_extra
ROOT = Path(__file__).resolve().parents[1]
GCS0 = (0, 255, 190)  # the stream of the GCS's link 0: (link id, sysid, compid)


def frame(msg=HB, *, key=KEY, link_id=0, ts=T0, sysid=255, compid=190, seq=0, signed=True) -> bytes:
    """A MAVLink 2 frame built by hand (not by pymavlink): header, payload, CRC, signature block."""
    msgid, payload, crc_extra = msg
    header = bytes([0xFD, len(payload), 0x01 if signed else 0x00, 0, seq, sysid, compid]) + msgid.to_bytes(3, "little")
    crc = M.x25crc(header[1:] + payload + bytes([crc_extra])).crc
    body = header + payload + struct.pack("<H", crc)
    return body + signature_block(key, body, link_id, ts) if signed else body


def forged(ts=POISON_TS, link_id=0, sysid=255, compid=190) -> bytes:
    """The attack frame: a HEARTBEAT with a wrong signature and a timestamp near the end of time."""
    return frame(key=OTHER_KEY, link_id=link_id, ts=ts, sysid=sysid, compid=compid)


# --- the check, on hand-built frames --------------------------------------------------------------
def test_hand_built_frame_is_what_pymavlink_signs_and_both_checks_accept_it():
    tx = dialect.codec(255, 190, Signing(KEY, link_id=1), signing_timestamp=T0)
    wire = dialect.pack(tx, M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    assert wire == frame(link_id=1, ts=T0)
    assert verify(KEY, wire, {}, T0, 0).ok
    plain = M.MAVLink(None, 1, 1)  # pymavlink's own check, untouched
    plain.signing.secret_key = KEY
    plain.signing.timestamp = T0
    (msg,) = plain.parse_buffer(frame(link_id=1, ts=T0))
    assert msg.get_type() == "HEARTBEAT" and msg._signed


def test_good_frame_is_accepted_and_advances_only_its_stream():
    st = SigningState(KEY, local=T0)
    c = st.check(frame(ts=T0 + 5))
    assert c.ok and c.stream == GCS0 and c.timestamp == T0 + 5
    assert st.streams == {GCS0: T0 + 5}
    assert st.local == T0 + 5  # a larger signed timestamp is adopted (spec)


def test_bad_signature_changes_no_state_whatever_its_timestamp():
    st = SigningState(KEY, local=T0)
    for link_id in (0, 1):
        c = st.check(forged(link_id=link_id))
        assert c.verdict is Verdict.BAD_SIGNATURE and c.timestamp == POISON_TS
    assert st.streams == {} and st.local == T0
    assert st.check(frame(ts=T0 + 1)).ok and st.check(frame(link_id=1, ts=T0 + 2)).ok


def test_old_or_repeated_timestamp_is_rejected_and_changes_nothing():
    st = SigningState(KEY, local=T0)
    assert st.check(frame(ts=T0 + 100)).ok
    for ts in (T0 + 100, T0 + 99, T0):
        assert st.check(frame(ts=ts)).verdict is Verdict.OLD_TIMESTAMP
    assert st.streams == {GCS0: T0 + 100}
    assert st.check(frame(ts=T0 + 100, link_id=2)).ok  # another link id is another stream


@pytest.mark.parametrize("window_s", [SPEC_NEW_STREAM_WINDOW_S, PERSISTED_NEW_STREAM_WINDOW_S])
def test_new_stream_is_accepted_inside_the_window_behind_our_clock_and_not_outside(window_s):
    w = int(window_s * TICKS_PER_S)
    st = SigningState(KEY, window_s=window_s, local=T0)
    assert st.check(frame(ts=T0 - w, sysid=1)).ok  # exactly the window behind: accepted
    assert st.check(frame(ts=T0 - w - 1, sysid=2)).verdict is Verdict.STALE_NEW_STREAM
    assert st.check(frame(ts=T0 + 10 ** 6, sysid=3)).ok  # ahead: accepted
    # the wall clock counts as our clock too: a 23 s old frame is stale for a 10 s window
    st = SigningState(KEY, window_s=window_s, local=0)
    old = T0 - 23 * TICKS_PER_S
    assert st.check(frame(ts=old), now_ticks=T0).verdict is (
        Verdict.STALE_NEW_STREAM if window_s < 23 else Verdict.OK)


def test_frames_that_are_not_signed_mavlink2_are_not_signed():
    st = SigningState(KEY, local=T0)
    good = frame()
    for bad in (frame(signed=False), good[:-1], good + b"\0", b"", bytes([0xFE]) + good[1:]):
        assert st.check(bad).verdict is Verdict.NOT_SIGNED
    assert st.streams == {}


def test_signing_clock_never_goes_back_and_follows_the_wall_clock():
    st = SigningState(KEY, local=T0)
    assert st.stamp() == T0
    st.used(T0 + 1)
    assert st.stamp(now_ticks=T0 - 500) == T0 + 1  # a wall clock that jumped back changes nothing
    assert st.stamp(now_ticks=T0 + 777) == T0 + 777
    assert st.stamp(now_ticks=MAX_TIMESTAMP + 10) == MAX_TIMESTAMP


# --- persistence -------------------------------------------------------------------------------------
def test_state_saves_bounds_before_it_accepts_beyond_them_about_once_per_lease():
    saved = []
    st = SigningState(KEY, local=T0, save=lambda s: saved.append(s) or True, lease_s=1.0)
    accepted = []
    for i in range(200):  # 2 s of a stream sending every 10 ms, our clock following the wall clock
        ts = T0 + i * 1000
        st.stamp(now_ticks=ts)
        c = st.check(frame(ts=ts + 1), now_ticks=ts)
        assert c.ok
        accepted.append(c.timestamp)
        # the last save (what a crash leaves) already covers everything accepted and signed
        assert saved[-1].streams[GCS0] >= max(accepted) and saved[-1].local > st.local - 1
    assert 2 <= len(saved) <= 6, len(saved)


def test_a_state_that_cannot_be_saved_rejects_frames_beyond_what_it_saved():
    ok = {"value": True}
    st = SigningState(KEY, local=T0, save=lambda s: ok["value"], lease_s=1.0)
    assert st.check(frame(ts=T0 + 10)).ok  # saved: bound T0 + 10 + 1 s
    ok["value"] = False
    assert st.check(frame(ts=T0 + 20)).ok  # still under the saved bound: no save needed
    c = st.check(frame(ts=T0 + 10 + 2 * TICKS_PER_S))
    assert c.verdict is Verdict.NOT_SAVED and st.streams[GCS0] == T0 + 20


def test_state_file_round_trip_other_key_and_malformed_files(tmp_path):
    p = tmp_path / "k.state"
    snap = Snapshot(T0 + 7, {(0, 255, 190): T0, (1, 255, 190): T0 + 3})
    write_state(p, KEY, snap, clean=True)
    doc = json.loads(p.read_text())
    assert doc["format"] == "a2g-isac signing state" and doc["version"] == 1 and doc["clean"] is True
    assert KEY.hex() not in p.read_text() and oct(p.stat().st_mode & 0o777) == "0o600"
    assert read_state(p, KEY) == snap
    assert read_state(p, OTHER_KEY) == Snapshot(T0 + 7, {})  # another key: the clock only
    assert read_state(tmp_path / "missing", KEY) is None
    for text, what in (("{", "not JSON"), ('{"format": "x"}', "not a"),
                       (p.read_text().replace(str(T0 + 7), "-1"), "local_timestamp")):
        p.write_text(text)
        with pytest.raises(SigningError, match=what):
            read_state(p, KEY)
    assert not list(tmp_path.glob(".*.tmp"))  # no temporary files left behind


def test_state_file_restores_streams_and_clock_and_is_one_process_at_a_time(tmp_path):
    p = tmp_path / "v.state"
    sf = StateFile.acquire(p, KEY, window_s=10, now_ticks=T0)
    assert sf.state.check(frame(ts=T0 + 50)).ok
    sf.state.stamp()
    crashed = read_state(p, KEY)  # what a crash now would leave: bounds at or beyond the truth
    assert crashed.streams[GCS0] >= T0 + 50 and crashed.local > T0
    with pytest.raises(SigningError, match="in use"):
        StateFile(p, KEY, 10, T0, 1.0)  # a second opener (another process has its own descriptor, too)
    assert StateFile.acquire(p, KEY, window_s=10, now_ticks=T0) is sf  # same process: shared
    sf.release()
    sf.release()
    assert str(p.resolve()) not in signing_state._registry
    assert json.loads(p.read_text())["clean"] is True
    again = StateFile.acquire(p, KEY, window_s=10, now_ticks=T0 - 10 ** 6)  # wall clock behind: clock kept
    try:
        assert again is not sf and again.state.local >= T0 + 50
        assert again.state.check(frame(ts=T0 + 50)).verdict is Verdict.OLD_TIMESTAMP
        assert again.state.check(frame(ts=T0 + 51)).ok
    finally:
        again.release()


def test_unwritable_state_file_is_an_error_at_start(tmp_path):
    with pytest.raises(SigningError, match="signing state"):
        StateFile.acquire(tmp_path / "no" / "such" / "dir.state", KEY, window_s=10, now_ticks=T0)


# --- the codecs of both sides ---------------------------------------------------------------------------
def test_pymavlink_alone_is_poisoned_by_one_forged_heartbeat():
    """The bug this module works around (pymavlink 2.4.50): the reproduction, without our check."""
    plain = M.MAVLink(None, 1, 1)
    plain.robust_parsing = True
    plain.signing.secret_key = KEY
    plain.signing.timestamp = T0
    plain.signing.allow_unsigned_callback = lambda _m, i: i in VEHICLE_ALLOW_UNSIGNED
    plain.parse_buffer(forged())
    assert plain.signing.stream_timestamps == {GCS0: POISON_TS}
    (msg,) = plain.parse_buffer(frame(_request_list(), ts=T0 + 1))
    assert msg.get_type() == "BAD_DATA"


def _request_list():
    """MISSION_REQUEST_LIST to 1/1: id, payload (mission_type 0 trimmed, as MAVLink 2 does), crc_extra."""
    return (M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, bytes([1, 1]), M.MAVLink_mission_request_list_message.crc_extra)


@pytest.mark.parametrize("side", ["vehicle", "gcs"])
def test_forged_frames_leave_both_codecs_unpoisoned(side):
    if side == "vehicle":
        rx = dialect.codec(1, 1, Signing(KEY, allow_unsigned=VEHICLE_ALLOW_UNSIGNED), signing_timestamp=T0)
        peer = dict(sysid=255, compid=190)
    else:  # the GCS accepts nothing unsigned; the attacker pretends to be vehicle 1
        rx = dialect.codec(255, 190, Signing(KEY), signing_timestamp=T0)
        peer = dict(sysid=1, compid=1)
    for link_id in (0, 1):
        (got,) = dialect.parse(rx, forged(link_id=link_id, **peer))
        assert got.get_type() == ("HEARTBEAT" if side == "vehicle" else "BAD_DATA")  # allow-listed unsigned, or not
    assert rx.signing.stream_timestamps == {} and rx.signing.timestamp == T0
    assert rx.a2g_signing.verdicts[Verdict.BAD_SIGNATURE] == 2
    for link_id in (0, 1):
        (got,) = dialect.parse(rx, frame(_request_list(), link_id=link_id, ts=T0 + 1, **peer))
        assert got.get_type() == "MISSION_REQUEST_LIST", got
    (again,) = dialect.parse(rx, frame(_request_list(), ts=T0 + 1, **peer))
    assert again.get_type() == "BAD_DATA"  # and a replay is still refused


def test_codec_signing_clock_follows_the_wall_clock_given():
    wall = {"t": 1.8e9}
    tx = dialect.codec(255, 190, Signing(KEY), signing_clock=lambda: wall["t"])
    a = dialect.pack(tx, M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    wall["t"] += 2.0
    b = dialect.pack(tx, M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    ts = [int.from_bytes(f[-12:-6], "little") for f in (a, b)]
    assert ts[0] == timestamp_from_unix(1.8e9) and ts[1] == timestamp_from_unix(1.8e9 + 2.0)
    wall["t"] -= 100.0  # the wall clock jumps back: timestamps still increase
    c = dialect.pack(tx, M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    assert int.from_bytes(c[-12:-6], "little") == ts[1] + 1


# --- UDP loopback against sim's vehicle ------------------------------------------------------------------
class SignedVehicle:
    """sim's emulated vehicle on udpin:127.0.0.1:<free port>, signing with ``key``, state in ``state``."""

    def __init__(self, sysid, key, state=None, origin=(-35.363261, 149.165230, 584.0)):
        from mavlink_bridge.beam_table import BeamTableServer
        from sim.endpoint import EndpointOptions, run_endpoint
        from sim.vehicle import Vehicle, VehicleConfig

        lat, lon, alt = origin
        cfg = VehicleConfig(sysid=sysid, home_lat_deg=lat, home_lon_deg=lon, home_alt_m=alt)
        ms = MissionServer(sysid, 1, timeouts=FAST)
        ms.set_home(int(round(lat * 1e7)), int(round(lon * 1e7)), alt)
        self.vehicle = Vehicle(cfg, dialect.load(), mission_server=ms, table_server=BeamTableServer(sysid, 191, timeouts=FAST),
                               sim_now=0.0, wall_now=time.monotonic())
        self.stop = threading.Event()
        opened = threading.Event()
        self.port = None
        self.counters = {}

        def ready(conn):
            self.port = conn.port.getsockname()[1]
            opened.set()

        opts = EndpointOptions("udpin:127.0.0.1:0", signing_key=key, signing_state=None if state is None else str(state))
        self.thread = threading.Thread(target=lambda: self.counters.update(run_endpoint(self.vehicle, opts, self.stop, ready)),
                                       daemon=True)
        self.thread.start()
        assert opened.wait(5.0), "vehicle did not open its socket"

    @property
    def conn(self):
        return f"udpout:127.0.0.1:{self.port}"

    def close(self):
        self.stop.set()
        self.thread.join(5.0)
        assert not self.thread.is_alive()


class RecordingRelay:
    """GCS <-> relay <-> vehicle, keeping every GCS datagram with its arrival time (the attacker's capture)."""

    def __init__(self, vehicle_port):
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.vehicle = ("127.0.0.1", vehicle_port)
        self.gcs = None
        self.captured = []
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
                    self.gcs = addr
                    self.captured.append((time.monotonic(), data))
                    self.back.sendto(data, self.vehicle)
                elif self.gcs is not None:
                    self.front.sendto(data, self.gcs)

    def close(self):
        self.stop.set()
        self.thread.join(5.0)
        self.front.close()
        self.back.close()


def replay(captured, port, max_gap_s=0.2):
    """Send the captured datagrams to 127.0.0.1:port with their original spacing (gaps capped)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        prev = None
        for t, data in captured:
            if prev is not None:
                time.sleep(min(max(t - prev, 0.0), max_gap_s))
            prev = t
            s.sendto(data, ("127.0.0.1", port))


def wait_until(cond, timeout_s):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


@pytest.fixture
def fleet():
    made = []

    def make(cls, *a, **kw):
        obj = cls(*a, **kw)
        made.append(obj)
        return obj

    yield make
    for obj in reversed(made):
        try:
            obj.close()
        except Exception:  # noqa: BLE001 - already closed
            pass


@pytest.mark.parametrize("persisted", [False, True])
def test_forged_heartbeats_do_not_lock_the_gcs_out_of_a_signed_vehicle(case1, fleet, tmp_path, persisted):
    from planner.schemes import get_scheme
    from mavlink_bridge.mission_encoding import encode_mission
    from mavlink_bridge.uploader import VehicleTarget, upload_plan

    plan = get_scheme("fhf").plan(case1)
    origin = (case1.origin_lat_deg, case1.origin_lon_deg, case1.origin_alt_m)
    states = {s: tmp_path / f"v{s}.state" if persisted else None for s in (case1.alice_sysid, case1.jack_sysid)}
    alice, jack = (fleet(SignedVehicle, s, KEY, states[s], origin) for s in (case1.alice_sysid, case1.jack_sysid))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as attacker:
        attacker.bind(("127.0.0.1", 0))
        for v in (alice, jack):
            for link_id in (0, 1):
                attacker.sendto(forged(link_id=link_id), ("127.0.0.1", v.port))
            # read (as unsigned, allow-listed GCS heartbeats) before the GCS says anything
            assert wait_until(lambda: v.vehicle._gcs == (255, 190), 5.0)
    targets = [VehicleTarget("alice", alice.conn, case1.alice_sysid), VehicleTarget("jack", jack.conn, case1.jack_sysid)]
    report = upload_plan(plan, targets, timeouts=FAST, signing=Signing(KEY))
    assert report.ok, report.lines()
    assert alice.vehicle.mission_server.items() == encode_mission(plan, "alice")
    for v in (alice, jack):
        v.close()
    if persisted:
        for s, p in states.items():
            ts = [row["timestamp"] for row in json.loads(p.read_text())["streams"]]
            assert ts and max(ts) < POISON_TS // 2


def _signed_gcs(conn, sysid=1):
    from mavlink_bridge.link import GroundStation, VehicleLink

    return GroundStation([VehicleLink("v", conn, sysid, signing=Signing(KEY))])


def _mission():
    from mavlink_bridge.items import MissionItem

    return [MissionItem(i, 3, 16, param2=0.5, x=int(-353632610 + 300 * i), y=1491652300, z=50.0) for i in range(5)]


def _capture(fleet, vehicle, op):
    relay = fleet(RecordingRelay, vehicle.port)
    gs = _signed_gcs(relay.conn)
    with gs:
        res = gs.run({"v": [op]}, deadline_s=20)
    assert res["v"][-1].outcome.ok, res["v"][-1].outcome.message()
    relay.close()
    return relay.captured


def test_signed_upload_replayed_to_a_restarted_vehicle_is_not_stored(fleet, tmp_path):
    from mavlink_bridge import mission

    state = tmp_path / "key.sysid1.state"
    first = fleet(SignedVehicle, 1, KEY, state)
    captured = _capture(fleet, first, lambda: mission.upload_op(_mission(), (1, 1), timeouts=FAST))
    assert len(first.vehicle.mission_server.items()) == 5
    first.close()
    seen = max(int.from_bytes(d[-12:-6], "little") for _, d in captured)
    rows = json.loads(state.read_text())["streams"]
    assert [r["timestamp"] for r in rows if (r["link_id"], r["system"], r["component"]) == (0, 255, 190)] == [seen]

    # control: the same capture stored by a restarted vehicle that keeps no state (what pymavlink alone does)
    forgetful = fleet(SignedVehicle, 1, KEY, None)
    replay(captured, forgetful.port)
    assert wait_until(lambda: len(forgetful.vehicle.mission_server.items()) == 5, 5.0), "the replay itself is broken"

    restarted = fleet(SignedVehicle, 1, KEY, state)
    replay(captured, restarted.port)
    assert not wait_until(lambda: restarted.vehicle.mission_server.items(), 1.5)
    # the owner of the key still gets in
    gs = _signed_gcs(restarted.conn)
    with gs:
        res = gs.run({"v": [lambda: mission.upload_op(_mission()[:3], (1, 1), timeouts=FAST)]}, deadline_s=20)
    assert res["v"][-1].outcome.ok, res["v"][-1].outcome.message()
    assert len(restarted.vehicle.mission_server.items()) == 3
    restarted.close()
    assert restarted.counters["rejected_signature"] > 0


def test_signed_arm_replayed_to_a_restarted_vehicle_does_not_arm_it(fleet, tmp_path):
    from mavlink_bridge.command import arm_op

    state = tmp_path / "key.sysid1.state"
    first = fleet(SignedVehicle, 1, KEY, state)
    captured = _capture(fleet, first, lambda: arm_op((1, 1), timeouts=FAST))
    assert first.vehicle.armed
    first.close()

    forgetful = fleet(SignedVehicle, 1, KEY, None)
    replay(captured, forgetful.port)
    assert wait_until(lambda: forgetful.vehicle.armed, 5.0), "the replay itself is broken"

    restarted = fleet(SignedVehicle, 1, KEY, state)
    assert not restarted.vehicle.armed
    replay(captured, restarted.port)
    assert not wait_until(lambda: restarted.vehicle.armed, 1.5)


def test_vehicle_process_keeps_its_state_beside_the_key_and_refuses_an_unwritable_one(tmp_path):
    kf = tmp_path / "key.bin"
    kf.write_bytes(KEY)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    base = [sys.executable, "-m", "sim.cli", "vehicle", "--sysid", "3", "--connect", f"udpin:127.0.0.1:{port}",
            "--signing-key", str(kf), "--log-level", "WARNING"]
    bad = subprocess.run(base + ["--signing-state", str(tmp_path / "missing" / "s.state")], capture_output=True,
                         text=True, timeout=60, cwd=ROOT, env=env)
    assert bad.returncode == 2 and "signing state" in bad.stderr and "Traceback" not in bad.stderr
    p = subprocess.Popen(base, stderr=subprocess.PIPE, cwd=ROOT, env=env)
    try:
        end = time.monotonic() + 30
        line = b""
        while time.monotonic() < end and b"ready" not in line:
            line = p.stderr.readline()
            if not line and p.poll() is not None:
                break
        assert b"ready" in line, line
        state = vehicle_state_file(kf, 3)
        assert state == tmp_path / "key.bin.sysid3.state" and state.exists()
    finally:
        p.send_signal(signal.SIGTERM)
        try:
            code = p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            code = p.wait(5)
    assert code == 0
    doc = json.loads(state.read_text())
    assert doc["clean"] is True and doc["local_timestamp"] > timestamp_from_unix(time.time() - 60)
