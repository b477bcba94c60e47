"""The emulated vehicle in OFFBOARD / GUIDED: the real rules, over an in-memory MAVLink wire, plus lockstep flights.

PX4: switching to OFFBOARD needs about a second of > 2 Hz setpoints; silence longer than
COM_OF_LOSS_T triggers the hold failsafe.  ArduPilot: GUIDED takes targets at once;
velocity targets time out after GUID_TIMEOUT.  Also: TIMESYNC in vehicle time, the 50 Hz
onboard log and its download over the log protocol.
"""

import math

import numpy as np
import pytest

from mavlink_bridge import dialect
from mavlink_bridge.geodesy import Origin, enu_to_global
from sim.vehicle import LOG_PERIOD_S, Vehicle, VehicleConfig
from tests.test_sim_vehicle import Wire

m = dialect.load()
NAN = float("nan")
PVA = m.POSITION_TARGET_TYPEMASK_YAW_IGNORE | m.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
VEL_ONLY = PVA | 0b111 | 0b111000000  # position and acceleration ignored
OFFBOARD = (m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
LOITER = (m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3)


def vehicle(autopilot="generic", dynamics=1, start=(0.0, 0.0, 30.0), **params):
    return Vehicle(VehicleConfig(sysid=1, autopilot=autopilot, start_enu_m=start,
                                 params={"SIM_DYNAMICS": dynamics, **params}), m)


def local_ned(pos_enu=(0.0, 0.0, 30.0), vel_enu=(0.0, 0.0, 0.0), acc_enu=(0.0, 0.0, 0.0), mask=PVA, sysid=1,
              frame=None):
    (e, n, u), (ve, vn, vu), (ae, an, au) = pos_enu, vel_enu, acc_enu
    return m.MAVLink_set_position_target_local_ned_message(0, sysid, 1, m.MAV_FRAME_LOCAL_NED if frame is None else frame,
                                                           mask, n, e, -u, vn, ve, -vu, an, ae, -au, 0.0, 0.0)


def stream(w, seconds, rate_hz=20.0, make=local_ned):
    """Send setpoints at ``rate_hz`` for ``seconds`` (vehicle time), stepping the wire in between."""
    for _ in range(int(round(seconds * rate_hz))):
        w.send(make())
        w.step(1.0 / rate_hz)


def custom_mode(w):
    w.step(1.0)
    return w.take("HEARTBEAT")[-1].custom_mode


def texts(w):
    return [x.text for x in w.take("STATUSTEXT")]


# ------------------------------------------------------------------------------ PX4 rules
def test_offboard_switch_is_denied_without_a_setpoint_stream():
    w = Wire(vehicle())
    assert w.command(m.MAV_CMD_DO_SET_MODE, *OFFBOARD) == m.MAV_RESULT_DENIED
    assert any("Offboard denied" in t for t in texts(w))
    stream(w, 0.5)  # too short
    assert w.command(m.MAV_CMD_DO_SET_MODE, *OFFBOARD) == m.MAV_RESULT_DENIED
    w2 = Wire(vehicle())
    stream(w2, 3.0, rate_hz=1.5)  # a long stream, but below 2 Hz
    assert w2.command(m.MAV_CMD_DO_SET_MODE, *OFFBOARD) == m.MAV_RESULT_DENIED


def test_offboard_switch_is_accepted_after_one_second_of_a_20_hz_stream():
    w = Wire(vehicle())
    stream(w, 1.05)
    assert w.command(m.MAV_CMD_DO_SET_MODE, *OFFBOARD) == m.MAV_RESULT_ACCEPTED
    assert w.take("HEARTBEAT")[-1].custom_mode == 6 << 16
    # the stream must be recent too: after a 0.6 s pause the switch (from hold) is denied again
    assert w.command(m.MAV_CMD_DO_SET_MODE, *LOITER) == m.MAV_RESULT_ACCEPTED
    w.step(0.6)
    assert w.command(m.MAV_CMD_DO_SET_MODE, *OFFBOARD) == m.MAV_RESULT_DENIED


def test_the_vehicle_follows_the_setpoints_in_offboard():
    w = Wire(vehicle())
    assert w.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    stream(w, 1.2)
    assert w.command(m.MAV_CMD_DO_SET_MODE, *OFFBOARD) == m.MAV_RESULT_ACCEPTED
    stream(w, 15.0, make=lambda: local_ned((20.0, 10.0, 40.0)))
    assert w.v.flight.pos_m == pytest.approx((20.0, 10.0, 40.0), abs=0.05)
    lp = w.take("LOCAL_POSITION_NED")[-1]
    assert (lp.x, lp.y, lp.z) == pytest.approx((10.0, 20.0, -40.0), abs=0.1)  # NED out, as in


def test_stream_loss_longer_than_com_of_loss_t_fails_safe_to_hold():
    w = Wire(vehicle())
    w.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    stream(w, 1.2, make=lambda: local_ned((0.0, 0.0, 30.0), (5.0, 0.0, 0.0)))
    assert w.command(m.MAV_CMD_DO_SET_MODE, *OFFBOARD) == m.MAV_RESULT_ACCEPTED
    stream(w, 3.0, make=lambda: local_ned((NAN,) * 3, (5.0, 0.0, 0.0), mask=VEL_ONLY))
    t_last = w.v._sp_last_t
    w.inbox.clear()
    w.step(0.01, 80)  # 0.8 s of silence: still OFFBOARD (COM_OF_LOSS_T = 1 s)
    assert w.v.mode.name == "OFFBOARD" and not w.v.failsafes
    w.step(0.01, 30)
    assert w.v.mode.name == "AUTO.LOITER"
    assert w.v.failsafes == [(pytest.approx(t_last + 1.0), "offboard_loss")]
    assert "Offboard lost: failsafe hold" in texts(w)
    assert w.take("HEARTBEAT")[0].custom_mode == (4 << 16) | (3 << 24)
    assert w.v.log_mode_code == 3
    w.step(0.05, 200)  # brakes to a hover where it stops
    assert w.v.flight.vel_mps == (0.0, 0.0, 0.0)
    x_stop = w.v.flight.pos_m[0]
    w.step(0.05, 20)
    assert w.v.flight.pos_m[0] == x_stop
    log = w.v.flightlog.snapshot()
    assert set(np.unique(log.mode)) == {0, 2, 3}


def test_com_of_loss_t_is_a_parameter_in_simulated_time():
    w = Wire(vehicle(COM_OF_LOSS_T=0.3))
    stream(w, 1.2)
    assert w.command(m.MAV_CMD_DO_SET_MODE, *OFFBOARD) == m.MAV_RESULT_ACCEPTED
    w.step(0.01, 40)
    assert [k for _, k in w.v.failsafes] == ["offboard_loss"]


# ------------------------------------------------------------------------------ ArduPilot rules
def test_ardupilot_guided_holds_a_position_target_and_stops_a_velocity_target_after_guid_timeout():
    w = Wire(vehicle("ardupilot"))
    w.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    w.send(local_ned((50.0, 0.0, 30.0)))  # ignored: not in GUIDED yet
    assert w.v.setpoint is None and w.v.stats["ignored"] >= 1
    assert w.command(m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4) == m.MAV_RESULT_ACCEPTED  # at once
    w.send(local_ned((NAN,) * 3, (4.0, 0.0, 0.0), mask=VEL_ONLY))
    w.step(0.01, 290)  # 2.9 s: moving at 4 m/s (velocity loop: 1.8 1/s)
    assert w.v.flight.vel_mps[0] == pytest.approx(4.0, abs=0.05) and not w.v.failsafes
    w.step(0.01, 20)  # past GUID_TIMEOUT = 3 s: the target is dropped and the vehicle brakes
    assert [k for _, k in w.v.failsafes] == ["guided_timeout"] and w.v.mode.name == "GUIDED"
    w.step(0.05, 100)
    assert w.v.flight.vel_mps == (0.0, 0.0, 0.0)
    # a position target is held (it does not time out into a stop somewhere else)
    w.send(local_ned((0.0, 20.0, 30.0)))
    w.step(0.05, 400)
    assert w.v.flight.pos_m == pytest.approx((0.0, 20.0, 30.0), abs=0.02)


def test_ardupilot_targets_advance_with_their_velocity_between_messages():
    w = Wire(vehicle("ardupilot", dynamics=0))
    w.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    w.command(m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
    w.send(local_ned((0.0, 0.0, 30.0), (2.0, 0.0, 0.0)))
    w.step(0.1, 10)
    assert w.v.flight.pos_m[0] == pytest.approx(2.0)


# ------------------------------------------------------------------------------ messages
def test_bad_setpoints_are_ignored_and_counted():
    w = Wire(vehicle())
    w.send(local_ned((NAN, 0.0, 30.0)))  # a used component is NaN
    w.send(local_ned(frame=m.MAV_FRAME_BODY_NED))  # unsupported frame
    w.send(local_ned(mask=0b111111111 | PVA))  # nothing to track
    assert w.v.stats["setpoints_rejected"] == 3 and w.v.setpoint is None
    w.send(local_ned(sysid=7))  # another vehicle's
    w.send(local_ned(sysid=0))  # broadcast: setpoints must name the vehicle
    assert w.v.stats["setpoints"] == 3 and w.v.setpoint is None
    w.send(local_ned((NAN,) * 3, (1.0, 2.0, 0.0), (NAN,) * 3, mask=VEL_ONLY))  # NaN where ignored is fine
    sp = w.v.setpoint
    assert sp.vel_mps == (1.0, 2.0, 0.0) and all(math.isnan(c) for c in sp.acc_mps2)
    assert all(math.isnan(c) for c in sp.pos_m)


def test_an_axis_with_nothing_to_track_keeps_its_position():
    w = Wire(vehicle())
    mask = PVA | m.POSITION_TARGET_TYPEMASK_Z_IGNORE | m.POSITION_TARGET_TYPEMASK_VZ_IGNORE | \
        m.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    w.send(local_ned((5.0, 6.0, 99.0), mask=mask))
    assert w.v.setpoint.pos_m == (5.0, 6.0, 30.0)


def test_global_int_setpoints_convert_to_the_local_frame():
    v = vehicle()
    w = Wire(v)
    target = (120.0, -80.0, 45.0)
    lat, lon, alt_rel = enu_to_global(*target, v.origin)
    for frame, alt in ((m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, float(alt_rel)),
                       (m.MAV_FRAME_GLOBAL_INT, float(alt_rel) + v.origin.alt_m)):
        w.send(m.MAVLink_set_position_target_global_int_message(0, 1, 1, frame, PVA, int(lat), int(lon), alt,
                                                                 1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        assert v.setpoint.pos_m == pytest.approx(target, abs=0.02)  # degE7 resolution
        assert v.setpoint.vel_mps == (2.0, 1.0, -0.0)  # NED (north 1, east 2) -> ENU


def test_timesync_is_answered_with_the_vehicle_clock():
    w = Wire(Vehicle(VehicleConfig(sysid=1), m, sim_now=100.0, wall_now=0.0))
    w.t = 100.5  # the wire passes sim = wall; the vehicle's clock is what matters
    w.send(m.MAVLink_timesync_message(0, 123456789))
    reply = w.take("TIMESYNC")[0]
    assert reply.tc1 == 100_500_000_000 and reply.ts1 == 123456789


def test_position_telemetry_geodesy_matches_the_bridge():
    # near home the local-level frame is the tangent plane at home's height (sim.local_frame); the
    # altitude above home is the local z itself, not the tangent plane's u + d^2 / (2 R) (0.2 m here)
    v = vehicle(start=(1234.5, -987.6, 55.0))
    lat, lon, msl, rel = v.position_global()
    want = enu_to_global(1234.5, -987.6, 0.0, Origin(v.cfg.home_lat_deg, v.cfg.home_lon_deg, v.cfg.home_alt_m))
    assert abs(lat - int(want[0])) <= 1 and abs(lon - int(want[1])) <= 1  # degE7 rounding
    assert rel == 55.0 and msl == v.cfg.home_alt_m + 55.0


# ------------------------------------------------------------------------------ onboard log
def test_the_onboard_log_records_the_true_state_at_50_hz_on_the_grid_from_boot():
    v = Vehicle(VehicleConfig(sysid=1, start_enu_m=(0, 0, 30), params={"SIM_DYNAMICS": 1}), m, sim_now=3.013)
    w = Wire(v)
    w.t = 3.013
    w.step(0.037, 100)  # ticks that never fall on the grid
    w.send(local_ned((0.0, 0.0, 30.0)))  # a message between ticks also flies to the grid first
    log = v.flightlog.snapshot()
    assert log.t_s[0] == pytest.approx(3.02) and np.allclose(np.diff(log.t_s), LOG_PERIOD_S)
    assert log.t_s[-1] <= w.t + 1e-9 and log.t_s[-1] > w.t - LOG_PERIOD_S
    assert np.all(log.pos_m == (0, 0, 30)) and not log.armed.any() and np.all(log.beam_slot == -1)


def test_the_log_shows_the_beam_slot_in_use_and_is_served_over_the_log_protocol(small):
    from mavlink_bridge.beam_table import table_from_plan
    from mavlink_bridge.log_protocol import LogFetchOp
    from planner.schemes import get_scheme
    from sim.flightlog import read_flight_log

    plan = get_scheme("fhf").plan(small)
    v = vehicle(SIM_START_T=2.0)
    v.store_tables(table_from_plan(plan, "alice"))
    w = Wire(v)
    w.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    stream(w, 1.5)
    assert w.command(m.MAV_CMD_DO_SET_MODE, *OFFBOARD) == m.MAV_RESULT_ACCEPTED
    stream(w, small.t_s + 1.0)
    got = w.run_op(LogFetchOp((1, 1)))
    assert got.ok
    log = read_flight_log(w.run_op(LogFetchOp((1, 1))).data)
    dt = small.dt_s
    for n in (1, small.n_slots):
        k = int(np.argmin(np.abs(log.t_s - (2.0 + n * dt))))
        assert log.beam_slot[k] == n  # at t0 + n dt: slot n (window ((n-1) dt, n dt])
        assert log.beam_slot[k + 1] == (n + 1 if n < small.n_slots else -1)
    assert log.beam_slot[int(np.argmin(np.abs(log.t_s - 1.9)))] == -1
    assert log.armed[-1] and log.mode[-1] == 2


# ------------------------------------------------------------------------------ lockstep flights
@pytest.fixture(scope="module")
def flyable_plan():
    from planner.scenario import load_scenario
    from planner.schemes import get_scheme
    from tests.conftest import MISSIONS

    return get_scheme("fhf").plan(load_scenario(MISSIONS / "case1-flyable.yaml"))


def ref_errors(plan, f, uav, t_lo=None, t_hi=None):
    """Flown (onboard log) vs the plan's reference at the log samples in [t0 + t_lo, t0 + t_hi]."""
    ref, tr = plan.reference(uav), f.tracks[uav]
    lo, hi = (0.0 if t_lo is None else t_lo), (ref.duration_s if t_hi is None else t_hi)
    sel = (tr.t_s >= f.t0_s + lo - 1e-9) & (tr.t_s <= f.t0_s + hi + 1e-9)
    return np.linalg.norm(tr.enu_m[sel] - ref.sample(tr.t_s[sel] - f.t0_s)[0], axis=1)


def test_lockstep_offboard_on_the_ideal_model_flies_the_reference_exactly(flyable_plan):
    from sim.lockstep import fly_lockstep

    f = fly_lockstep(flyable_plan, control="offboard", dynamics="ideal")
    assert f.complete == {"alice": True, "jack": True} and f.source == "onboard log"
    assert max(ref_errors(flyable_plan, f, u).max() for u in f.tracks) < 1e-3


def test_lockstep_offboard_on_the_multirotor_matches_the_reference(flyable_plan):
    from sim.lockstep import fly_lockstep

    f = fly_lockstep(flyable_plan, control="offboard", dynamics="multirotor")
    assert f.complete == {"alice": True, "jack": True} and not any(f.failsafes.values())
    for u in f.tracks:
        # mid-flight: centimetres; the whole flight: within 0.5 m (the reference steps its
        # acceleration at t0 and T, which a jerk-limited vehicle needs ~1 s to absorb)
        assert ref_errors(flyable_plan, f, u, 3.0, flyable_plan.scenario.t_s - 1.0).max() < 0.1
        assert ref_errors(flyable_plan, f, u).max() < 0.5
    assert set(np.unique(f.logs["alice"].mode)) == {0, 2}  # hold, offboard, hold again at the end


def test_lockstep_offboard_survives_20_percent_setpoint_loss_and_fails_safe_when_cut(flyable_plan):
    from sim.lockstep import fly_lockstep

    rng = np.random.default_rng(1)
    f = fly_lockstep(flyable_plan, control="offboard", dynamics="multirotor",
                     setpoint_filter=lambda uav, t: rng.random() >= 0.2)
    assert not any(f.failsafes.values()) and f.complete == {"alice": True, "jack": True}
    # PX4 holds a setpoint until the next one: a run of lost ones at 18 m/s costs up to ~0.7 m at 20 Hz
    assert max(ref_errors(flyable_plan, f, u).max() for u in f.tracks) < 1.0
    cut = fly_lockstep(flyable_plan, control="offboard", dynamics="multirotor",
                       setpoint_filter=lambda uav, t: not (uav == "jack" and 8.0 <= t <= 10.0))
    assert [k for _, k in cut.failsafes["jack"]] == ["offboard_loss"] and not cut.failsafes["alice"]
    assert cut.complete == {"alice": True, "jack": False}


def test_lockstep_mission_on_the_multirotor_completes_within_its_limits(flyable_plan):
    from sim.lockstep import fly_lockstep

    f = fly_lockstep(flyable_plan, control="mission", dynamics="multirotor")
    assert f.complete == {"alice": True, "jack": True}
    sc = flyable_plan.scenario
    for u, tr in f.tracks.items():
        assert np.hypot(tr.vel_mps[:, 0], tr.vel_mps[:, 1]).max() <= sc.v_max_mps * 1.01 + 1e-3
        end = sc.alice_end_m if u == "alice" else sc.jack_end_m
        assert np.linalg.norm(tr.enu_m[-1, :2] - end) < 0.2


def test_each_arming_starts_a_new_onboard_log_and_the_newest_has_the_highest_id():
    from mavlink_bridge import dialect
    from sim.vehicle import LOG_ID, Vehicle, VehicleConfig

    m = dialect.load()
    v = Vehicle(VehicleConfig(sysid=1, start_enu_m=(0.0, 0.0, 30.0), params={"SIM_DYNAMICS": 1}), m)

    def arm(value, t):
        msg = m.MAVLink_command_long_message(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, value, 21196, 0, 0, 0, 0, 0)
        msg._header = m.MAVLink_header(msg.id, srcSystem=255, srcComponent=190)
        return [x for x in v.receive(msg, t, t) if x.get_type() == "COMMAND_ACK"][0].result

    v.tick(1.0, 1.0)
    assert [i for i, _, _ in v.logs()] == [LOG_ID]
    assert arm(1, 1.0) == m.MAV_RESULT_ACCEPTED
    v.tick(2.0, 2.0)
    assert arm(0, 2.0) == m.MAV_RESULT_ACCEPTED and arm(1, 2.0) == m.MAV_RESULT_ACCEPTED
    v.tick(3.0, 3.0)
    logs = v.logs()
    assert [i for i, _, _ in logs] == [LOG_ID, LOG_ID + 1, LOG_ID + 2]
    from sim.flightlog import read_flight_log

    boot, first, newest = (read_flight_log(d) for _, _, d in logs)
    assert boot.t_s[-1] < 1.0 + 1e-9 and not boot.armed.any()
    assert first.t_s[0] >= 1.0 - 1e-9 and first.t_s[-1] <= 2.0 + 1e-9
    assert newest.t_s[0] >= 2.0 - 1e-9 and newest.armed.all() and len(newest) >= 49  # 50 Hz from the arming on
