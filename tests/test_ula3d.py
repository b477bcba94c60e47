"""The oriented-array model ``radio.array_model: ula3d`` (beyond the paper).

cos(theta) = (v - p) . axis / d with p the UAV's 3-D position and v the node's; the axis
``vertical`` is (0, 0, -1) and gives the paper's cos(theta) = H / d (9).  Off by default: with
the keys absent every plan file is the paper model's.
"""

import json

import numpy as np
import pytest

from planner.certificate import mission_upper_bound, slot_upper_bounds
from planner.errors import ScenarioError
from planner.eve_region import leakage_bps_hz, worst_leakage
from planner.model import VERTICAL_AXIS, channel, cos_theta, cos_theta_box, heading_axis, steering_vector
from planner.optim.fast_beams import sc_optimum, scs_optimum, slot_channels
from planner.optim.gradients import gain_and_gradient
from planner.schemes import get_scheme
from tests.test_certificate import _random_feasible_tracks

AXES = {"radio.array_model": "ula3d", "radio.alice_array_axis_deg": 90, "radio.jack_array_axis_deg": 0}


def _without_scenario_echo(text: str) -> dict:
    d = json.loads(text)
    for key in ("scenario", "mission", "scenario_sha256", "source"):
        d.pop(key, None)
    return d


# --- the model ----------------------------------------------------------------------------------


def test_vertical_axis_is_the_paper_steering_vector():
    rng = np.random.default_rng(1)
    u = rng.uniform(-500, 500, (200, 2))
    v = rng.uniform(-500, 500, (200, 2))
    for h in (1.0, 100.0, 120.0, 3000.0):
        for m, s in ((1, 0.5), (4, 0.5), (16, 0.5), (8, 1.7)):
            paper = steering_vector(u, h, v, m, s)
            ula = steering_vector(u, h, v, m, s, axis=heading_axis("vertical"))
            assert np.max(np.abs(ula - paper)) <= 1e-12
            assert np.max(np.abs(channel(u, h, v, m, s, 1e-3, axis=VERTICAL_AXIS) - channel(u, h, v, m, s, 1e-3))) <= 1e-12
    assert np.array_equal(heading_axis("vertical"), [0.0, 0.0, -1.0])


def test_horizontal_axis_against_hand_computed_cases():
    h = 100.0
    # node 50 m due east of the UAV, axis east: cos(theta) = 50 / sqrt(50^2 + 100^2)
    east = heading_axis(90)
    assert np.array_equal(east, [1.0, 0.0, 0.0])
    c = 50.0 / np.sqrt(50.0**2 + h**2)
    assert cos_theta(np.array([10.0, 20.0]), h, np.array([60.0, 20.0]), east) == pytest.approx(c, abs=1e-15)
    a = steering_vector(np.array([10.0, 20.0]), h, np.array([60.0, 20.0]), 4, 0.5, axis=east)
    assert np.allclose(a, np.exp(1j * np.pi * c * np.arange(4)), atol=1e-12)
    # due west: the opposite sign; due north with an east axis: broadside, all phases equal
    assert cos_theta(np.zeros(2), h, np.array([-50.0, 0.0]), east) == pytest.approx(-c, abs=1e-15)
    assert np.allclose(steering_vector(np.zeros(2), h, np.array([0.0, 70.0]), 4, 0.5, axis=east), 1.0, atol=1e-12)
    # heading 0 is north (the y axis), 180 south, 45 north-east; a node 30 m north, 40 m east, 0 m down
    assert np.array_equal(heading_axis(0), [0.0, 1.0, 0.0]) and np.array_equal(heading_axis(180), [0.0, -1.0, 0.0])
    ne = heading_axis(45)
    assert ne == pytest.approx([np.sqrt(0.5), np.sqrt(0.5), 0.0], abs=1e-15)
    assert cos_theta(np.zeros(2), 1e-9, np.array([40.0, 30.0]), heading_axis(0)) == pytest.approx(0.6, abs=1e-9)


def test_gradient_of_the_gain_with_an_oriented_axis_matches_finite_differences():
    rng = np.random.default_rng(2)
    m, s, h = 4, 0.5, 100.0
    u = rng.uniform(-200, 200, (20, 2))
    node = np.array([120.0, -40.0])
    X = rng.normal(size=(20, m, m)) + 1j * rng.normal(size=(20, m, m))
    W = X @ np.conj(np.swapaxes(X, -1, -2))
    for axis in (heading_axis(90), heading_axis(33.0), np.array([0.6, 0.0, -0.8]), VERTICAL_AXIS):
        g, grad = gain_and_gradient(u, h, node, W, m, s, axis)
        eps = 1e-4
        for k in range(2):
            e = np.zeros(2)
            e[k] = eps
            gp, _ = gain_and_gradient(u + e, h, node, W, m, s, axis)
            gm, _ = gain_and_gradient(u - e, h, node, W, m, s, axis)
            fd = (gp - gm) / (2 * eps)
            assert np.allclose(grad[:, k], fd, rtol=1e-5, atol=1e-9 * np.max(np.abs(g)))
    # the vertical axis gives the paper's gradient
    g0, d0 = gain_and_gradient(u, h, node, W, m, s)
    g1, d1 = gain_and_gradient(u, h, node, W, m, s, VERTICAL_AXIS)
    assert np.allclose(g0, g1, rtol=1e-12) and np.allclose(d0, d1, rtol=1e-10, atol=1e-18)


def test_cos_theta_box_contains_every_sampled_value():
    rng = np.random.default_rng(4)
    for axis in (heading_axis(90), heading_axis(211.0), np.array([0.6, 0.0, -0.8]), VERTICAL_AXIS):
        lo = rng.uniform(-300, 300, (300, 2))
        hi = lo + rng.uniform(0, 200, (300, 2))
        h = rng.uniform(5, 200)
        c_lo, c_hi = cos_theta_box(lo, hi, h, axis)
        t = rng.uniform(size=(64, 1, 2))
        off = lo + t * (hi - lo)  # (64, 300, 2) points of each box
        c = cos_theta(np.zeros(2), h, off, axis)
        assert np.all(c >= c_lo - 1e-15) and np.all(c <= c_hi + 1e-15)


# --- scenario keys --------------------------------------------------------------------------------


def test_keys_absent_keep_the_paper_model_and_the_normalised_dict(case1):
    assert case1.array_model == "paper" and case1.alice_axis is None and case1.jack_axis is None
    assert case1.array_axes() == (None, None)
    radio = case1.to_dict()["radio"]
    assert not {"array_model", "alice_array_axis_deg", "jack_array_axis_deg"} & set(radio)
    sc = case1.with_overrides(AXES)
    assert np.array_equal(sc.alice_axis, [1.0, 0.0, 0.0]) and np.array_equal(sc.jack_axis, [0.0, 1.0, 0.0])
    vert = case1.with_overrides({"radio.array_model": "ula3d"})  # axes default to vertical
    assert np.array_equal(vert.alice_axis, VERTICAL_AXIS) and np.array_equal(vert.jack_axis, VERTICAL_AXIS)
    assert case1.with_overrides({"radio.array_model": "paper"}).alice_axis is None


@pytest.mark.parametrize("overrides, key", [
    ({"radio.alice_array_axis_deg": 90}, "radio.alice_array_axis_deg"),  # an axis needs ula3d
    ({"radio.array_model": "paper", "radio.jack_array_axis_deg": "vertical"}, "radio.jack_array_axis_deg"),
    ({"radio.array_model": "ula3d", "radio.alice_array_axis_deg": 400}, "radio.alice_array_axis_deg"),
    ({"radio.array_model": "ula3d", "radio.alice_array_axis_deg": "east"}, "radio.alice_array_axis_deg"),
    ({"radio.array_model": "ula3d", "radio.jack_array_axis_deg": True}, "radio.jack_array_axis_deg"),
    ({"radio.array_model": "ula3d", "radio.jack_array_axis_deg": float("nan")}, "radio.jack_array_axis_deg"),
    ({"radio.array_model": "oriented"}, "radio.array_model"),
])
def test_bad_array_keys_are_refused_naming_the_key(case1, overrides, key):
    with pytest.raises(ScenarioError) as e:
        case1.with_overrides(overrides)
    assert e.value.path == key


def test_options_absent_give_the_same_plan_file_and_a_vertical_ula3d_the_same_design(case1):
    for s in ("fast", "fhf_bf"):
        plan = get_scheme(s).plan(case1)
        text = plan.to_json()
        assert "array_model" not in text and "array_axis" not in text
        explicit = get_scheme(s).plan(case1.with_overrides({"radio.array_model": "paper"})).to_json()
        assert _without_scenario_echo(explicit) == _without_scenario_echo(text), s
        # ula3d with vertical axes: the same channels exactly; the gradients' other (equal) formula rounds
        # differently, so the searched tracks agree to rounding, not bit for bit
        vert = get_scheme(s).plan(case1.with_overrides({"radio.array_model": "ula3d"}))
        assert np.allclose(vert.alice_m, plan.alice_m, rtol=0, atol=1e-5), s
        assert np.allclose(vert.jack_m, plan.jack_m, rtol=0, atol=1e-5), s
        assert vert.asr_bps_hz == pytest.approx(plan.asr_bps_hz, abs=1e-6), s
        assert vert.asr_bps_hz <= vert.certificate["upper_bound_bps_hz"] <= vert.certificate["mission_upper_bound_bps_hz"]


# --- planning under ula3d ------------------------------------------------------------------------


@pytest.mark.parametrize("case", ["case1", "case2"])
@pytest.mark.parametrize("scheme", ["fast", "fhf_bf"])
def test_ula3d_plans_are_feasible_below_their_bounds_and_differ_from_the_paper(request, case, scheme):
    paper_sc = request.getfixturevalue(case)
    sc = paper_sc.with_overrides(AXES)
    plan = get_scheme(scheme).plan(sc)
    paper = get_scheme(scheme).plan(paper_sc)
    assert plan.violations() == []
    c = plan.certificate
    rates = plan.metrics.secrecy_rate_bps_hz
    assert np.all(rates <= np.array(c["slot_upper_bound_bps_hz"]))
    assert plan.asr_bps_hz <= c["upper_bound_bps_hz"] <= c["mission_upper_bound_bps_hz"]
    assert abs(plan.asr_bps_hz - paper.asr_bps_hz) > 1e-3
    assert not np.allclose(plan.w_a, paper.w_a)
    # the plan file reads back to the same oriented model and the same rates
    from planner.plan import Plan

    again = Plan.from_json(plan.to_json())
    assert np.array_equal(again.scenario.alice_axis, [1.0, 0.0, 0.0])
    assert np.allclose(again.metrics.secrecy_rate_bps_hz, rates, rtol=1e-12, atol=1e-12)


def test_random_trajectories_never_beat_the_ula3d_mission_bound(small):
    for axes in ((90, 0), (30, 250)):
        sc = small.with_overrides({"radio.array_model": "ula3d", "radio.alice_array_axis_deg": axes[0],
                                   "radio.jack_array_axis_deg": axes[1]})
        bound = mission_upper_bound(sc)
        rng = np.random.default_rng(7)
        for _ in range(15):
            a, j = _random_feasible_tracks(sc, rng)
            ch = slot_channels(sc, a[1:], j[1:])
            _, r_sc = sc_optimum(ch)
            *_, r_scs = scs_optimum(ch)
            gain = np.sort(r_scs - r_sc)[::-1][:sc.n_sensing]
            assert (r_sc.sum() + gain.sum()) / sc.n_slots <= bound
            assert np.all(r_sc <= slot_upper_bounds(sc, a[1:], j[1:], -np.ones(sc.n_slots, int)) + 1e-12)


def test_worst_leakage_bound_holds_for_random_eves_under_ula3d(small):
    sc = small.with_overrides({**AXES, "ground.eve_uncertainty_m": 15.0})
    plan = get_scheme("fast").plan(sc)
    from planner.beams import covariance

    W_a, W_j = covariance(plan.w_a), covariance(plan.w_j)
    wl = worst_leakage(sc, plan.alice_slots_m, W_a, plan.R_r, plan.jack_slots_m, W_j)
    rng = np.random.default_rng(5)
    rho = 15.0 * np.sqrt(rng.uniform(size=2000))
    t = rng.uniform(0, 2 * np.pi, 2000)
    pts = sc.eve_m + np.column_stack([rho * np.cos(t), rho * np.sin(t)])
    leak = leakage_bps_hz(sc, plan.alice_slots_m, W_a, plan.R_r, plan.jack_slots_m, W_j,
                          np.broadcast_to(pts, (plan.n_slots,) + pts.shape))
    assert np.all(leak.max(axis=1) <= wl.bound_bps_hz + 1e-12)
    assert np.all(wl.value_bps_hz <= wl.bound_bps_hz)
