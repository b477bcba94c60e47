"""The coupled mission bound (planner.bound_mission): rigorous, never below a design, deterministic, reported."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

import planner.bound_mission as bm
from planner import bound_taylor as T
from planner.bound_rate import leaf_bounds
from planner.certificate import _COUPLED_CACHE, mission_upper_bound
from planner.optim.fast_beams import sc_optimum, sc_upper_bound, scs_optimum, slot_channels
from planner.schemes import get_scheme


@pytest.fixture()
def cheap(monkeypatch):
    """A small search: a coarse grid and a budget of 1,500 leaves (the shipped one is 170,000)."""
    monkeypatch.setattr(bm, "GRID", 3)
    monkeypatch.setattr(bm, "LEAF_BUDGET", 1500)
    _COUPLED_CACHE.clear()
    yield
    _COUPLED_CACHE.clear()


def test_taylor_models_enclose_sampled_values():
    rng = np.random.default_rng(3)
    c = rng.uniform(0.5, 2.0, (200, 2))
    h = rng.uniform(0.0, 0.3, (200, 2))
    x, y = T.variable(c, h, 0), T.variable(c, h, 1)
    f = T.log2(T.add(T.mul(x, T.inv(y)), T.sqrt(T.mul(x, y))))  # log2(x / y + sqrt(x y))
    pts = c[:, None, :] + h[:, None, :] * rng.uniform(-1, 1, (200, 50, 2))
    val = np.log2(pts[..., 0] / pts[..., 1] + np.sqrt(pts[..., 0] * pts[..., 1]))
    assert np.all(val <= T.upper(f)[:, None]) and np.all(val >= T.lower(f)[:, None])
    z = T.variable(c, 0 * h, 0)  # a box of zero width: the value itself, up to the rounding slack
    assert np.allclose(T.upper(T.log2(z)), np.log2(c[:, 0]), rtol=0, atol=1e-6)


@pytest.mark.parametrize("sensing", [False, True])
def test_leaf_bounds_hold_for_sampled_designs_and_are_tight_on_small_boxes(case1, sensing):
    rng = np.random.default_rng(5)
    n, k = (12, 12) if sensing else (30, 30)  # the sensing slots' sampled optimum is a branch and bound itself
    lo_a, lo_j = rng.uniform([-60, -40], [140, 120], (n, 2)), rng.uniform([-60, -40], [140, 120], (n, 2))
    wa, wj = rng.uniform(0.1, 6.0, (n, 2)), rng.uniform(0.1, 6.0, (n, 2))
    b = leaf_bounds(case1, lo_a, lo_a + wa, lo_j, lo_j + wj, sensing=sensing)
    for i in range(n):
        pa = lo_a[i] + wa[i] * rng.uniform(0, 1, (k, 2))
        pj = lo_j[i] + wj[i] * rng.uniform(0, 1, (k, 2))
        ch = slot_channels(case1, pa, pj)
        r = scs_optimum(ch)[3] if sensing else sc_optimum(ch)[1]
        assert np.all(r <= b[i]), i
    if not sensing:  # 0.5 m boxes at case 1's optimum positions: within 0.05 bps/Hz of the point bound
        a, j = np.array([[-19.9, 56.1]]), np.array([[43.9, 35.5]])
        pt = sc_upper_bound(slot_channels(case1, a, j))[0]
        box = leaf_bounds(case1, a - 0.25, a + 0.25, j - 0.25, j + 0.25)[0]
        assert pt - 1e-9 <= box <= pt + 0.05


def test_reach_radii_by_hand_and_against_random_flyable_tracks(case1):
    fly = case1.with_overrides({"uav.a_max_mps2": 5.0, "uav.j_max_mps3": 10.0})
    r = bm.reach_radii(fly, "alice", 6)
    h, a = fly.dt_s, 5.0
    # from hover: the first chord is at most a h^2 / 6 (a(0) = 0, a_1 <= a_max), then it grows by
    # h^2 (a_{k-1} + 4 a_k + a_{k+1}) / 6 <= a h^2 per slot
    assert r[1] == pytest.approx(a * h * h / 6, rel=1e-6)
    assert r[2] == pytest.approx(r[1] + a * h * h / 6 + 5 * a * h * h / 6, rel=1e-6)
    assert np.all(bm.reach_radii(case1, "alice", 6) == pytest.approx(np.arange(7) * 10.0, rel=1e-6))
    rng = np.random.default_rng(2)
    for _ in range(200):  # random knot accelerations within a_max and j_max h of each other, a_0 = 0
        acc = np.zeros((8, 2))
        for k in range(1, 8):
            step = rng.uniform(-1, 1, 2) * 10.0 * h
            acc[k] = acc[k - 1] + step
            n = np.linalg.norm(acc[k])
            acc[k] *= min(1.0, a / n) if n > 0 else 1.0
            if np.linalg.norm(acc[k] - acc[k - 1]) > 10.0 * h:
                acc[k] = acc[k - 1]
        u = [np.zeros(2) - 0.0, np.zeros(2)]  # u_{-1} = u_0 (hover before the start)
        for k in range(0, 6):
            prev = acc[k - 1] if k >= 1 else np.zeros(2)
            u.append(2 * u[-1] - u[-2] + h * h * (prev + 4 * acc[k] + acc[k + 1]) / 6)
        u = np.array(u[1:])
        if np.max(np.linalg.norm(np.diff(u, axis=0), axis=1)) > fly.v_max_mps * h:
            continue
        assert np.all(np.linalg.norm(u - u[0], axis=1) <= r + 1e-9)


def _random_designs(sc, rng, n):
    """Mean rate of random feasible tracks (random walks within V_max inside the lenses) with every
    slot's beams optimised and the N_s largest AN gains in sensing slots (the sensing constraint left out)."""
    D = sc.v_max_mps * sc.dt_s
    best = 0.0
    for _ in range(n):
        tr = []
        for s, e in ((sc.alice_start_m, sc.alice_end_m), (sc.jack_start_m, sc.jack_end_m)):
            s, e = np.asarray(s, float), np.asarray(e, float)
            p = [s]
            for k in range(1, sc.n_slots):
                for _ in range(100):
                    q = p[-1] + rng.uniform(-D, D, 2)
                    if np.linalg.norm(q - p[-1]) <= D and np.linalg.norm(q - e) <= (sc.n_slots - k) * D:
                        break
                else:
                    q = p[-1] + (e - p[-1]) * min(1.0, D / max(np.linalg.norm(e - p[-1]), 1e-9))
                p.append(q)
            p.append(e)
            tr.append(np.array(p)[1:])
        ch = slot_channels(sc, tr[0], tr[1])
        r_sc = sc_optimum(ch)[1]
        gain = np.sort(scs_optimum(ch)[3] - r_sc)[::-1][:sc.n_sensing]
        best = max(best, (r_sc.sum() + np.maximum(gain, 0).sum()) / sc.n_slots)
    return best


def test_no_scheme_and_no_random_design_beats_the_coupled_bound(small, cheap):
    cb = bm.coupled_bound(small)
    assert cb.stopped == "budget" and cb.rounds >= 2
    values = [v for _, v in cb.history]
    assert all(b <= a for a, b in zip(values, values[1:]))  # anytime: never rises
    for name in ("fast", "fhf_bf", "fhf", "single_uav"):
        assert get_scheme(name).plan(small).asr_bps_hz <= cb.value_bps_hz, name
    assert _random_designs(small, np.random.default_rng(9), 20) <= cb.value_bps_hz
    # the box graph and the leaves only tighten the slot-decoupled bound here (M = 2, N = 6)
    assert cb.value_bps_hz <= mission_upper_bound(small)


def test_flyable_designs_stay_below_the_coupled_bound_with_the_dynamics_reach(small, cheap):
    fly = small.with_overrides({"uav.a_max_mps2": 5.0, "uav.j_max_mps3": 10.0, "timing.t_s": 5,
                                "uav.alice_end_m": [20, 0], "uav.jack_end_m": [20, 0]})
    cb = bm.coupled_bound(fly)
    for name in ("fast", "fhf"):
        plan = get_scheme(name).plan(fly)
        assert not plan.violations()
        assert plan.asr_bps_hz <= cb.value_bps_hz, name
    # the reach of a flyable spline is far below V_max n dt: the bound is below the speed-only one
    assert cb.value_bps_hz < bm.coupled_bound(fly.with_overrides({"uav.a_max_mps2": None, "uav.j_max_mps3": None})).value_bps_hz


def test_certify_keys_run_the_coupled_bound_and_record_how(small, cheap):
    plan = get_scheme("fast").plan(small.with_overrides({"solver.certify_gap": 0.005}))
    c = plan.certificate
    rec = c["mission_bound"]
    assert rec["method"].startswith("coupled") and rec["stopped"] in {"budget", "target", "converged"}
    assert c["mission_upper_bound_bps_hz"] == min(rec["decoupled_bps_hz"], rec["coupled_bps_hz"])
    assert c["certified_gap"] == pytest.approx((c["mission_upper_bound_bps_hz"] - plan.asr_bps_hz) / plan.asr_bps_hz)
    assert "time_s" not in rec  # no wall-clock figure in the file without a time budget
    again = json.loads(plan.to_json())["certificate"]["mission_bound"]
    _COUPLED_CACHE.clear()
    fresh = get_scheme("fast").plan(small.with_overrides({"solver.certify_gap": 0.005}))
    assert json.loads(fresh.to_json())["certificate"]["mission_bound"] == again  # deterministic
    timed = get_scheme("fast").plan(small.with_overrides({"solver.certify_time_s": 0.5})).certificate["mission_bound"]
    assert timed["reproducible"] is False and timed["time_budget_s"] == 0.5 and math.isfinite(timed["time_s"])


def test_keys_absent_keep_the_slot_decoupled_bound(small):
    c = get_scheme("fhf").plan(small).certificate
    assert c["mission_bound"] == {"decoupled_bps_hz": mission_upper_bound(small), "coupled_bps_hz": None,
                                  "method": "slot-decoupled"}
    assert c["mission_upper_bound_bps_hz"] == mission_upper_bound(small)


@pytest.mark.parametrize("name", ["case1", "case2", "case1-flyable", "case2-flyable", "case1-ardupilot", "case2-ardupilot"])
def test_the_coupled_bound_after_one_round_is_above_fast_on_the_shipped_missions(name, monkeypatch):
    """One round on a 2 x 2 grid (a second or two): already rigorous, so never below the best known plan."""
    from planner.scenario import load_scenario

    monkeypatch.setattr(bm, "GRID", 2)
    sc = load_scenario(Path(__file__).resolve().parents[1] / "missions" / f"{name}.yaml")
    cb = bm.coupled_bound(sc, leaf_budget=1)
    assert cb.rounds == 1 and cb.stopped == "budget"
    assert get_scheme("fast").plan(sc).asr_bps_hz <= cb.value_bps_hz
