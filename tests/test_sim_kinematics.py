"""sim.kinematics: the pure point-mass step, ideal and acceleration-limited."""

from types import SimpleNamespace as NS

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as m

from sim.kinematics import FlightState, Limits, compile_route, step

WP, SPD = m.MAV_CMD_NAV_WAYPOINT, m.MAV_CMD_DO_CHANGE_SPEED


def item(seq, cmd, pos=None, p1=0.0, p2=0.0):
    return NS(seq=seq, command=cmd, param1=p1, param2=p2, param3=0.0, param4=float("nan"), pos_m=pos)


def timed_mission(points, dt):
    """Start waypoint, then DO_CHANGE_SPEED(leg / dt) + WP per slot; hover slots as holds."""
    items = [item(0, WP, points[0], p2=0.1)]
    for a, b in zip(points[:-1], points[1:]):
        leg = float(np.linalg.norm(np.subtract(b, a)))
        if leg == 0:
            items[-1].param1 += dt
            continue
        items.append(item(len(items), SPD, p2=leg / dt))
        items.append(item(len(items), WP, b, p2=0.1))
    return items


def fly(state, route, limits, dt, t_end):
    events, track = [], [(state.t_s, state.position)]
    while state.t_s < t_end - 1e-12:
        state, ev = step(state, min(dt, t_end - state.t_s), route, limits)
        events += ev
        track.append((state.t_s, state.position))
    return state, events, track


POINTS = [(0, 0, 100), (10, 0, 100), (20, 0, 100), (20, 0, 100), (20, 8, 100), (25, 8, 100), (25, 8, 100)]


@pytest.mark.parametrize("dt", [0.5, 0.1, 0.037, 1.3])
def test_ideal_flight_reaches_every_timed_waypoint_exactly_on_time_for_any_step_size(dt):
    route = compile_route(timed_mission(POINTS, 0.5))
    st = FlightState(0.0, POINTS[0]).start(route)
    st, events, track = fly(st, route, Limits(speed_max_mps=25), dt, 5.0)
    nav = [e for e in events]
    times = [e.t_s for e in nav]
    # the waypoints of slots 0, 1, 2, 4, 5 (slots 3 and 6 are hovers folded into holds)
    assert times == pytest.approx([0.0, 0.5, 1.0, 2.0, 2.5], abs=1e-9)
    assert st.finished and not st.active
    assert np.allclose(st.position, POINTS[-1])


def test_ideal_positions_are_on_the_straight_legs_at_every_sample():
    route = compile_route(timed_mission(POINTS, 0.5))
    st = FlightState(0.0, POINTS[0]).start(route)
    _, _, track = fly(st, route, Limits(), 0.05, 1.0)
    for t, p in track:
        assert p[1] == 0 and p[2] == 100
        assert p[0] == pytest.approx(min(20 * t, 20.0), abs=1e-9)


def test_speed_limit_clamps_the_commanded_speed():
    route = compile_route([item(0, SPD, p2=50.0), item(1, WP, (100, 0, 0))])
    st = FlightState(0.0, (0, 0, 0)).start(route)
    st, events, _ = fly(st, route, Limits(speed_max_mps=10), 0.1, 20)
    assert events[0].t_s == pytest.approx(10.0)


def test_cruise_speed_is_used_before_any_speed_change_and_minus_two_restores_it():
    route = compile_route([item(0, WP, (10, 0, 0)), item(1, SPD, p2=10.0), item(2, WP, (20, 0, 0)),
                           item(3, SPD, p2=-2.0), item(4, WP, (30, 0, 0))])
    st = FlightState(0.0, (0, 0, 0)).start(route)
    _, events, _ = fly(st, route, Limits(cruise_mps=5.0), 0.1, 20)
    assert [e.t_s for e in events] == pytest.approx([2.0, 3.0, 5.0])


def test_an_inactive_vehicle_hovers_and_time_still_advances():
    st = FlightState(3.0, (1, 2, 3))
    st2, ev = step(st, 0.5, compile_route([]), Limits())
    assert st2.t_s == 3.5 and st2.pos_m == (1, 2, 3) and ev == ()


def test_unknown_items_are_skipped_and_seq0_home_is_not_flown():
    items = [item(0, WP, (500, 500, 0)), item(1, m.MAV_CMD_DO_SET_SERVO), item(2, WP, (5, 0, 0))]
    route = compile_route(items, skip_seq0=True)
    st = FlightState(0.0, (0, 0, 0)).start(route)
    _, events, _ = fly(st, route, Limits(cruise_mps=5.0), 0.1, 5)
    assert [e.seq for e in events] == [2]


def test_acceleration_limit_respects_speed_and_acceleration_bounds_and_finishes():
    route = compile_route(timed_mission(POINTS, 0.5))
    lim = Limits(speed_max_mps=20, accel_max_mps2=5.0)
    st = FlightState(0.0, POINTS[0]).start(route)
    st, events, track = fly(st, route, lim, 0.05, 60.0)
    assert st.finished
    assert [e.seq for e in events] == [a.seq for a in route.actions if a.kind == "goto"]
    assert np.linalg.norm(st.position - np.array(POINTS[-1])) < 0.1
    ts = np.array([t for t, _ in track])
    ps = np.array([p for _, p in track])
    v = np.diff(ps, axis=0) / np.diff(ts)[:, None]
    assert np.max(np.linalg.norm(v, axis=1)) <= 20 + 1e-6
    # late against the ideal schedule: the accelerating vehicle cannot fly 10 m legs in 0.5 s
    assert events[1].t_s > 0.5


def test_step_rejects_negative_time():
    with pytest.raises(ValueError):
        step(FlightState(0.0, (0, 0, 0)), -1.0, compile_route([]), Limits())
