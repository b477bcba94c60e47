"""ArduPilot's own DataFlash logs through the one reader: a real ArduCopter 4.5.7 SITL flight (tests/fixtures/
ardupilot-copter-fence.BIN, made by tests/fixtures/make_ardupilot_log.py: GUIDED, a commanded BRAKE, a fence breach
that switches to BRAKE, LAND) read into the FlightLog our emulator's logs give, checked against the log's raw
messages read independently (pymavlink's DFReader and pymap3d, no project code)."""

from pathlib import Path

import numpy as np
import pymap3d
import pytest
from pymavlink import DFReader, mavutil

from mavlink_bridge.geodesy import Origin
from sim.flightlog import AUTOPILOT_ARDUPILOT, FlightLogError, behaviour_codes, read_flight_log
from sim.verify import safety_checks

FIXTURE = Path(__file__).parent / "fixtures" / "ardupilot-copter-fence.BIN"
MISSION = Origin(-35.363261, 149.165230, 584.0)  # SITL's --home: the mission's origin


@pytest.fixture(scope="module")
def data():
    return FIXTURE.read_bytes()


@pytest.fixture(scope="module")
def log(data):
    return read_flight_log(data, origin=MISSION)


@pytest.fixture(scope="module")
def raw():
    """The fixture's messages as DFReader gives them, per type: a list of dicts."""
    r = DFReader.DFReader_binary(str(FIXTURE), zero_time_base=True)
    out = {}
    while True:
        m = r.recv_match(type=["POS", "SIM", "MODE", "ARM", "ERR", "ORGN"])
        if m is None:
            break
        out.setdefault(m.get_type(), []).append(m.to_dict())
    r.close()
    return out


def test_the_fixture_is_small_and_the_log_says_what_it_is(data, log):
    assert len(data) < 300_000
    assert log.autopilot == AUTOPILOT_ARDUPILOT and log.label == "ArduCopter V4.5.7 (2a3dc4b7)" and log.sysid == 1
    assert log.source == "truth" and log.truth_pos_m is not None and log.estimate_pos_m is not None
    assert log.period_s == pytest.approx(0.04, abs=1e-4)  # SIM2 (400 Hz in SITL) thinned to 25 Hz in the fixture
    assert log.origin == MISSION and log.home == Origin(-35.363261, 149.1652299, 584.09)  # ORGN Type 1 (degE7, cm)
    assert np.all(np.diff(log.t_s) > 0)
    assert np.all(log.beam_slot == -1) and np.all(log.seq == -1)  # ArduPilot logs no beam slot; no mission: no CMD


def test_arducopter_modes_map_to_the_behaviour_codes_in_the_order_they_were_flown(log, raw):
    modes = [(m["ModeNum"], m["Rsn"]) for m in raw["MODE"]]
    assert modes == [(0, 26), (4, 2), (4, 2), (17, 2), (4, 2), (17, 10), (9, 2)]  # STABILIZE..GUIDED..BRAKE..LAND
    runs = log.mode[np.r_[True, log.mode[1:] != log.mode[:-1]]].tolist()
    assert runs == [0, 2, 0, 2, 4, 0]  # hold, offboard, hold (commanded BRAKE), offboard, geofence hold, hold (LAND)
    t_fence = next(m["TimeUS"] for m in raw["MODE"] if m["Rsn"] == 10) / 1e6
    k = int(np.searchsorted(log.t_s, t_fence))
    assert log.mode[k] == 4 and log.mode[k - 1] == 2


def test_every_arducopter_mode_has_a_behaviour_and_the_reason_marks_failsafes_and_fences():
    nums = np.array(sorted(mavutil.mode_mapping_acm))
    code = behaviour_codes(nums, np.full(len(nums), 2))  # GCS_COMMAND
    names = [mavutil.mode_mapping_acm[n] for n in nums]
    assert dict(zip(names, code.tolist())) == {n: 2 if n == "GUIDED" else 1 if n == "AUTO" else 0 for n in names}
    assert behaviour_codes([5, 17, 6, 9, 4, 3], [10, 10, 5, 3, 5, 10]).tolist() == [4, 4, 3, 3, 2, 1]


def test_positions_are_enu_relative_to_the_origin_given_and_match_the_raw_messages(log, raw):
    # a hand-computed point: the last POS sample before the commanded BRAKE (the copter had stopped 10 m east at
    # 10 m), its geodetic position through pymap3d
    t_brake = next(m["TimeUS"] for m in raw["MODE"] if m["ModeNum"] == 17)
    p = [p for p in raw["POS"] if p["TimeUS"] < t_brake][-1]
    e, n, u = pymap3d.geodetic2enu(p["Lat"], p["Lng"], p["Alt"], MISSION.lat_deg, MISSION.lon_deg, MISSION.alt_m)
    assert (e, n, u) == pytest.approx((10.0, 0.0, 10.0), abs=1.0)  # where the copter was sent
    est = [np.interp(p["TimeUS"] / 1e6, log.t_s, log.estimate_pos_m[:, k]) for k in range(3)]
    assert est == pytest.approx([e, n, u], abs=0.005)  # hovering: interpolating onto SIM2's times moves < 5 mm
    # the truth (SIM2, NED metres) against SIM's true latitude/longitude, through pymap3d
    sim = raw["SIM"]
    ts = np.array([s["TimeUS"] for s in sim]) / 1e6
    ok = (ts > log.t_s[0]) & (ts < log.t_s[-1])
    enu = np.stack(pymap3d.geodetic2enu(np.array([s["Lat"] for s in sim]), np.array([s["Lng"] for s in sim]),
                                        np.array([s["Alt"] for s in sim]), MISSION.lat_deg, MISSION.lon_deg,
                                        MISSION.alt_m), axis=1)[ok]
    truth = np.stack([np.interp(ts[ok], log.t_s, log.truth_pos_m[:, k]) for k in range(3)], axis=1)
    err = np.abs(truth - enu)
    assert np.median(err[:, :2]) < 0.02 and np.median(err[:, 2]) < 0.05  # degE7 and float32 rounding
    # truth and estimate both there, and apart by what SITL's EKF gets wrong
    d = log.truth_pos_m - log.estimate_pos_m
    assert np.nanmax(np.hypot(d[:, 0], d[:, 1])) < 1.0 and np.nanmedian(np.abs(d[:, 2])) < 0.5


def test_another_origin_moves_every_position_by_where_that_origin_is(data, log):
    north = Origin(MISSION.lat_deg + 100.0 / 111_000.0, MISSION.lon_deg, MISSION.alt_m - 2.0)  # ~100 m north, 2 m lower
    moved = read_flight_log(data, origin=north)
    shift = np.array(pymap3d.geodetic2enu(MISSION.lat_deg, MISSION.lon_deg, MISSION.alt_m, north.lat_deg,
                                          north.lon_deg, north.alt_m))
    assert np.allclose(moved.pos_m - log.pos_m, shift, atol=0.01)
    default = read_flight_log(data)  # the log's EKF origin: ORGN Type 0, 0.09 m above SITL's home
    assert default.origin == Origin(-35.363261, 149.1652299, 584.09)
    assert np.allclose(default.pos_m[:, 2], log.pos_m[:, 2] - 0.09, atol=0.01)


def test_arming_and_the_fence_breach_come_from_arm_and_err(log, raw):
    arm = [(a["TimeUS"] / 1e6, a["ArmState"]) for a in raw["ARM"]]
    assert [s for _, s in arm] == [1, 0]
    t_on, t_off = arm[0][0], arm[1][0]
    assert not log.armed[log.t_s < t_on].any() and log.armed[(log.t_s >= t_on) & (log.t_s < t_off)].all()
    assert not log.armed[log.t_s >= t_off].any()
    breach = next(e["TimeUS"] / 1e6 for e in raw["ERR"] if e["Subsys"] == 9 and e["ECode"] != 0)
    first = log.t_s[np.argmax(log.fence_breach)]
    assert log.fence_breach.any() and breach <= first < breach + log.period_s + 1e-6 and not log.crashed.any()
    no_crash, fence = safety_checks(log, "alice", t0_s=40.0)
    assert no_crash.passed and not fence.passed
    assert "GEOFENCE: alice breached its geofence at t = 75.49 s" in fence.detail


def test_logs_of_other_ardupilot_vehicles_are_refused_by_name(data):
    plane = data.replace(b"ArduCopter V4.5.7", b"ArduPlane  V4.5.7")
    with pytest.raises(FlightLogError, match="only ArduCopter's mode numbers are mapped"):
        read_flight_log(plane)
