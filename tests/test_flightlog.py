"""The onboard flight log and the MAVLink log protocol: the recorder and its DataFlash log read back through
pymavlink's DFReader (and mavlogdump), the log server and the GCS operations on a fake clock, then a server <-> GCS
pair through real codecs over lossy, duplicating, reordering links, and one loopback-UDP download.  ArduPilot's own
logs through the same reader: tests/test_flightlog_ardupilot.py."""

import math
import random
import select
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mavlink_bridge import dialect
from mavlink_bridge.dataflash_read import read_dataflash
from mavlink_bridge.geodesy import Origin, geodetic2enu
from mavlink_bridge.log_formats import PAYLOAD_FORMATS, VEHICLE_FORMATS
from mavlink_bridge.log_protocol import (LOG_DATA_BYTES, TO_END, LogDownloadOp, LogEntry, LogError, LogFetchOp,
                                         LogListOp, LogResult, LogServer, missing_runs)
from mavlink_bridge.mission_protocol import Result, Timeouts
from sim.flightlog import AUTOPILOT_EMULATOR, FlightLogError, FlightLogRecorder, read_flight_log

M = dialect.load()
V = (1, 1)
GCS = (255, 190)
FAST = Timeouts(default_s=0.2, item_s=0.05, retries=5)
HOME = (-35.363261, 149.165230, 584.0)
ROOT = Path(__file__).resolve().parents[1]


def flown(seconds=30.0, period_s=0.02, **kw):
    """A recorder after a made-up flight: a 10 m/s leg east, climbing, the vehicle stepping to the grid."""
    rec = FlightLogRecorder(period_s, sysid=1, compid=1, home_lat_deg=HOME[0], home_lon_deg=HOME[1],
                            home_alt_m=HOME[2], label="alice", **kw)
    while rec.next_due_s <= seconds + 1e-9:
        t = rec.next_due_s
        rec.record(t, (10.0 * t, 0.5 * t, min(t, 20.0)), (10.0, 0.5, 1.0 if t < 20 else 0.0), 2 if t > 2 else 0,
                   int(t // 5), int(t // 0.5) if t > 1 else -1, t > 0.5)
    return rec


# --- recorder, and its DataFlash log read back ----------------------------------------------------------
def test_records_land_on_the_grid_when_the_vehicle_steps_to_next_due():
    rec = FlightLogRecorder(0.02)
    rng = random.Random(4)
    t, events = 0.0, 0.0
    while t < 10.0:  # the vehicle's own events at random times, plus the recorder's grid points
        events = events if events > t else t + rng.uniform(0.001, 0.05)
        t = min(events, rec.next_due_s)
        rec.record(t, (t, 0, 0), (1, 0, 0), 0, 0, -1, True)
    log = read_flight_log(rec.to_bytes())
    k = np.arange(len(log))
    assert len(log) == 501 and np.array_equal(np.rint(log.t_s * 1e6), k * 20_000)  # the grid 0..10 s, whole us
    assert log.period_s == 0.02 and log.source == "truth" and log.autopilot == AUTOPILOT_EMULATOR


def test_calls_between_grid_points_are_ignored_and_a_jump_keeps_one_record():
    rec = FlightLogRecorder(0.02)
    assert rec.record(0.0, (0, 0, 0), (0, 0, 0), 0, 0, -1, False)
    assert not rec.record(0.019, (0, 0, 0), (0, 0, 0), 0, 0, -1, False)
    assert rec.next_due_s == pytest.approx(0.02)
    assert rec.record(0.1, (1, 0, 0), (0, 0, 0), 0, 0, -1, False)  # skipped 0.02..0.08: one record at 0.1
    assert rec.next_due_s == pytest.approx(0.12)
    assert np.allclose(read_flight_log(rec.to_bytes()).t_s, [0.0, 0.1])


_coord = st.floats(-5e4, 5e4, allow_nan=False)
_state = st.tuples(st.tuples(_coord, _coord, st.floats(0, 5e3)), st.tuples(_coord, _coord, _coord),
                   st.integers(0, 4), st.integers(0, 65535), st.integers(-1, 32767), st.booleans(), st.booleans(),
                   st.booleans())


@settings(max_examples=40, deadline=None)
@given(states=st.lists(_state, min_size=1, max_size=30), period=st.sampled_from([0.02, 0.01, 0.004]),
       sysid=st.integers(0, 255), label=st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=24))
def test_what_was_recorded_reads_back_through_dfreader_to_the_documented_precision(states, period, sysid, label):
    rec = FlightLogRecorder(period, sysid=sysid, compid=1, home_lat_deg=HOME[0], home_lon_deg=HOME[1],
                            home_alt_m=HOME[2], label=label)
    for pos, vel, mode, seq, slot, armed, crashed, outside in states:
        assert rec.record(rec.next_due_s, pos, vel, mode, seq, slot, armed, crashed, outside)
    log = read_flight_log(rec.to_bytes())
    pos, vel, mode, seq, slot, armed, crashed, outside = (np.array(c) for c in zip(*states))
    assert len(log) == len(states) and log.sysid == sysid and log.label == (f"a2g-isac emulator: {label}" if label else "a2g-isac emulator")
    assert np.array_equal(log.t_s, np.rint(np.arange(len(states)) * period * 1e6) / 1e6)  # whole microseconds
    assert np.array_equal(log.pos_m, pos) and np.array_equal(log.truth_pos_m, pos)  # SIM2: float64, exact
    assert np.array_equal(log.vel_mps, vel.astype(np.float32))  # SIM2 velocity: float32
    assert np.array_equal(log.mode, mode) and np.array_equal(log.seq, seq) and np.array_equal(log.beam_slot, slot)
    assert np.array_equal(log.armed, armed) and np.array_equal(log.crashed, crashed)
    assert np.array_equal(log.fence_breach, outside)
    est = log.estimate_pos_m  # POS: degE7 (<= 0.56 cm north, less east) and float32 AMSL altitude
    assert np.all(np.abs(est[:, :2] - pos[:, :2]) <= 0.0056)
    assert np.all(np.abs(est[:, 2] - pos[:, 2]) <= 2.0 ** -24 * (HOME[2] + pos[:, 2]) + 1e-9)
    assert log.origin == Origin(*HOME) and log.home == Origin(*HOME) and log.t_s.flags.writeable is False


def test_a_long_log_grows_past_the_first_chunk_and_keeps_every_record():
    rec = flown(200.0)  # 10,001 records: the preallocated arrays doubled twice
    log = rec.snapshot()
    assert len(log) == len(rec) == 10001
    assert np.allclose(log.pos_m[:, 0], 10.0 * log.t_s) and log.pos_m[-1, 2] == 20.0
    assert log.armed[0] == False and log.armed[-1] == True  # noqa: E712
    assert "10001 truth samples at 50 Hz" in repr(log)


def test_packing_is_incremental_and_the_bytes_are_the_same_as_packing_at_once():
    a, b = flown(3.0), flown(3.0)
    a.to_bytes()  # packs the first 151 records now, the rest later
    while a.next_due_s <= 6.0 + 1e-9:
        t = a.next_due_s
        for r in (a, b):
            r.record(t, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), 1, 7, 3, True)
    assert a.to_bytes() == b.to_bytes() and a.to_bytes() is a.to_bytes()  # cached until something new


def test_the_cap_stops_recording_and_the_log_says_what_was_dropped():
    rec = FlightLogRecorder(0.02, max_records=5, home_lat_deg=HOME[0], home_lon_deg=HOME[1], home_alt_m=HOME[2])
    kept = [rec.record(rec.next_due_s, (0, 0, 0), (0, 0, 0), 0, 0, -1, False) for _ in range(8)]
    assert kept == [True] * 5 + [False] * 3 and rec.capped and rec.dropped == 3 and len(rec._buf) == 5
    log = read_flight_log(rec.to_bytes())
    assert len(log) == 5 and log.dropped_messages == 9  # DSF.Dp: POS, SIM2, A2GV of 3 grid points
    assert "9 messages dropped" in repr(log)
    assert FlightLogRecorder(0.02).max_records == 360000  # 2 h at 50 Hz by default


def test_modes_arming_and_parameter_changes_are_written_where_they_change():
    rec = flown(1.0, params=[("SIM_START_T", 0.0, 0.0)])
    rec.param(1.0, "SIM_START_T", 12.5, 0.0)
    lt = read_dataflash(rec.to_bytes(), ["MODE", "ARM", "PARM", "ORGN", "MSG"])
    assert lt["MODE"]["TimeUS"].tolist() == [0] and lt["MODE"]["Mode"].tolist() == [5]  # hold: LOITER, no change
    assert lt["ARM"]["TimeUS"].tolist() == [0, 520_000] and lt["ARM"]["ArmState"].tolist() == [0, 1]
    assert lt["ARM"]["Method"].tolist() == [100, 1]  # the state at the log's start, then a MAVLink arming
    assert list(lt["PARM"]["Name"]) == ["MAV_SYS_ID", "SIM_START_T", "SIM_START_T"]
    assert lt["PARM"]["Value"].tolist() == [1.0, 0.0, 12.5] and lt["PARM"]["TimeUS"].tolist()[-1] == 1_000_000
    assert lt["ORGN"]["Type"].tolist() == [0, 1] and lt["ORGN"]["Lat"].tolist() == [HOME[0]] * 2
    assert list(lt["MSG"]["Message"]) == ["a2g-isac emulator: alice",
                                          "MODE.Mode: ArduCopter mode number; MODE.ModeNum: PX4's nav_state"]


def test_an_emulator_log_read_relative_to_another_origin_goes_through_geodetic_coordinates():
    rec = flown(10.0)
    own = read_flight_log(rec.to_bytes())
    same = read_flight_log(rec.to_bytes(), origin=Origin(*HOME))
    assert np.array_equal(own.pos_m, same.pos_m)  # the log's home: its own frame, as recorded
    other = Origin(HOME[0] + 1e-4, HOME[1] - 2e-4, 580.0)  # 11 m south... of it, 18 m east, 4 m lower
    moved = read_flight_log(rec.to_bytes(), origin=other)
    assert moved.origin == other
    e, n, u = geodetic2enu(HOME[0], HOME[1], HOME[2], other)  # where home is in the other frame
    assert np.allclose(moved.pos_m[0], (e, n, u), atol=1e-6)
    d = moved.pos_m - own.pos_m
    assert np.allclose(d, d[0], atol=0.01)  # a shift (100 m of flight: rotation and curvature below 1 cm)
    assert np.allclose(moved.estimate_pos_m, moved.truth_pos_m, atol=0.01)


def test_a_log_without_home_has_no_estimate_and_refuses_another_origin():
    rec = FlightLogRecorder(0.02)
    rec.record(0.0, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), 0, 0, -1, False)
    log = read_flight_log(rec.to_bytes())
    assert log.origin is None and log.estimate_pos_m is None and np.array_equal(log.pos_m, [[1.0, 2.0, 3.0]])
    with pytest.raises(FlightLogError, match="no ORGN"):
        read_flight_log(rec.to_bytes(), origin=Origin(*HOME))


def test_bad_inputs_are_refused_with_the_allowed_range():
    with pytest.raises(ValueError, match="period_s: got 0.05"):
        FlightLogRecorder(0.05)
    rec = FlightLogRecorder()
    with pytest.raises(ValueError, match="mode 300"):
        rec.record(0.0, (0, 0, 0), (0, 0, 0), 300, 0, -1, False)
    assert rec.next_due_s == 0.0  # the refused call did not consume the grid point
    with pytest.raises(ValueError, match="label"):
        FlightLogRecorder(label="x" * 60)


def test_track_and_window_feed_verify():
    log = flown(10.0).snapshot()
    tr = log.track()
    assert len(tr) == len(log) and np.array_equal(tr.enu_m, log.pos_m) and tr.vel_mps.dtype == float
    w = log.window(2.0, 3.0)
    assert w.t_s[0] == pytest.approx(2.0) and w.t_s[-1] == pytest.approx(3.0) and len(w) == 51
    assert w.sysid == log.sysid and w.label == log.label and len(w.estimate_pos_m) == 51
    assert log.slot_at([0.0, 1.25, 100.0]).tolist() == [-1, 2, 20]  # the latest row at or before; the last after


# --- malformed input ---------------------------------------------------------------------------------
def test_malformed_logs_raise_flight_log_errors_that_say_what_is_wrong():
    data = flown(1.0).to_bytes()
    for bad, what in [(b"", "empty"), (b"ULog\x01\x12" + data[6:], "not a DataFlash log"),
                      (data[:500], "no SIM2 \\(true state\\) or POS"),
                      (data[:89] + b"\xa3\x95\x80" + struct.pack("<BB4s16s64s", 7, 0, b"XXXX", b"", b"") + data[89:],
                       "FMT of 'XXXX' \\(type 7\\) declares 0 bytes per message; its format '' needs 3")]:
        with pytest.raises(FlightLogError, match=what):
            read_flight_log(bad)
    assert isinstance(FlightLogError("x"), ValueError)
    log = read_flight_log(data[:-10])  # a cut-off tail: the complete messages are read
    assert len(log) == len(read_flight_log(data)) and log.mode[-1] == log.mode[-2]
    rec = flown(1.0)
    back = rec.to_bytes()
    t = np.rint(rec.records()["t_s"] * 1e6).astype(np.uint64)
    i = back.index(struct.pack("<Q", int(t[10])), len(back) // 3)  # a SIM2/POS time set back
    with pytest.raises(FlightLogError, match=r"TimeUS goes back"):
        read_flight_log(back[:i] + struct.pack("<Q", 0) + back[i + 8:])


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.one_of(st.binary(max_size=600), st.binary(max_size=400).map(lambda b: b"\xa3\x95\x80" + b)))
def test_random_bytes_give_a_flight_log_error_and_nothing_else(data):
    try:
        read_flight_log(data)
    except FlightLogError:
        pass


@pytest.fixture(scope="module")
def short_log():
    return flown(1.0).to_bytes()


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(edits=st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)), min_size=1, max_size=8),
       cut=st.floats(0.05, 1.0))
def test_a_corrupted_emulator_log_reads_or_fails_with_a_flight_log_error(short_log, edits, cut):
    data = bytearray(short_log[:max(3, int(len(short_log) * cut))])
    for where, value in edits:
        data[int(where * len(data))] = value
    try:
        log = read_flight_log(bytes(data))
    except FlightLogError:
        return
    assert len(log.t_s) == len(log.pos_m) == len(log.mode) == len(log.armed)


# --- what users see: tools and docs ------------------------------------------------------------------------
def test_mavlogdump_prints_the_emulator_log(tmp_path):
    rec = flown(2.0)
    path = tmp_path / "flightlog-alice.BIN"
    path.write_bytes(rec.to_bytes())
    tool = Path(sys.executable).parent / "mavlogdump.py"
    if not tool.exists():
        pytest.skip(f"pymavlink's mavlogdump.py is not installed next to {sys.executable}")
    out = subprocess.run([sys.executable, str(tool), "--types", "POS", str(path)], capture_output=True, text=True,
                         timeout=60, check=True).stdout
    lines = [ln for ln in out.splitlines() if " POS {" in ln]
    assert len(lines) == len(rec) == 101
    assert "Lat : -35.363261, Lng : 149.16523, Alt : 584.0" in lines[0]
    verbose = subprocess.run([sys.executable, str(tool), "--types", "SIM2", "--verbose", str(path)],
                             capture_output=True, text=True, timeout=60, check=True).stdout
    assert "PN" in verbose and "m/s" in verbose  # units from FMTU


def test_every_message_we_write_is_documented_with_its_columns():
    doc = (ROOT / "docs" / "flight-log.md").read_text()
    for f in {f.name: f for f in VEHICLE_FORMATS + PAYLOAD_FORMATS}.values():
        row = next((ln for ln in doc.splitlines() if ln.startswith(f"| `{f.name}` |")), None)
        assert row is not None, f"docs/flight-log.md has no row for {f.name}"
        for col in f.columns:
            assert f"`{col}`" in row, f"docs/flight-log.md: {f.name} row lacks column {col}"


# --- the vehicle's logs: one per arming, ArduPilot's mode numbers ------------------------------------------
def test_each_arming_starts_a_log_that_begins_armed_in_the_vehicle_s_mode_numbers():
    from sim.vehicle import Vehicle, VehicleConfig

    for autopilot, mode, num in (("px4", 5, 4), ("ardupilot", 5, 5)):  # AUTO.LOITER = LOITER, nav_state 4
        v = Vehicle(VehicleConfig(sysid=3, autopilot=autopilot, start_enu_m=(0, 0, 10)), M)
        v.tick(1.0, 1.0)
        assert v._cmd_arm([1, 0, 0, 0, 0, 0, 0], []) == M.MAV_RESULT_ACCEPTED
        v.tick(1.5, 1.5)
        (ps,) = dialect.parse(dialect.codec(3, 1), dialect.pack(dialect.codec(*GCS), M.MAVLink_param_set_message(
            3, 1, b"SIM_START_T", 12.5, M.MAV_PARAM_TYPE_REAL32)))
        v.receive(ps, 1.5, 1.5)
        v.tick(2.0, 2.0)
        (_, _, boot), (_, _, armed) = v.logs()
        b = read_dataflash(boot, ["ARM", "MODE"])
        a = read_dataflash(armed, ["ARM", "MODE", "PARM"])
        start = a["PARM"]["Name"] == "SIM_START_T"
        assert a["PARM"]["Value"][start].tolist() == [0.0, 12.5] and a["PARM"]["TimeUS"][start][-1] == 1_500_000
        assert b["ARM"]["ArmState"].tolist() == [0] and a["ARM"]["ArmState"].tolist() == [1]
        assert a["ARM"]["TimeUS"][0] == 1_000_000 and a["ARM"]["Method"].tolist() == [1]
        assert (a["MODE"]["Mode"][0], a["MODE"]["ModeNum"][0]) == (mode, num)
        assert read_flight_log(armed).armed.all() and read_flight_log(armed).sysid == 3


# --- the log protocol: pure helpers and the server alone ---------------------------------------------
def test_missing_runs_are_coalesced_across_small_gaps():
    have = np.array([1, 0, 0, 1, 0, 1, 1, 1, 0, 1], bool)
    assert missing_runs(have).tolist() == [[1, 3], [4, 5], [8, 9]]
    assert missing_runs(have, merge_gap=1).tolist() == [[1, 5], [8, 9]]
    assert missing_runs(have, merge_gap=3).tolist() == [[1, 9]]
    assert missing_runs(np.ones(4, bool)).shape == (0, 2)


class Wire:
    """Messages through real codecs, so source ids and the wire format are exercised."""

    def __init__(self):
        self.gcs, self.veh = dialect.codec(*GCS), dialect.codec(*V)

    def up(self, *msgs):
        return [m for x in msgs for m in dialect.parse(self.veh, dialect.pack(self.gcs, x))]

    def down(self, msgs):
        return [m for x in msgs for m in dialect.parse(self.gcs, dialect.pack(self.veh, x))]


def test_no_logs_is_one_entry_with_id_zero():
    srv, w = LogServer(1, 1, lambda: []), Wire()
    (req,) = w.up(M.MAVLink_log_request_list_message(1, 1, 0, 0xFFFF))
    out = srv.receive(req, 0.0)
    assert out.handled and [(m.id, m.num_logs, m.last_log_num, m.size) for m in out.send] == [(0, 0, 0, 0)]
    assert srv.deadline is None and not srv.busy
    op = LogListOp(V, timeouts=FAST)
    op.start(0.0)
    (entry,) = w.down(out.send)
    done = op.receive(entry, 0.01).done
    assert done.ok and done.items == () and op.entries == ()


def test_server_streams_ceil_count_over_90_pieces_in_rate_limited_bursts():
    data = bytes(range(256)) * 4  # 1024 bytes: 11 full pieces and one of 34
    srv, w = LogServer(1, 1, lambda: [(1, 1_700_000_000, data)], burst=5, interval_s=0.01), Wire()
    (lst,) = w.up(M.MAVLink_log_request_list_message(1, 1, 0, 0xFFFF))
    (e,) = srv.receive(lst, 0.0).send
    assert (e.id, e.num_logs, e.last_log_num, e.time_utc, e.size) == (1, 1, 1, 1_700_000_000, 1024)
    (req,) = w.up(M.MAVLink_log_request_data_message(1, 1, 1, 0, TO_END))
    got = list(srv.receive(req, 0.005).send)  # the rate limit allows a burst 10 ms after the entry
    assert got == [] and srv.deadline == pytest.approx(0.01)
    t = 0.01
    while srv.deadline is not None:
        burst = srv.tick(t).send
        assert len(burst) <= 5 and srv.tick(t + 0.001).send == ()  # at most one burst per interval
        got += burst
        t += 0.01
    assert len(got) == math.ceil(1024 / 90) and [m.count for m in got] == [90] * 11 + [34]
    assert b"".join(bytes(m.data[:m.count]) for m in got) == data and [m.ofs for m in got] == list(range(0, 1024, 90))
    # a bounded request, one past the end, and one replacing another
    (part,) = w.up(M.MAVLink_log_request_data_message(1, 1, 1, 900, 100))
    assert [(m.ofs, m.count) for m in srv.receive(part, 1.0).send] == [(900, 90), (990, 10)]
    (past,) = w.up(M.MAVLink_log_request_data_message(1, 1, 1, 1024, 90))
    assert [(m.ofs, m.count) for m in srv.receive(past, 2.0).send] == [(1024, 0)]
    a, b = w.up(M.MAVLink_log_request_data_message(1, 1, 1, 0, TO_END),
                M.MAVLink_log_request_data_message(1, 1, 1, 450, 180))
    srv.receive(a, 3.0)
    assert [m.ofs for m in srv.receive(b, 3.001).send] == [] and [m.ofs for m in srv.tick(3.01).send] == [450, 540]
    (end,) = w.up(M.MAVLink_log_request_end_message(1, 1))
    assert srv.receive(end, 4.0).handled and srv.deadline is None and srv._logs is None


def test_server_ignores_other_targets_and_other_messages():
    srv, w = LogServer(1, 1, lambda: []), Wire()
    other, hb = w.up(M.MAVLink_log_request_list_message(2, 1, 0, 0xFFFF), M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    assert not srv.receive(other, 0.0).handled and not srv.receive(hb, 0.0).handled


def test_a_download_session_sees_one_snapshot_of_a_growing_log():
    rec = flown(5.0)
    calls = []

    def provider():
        calls.append(len(rec))
        return [(1, 0, rec.to_bytes())]

    srv = LogServer(1, 1, provider)
    pair = Pair(srv)
    listing = pair.run(LogListOp(V, timeouts=FAST))
    size = listing.items[0].size_bytes
    for _ in range(100):  # the vehicle keeps flying and recording
        rec.record(rec.next_due_s, (0, 0, 0), (0, 0, 0), 0, 0, -1, True)
    op = LogDownloadOp(V, 1, size, timeouts=FAST)
    assert pair.run(op).ok and len(op.data) == size and len(calls) == 1
    assert len(read_flight_log(op.data)) == calls[0]


# --- GCS <-> server in memory, through codecs --------------------------------------------------------
class Pair:
    """One GCS operation against a :class:`LogServer` on a made-up clock, through real codecs and a
    seeded link that drops (``loss``, only messages ``lossy(msg)`` selects), duplicates and reorders."""

    def __init__(self, server, loss=0.0, dup=0.0, reorder=0.0, seed=0, latency_s=0.002, lossy=None):
        self.server = server
        self.rng = random.Random(seed)
        self.loss, self.dup, self.reorder, self.latency = loss, dup, reorder, latency_s
        self.lossy = lossy or (lambda msg: True)
        self.wire = Wire()
        self.t = 0.0
        self.gone = False  # the vehicle stops answering
        self.stats = {"sent": 0, "dropped": 0, "duplicated": 0, "log_data": 0}

    def _queue(self, q, msgs, codec):
        for m in msgs:
            self.stats["sent"] += 1
            self.stats["log_data"] += m.get_type() == "LOG_DATA"
            if self.lossy(m) and self.rng.random() < self.loss:
                self.stats["dropped"] += 1
                continue
            frame = dialect.pack(codec, m)
            delay = self.latency * (1 + (5 * self.rng.random() if self.rng.random() < self.reorder else 0))
            q.append((self.t + delay, frame))
            if self.rng.random() < self.dup:
                self.stats["duplicated"] += 1
                q.append((self.t + 2 * delay, frame))

    def run(self, op, limit_s=60.0):
        up, down = [], []
        self._queue(up, op.start(self.t).send, self.wire.gcs)
        settle = 0.02  # after the end, deliver what is in flight (LOG_REQUEST_END)
        while (not op.done or settle > 0) and self.t < limit_s:
            settle -= 0.001 if op.done else 0.0
            self.t += 0.001
            for q, rx, handler, back, tx in ((up, self.wire.veh, self.server.receive, down, self.wire.veh),
                                             (down, self.wire.gcs, op.receive, up, self.wire.gcs)):
                due = sorted((x for x in q if x[0] <= self.t), key=lambda x: x[0])
                for x in due:
                    q.remove(x)
                    for m in dialect.parse(rx, x[1]):
                        out = handler(m, self.t).send
                        if not (self.gone and handler == self.server.receive):
                            self._queue(back, out, tx)
            if not self.gone:
                self._queue(down, self.server.tick(self.t).send, self.wire.veh)
            self._queue(up, op.tick(self.t).send, self.wire.gcs)
        return op.outcome


@pytest.fixture(scope="module")
def log_bytes():
    return flown(60.0).to_bytes()  # 3,001 records, 312 kB: 3,463 LOG_DATA


def test_a_multi_kilobyte_log_downloads_byte_exact_and_reads_back(log_bytes):
    srv = LogServer(1, 1, lambda: [(1, 1_700_000_000, log_bytes)])
    pair = Pair(srv)
    op = LogFetchOp(V, timeouts=FAST)
    out = pair.run(op)
    assert out.ok, out.message()
    assert out.data == op.data == log_bytes and out.entry == LogEntry(1, 1_700_000_000, len(log_bytes))
    assert out.items == (out.entry,) and op.download.stats["requests"] == 1  # no loss: one request
    assert pair.stats["log_data"] == math.ceil(len(log_bytes) / LOG_DATA_BYTES)
    assert srv._logs is None  # LOG_REQUEST_END ended the session
    log = read_flight_log(out.data)
    assert len(log) == 3001 and log.label == "a2g-isac emulator: alice" and log.t_s[-1] == pytest.approx(60.0)


def test_twenty_percent_of_log_data_dropped_still_arrives_byte_exact(log_bytes):
    srv = LogServer(1, 1, lambda: [(1, 0, log_bytes)])
    pair = Pair(srv, loss=0.2, seed=7, lossy=lambda m: m.get_type() == "LOG_DATA")
    op = LogFetchOp(V, timeouts=FAST)
    out = pair.run(op)
    assert out.ok, out.message()
    assert out.data == log_bytes and pair.stats["dropped"] > 300
    n = math.ceil(len(log_bytes) / LOG_DATA_BYTES)
    assert op.download.stats["requests"] > 1 and pair.stats["log_data"] < 2.5 * n  # re-requested the gaps only


@pytest.mark.parametrize("seed", range(4))
def test_lossy_duplicating_reordering_link_still_downloads_exactly(log_bytes, seed):
    srv = LogServer(1, 1, lambda: [(1, 0, log_bytes[:20_000]), (2, 0, log_bytes)])
    pair = Pair(srv, loss=0.1, dup=0.2, reorder=0.3, seed=seed)
    op = LogFetchOp(V, 1, timeouts=FAST)
    out = pair.run(op)
    assert out.ok, out.message()
    assert out.data == log_bytes[:20_000] and [e.log_id for e in out.items] == [1, 2]
    assert pair.stats["duplicated"] > 0 and op.download.stats["duplicates"] > 0


def test_duplicated_and_reordered_pieces_alone_are_harmless():
    data = bytes(random.Random(1).randbytes(1000))
    op = LogDownloadOp(V, 1, 1000, timeouts=FAST)
    op.start(0.0)
    w = Wire()
    pieces = [M.MAVLink_log_data_message(1, o, min(90, 1000 - o), data[o:o + 90].ljust(90, b"\0"))
              for o in range(0, 1000, 90)]
    order = pieces[::-1] + pieces[3:6]
    outs = [op.receive(m, 0.001 * i) for i, m in enumerate(w.down(order))]
    assert op.done and op.data == data and sum(o.done is not None for o in outs) == 1
    assert [m.get_type() for m in outs[11].send] == ["LOG_REQUEST_END"]
    assert all(not o.send and o.done is None for o in outs[-3:])  # late duplicates after completion: ignored


def test_the_server_gone_mid_download_ends_in_a_timeout_that_says_how_far_it_got(log_bytes):
    srv = LogServer(1, 1, lambda: [(1, 0, log_bytes)])
    pair = Pair(srv)
    op = LogFetchOp(V, timeouts=FAST)
    orig = srv.tick

    def tick(now):  # the vehicle disappears after about 400 pieces
        if srv.stats["log_data"] > 400:
            pair.gone = True
        return orig(now)

    srv.tick = tick
    out = pair.run(op)
    assert out.result is Result.TIMEOUT and out.heard and op.data is None
    msg = LogError("Alice (sysid 1)", out).args[0]
    assert msg.startswith("Alice (sysid 1): log download failed at step 'log 1 download: waiting for LOG_DATA': "
                          "no answer from the vehicle")
    assert f"of {len(log_bytes)} bytes" in msg and "nothing new after 5 re-requests, 0.05 s each" in msg


def test_a_vehicle_that_never_answers_times_out_listing():
    srv = LogServer(1, 1, lambda: [])
    pair = Pair(srv)
    pair.gone = True
    out = pair.run(LogFetchOp(V, timeouts=FAST))
    assert out.result is Result.TIMEOUT and not out.heard
    assert "no LOG_ENTRY after 5 retries, 0.2 s each" in out.message()
    assert LogError("v", out).result is LogResult.TIMEOUT


def test_no_log_or_a_wrong_id_fails_clearly_and_a_changed_log_is_detected(log_bytes):
    out = Pair(LogServer(1, 1, lambda: [])).run(LogFetchOp(V, timeouts=FAST))
    assert out.result is Result.ERROR and "the vehicle lists no logs" in out.message()
    assert LogError("v", out).result is LogResult.NOT_FOUND
    out = Pair(LogServer(1, 1, lambda: [(1, 0, b"abc")])).run(LogFetchOp(V, 4, timeouts=FAST))
    assert "log 4 is not on the vehicle (it lists 1)" in out.message()
    srv = LogServer(1, 1, lambda: [(1, 0, log_bytes)])
    out = Pair(srv).run(LogDownloadOp(V, 1, 1000, timeouts=FAST))  # listed smaller than it is
    assert out.result is Result.PROTOCOL_ERROR and "changed since it was listed" in out.detail
    out = Pair(srv).run(LogDownloadOp(V, 1, len(log_bytes) + 500, timeouts=FAST))  # listed larger
    assert out.result is Result.PROTOCOL_ERROR and f"ends at byte {len(log_bytes)}" in out.detail
    out = Pair(srv).run(LogDownloadOp(V, 9, 100, timeouts=FAST))
    assert out.result is Result.ERROR and "no data for log 9" in out.detail
    out = Pair(srv).run(LogDownloadOp(V, 0, 100, timeouts=FAST))
    assert out.result is Result.INVALID_INPUT and "log id 0" in out.detail


def test_an_empty_log_downloads_at_once():
    op = LogDownloadOp(V, 1, 0)
    out = op.start(0.0)
    assert out.done.ok and op.data == b"" and [m.get_type() for m in out.send] == ["LOG_REQUEST_END"]


def test_log_messages_survive_the_wire_with_all_90_data_bytes():
    w = Wire()
    payload = bytes(range(1, 80)) + bytes(11)  # trailing zeros: MAVLink 2 trims them on the wire
    (got,) = w.down([M.MAVLink_log_data_message(65535, 0xFFFFFFFE - 90, 90, payload)])
    assert (got.id, got.ofs, got.count) == (65535, 0xFFFFFFFE - 90, 90) and bytes(got.data) == payload
    (short,) = w.down([M.MAVLink_log_data_message(2, 180, 7, b"1234567" + bytes(83))])
    assert short.count == 7 and bytes(short.data[:7]) == b"1234567" and len(short.data) == 90
    (entry,) = w.down([M.MAVLink_log_entry_message(3, 3, 3, 0xFFFFFFFF, 0xFFFFFFFE)])
    assert (entry.id, entry.num_logs, entry.last_log_num, entry.time_utc, entry.size) == (3, 3, 3, 2**32 - 1, 2**32 - 2)
    (req,) = w.up(M.MAVLink_log_request_data_message(1, 1, 7, 450, TO_END))
    assert (req.target_system, req.id, req.ofs, req.count) == (1, 7, 450, 0xFFFFFFFF)
    assert req.get_srcSystem() == 255 and got.get_srcSystem() == 1


# --- loopback UDP -----------------------------------------------------------------------------------
class UdpLogVehicle:
    """A LogServer behind a UDP socket on 127.0.0.1 (a thread stopped by close(); every wait bounded)."""

    def __init__(self, logs):
        self.server = LogServer(1, 1, lambda: logs)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        mav, peer = dialect.codec(*V), None
        while not self.stop.is_set():
            now = time.monotonic()
            d = self.server.deadline
            r, _, _ = select.select([self.sock], [], [], 0.02 if d is None else min(max(d - now, 0.0), 0.02))
            out = []
            if r:
                data, peer = self.sock.recvfrom(65535)
                for m in dialect.parse(mav, data):
                    if not dialect.is_bad(m):
                        out += self.server.receive(m, time.monotonic()).send
            out += self.server.tick(time.monotonic()).send
            for m in out:
                if peer is not None:
                    self.sock.sendto(dialect.pack(mav, m), peer)

    def close(self):
        self.stop.set()
        self.thread.join(5.0)
        self.sock.close()
        assert not self.thread.is_alive()


def test_ground_station_downloads_a_log_over_loopback_udp(log_bytes):
    from mavlink_bridge.link import GroundStation, VehicleLink

    veh = UdpLogVehicle([(1, 1_700_000_000, log_bytes)])
    try:
        link = VehicleLink("alice", f"udpout:127.0.0.1:{veh.port}", 1, 1)
        seen = []
        with GroundStation([link]) as gs:
            t0 = time.monotonic()
            res = gs.run({"alice": [lambda: LogFetchOp(V, timeouts=FAST)]}, deadline_s=20.0,
                         progress=lambda name, p: seen.append(p.done))
        (job,) = res["alice"]
        assert job.outcome.ok, job.outcome.message()
        assert job.outcome.data == log_bytes and time.monotonic() - t0 < 10.0
        assert seen and seen[-1] == len(log_bytes) and len(seen) <= 110  # progress every 1 %, not per message
    finally:
        veh.close()
