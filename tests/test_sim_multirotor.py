"""sim.multirotor: the ruckig mission navigator, the offboard position controller, the braking hold.

Hand-checked numbers: a rest-to-rest straight leg that reaches cruise takes
L / v + v / a + a / j; PX4's corner speed at a right angle is sqrt(MPC_XY_TRAJ_P a R);
a held 20 Hz setpoint without lead lags by v / (2 * 20 Hz).
"""

import math
from types import SimpleNamespace as NS

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as m

from planner.reference import Reference
from sim.kinematics import FlightState, compile_route
from sim.multirotor import (SUBSTEP_S, MultirotorParams, RotorState, Setpoint, corner_speed, hold_step,
                            ideal_offboard_step, max_speed_over_distance, min_speed_over_distance, mission_step,
                            offboard_step, turn_speed)
from sim.params import ParamServer

WP, SPD = m.MAV_CMD_NAV_WAYPOINT, m.MAV_CMD_DO_CHANGE_SPEED
NAN = float("nan")


def item(seq, cmd, pos=None, p1=0.0, p2=0.0):
    return NS(seq=seq, command=cmd, param1=p1, param2=p2, param3=0.0, param4=NAN, pos_m=pos)


def fly(route, params, start, t_end, dt=0.01):
    """Sampled flight: times, positions, velocities, accelerations (K, 3) and the reached events."""
    st = RotorState(0.0, start).start(route)
    rows, events = [(0.0, st.pos_m, st.vel_mps, st.acc_mps2)], []
    for _ in range(int(round(t_end / dt))):
        st, ev = mission_step(st, dt, route, params)
        events += ev
        rows.append((st.t_s, st.pos_m, st.vel_mps, st.acc_mps2))
    t = np.array([r[0] for r in rows])
    p, v, a = (np.array([r[i] for r in rows]) for i in (1, 2, 3))
    return st, t, p, v, a, events


def horizontal_norm(x):
    return np.hypot(x[:, 0], x[:, 1])


SQUARE = [(0.0, 0.0, 10.0), (40.0, 0.0, 10.0), (40.0, 30.0, 10.0), (0.0, 30.0, 10.0), (0.0, 0.0, 10.0)]


def test_params_from_the_parameter_table_are_px4_defaults_and_acc_hor_max_zero_means_px4s_five():
    p = MultirotorParams.from_params(ParamServer())
    assert (p.acc_hor_mps2, p.jerk_auto_mps3, p.jerk_max_mps3, p.xy_traj_p) == (3.0, 4.0, 8.0, 0.5)
    assert (p.xy_p, p.xy_vel_p_acc, p.z_p, p.z_vel_p_acc) == (0.95, 1.8, 1.0, 4.0)
    assert p.acc_hor_max_mps2 == 5.0  # MPC_ACC_HOR_MAX = 0 ("no limit" for the ideal model)
    assert MultirotorParams.from_params(ParamServer({"MPC_ACC_HOR_MAX": 2.5})).acc_hor_max_mps2 == 2.5


def test_a_rest_to_rest_straight_leg_takes_the_s_curve_time_and_stays_on_the_line():
    # L = 100 m, v = 5 m/s, a = 3 m/s^2, j = 4 m/s^3: T = L/v + v/a + a/j = 20 + 5/3 + 3/4
    route = compile_route([item(0, WP, (0.0, 0.0, 10.0)), item(1, WP, (60.0, 80.0, 10.0))])
    st, t, p, v, a, ev = fly(route, MultirotorParams(xy_cruise_mps=5.0), (0.0, 0.0, 10.0), 25.0)
    assert ev[-1].seq == 1 and ev[-1].t_s == pytest.approx(20 + 5 / 3 + 0.75, abs=1e-6)
    assert np.allclose(p[:, 0] * 0.8, p[:, 1] * 0.6, atol=1e-9)  # on the straight line through (60, 80)
    assert st.pos_m == (60.0, 80.0, 10.0) and st.vel_mps == (0.0, 0.0, 0.0)


def test_navigator_respects_the_euclidean_speed_acceleration_and_jerk_limits_through_corners():
    params = MultirotorParams(xy_cruise_mps=8.0, acc_hor_mps2=3.0, jerk_auto_mps3=4.0)
    route = compile_route([item(i, WP, q, p2=2.0) for i, q in enumerate(SQUARE)])
    st, t, p, v, a, ev = fly(route, params, SQUARE[0], 60.0)
    assert [e.seq for e in ev] == [0, 1, 2, 3, 4] and st.finished
    assert np.allclose(st.pos_m, SQUARE[-1], atol=1e-9)
    assert horizontal_norm(v).max() <= 8.0 + 1e-6
    assert horizontal_norm(a).max() <= 3.0 + 1e-6
    jerk = np.diff(a, axis=0) / np.diff(t)[:, None]
    assert horizontal_norm(jerk).max() <= 4.0 + 1e-3
    # the swing out of each right-angle corner stays within about the acceptance radius
    assert p[:, 0].max() < 40 + 2.0 and p[:, 1].max() < 30 + 2.0


def test_corner_speed_follows_px4s_rule_and_straight_waypoints_are_flown_through_at_cruise():
    params = MultirotorParams(xy_cruise_mps=8.0, acc_hor_mps2=3.0, jerk_auto_mps3=4.0, xy_traj_p=0.5)
    assert turn_speed(math.pi, 3.0, 2.0) == math.inf
    assert turn_speed(math.pi / 2, 1.5, 2.0) == pytest.approx(math.sqrt(3.0))
    assert turn_speed(0.0, 1.5, 2.0) == 0.0  # reversal: stop
    # a right angle: sqrt(0.5 * 3 * 2 * tan(45 deg)) = sqrt(3) (long legs, so no other term binds)
    assert corner_speed((0, 0, 0), (40, 0, 0), (40, 30, 0), 2.0, 8.0, 8.0, params, 8.0) == pytest.approx(math.sqrt(3))
    route = compile_route([item(i, WP, q, p2=2.0) for i, q in enumerate(SQUARE)])
    _, t, p, v, a, ev = fly(route, params, SQUARE[0], 60.0)
    for e in ev[1:4]:
        k = int(np.argmin(np.abs(t - e.t_s)))
        assert horizontal_norm(v[k:k + 1])[0] == pytest.approx(math.sqrt(3), abs=0.05)
    # collinear waypoints: no slowdown at the middle one
    line = compile_route([item(0, WP, (0, 0, 5)), item(1, WP, (50, 0, 5)), item(2, WP, (100, 0, 5))])
    _, t, p, v, a, ev = fly(line, params, (0, 0, 5), 20.0)
    k = int(np.argmin(np.abs(t - ev[1].t_s)))
    assert v[k, 0] == pytest.approx(8.0, abs=1e-6)


def test_speed_over_distance_matches_the_jerk_limited_closed_form():
    # from rest to v < a^2/j: t = 2 sqrt(v / j), d = v t / 2; with v = 1, j = 4: d = 0.5 m
    assert max_speed_over_distance(0.5, 0.0, 3.0, 4.0, 10.0) == pytest.approx(1.0, abs=1e-9)
    # v = 5 >= a^2/j = 2.25: t = v/a + a/j = 2.4167 s, d = 6.0417 m
    assert max_speed_over_distance(5 / 2 * (5 / 3 + 0.75), 0.0, 3.0, 4.0, 10.0) == pytest.approx(5.0, abs=1e-9)
    assert max_speed_over_distance(1e3, 0.0, 3.0, 4.0, 7.0) == 7.0  # capped
    assert min_speed_over_distance(0.5, 1.0, 3.0, 4.0) == pytest.approx(0.0, abs=1e-9)
    assert min_speed_over_distance(0.25, 1.0, 3.0, 4.0) > 0.0


def test_do_change_speed_sets_the_cruise_of_the_following_legs():
    route = compile_route([item(0, WP, (0, 0, 5)), item(1, SPD, p2=2.0), item(2, WP, (100, 0, 5))])
    _, t, p, v, a, ev = fly(route, MultirotorParams(xy_cruise_mps=8.0), (0, 0, 5), 60.0)
    assert horizontal_norm(v).max() == pytest.approx(2.0, abs=1e-6)
    # T = L/v + v/a + a/j (v = 2 < a^2/j = 2.25: the acceleration limit is not reached, T = L/v + 2 sqrt(v/j))
    assert ev[-1].t_s == pytest.approx(100 / 2 + 2 * math.sqrt(2 / 4), abs=1e-6)


def test_a_hold_before_the_next_leg_stops_on_the_waypoint():
    route = compile_route([item(0, WP, (20, 0, 5), p1=3.0), item(1, WP, (20, 20, 5))])
    _, t, p, v, a, ev = fly(route, MultirotorParams(), (0, 0, 5), 30.0)
    k = int(np.argmin(np.abs(t - (ev[0].t_s + 1.5))))
    assert np.allclose(p[k], (20, 0, 5)) and not np.any(v[k])
    assert ev[1].t_s > ev[0].t_s + 3.0


def test_hold_brakes_within_the_limits_and_stays_where_it_stopped():
    params = MultirotorParams(acc_hor_mps2=3.0, jerk_auto_mps3=4.0)
    st = RotorState(0.0, (0.0, 0.0, 20.0), (10.0, 0.0, 0.0))
    vs, acc = [], []
    for _ in range(1000):
        st = hold_step(st, 0.01, params)
        vs.append(st.vel_mps[0])
        acc.append(st.acc_mps2[0])
    assert st.vel_mps == (0.0, 0.0, 0.0) and st.leg is None
    assert min(acc) >= -3.0 - 1e-9 and np.all(np.diff(vs) <= 1e-12)
    # braking 10 -> 0 m/s at a = 3, j = 4: d = 10/2 * (10/3 + 3/4) = 20.4167 m
    assert st.pos_m[0] == pytest.approx(10 / 2 * (10 / 3 + 0.75), abs=1e-6)
    assert hold_step(st, 5.0, params).pos_m == st.pos_m


def _circle_reference():
    t = np.arange(0, 21) * 1.0
    pts = np.stack([30 * np.sin(2 * np.pi * t / 20), 20 * (1 - np.cos(2 * np.pi * t / 20))], axis=1)
    return Reference.build("cubic", pts, 1.0, 30.0, v_start=(3 * np.pi, 0), v_end=(3 * np.pi, 0))


def _track(ref, params, period_s, lead_s, t_end=20.0):
    p0, v0, a0 = (tuple(x[0]) for x in ref.sample(0.0))
    st = RotorState(0.0, p0, v0, a0)
    err = []
    for _ in range(int(round(t_end / period_s))):
        p, v, a = (tuple(x[0]) for x in ref.sample(st.t_s + lead_s))
        st = offboard_step(st, period_s, Setpoint(st.t_s, p, v, a), params)
        err.append(float(np.linalg.norm(np.subtract(st.pos_m, ref.sample(st.t_s)[0][0]))))
    return st, np.array(err)


def test_offboard_controller_tracks_a_feasible_cubic_reference_to_within_centimetres():
    params = MultirotorParams(xy_vel_max_mps=20.0, acc_hor_max_mps2=5.0, jerk_max_mps3=8.0)
    ref = _circle_reference()  # 9.4 m/s, 3 m/s^2 peak: inside the limits
    _, err = _track(ref, params, SUBSTEP_S, 0.0)
    assert err.max() < 0.005  # setpoint refreshed every sub-step
    _, err = _track(ref, params, 0.05, 0.025)
    assert err.max() < 0.03  # 20 Hz, held (PX4), sampled half a period ahead
    _, err = _track(ref, params, 0.05, 0.0)
    assert err.max() == pytest.approx(3 * np.pi * 0.025, rel=0.05)  # held without lead: v / (2 f)


def test_offboard_controller_saturates_at_the_velocity_acceleration_and_jerk_limits():
    params = MultirotorParams(xy_vel_max_mps=12.0, acc_hor_max_mps2=5.0, jerk_max_mps3=8.0)
    st = RotorState(0.0, (0.0, 0.0, 20.0))
    sp = Setpoint(0.0, (300.0, 400.0, 20.0))  # 500 m away, no feed-forward
    rows = []
    for _ in range(6000):  # 500 m at 12 m/s, then settling
        st = offboard_step(st, 0.01, sp, params)
        rows.append((st.vel_mps, st.acc_mps2))
    v = np.array([r[0] for r in rows])
    a = np.array([r[1] for r in rows])
    assert horizontal_norm(v).max() <= 12.0 + 1e-6 and horizontal_norm(v).max() > 11.9
    assert horizontal_norm(a).max() <= 5.0 + 1e-9 and horizontal_norm(a).max() > 4.9
    assert horizontal_norm(np.diff(a, axis=0) / 0.01).max() <= 8.0 + 1e-6
    assert np.allclose(st.pos_m, (300.0, 400.0, 20.0), atol=0.05)


def test_offboard_velocity_only_setpoint_and_the_ground():
    params = MultirotorParams()
    st = RotorState(0.0, (0.0, 0.0, 2.0))
    sp = Setpoint(0.0, (NAN, NAN, NAN), (3.0, -1.0, -1.0))  # descend at 1 m/s: reaches the ground
    for _ in range(1000):
        st = offboard_step(st, 0.01, sp, params)
    assert st.vel_mps[0] == pytest.approx(3.0, abs=1e-6) and st.vel_mps[1] == pytest.approx(-1.0, abs=1e-6)
    assert st.pos_m[2] == 0.0 and st.vel_mps[2] >= 0.0


def test_offboard_sub_steps_make_the_result_independent_of_how_the_interval_is_split():
    params = MultirotorParams()
    sp = Setpoint(0.0, (10.0, 5.0, 30.0), (1.0, 0.0, 0.0), (0.5, 0.0, 0.0))
    a = offboard_step(RotorState(0.0, (0.0, 0.0, 30.0)), 0.02, sp, params)
    b = RotorState(0.0, (0.0, 0.0, 30.0))
    for _ in range(4):
        b = offboard_step(b, 0.005, sp, params)
    assert a.pos_m == pytest.approx(b.pos_m, abs=1e-12) and a.vel_mps == pytest.approx(b.vel_mps, abs=1e-12)


def test_setpoint_extrapolation_is_arducopters_and_holding_is_px4s():
    held = Setpoint(1.0, (0.0, 0.0, 10.0), (2.0, 0.0, 0.0), (1.0, 0.0, 0.0))
    assert held.at(3.0) == held.at(1.0)
    moving = Setpoint(1.0, (0.0, 0.0, 10.0), (2.0, 0.0, 0.0), (1.0, 0.0, 0.0), extrapolate=True)
    p, v, _ = moving.at(3.0)
    assert p[0] == pytest.approx(2.0 * 2 + 0.5 * 4) and v[0] == pytest.approx(4.0)


def test_ideal_offboard_follows_the_setpoint_kinematics_exactly():
    sp = Setpoint(0.0, (1.0, 2.0, 10.0), (2.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    st = ideal_offboard_step(FlightState(0.0, (0.0, 0.0, 0.0)), 2.0, sp)
    assert st.pos_m == pytest.approx((5.0, 4.0, 10.0)) and st.vel_mps == pytest.approx((2.0, 2.0, 0.0))
    st = ideal_offboard_step(FlightState(0.0, (0.0, 0.0, 1.0)), 2.0, Setpoint(0.0, (NAN,) * 3, (0.0, 0.0, -1.0)))
    assert st.pos_m[2] == 0.0  # never below the ground
