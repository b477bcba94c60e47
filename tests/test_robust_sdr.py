"""Robust Eve in the optimisers (ground.eve_uncertainty_m / ground.eves_m): the P6/P13 SCA against the
sampled worst case, the P8/P10 gradients at the worst sample, Jack's AN aimed at the sampled Eve set.
Without the keys nothing changes."""

import json

import numpy as np
import pytest

from planner.beams import covariance
from planner.optim.gradients import rate_and_gradients
from planner.optim.rates import raw_secrecy_rate
from planner.optim.sdr import normalised_slots
from planner.plan import Plan
from planner.schemes import get_scheme

SMALL = {"timing.t_s": 3, "uav.alice_end_m": [50, 0], "uav.jack_end_m": [50, 0], "radio.antennas": 2,
         "sensing.delta_ns": 1}
R_M = 10.0


@pytest.fixture(scope="module")
def nominal(case1):
    return case1.with_overrides(SMALL)


@pytest.fixture(scope="module")
def robust(case1):
    return case1.with_overrides({**SMALL, "ground.eve_uncertainty_m": R_M})


@pytest.fixture(scope="module")
def nominal_plans(nominal):
    return {s: get_scheme(s).plan(nominal) for s in ("proposed", "fhf_bf", "fhf", "single_uav")}


@pytest.fixture(scope="module")
def robust_plans(robust):
    return {s: get_scheme(s).plan(robust) for s in ("proposed", "fhf_bf", "fhf")}


def _without_scenario_echo(text: str) -> dict:
    """A plan file without the parts that echo the scenario's keys (r = 0 is spelled in them)."""
    d = json.loads(text)
    for key in ("scenario", "mission", "scenario_sha256", "source"):
        d.pop(key, None)
    return d


def test_r_zero_is_the_nominal_plan(case1, nominal, nominal_plans):
    zero = case1.with_overrides({**SMALL, "ground.eve_uncertainty_m": 0.0})
    assert not zero.robust_eve and not nominal.robust_eve
    for s, p in nominal_plans.items():
        again = get_scheme(s).plan(nominal).to_json()
        assert again == p.to_json(), s  # deterministic, and the nominal path is the old one
        z = get_scheme(s).plan(zero).to_json()
        if z != again:  # only the echoed scenario may spell the (zero) key
            assert _without_scenario_echo(z) == _without_scenario_echo(again), s


def _worst(p, sc_robust) -> float:
    q = Plan(p.scheme, sc_robust, p.alice_m, p.jack_m, p.W_a, p.W_j, p.R_r, p.w_a, p.w_j, p.targets)
    return q.worst_case["worst_case_asr_bps_hz"]


@pytest.mark.parametrize("scheme", ["proposed", "fhf_bf", "fhf"])
def test_robust_plans_beat_nominal_plans_in_the_worst_case(scheme, robust, nominal_plans, robust_plans):
    nom = _worst(nominal_plans[scheme], robust)
    rob = robust_plans[scheme].worst_case["worst_case_asr_bps_hz"]
    assert rob > nom + 1e-3, (scheme, rob, nom)
    assert robust_plans[scheme].worst_case["worst_case_asr_bps_hz"] <= robust_plans[scheme].asr_bps_hz + 1e-9


def test_robust_plans_are_feasible(robust_plans):
    for s, p in robust_plans.items():
        assert not p.violations(), (s, p.violations())


def test_robust_gradient_is_the_worst_sample_rate_and_matches_differences(robust):
    rng = np.random.default_rng(3)
    n, m = 5, robust.antennas
    ua, uj = rng.uniform(0, 100, (n, 2)), rng.uniform(0, 100, (n, 2))

    def beams(p):
        w = rng.normal(size=(n, m)) + 1j * rng.normal(size=(n, m))
        return covariance(w * np.sqrt(p) / np.linalg.norm(w, axis=1, keepdims=True))

    Wa, Wj = beams(robust.p_a_max_w), beams(robust.p_j_max_w)
    rate, ga, _ = rate_and_gradients(robust, ua, uj, Wa, Wj)
    np.testing.assert_allclose(rate, raw_secrecy_rate(robust, ua, uj, Wa, Wj), rtol=1e-10, atol=1e-12)
    h = 1e-5  # the max is piecewise smooth; a tiny step stays on the active sample's piece
    for c in range(2):
        d = np.zeros(2)
        d[c] = h
        fd = (raw_secrecy_rate(robust, ua + d, uj, Wa, Wj) - raw_secrecy_rate(robust, ua - d, uj, Wa, Wj)) / (2 * h)
        np.testing.assert_allclose(ga[:, c], fd, rtol=1e-4, atol=1e-7)


def test_robust_p6_block_raises_the_sampled_worst_case_rate(robust):
    """P6 with the robust surrogate from the robust MRT beams: every slot's sampled worst-case secrecy
    rate (the model's) at least that of the start, and strictly higher on average."""
    from planner.optim.bcd import mrt_beams
    from planner.optim.beam_blocks import sc_beams
    from planner.optim.rates import secrecy_rates
    from planner.optim.solve import SolveStats
    from planner.trajectory import fhf_trajectory

    sc = robust
    ua = fhf_trajectory(sc.alice_start_m, sc.alice_end_m, sc.bob_m, sc.n_slots, sc.d_max_m)[1:]
    uj = fhf_trajectory(sc.jack_start_m, sc.jack_end_m, sc.eve_m, sc.n_slots, sc.d_max_m)[1:]
    wa0, wj0 = mrt_beams(sc, ua, uj)
    ch = normalised_slots(sc, ua, uj)
    assert ch.robust and ch.g_ae_s.shape == (sc.n_slots, len(sc.eve_samples_m), sc.antennas)
    blk = sc_beams(sc, ua, uj, wa0, wj0, SolveStats())
    start = secrecy_rates(sc, ua, uj, covariance(wa0), covariance(wj0))
    np.testing.assert_array_less(start - 1e-12, blk.rates_bps_hz)
    assert np.mean(blk.rates_bps_hz) > np.mean(start) + 1e-2
