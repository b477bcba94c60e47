"""Several and uncertain eavesdroppers (beyond the paper): scenario keys, the planners' sample set,
the verified worst case over the disks, the plan's worst_case section and the flight's checks."""

import json

import numpy as np
import pytest

from planner.beams import covariance
from planner.errors import ScenarioError
from planner.eve_region import (draw_true_eves, eve_sample_points, leakage_bps_hz, true_eve_rates,
                                worst_leakage)
from planner.plan import Plan
from planner.schemes import get_scheme


@pytest.fixture(scope="module")
def fast1(case1):
    return get_scheme("fast").plan(case1)


def _on(plan, sc):
    """The same design judged on another scenario (e.g. the nominal plan against uncertain Eves)."""
    p = plan
    return Plan(p.scheme, sc, p.alice_m, p.jack_m, p.W_a, p.W_j, p.R_r, p.w_a, p.w_j, p.targets)


def test_keys_absent_or_zero_radius_keep_the_paper_s_single_eve(case1, fast1):
    assert not case1.robust_eve and case1.eves_m is None and case1.eve_uncertainty_m is None
    assert case1.all_eves_m.tolist() == [case1.eve_m.tolist()] and case1.eve_radii_m.tolist() == [0.0]
    zero = case1.with_overrides({"ground.eve_uncertainty_m": 0})
    assert not zero.robust_eve
    p0 = get_scheme("fast").plan(zero)
    assert p0.asr_bps_hz == fast1.asr_bps_hz and np.array_equal(p0.alice_m, fast1.alice_m)
    assert np.array_equal(p0.w_a, fast1.w_a) and np.array_equal(p0.w_j, fast1.w_j)
    assert fast1.worst_case is None and "worst_case" not in json.loads(fast1.to_json())


def test_sample_points_are_the_centre_and_two_rings():
    pts = eve_sample_points([[60.0, 60.0], [80.0, 20.0]], [10.0, 0.0])
    assert pts.shape == (1 + 6 + 12 + 1, 2)
    d = np.linalg.norm(pts[:19] - [60, 60], axis=1)
    assert d[0] == 0 and np.allclose(d[1:7], 5.0) and np.allclose(d[7:19], 10.0)
    assert pts[19].tolist() == [80.0, 20.0]


def test_the_worst_case_bound_holds_at_10000_random_eves_and_its_value_is_attained(case1, fast1):
    """Case 1, r = 10 m: no uniformly drawn Eve leaks more than the bound; the value is a real point's."""
    sc = case1.with_overrides({"ground.eve_uncertainty_m": 10})
    A, J, W_a, W_j, R = fast1.alice_slots_m, fast1.jack_slots_m, covariance(fast1.w_a), covariance(fast1.w_j), fast1.R_r
    wl = worst_leakage(sc, A, W_a, R, J, W_j)
    rng = np.random.default_rng(7)
    rho, ang = 10 * np.sqrt(rng.uniform(size=10000)), rng.uniform(0, 2 * np.pi, 10000)
    pts = sc.eve_m + np.column_stack([rho * np.cos(ang), rho * np.sin(ang)])
    leak = leakage_bps_hz(sc, A, W_a, R, J, W_j, np.broadcast_to(pts, (len(A),) + pts.shape))
    assert np.all(leak.max(axis=1) <= wl.bound_bps_hz + 1e-12)
    assert np.all(wl.error_bps_hz >= 0) and np.max(wl.error_bps_hz) < 0.05
    at = leakage_bps_hz(sc, A, W_a, R, J, W_j, wl.where_m[:, None, :])[:, 0]
    assert np.allclose(at, wl.value_bps_hz, rtol=0, atol=1e-12)
    assert np.all(np.linalg.norm(wl.where_m - sc.eve_m, axis=1) <= 10 + 1e-9)
    # the nominal Eve is one point of the disk: never more than the worst case
    assert np.all(leakage_bps_hz(sc, A, W_a, R, J, W_j, sc.eve_m) <= wl.value_bps_hz + 1e-12)


def test_a_zero_radius_eve_is_evaluated_exactly(case1, fast1):
    sc = case1.with_overrides({"ground.eves_m": [[80.0, 20.0]]})
    A, J, W_a, W_j = fast1.alice_slots_m, fast1.jack_slots_m, covariance(fast1.w_a), covariance(fast1.w_j)
    wl = worst_leakage(sc, A, W_a, fast1.R_r, J, W_j)
    each = [leakage_bps_hz(sc, A, W_a, fast1.R_r, J, W_j, e) for e in sc.all_eves_m]
    assert np.array_equal(wl.value_bps_hz, np.maximum(*each)) and np.array_equal(wl.bound_bps_hz, wl.value_bps_hz)
    assert np.array_equal(wl.eve_index, (each[1] > each[0]).astype(int))


def test_the_plan_records_its_worst_case_and_the_nominal_plan_loses_to_uncertainty(case1, fast1):
    sc = case1.with_overrides({"ground.eve_uncertainty_m": 10, "ground.eves_m": [[80.0, 20.0]]})
    judged = _on(fast1, sc)
    w = judged.worst_case
    assert w["worst_case_asr_lower_bound_bps_hz"] <= w["worst_case_asr_bps_hz"] <= judged.asr_bps_hz  # sampled
    assert w["worst_case_asr_bps_hz"] < fast1.asr_bps_hz - 1.0  # case 1: 9.85 at the assumed Eve only
    assert len(w["worst_eve_m"]) == sc.n_slots and set(w["worst_eve_index"]) <= {0, 1}
    doc = json.loads(judged.to_json())
    assert doc["worst_case"]["worst_case_asr_bps_hz"] == pytest.approx(w["worst_case_asr_bps_hz"])
    back = Plan.from_dict(doc)  # derived: recomputed from the file's positions and beams
    assert back.worst_case["worst_case_asr_bps_hz"] == pytest.approx(w["worst_case_asr_bps_hz"], rel=1e-12)


def test_true_eves_are_drawn_in_their_disks_and_never_beat_the_verified_worst_case(case1, fast1):
    sc = case1.with_overrides({"ground.eve_uncertainty_m": [10, 4], "ground.eves_m": [[80.0, 20.0]]})
    judged = _on(fast1, sc)
    low = np.array(judged.worst_case["slot_rate_lower_bound_bps_hz"])
    for seed in range(20):
        t = draw_true_eves(sc, seed)
        assert np.all(np.linalg.norm(t - sc.all_eves_m, axis=1) <= sc.eve_radii_m)
        assert np.all(true_eve_rates(sc, judged, t) >= low - 1e-12)
    assert np.array_equal(draw_true_eves(sc, 3), draw_true_eves(sc, 3))


@pytest.mark.parametrize("over,match", [
    ({"ground.eve_uncertainty_m": -1}, r"ground\.eve_uncertainty_m: got -1"),
    ({"ground.eve_uncertainty_m": [1, 2]}, r"a list of 1 radii"),
    ({"ground.eve_uncertainty_m": 200}, r"\[0, 100\] m"),
    ({"ground.eves_m": [[1.0, 2.0]] * 8}, r"at most 7 further eavesdroppers"),
    ({"ground.eve_uncertainty_m": 30}, r"does not reach Bob"),
])
def test_bad_eve_keys_name_the_field(case1, over, match):
    with pytest.raises(ScenarioError, match=match):
        case1.with_overrides(over)


def test_a_flight_reports_its_worst_case_and_the_hidden_true_eve(case1):
    from sim.lockstep import fly_lockstep
    from sim.verify import FlownBeams, verify

    sc = case1.with_overrides({"ground.eve_uncertainty_m": 10})
    plan = get_scheme("fhf").plan(sc)
    flight = fly_lockstep(plan)
    beams = FlownBeams.from_tables(plan, flight.tables["alice"], flight.tables["jack"])
    rep = verify(plan, flight.tracks["alice"], flight.tracks["jack"], flight.t0_s, beams,
                 mission_complete=flight.complete)
    assert rep.passed, rep.table()
    w = rep.worst_case
    assert w["flown_lower_bound_bps_hz"] <= w["flown_asr_bps_hz"] and w["true_eve_seed"] == 0
    assert rep.check("true_eve_rate_vs_worst_case").passed and rep.check("worst_case_asr_flown").passed
    assert "hidden true Eve (seed 0) at" in rep.table() and json.dumps(rep.to_dict(), allow_nan=False)


def test_the_claimed_worst_case_holds_from_the_plan_file_alone(case1):
    """Case 1, r = 10 m: read the plan file as plain JSON (positions, beams, sensing covariances and the
    claimed per-slot worst case), evaluate 10,000 uniformly drawn Eve positions with the model's
    channel and SINR functions: no slot's secrecy rate falls below the claimed lower bound, and none
    below the claimed worst-case rate by more than the stated error."""
    from planner.model import channel, secrecy_rate, sinr

    sc = case1.with_overrides({"ground.eve_uncertainty_m": 10})
    doc = json.loads(get_scheme("fast").plan(sc).to_json())
    slots = doc["slots"]

    def arr(key):
        return np.array([np.array(s[key])[..., 0] + 1j * np.array(s[key])[..., 1] for s in slots])

    ua = np.array([[s["alice"]["x_m"], s["alice"]["y_m"]] for s in slots])
    uj = np.array([[s["jack"]["x_m"], s["jack"]["y_m"]] for s in slots])
    w_a, w_j, R = arr("w_a"), arr("w_j"), arr("R_r")
    W_a, W_j = w_a[:, :, None] * np.conj(w_a[:, None, :]), w_j[:, :, None] * np.conj(w_j[:, None, :])
    g = doc["scenario"]["ground"]
    M, s_, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    g_b = sinr(channel(ua, sc.h_a_m, g["bob_m"], M, s_, beta), W_a, sc.noise_bob_w,
               channel(uj, sc.h_j_m, g["bob_m"], M, s_, beta), W_j, sc.phi_jb, R, sc.phi_rb)
    rng = np.random.default_rng(2026)
    rho, ang = 10 * np.sqrt(rng.uniform(size=10000)), rng.uniform(0, 2 * np.pi, 10000)
    eves = np.array(g["eve_m"]) + np.column_stack([rho * np.cos(ang), rho * np.sin(ang)])
    lowest = np.full(len(slots), np.inf)
    for chunk in np.array_split(eves, 10):
        e = chunk[None, :, :]
        g_e = sinr(channel(ua[:, None], sc.h_a_m, e, M, s_, beta), W_a[:, None], sc.noise_eve_w,
                   channel(uj[:, None], sc.h_j_m, e, M, s_, beta), W_j[:, None], sc.phi_je, R[:, None], sc.phi_re)
        lowest = np.minimum(lowest, secrecy_rate(g_b[:, None], g_e).min(axis=1))
    w = doc["worst_case"]
    assert np.all(lowest >= np.array(w["slot_rate_lower_bound_bps_hz"]) - 1e-9)
    assert np.all(lowest >= np.array(w["slot_rate_bps_hz"]) - w["max_error_bps_hz"] - 1e-9)
    assert w["max_error_bps_hz"] <= 0.0101


def test_the_stated_error_stays_small_with_eight_antennas(case1):
    """Boxes are kept by rank: a slot whose leakage has many near-maximal regions (M = 8) is searched
    again with more boxes until its bound is within 0.01 bps/Hz of an attained value (it was 0.2)."""
    sc = case1.with_overrides({"ground.eve_uncertainty_m": 10, "radio.antennas": 8})
    p = get_scheme("fhf").plan(sc)
    A, J, W_a, W_j = p.alice_slots_m, p.jack_slots_m, covariance(p.w_a), covariance(p.w_j)
    wl = worst_leakage(sc, A, W_a, p.R_r, J, W_j)
    assert np.max(wl.error_bps_hz) <= 0.0101
    coarse = worst_leakage(sc, A, W_a, p.R_r, J, W_j, keep=4, rounds=4)  # the passes also repair coarse settings
    assert np.all(coarse.bound_bps_hz >= wl.value_bps_hz - 1e-12) and np.max(coarse.error_bps_hz) <= 0.0101
    assert np.all(worst_leakage(sc, A, W_a, p.R_r, None, None).value_bps_hz >= wl.value_bps_hz)  # no Jack: more leaks
