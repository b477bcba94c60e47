"""The ``fast`` scheme against uncertain / several eavesdroppers (Scenario.robust_eve): with the keys
absent or r = 0 nothing changes; with r = 10 m (and a second Eve) the robust plan's verified worst
case beats the nominal plan's, and no Eve inside the disk leaks more than the plan's bound."""

from pathlib import Path

import numpy as np
import pytest

from planner.beams import covariance
from planner.eve_region import leakage_bps_hz
from planner.model import channel, sinr
from planner.plan import Plan
from planner.scenario import load_scenario
from planner.schemes import get_scheme

ROOT = Path(__file__).resolve().parents[1]
R = 10.0


@pytest.fixture(scope="module")
def case1():
    return load_scenario(ROOT / "missions" / "case1.yaml")


@pytest.fixture(scope="module")
def nominal(case1):
    return get_scheme("fast").plan(case1)


def _worst_of(p, sc):
    """The worst case of plan p's tracks and beams over sc's disks."""
    return Plan(p.scheme, sc, p.alice_m, p.jack_m, p.W_a, p.W_j, p.R_r, p.w_a, p.w_j, p.targets).worst_case


def test_zero_radius_is_the_nominal_plan(case1, nominal):
    sc0 = case1.with_overrides({"ground.eve_uncertainty_m": 0})
    assert not sc0.robust_eve
    text = get_scheme("fast").plan(sc0).to_json()
    # byte for byte the nominal plan file, but for the echoed mission key itself
    assert ',\n   "eve_uncertainty_m": 0' in text
    assert text.replace(',\n   "eve_uncertainty_m": 0', "", 1) == nominal.to_json()
    assert get_scheme("fast").plan(load_scenario(ROOT / "missions" / "case1.yaml")).to_json() == nominal.to_json()


def test_robust_plan_beats_nominal_worst_case_and_bound_holds(case1, nominal):
    sc = case1.with_overrides({"ground.eve_uncertainty_m": R})
    p = get_scheme("fast").plan(sc)
    wc = p.worst_case
    nom = _worst_of(nominal, sc)["worst_case_asr_bps_hz"]
    assert wc["worst_case_asr_bps_hz"] > nom + 0.5, (wc["worst_case_asr_bps_hz"], nom)
    # 10,000 Eves drawn uniformly in the disk: none pushes a slot below the plan's lower bound
    rng = np.random.default_rng(0)
    rad, ang = R * np.sqrt(rng.uniform(size=10_000)), rng.uniform(0, 2 * np.pi, size=10_000)
    eves = sc.eve_m + np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])
    ua, uj = p.alice_m[1:], p.jack_m[1:]
    W_a, W_j = covariance(p.w_a), covariance(p.w_j)
    n = sc.n_slots
    leak = leakage_bps_hz(sc, ua, W_a, p.R_r, uj, W_j, np.broadcast_to(eves, (n,) + eves.shape))  # (n, 10000)
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    g_b = sinr(channel(ua, sc.h_a_m, sc.bob_m, M, s, beta), W_a, sc.noise_bob_w, channel(uj, sc.h_j_m, sc.bob_m, M, s, beta),
               W_j, sc.phi_jb, p.R_r, sc.phi_rb)
    rate = np.maximum(np.log2(1 + g_b)[:, None] - leak, 0.0)
    low = np.asarray(wc["slot_rate_lower_bound_bps_hz"])
    assert np.all(rate >= low[:, None] - 1e-9)
    pos = low > 0  # the same, as leakage, where the bound is not clamped at 0
    assert np.all(leak.max(axis=1)[pos] <= (np.log2(1 + g_b) - low)[pos] + 1e-9)


def test_two_eves_robust_plan_beats_nominal(case1, nominal):
    sc = case1.with_overrides({"ground.eve_uncertainty_m": R, "ground.eves_m": [[80, 20]]})
    p = get_scheme("fast").plan(sc)
    assert p.worst_case["worst_case_asr_bps_hz"] > _worst_of(nominal, sc)["worst_case_asr_bps_hz"] + 0.5
    assert p.asr_bps_hz >= p.worst_case["worst_case_asr_bps_hz"] - 1e-9  # the samples are points of the disks


def test_p13_polish_only_raises_slots_and_keeps_gamma(case1, monkeypatch):
    """Robust sensing slots where the closed form meets Gamma get a few P13 steps; a slot takes them only
    where its sampled worst case rises and Gamma still holds (case 1, r = 10 m, a second Eve)."""
    import planner.schemes.fast as fast_mod

    sc = case1.with_overrides({"ground.eve_uncertainty_m": R, "ground.eves_m": [[80, 20]]})
    p1 = get_scheme("fast").plan(sc)
    kept = np.asarray(p1.solver["p13_polish_slots_kept"], int) - 1
    monkeypatch.setattr(fast_mod, "_robust_polish", lambda *a, **k: np.zeros(0, int))
    p0 = get_scheme("fast").plan(sc)
    assert np.array_equal(p0.alice_m, p1.alice_m) and np.array_equal(p0.jack_m, p1.jack_m)  # beams only
    r0, r1 = p0.metrics.secrecy_rate_bps_hz, p1.metrics.secrecy_rate_bps_hz
    assert kept.size >= 4 and np.all(r1[kept] > r0[kept])
    others = np.setdiff1d(np.arange(sc.n_slots), kept)
    assert np.array_equal(r1[others], r0[others])
    assert p1.asr_bps_hz > p0.asr_bps_hz + 0.05  # 7.6333 -> 7.7071
    assert p1.min_sensing_margin_db >= 0.0
