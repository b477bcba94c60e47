"""The certificate with several or uncertain Eves (beyond the paper) bounds the worst case over the
region: no scheme, no random design judged on a dense sample of the disks, beats it; it is never
looser than the bound at the paper's Eve; with the keys at their neutral values it is that bound."""

import numpy as np
import pytest

from planner.beams import covariance
from planner.certificate import mission_upper_bound, slot_upper_bounds
from planner.eve_region import leakage_bps_hz
from planner.model import channel, sinr
from planner.schemes import SCHEMES, get_scheme

REGION = {"ground.eve_uncertainty_m": 10, "ground.eves_m": [[40, 20]]}


@pytest.fixture(scope="module")
def region(small):
    return small.with_overrides(REGION)


@pytest.fixture(scope="module")
def region_plans(region):
    return {name: get_scheme(name).plan(region) for name in SCHEMES}


def _dense_disks(sc, per_disk: int = 400, seed: int = 3) -> np.ndarray:
    """(E * per_disk, 2) Eves drawn uniformly in every disk, plus the disks' samples."""
    rng = np.random.default_rng(seed)
    pts = [sc.eve_samples_m]
    for c, r in zip(sc.all_eves_m, sc.eve_radii_m):
        rho, ang = r * np.sqrt(rng.uniform(size=per_disk)), rng.uniform(0, 2 * np.pi, per_disk)
        pts.append(c + np.column_stack([rho * np.cos(ang), rho * np.sin(ang)]))
    return np.vstack(pts)


def _worst_rates(sc, ua, w_a, uj, w_j, eves, R_r=None) -> np.ndarray:
    """(n,) secrecy rate of beams (n, M) (and a sensing covariance R_r (n, M, M): an SCS slot) against
    the strongest of ``eves`` (P, 2)."""
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    W_a, W_j = covariance(w_a), None if w_j is None else covariance(w_j)
    h_jb = None if uj is None else channel(uj, sc.h_j_m, sc.bob_m, M, s, beta)
    g_b = sinr(channel(ua, sc.h_a_m, sc.bob_m, M, s, beta), W_a, sc.noise_bob_w, h_jb, W_j, sc.phi_jb, R_r, sc.phi_rb)
    leak = leakage_bps_hz(sc, ua, W_a, R_r, uj, W_j, np.broadcast_to(eves, (len(ua),) + eves.shape))
    return np.maximum(np.log2(1 + g_b) - leak.max(axis=1), 0.0)


def test_every_scheme_stays_below_the_region_bounds(small, region, region_plans):
    for name, plan in region_plans.items():
        c = plan.certificate
        ub = np.array(c["slot_upper_bound_bps_hz"])
        # the plan's own rates are its worst over the samples; its verified worst case is lower still
        assert np.all(plan.metrics.secrecy_rate_bps_hz <= ub), name
        assert np.all(np.array(plan.worst_case["slot_rate_bps_hz"]) <= ub), name
        # the worst case searches the samples too: never above the rates against them
        assert np.all(np.array(plan.worst_case["slot_rate_bps_hz"]) <= plan.metrics.secrecy_rate_bps_hz + 1e-12), name
        assert plan.asr_bps_hz <= c["upper_bound_bps_hz"], name
        assert plan.asr_bps_hz <= c["mission_upper_bound_bps_hz"], name
        # each Eve position of the region bounds the worst case: never looser than the paper's Eve alone
        nominal = slot_upper_bounds(small, plan.alice_slots_m, plan.jack_slots_m, np.asarray(plan.targets))
        assert np.all(ub <= nominal), name
    assert mission_upper_bound(region) <= mission_upper_bound(small)
    # and, for the beam-optimised fast plan, tighter by a margin that matters
    fast = region_plans["fast"]
    nominal = slot_upper_bounds(small, fast.alice_slots_m, fast.jack_slots_m, np.asarray(fast.targets))
    assert np.mean(nominal) - fast.certificate["upper_bound_bps_hz"] > 0.1  # 0.24 bps/Hz here (M = 2)


def test_random_designs_against_a_dense_disk_never_beat_the_slot_bound(region, region_plans):
    """Multistart from below: 1,200 random full-power beam pairs per slot at three plans' positions,
    each judged against 800 Eves drawn in the disks; the best of them stays below the bound."""
    sc = region
    eves = _dense_disks(sc)
    rng = np.random.default_rng(5)
    M = sc.antennas
    for name in ("fast", "fhf_bf", "proposed"):
        plan = region_plans[name]
        ua, uj = plan.alice_slots_m, plan.jack_slots_m
        n = len(ua)
        ub = slot_upper_bounds(sc, ua, uj, -np.ones(n, int))
        best = np.zeros(n)
        for _ in range(12):
            k = 100
            w = rng.normal(size=(2, k, n, M)) + 1j * rng.normal(size=(2, k, n, M))
            w /= np.linalg.norm(w, axis=-1, keepdims=True)
            w_a = np.sqrt(sc.p_a_max_w) * w[0].reshape(-1, M)
            w_j = np.sqrt(sc.p_j_max_w) * w[1].reshape(-1, M)
            r = _worst_rates(sc, np.tile(ua, (k, 1)), w_a, np.tile(uj, (k, 1)), w_j, eves).reshape(k, n)
            best = np.maximum(best, r.max(axis=0))
        assert np.all(best <= ub + 1e-12), name
        assert np.all(best > 0)  # the multistart found real designs, so the comparison means something


def test_random_sensing_designs_against_a_dense_disk_never_beat_the_sensing_slot_bound(region, region_plans):
    """SCS slots: random beams with a random share p of Alice's power in a rank-one sensing signal
    (which also jams the Eves), judged against 800 Eves in the disks, stay below the SCS bound of
    every slot (the sensing constraint is left out of the bound, so any such design is covered)."""
    sc = region
    eves = _dense_disks(sc)
    rng = np.random.default_rng(9)
    M = sc.antennas
    plan = region_plans["fast"]
    ua, uj = plan.alice_slots_m, plan.jack_slots_m
    n = len(ua)
    ub = slot_upper_bounds(sc, ua, uj, np.zeros(n, int))
    best = np.zeros(n)
    for _ in range(12):  # 1,200 designs per slot
        k = 100
        w = rng.normal(size=(3, k, n, M)) + 1j * rng.normal(size=(3, k, n, M))
        w /= np.linalg.norm(w, axis=-1, keepdims=True)
        p = rng.uniform(0.0, 1.0, size=(k * n, 1))
        w_a = np.sqrt((1.0 - p) * sc.p_a_max_w) * w[0].reshape(-1, M)
        v = np.sqrt(p * sc.p_a_max_w) * w[1].reshape(-1, M)
        w_j = np.sqrt(sc.p_j_max_w) * w[2].reshape(-1, M)
        r = _worst_rates(sc, np.tile(ua, (k, 1)), w_a, np.tile(uj, (k, 1)), w_j, eves, covariance(v)).reshape(k, n)
        best = np.maximum(best, r.max(axis=0))
    assert np.all(best <= ub + 1e-12)
    assert np.all(best > 0)


def test_neutral_region_keys_give_the_paper_bounds(small, region_plans):
    """r = 0 and no extra Eve: the certificate is the one at the paper's Eve, value for value."""
    sc = small.with_overrides({"ground.eve_uncertainty_m": 0})
    plan = get_scheme("fhf_bf").plan(small)
    args = (plan.alice_slots_m, plan.jack_slots_m, np.asarray(plan.targets))
    assert np.array_equal(slot_upper_bounds(sc, *args), slot_upper_bounds(small, *args))
    assert mission_upper_bound(sc) == mission_upper_bound(small)
