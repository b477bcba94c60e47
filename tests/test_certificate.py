"""The certificate: no scheme, no random design and no local search beats its bounds."""

import json

import numpy as np
import pytest

from planner.certificate import _fejer_min, certificate, mission_upper_bound, slot_upper_bounds
from planner.optim.fast_beams import sc_optimum, scs_optimum, slot_channels
from planner.optim.fast_search import refine
from planner.optim.fast_socp import TrackProgram
from planner.plan import Plan
from planner.schemes import SCHEMES, get_scheme


@pytest.fixture(scope="module")
def small_plans(small):
    return {name: get_scheme(name).plan(small) for name in SCHEMES}


def test_every_scheme_stays_below_both_bounds(small_plans):
    for name, plan in small_plans.items():
        c = plan.certificate
        rates = plan.metrics.secrecy_rate_bps_hz
        assert np.all(rates <= np.array(c["slot_upper_bound_bps_hz"])), name
        assert plan.asr_bps_hz <= c["upper_bound_bps_hz"] <= c["mission_upper_bound_bps_hz"], name
        assert c["gap_bps_hz"] == pytest.approx(c["upper_bound_bps_hz"] - plan.asr_bps_hz)
    # fast's SC beams are the per-slot optimum at its positions: there the gap is the bound's own slack
    fast = small_plans["fast"]
    gap = np.array(fast.certificate["slot_upper_bound_bps_hz"]) - fast.metrics.secrecy_rate_bps_hz
    assert np.all(gap[fast.targets < 0] < 5e-3)
    assert np.all(gap < 0.6)  # sensing slots: rigorous, looser with M = 2 (docs/plan-format.md)


def test_certificate_is_in_the_plan_file_and_not_read_back(small_plans):
    plan = small_plans["fast"]
    doc = json.loads(plan.to_json())
    c = doc["certificate"]
    assert set(c) >= {"upper_bound_bps_hz", "gap_bps_hz", "mission_upper_bound_bps_hz", "mission_gap_bps_hz",
                      "slot_upper_bound_bps_hz", "method"}
    want = c["upper_bound_bps_hz"]
    doc["certificate"]["upper_bound_bps_hz"] = -1.0  # derived data: recomputed, never trusted
    assert Plan.from_dict(doc).certificate["upper_bound_bps_hz"] == pytest.approx(want, rel=1e-12)


def _random_feasible_tracks(sc, rng):
    """A random pair of tracks meeting (1)-(2): a random walk inside the reachable lenses."""
    d = sc.v_max_mps * sc.dt_s
    out = []
    for s, e in ((sc.alice_start_m, sc.alice_end_m), (sc.jack_start_m, sc.jack_end_m)):
        s, e = np.asarray(s, float), np.asarray(e, float)
        tr = [s]
        for n in range(1, sc.n_slots):
            for _ in range(200):
                step = rng.uniform(-d, d, 2)
                if np.linalg.norm(step) > d:
                    continue
                p = tr[-1] + step
                if np.linalg.norm(p - e) <= (sc.n_slots - n) * d:
                    break
            else:
                p = tr[-1] + (e - tr[-1]) * min(1.0, d / max(np.linalg.norm(e - tr[-1]), 1e-9))
            tr.append(p)
        tr.append(e)
        out.append(np.array(tr))
    return out


def test_random_trajectories_with_optimal_beams_never_beat_the_mission_bound(small):
    sc = small
    bound = mission_upper_bound(sc)
    rng = np.random.default_rng(7)
    best = 0.0
    for _ in range(25):
        a, j = _random_feasible_tracks(sc, rng)
        ch = slot_channels(sc, a[1:], j[1:])
        _, r_sc = sc_optimum(ch)
        *_, r_scs = scs_optimum(ch)
        # the N_s best AN gains may go to sensing slots, the rest are SC slots (sensing constraint relaxed)
        gain = np.sort(r_scs - r_sc)[::-1][:sc.n_sensing]
        best = max(best, (r_sc.sum() + gain.sum()) / sc.n_slots)
        assert np.all(r_sc <= slot_upper_bounds(sc, a[1:], j[1:], -np.ones(sc.n_slots, int)) + 1e-12)
    assert best <= bound


def test_local_search_from_random_starts_never_beats_the_mission_bound(small):
    sc = small
    prog = TrackProgram(sc)
    rng = np.random.default_rng(11)
    bound = mission_upper_bound(sc)
    for _ in range(4):
        a, j = _random_feasible_tracks(sc, rng)
        sep = np.sqrt(np.sum((a - j) ** 2, 1) + (sc.h_a_m - sc.h_j_m) ** 2)[1:]
        if np.any(sep < sc.d_min_m):
            continue
        res = refine(sc, prog, a, j)
        assert res.rate_bps_hz <= bound


def test_fejer_minimum_against_dense_sampling():
    rng = np.random.default_rng(3)
    for m in (2, 3, 4, 8):
        for _ in range(200):
            lo = rng.uniform(-2, 2)
            hi = lo + rng.uniform(0, 0.5)
            d = np.linspace(lo, hi, 4001)
            x = np.pi * 0.5 * d
            with np.errstate(invalid="ignore", divide="ignore"):
                f = np.where(np.abs(np.sin(x)) > 1e-12, np.sin(m * x) ** 2 / np.sin(x) ** 2, m * m) / m**2
            got = _fejer_min(np.array([lo]), np.array([hi]), m, 0.5)[0]
            assert got <= f.min() + 1e-9


def test_case1_all_schemes_below_the_bounds(case1):
    plans = [get_scheme(n).plan(case1) for n in ("fast", "fhf", "single_uav")]
    mission = mission_upper_bound(case1)
    for p in plans:
        c = certificate(p)
        assert p.asr_bps_hz <= c["upper_bound_bps_hz"] <= mission
    assert plans[0].asr_bps_hz >= 9.8195  # fast >= the paper's proposed on case 1


def test_a_long_mission_is_bounded_over_groups_of_slots_which_only_loosens_the_bound(small, small_plans, monkeypatch):
    """Beyond MAX_BOUND_ROWS slots the mission bound is taken over groups of consecutive slots (the
    union of their lenses): never below the slot-by-slot bound, and every scheme stays below it."""
    import planner.certificate as cert

    per_slot = cert._mission_bound(small)
    assert small.n_slots <= cert.MAX_BOUND_ROWS and list(cert._slot_groups(small.n_slots)) == list(
        range(1, small.n_slots + 1))
    monkeypatch.setattr(cert, "MAX_BOUND_ROWS", 3)
    monkeypatch.setattr(cert, "_MISSION_CACHE", {})  # the grouped value must not reach later tests
    first = cert._slot_groups(small.n_slots)
    assert len(first) == 3 and first[0] == 1 and np.all(np.diff(first) >= 1)
    assert len(cert._per_slot(np.arange(3.0), small.n_slots)) == small.n_slots
    grouped = cert._mission_bound(small)
    assert per_slot <= grouped < per_slot + 3.0
    for name, plan in small_plans.items():
        assert plan.asr_bps_hz <= grouped, name
    assert cert.mission_upper_bound(small) == grouped
