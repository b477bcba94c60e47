"""ArduPilot as a first-class vehicle, without SITL: the profile's exact read-back, the limits, the take-off and
landing operations and their refusals, the legs around the mission, the tracking model and its inverse, the
stream's clock tracking and the log window's framing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavlink_bridge import dialect
from mavlink_bridge.autopilots import PROFILES, LimitError, profile_for
from mavlink_bridge.flight_ops import GuidedTakeoffOp, LandOp, ParamReadOp
from mavlink_bridge.items import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_WAYPOINT, MissionItem
from mavlink_bridge.transfer_results import Result

m = dialect.load()
AP = profile_for(3)


@pytest.fixture(scope="module")
def case1_flyable_plan():
    from planner.scenario import load_scenario
    from planner.schemes import get_scheme

    from tests.conftest import MISSIONS

    return get_scheme("fhf_bf").plan(load_scenario(MISSIONS / "case1-flyable.yaml"))


# --- the profile -----------------------------------------------------------------------------------------
def test_the_heartbeat_picks_the_profile():
    assert profile_for(3).name == "ardupilot" and profile_for(12).name == "px4" and profile_for(0).name == "generic"
    assert AP.home_at_seq0 is True and AP.boots_on_ground and AP.offboard_mode == ((1.0, 4.0, 0.0), 4)
    assert AP.hold_mode[1] == 4 and AP.land_mode[1] == 9  # GUIDED holds; LOITER would follow SITL's RC sticks
    assert PROFILES["px4"].offboard_mode[1] == 6 << 16


def test_arducopter_storage_is_modelled_exactly_and_nothing_looser():
    wp = MissionItem(1, 3, MAV_CMD_NAV_WAYPOINT, param1=2.7, param2=0.5, param3=0.0, param4=math.nan, x=-353632610,
                     y=1491652300, z=119.99999)
    speed = MissionItem(2, 2, MAV_CMD_DO_CHANGE_SPEED, param1=1.0, param2=12.5, param3=-1.0)
    s = AP.stored_item(wp)
    assert (s.param1, s.param2, s.param3, s.param4) == (2.0, 0.0, 0.0, 0.0)  # whole seconds (uint16), 2-4 zero
    assert s.z == pytest.approx(119.99, abs=1e-5)  # float32 cm, truncated as C converts
    assert AP.stored_item(speed).frame == 0 and AP.stored_item(speed).param2 == speed.param2
    home = MissionItem(0, 0, MAV_CMD_NAV_WAYPOINT, x=1, y=2, z=584.0)
    up = [home, wp, speed]
    down = [MissionItem(0, 0, 16, x=3, y=4, z=584.09), s, AP.stored_item(speed)]
    assert AP.compare_mission(up, down, skip_seq0=True) == []
    off = [down[0], MissionItem(**{**s.__dict__, "x": s.x + 1}), down[2]]  # one degE7: a difference
    assert AP.compare_mission(up, off, skip_seq0=True) == ["seq 1: x -353632610 != -353632609"]
    assert PROFILES["px4"].stored_item(wp) is wp


def test_the_limits_come_from_what_is_streamed_and_an_impossible_one_is_refused():
    p = AP.limit_params("Alice", v_max_mps=21.0, a_max_mps2=6.6, j_max_mps3=23.0, lean_deg=58.1, mission_j_mps3=10.0)
    assert p == {"WPNAV_SPEED": 2310.0, "WPNAV_ACCEL": 1320.0, "PSC_JERK_XY": 46.0, "ANGLE_MAX": 6400.0, "WPNAV_JERK": 10.0}
    assert AP.limit_params("Alice", v_max_mps=2.0, a_max_mps2=None, j_max_mps3=None, lean_deg=5.0)["ANGLE_MAX"] == 3000.0
    with pytest.raises(LimitError, match="Alice: the plan needs ANGLE_MAX = 8600"):
        AP.limit_params("Alice", v_max_mps=20.0, a_max_mps2=5.0, j_max_mps3=10.0, lean_deg=80.2)
    assert PROFILES["generic"].limit_params("x", v_max_mps=20, a_max_mps2=5, j_max_mps3=10, lean_deg=60) == {}


# --- take-off and landing, against a scripted autopilot ------------------------------------------------------
class Copter:
    """Answers like ArduCopter: arming is refused (with its STATUSTEXT) until ``ready_after`` s."""

    def __init__(self, ready_after=3.0, alt=0.0):
        self.ready_after, self.alt, self.armed, self.climbing = ready_after, alt, False, None
        self.mav = dialect.codec(1, 1)

    def _msg(self, msg):
        return dialect.parse(self.mav, dialect.pack(self.mav, msg))[0]

    def answer(self, msg, t):
        out = []
        if msg.get_type() == "COMMAND_LONG":
            cmd = int(msg.command)
            res = 0
            if cmd == 400:
                if t < self.ready_after:
                    res = 4
                    out.append(self._msg(m.MAVLink_statustext_message(4, b"PreArm: Need Position Estimate")))
                else:
                    self.armed = True
            elif cmd == 22:
                self.climbing = float(msg.param7) if self.armed else None
                res = 0 if self.armed else 4
            elif cmd == 176 and int(msg.param2) == 9:
                self.climbing = 0.0
            out.append(self._msg(m.MAVLink_command_ack_message(cmd, res, 0, 0, 255, 190)))
        return out

    def tick(self, t, dt):
        if self.climbing is not None:
            self.alt += max(-2.5 * dt, min(2.5 * dt, self.climbing - self.alt))
            if self.climbing == 0.0 and self.alt < 0.01:
                self.armed = False
        hb = self._msg(m.MAVLink_heartbeat_message(2, 3, 128 if self.armed else 0, 4, 3, 3))
        pos = self._msg(m.MAVLink_global_position_int_message(int(t * 1e3), 0, 0, 0, int(self.alt * 1000), 0, 0, 0, 0))
        return [hb, pos]


def _drive(op, copter, t_end=400.0, dt=0.05):
    t = 0.0
    out = op.start(t)
    while op.outcome is None and t < t_end:
        for msg in out.send:
            for reply in copter.answer(msg, t):
                op.receive(reply, t)
        t += dt
        for msg in copter.tick(t, dt):
            op.receive(msg, t)
        out = op.tick(t)
    return op.outcome


def test_take_off_waits_for_the_pre_arm_checks_then_climbs_to_the_altitude():
    c = Copter(ready_after=3.0)
    o = _drive(GuidedTakeoffOp((1, 1), 20.0, mode_params=AP.offboard_mode[0], ready_s=30.0), c)
    assert o.ok and c.armed and abs(c.alt - 20.0) < 0.5


def test_a_refused_arming_is_one_line_with_what_the_autopilot_said():
    c = Copter(ready_after=1e9)
    o = _drive(GuidedTakeoffOp((1, 1), 20.0, mode_params=AP.offboard_mode[0], ready_s=5.0), c)
    assert not o.ok and o.result is Result.ERROR and o.step == "arm (pre-arm checks)"
    assert "the vehicle said: PreArm: Need Position Estimate" in o.message() and "\n" not in o.message()


def test_landing_waits_until_the_copter_disarmed_itself():
    c = Copter(ready_after=0.0)
    assert _drive(GuidedTakeoffOp((1, 1), 10.0, mode_params=AP.offboard_mode[0]), c).ok
    assert _drive(LandOp((1, 1), 10.0, mode_params=AP.land_mode[0]), c).ok and not c.armed


def test_a_parameter_the_autopilot_does_not_know_times_out():
    op = ParamReadOp("NOT_A_PARAM", (1, 1))
    t, out = 0.0, op.start(0.0)
    while op.outcome is None and t < 10:
        t += 0.1
        op.tick(t)
    assert op.outcome.result is Result.TIMEOUT and op.value is None


# --- the legs around the mission -----------------------------------------------------------------------------
def test_a_transit_is_a_rest_to_rest_straight_leg_within_its_limits():
    from planner.transit import transit

    tr = transit([0, -20, 120], [0, 0, 120], -10.0, limits=(5.0, 2.0, 4.0))
    t = np.linspace(-11, tr.t_end + 1, 2000)
    p, v, a = tr.sample(t)
    assert np.allclose(p[0], [0, -20, 120]) and np.allclose(p[-1], [0, 0, 120]) and np.allclose(p[:, 0], 0)
    assert np.max(np.linalg.norm(v, axis=1)) <= 5.0 + 1e-6 and np.max(np.linalg.norm(a, axis=1)) <= 2.0 + 1e-6
    longer = transit([0, -20, 120], [0, 0, 120], 0.0, duration_s=2 * tr.duration_s)
    assert longer.duration_s == pytest.approx(2 * tr.duration_s)


def test_the_legs_are_refused_when_they_would_break_d_min(case1):
    from planner.schemes import get_scheme
    from sim.fly_guided import ApproachRefused, approach

    plan = get_scheme("fhf").plan(case1)
    refs = {u: plan.reference(u) for u in ("alice", "jack")}
    # both hover at the same height and must cross each other's path to their starts: no order keeps 20 m
    hover = {"alice": (0.0, 30.0, 110.0), "jack": (0.0, -30.0, 110.0)}
    landing = {"alice": (100.0, -20.0, 120.0), "jack": (100.0, 20.0, 100.0)}
    with pytest.raises(ApproachRefused, match="d_min 20 m"):
        approach(plan, refs, hover, landing, limits=(5.0, 2.0, 4.0))
    ok = approach(plan, refs, {"alice": (0.0, -20.0, 120.0), "jack": (0.0, 20.0, 100.0)}, landing, limits=(5.0, 2.0, 4.0))
    assert ok.min_separation_m >= 20.0 and ok.start_s < 0 < plan.scenario.t_s < ok.end_s


# --- the tracking model and its inverse ------------------------------------------------------------------
def test_without_drag_and_lag_the_loop_tracks_a_consistent_command_exactly():
    from planner.tracking import Airframe, track

    af = Airframe("none", thrust_lag_s=1e-4, lean_max_deg=88.0)
    t = np.arange(0, 5, 0.01)
    p = np.stack([2 * t ** 2, np.zeros_like(t)], 1)
    v = np.stack([4 * t, np.zeros_like(t)], 1)
    a = np.stack([np.full_like(t, 4.0), np.zeros_like(t)], 1)
    r = track(af, t, p, v, a)
    assert np.max(np.abs(r["pos"] - p)) < 0.02


def test_compensation_makes_the_model_fly_the_plan_and_is_deterministic(case1_flyable_plan):
    from planner.tracking import ARDUCOPTER_SITL, compensate, track

    ref = case1_flyable_plan.reference("alice")
    c1, c2 = compensate(ref, ARDUCOPTER_SITL), compensate(ref, ARDUCOPTER_SITL)
    assert c1.uncompensated_error_m > 2.0 and c1.predicted_error_m < 0.05
    t = np.arange(-2, 12, 0.01)
    assert np.array_equal(c1.sample(t)[0], c2.sample(t)[0])
    # outside the fade the stream is the plain reference, and its jerk stays that of a smooth feed-forward
    far = np.array([-3.0, 15.0])
    assert np.allclose(c1.sample(far)[0], ref.sample(far)[0])
    _, _, acc = c1.sample(t)
    assert np.max(np.linalg.norm(np.gradient(acc[:, :2], t, axis=0), axis=1)) < 40.0
    p, v, a = c1.sample(t)
    fl = track(ARDUCOPTER_SITL, t, p[:, :2], v[:, :2], a[:, :2], limits=False)  # compensate learns without the lean limit
    inside = (t >= 0) & (t <= case1_flyable_plan.scenario.t_s)
    assert np.max(np.linalg.norm(fl["pos"][inside] - ref.sample(t[inside])[0][:, :2], axis=1)) < 0.05


# --- the stream's clock ------------------------------------------------------------------------------------
def test_the_drift_tracker_learns_a_clock_that_runs_slower_than_assumed():
    from mavlink_bridge.timesync import ClockMap, DriftTracker

    true_rate, offset = 3.96, 100.0  # a SITL asked for 4x that runs at 3.96x
    tr = DriftTracker(ClockMap(offset, 4.0), interval_s=0.19)
    mav = dialect.codec(1, 1)
    for k in range(40):
        now = k * 0.2
        req = tr.request(now)
        assert req is not None
        reply = m.MAVLink_timesync_message(int((offset + true_rate * (now + 0.001)) * 1e9), req.ts1)
        tr.receive(dialect.parse(mav, dialect.pack(mav, reply))[0], now + 0.002)
    assert tr.clock.rate == pytest.approx(true_rate, rel=1e-4)
    assert tr.clock.vehicle_s(10.0) == pytest.approx(offset + true_rate * 10.0, abs=2e-3)


# --- the log window's framing --------------------------------------------------------------------------------
def test_a_window_is_framed_at_a_message_and_learns_formats_written_on_the_way():
    from mavlink_bridge.dataflash import DataFlashWriter, Format
    from sim.log_window import _cut, _lengths, _whole, time_span

    pos = Format(130, "POS", "QLLf", "TimeUS,Lat,Lng,Alt")
    w = DataFlashWriter([pos])
    for k in range(50):
        w.write("POS", 1_000_000 + k * 100_000, -35.0, 149.0, 584.0)
    head = w.to_bytes()
    # later in the log: more POS, then the FMT of a type first logged mid-flight (ArduPilot's way), then both
    w2 = DataFlashWriter([Format(131, "LATE", "QB", "TimeUS,V"), pos])
    h1, h2 = len(DataFlashWriter([pos]).to_bytes()), len(DataFlashWriter([Format(131, "LATE", "QB", "TimeUS,V"), pos]).to_bytes())
    fmt_late = w2.to_bytes()[89:178]  # after the FMT that describes FMT itself
    for k in range(50):
        w2.write("LATE", 9_000_000 + k * 100_000, 1)
        w2.write("POS", 9_000_000 + k * 100_000, -35.0, 149.0, 584.0)
    n = pos.length  # 23 bytes: header 3 + Q 8 + L 4 + L 4 + f 4
    later = b"".join(w.to_bytes()[h1 + k * n: h1 + (k + 1) * n] for k in range(5)) + fmt_late + w2.to_bytes()[h2:]
    lengths = _lengths(head)
    assert lengths[130] == n == 23 and 131 not in lengths
    piece = _whole(_cut(later[11:], lengths), lengths)  # the window starts inside a POS message
    assert piece.startswith(b"\xa3\x95") and piece.count(b"\xa3\x95\x83") == 50  # every LATE kept
    span = time_span(head + piece, after_s=6.0)
    assert span is not None and span == pytest.approx((9.0, 13.9))


def test_the_althold_lean_limit_of_the_sitl_quad_is_acos_of_its_hover_throttle_over_0_8():
    """ArduCopter keeps 20 % of the thrust for attitude: at ThI 0.345 (the hover ThI of every
    SITL flight's CTUN) the lean limit is acos(0.345 / 0.8) = 64.45 deg, g tan(64.45 deg) = 20.52 m/s^2 (ANGLE_MAX 70 deg
    alone would allow 26.94)."""
    from dataclasses import replace

    from planner.tracking import ARDUCOPTER_SITL

    assert ARDUCOPTER_SITL.hover_throttle == 0.345 and ARDUCOPTER_SITL.lean_max_deg == 70.0
    assert abs(ARDUCOPTER_SITL.althold_accel_max_mps2 - 20.517) < 0.01
    assert abs(ARDUCOPTER_SITL.accel_max_mps2 - 26.94) < 0.01
    assert replace(ARDUCOPTER_SITL, lean_max_deg=45.0).althold_accel_max_mps2 == replace(
        ARDUCOPTER_SITL, lean_max_deg=45.0).accel_max_mps2  # ANGLE_MAX below the althold limit wins
