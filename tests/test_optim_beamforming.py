"""SDR beamforming (P6, P13): embedding, the SCA bound against the model, the closed form."""

import math

import numpy as np
import pytest

from planner.beams import covariance
from planner.errors import SolverError
from planner.model import evaluate_slots
from planner.optim import solve as solve_mod
from planner.optim.beam_blocks import sc_beams
from planner.optim.rates import raw_secrecy_rate
from planner.optim.bcd import mrt_beams
from planner.optim.beamforming import ScBeamforming, ScsBeamforming, SdrIterate
from planner.optim.closed_form import alice_closed_form, alternating_warm_start, jack_best_response
from planner.optim.sdr import embed, hermitian_from_embedding, normalised_slots
from planner.optim.solve import SolveStats
from planner.schemes.benchmarks import fhf_paths


def _random_cov(rng, n, m, trace=1.0, rank=None):
    rank = m if rank is None else rank
    G = rng.normal(size=(n, m, rank)) + 1j * rng.normal(size=(n, m, rank))
    W = G @ np.conj(np.swapaxes(G, -1, -2))
    return W * (trace / np.real(np.trace(W, axis1=1, axis2=2)))[:, None, None]


def _S(W):
    """The real PSD embedding [[X, -Y], [Y, X]] of Hermitian W (n, M, M)."""
    X, Y = W.real, W.imag
    return np.block([[X, -Y], [Y, X]])


def test_embedding_round_trip_and_functionals():
    rng = np.random.default_rng(0)
    W = _random_cov(rng, 3, 3)
    H = _random_cov(rng, 3, 3, trace=5.0)
    S = np.array([_S(w) for w in W])
    np.testing.assert_allclose(hermitian_from_embedding(S), W, atol=1e-14)
    lin = np.sum(embed(H) * S.reshape(3, -1), axis=1)
    np.testing.assert_allclose(lin, np.real(np.einsum("nij,nji->n", H, W)), rtol=1e-12)
    # any PSD S maps to a PSD W (the averaging of the complexification)
    G = rng.normal(size=(3, 6, 6))
    W2 = hermitian_from_embedding(G @ np.swapaxes(G, -1, -2))
    assert np.min(np.linalg.eigvalsh(W2)) > -1e-12


def test_problems_are_dpp_and_compiled_once():
    p = ScBeamforming.compiled(4, 2)
    assert p is ScBeamforming.compiled(4, 2)
    assert p.problem.is_dcp(dpp=True)
    q = ScsBeamforming.compiled(3, 2, 1)
    assert q.problem.is_dcp(dpp=True) and q is ScsBeamforming.compiled(3, 2, 1)


def _surrogate_and_merit(small, cls, it0, trials, sensing):
    """Objective of the compiled problem (nats, constants dropped) and ln2 * merit of the model."""
    sc = small
    alice, jack = fhf_paths(sc)
    ua, uj = alice[1:], jack[1:]
    n, m = len(ua), sc.antennas
    targets = np.arange(n) % sc.n_targets if sensing else None
    ch = normalised_slots(sc, ua, uj, targets)
    prob = cls.compiled(n, m, ch.s_a.shape[1] if sensing else 0)
    kappa = sc.rank_penalty * math.log(2)
    prob.set_point(ch, it0, kappa)

    def objective(it):
        for S, W in zip(prob._S_a, it.W_a):
            S.value = _S(W)
        for S, W in zip(prob._S_j, it.W_j):
            S.value = _S(W)
        if sensing:
            for S, W in zip(prob._S_r, it.R):
                S.value = _S(W)
        return float(prob.problem.objective.value)

    def merit(it):
        lam = lambda W: np.sum(np.linalg.eigvalsh(W), -1) - np.linalg.eigvalsh(W)[..., -1]  # noqa: E731
        R = None if it.R is None else sc.p_a_max_w * it.R
        r = raw_secrecy_rate(sc, ua, uj, sc.p_a_max_w * it.W_a, sc.p_j_max_w * it.W_j, R)
        return math.log(2) * float(np.sum(r - sc.rank_penalty * (lam(it.W_a) + lam(it.W_j))))

    f0, m0 = objective(it0), merit(it0)
    return [(objective(t) - f0, merit(t) - m0) for t in trials]


@pytest.mark.parametrize("cls, sensing", [(ScBeamforming, False), (ScsBeamforming, True)])
def test_sca_bound_is_a_tight_minorant_of_the_model(small, cls, sensing):
    rng = np.random.default_rng(1)
    n, m = small.n_slots, small.antennas
    R0 = _random_cov(rng, n, m, 0.1) if sensing else None
    it0 = SdrIterate(_random_cov(rng, n, m, 0.8, rank=1), _random_cov(rng, n, m, 0.9, rank=1), R0)
    far = [SdrIterate(_random_cov(rng, n, m, 0.7), _random_cov(rng, n, m, 1.0),
                      _random_cov(rng, n, m, 0.2) if sensing else None) for _ in range(5)]
    for d_sur, d_mer in _surrogate_and_merit(small, cls, it0, far, sensing):
        assert d_sur <= d_mer + 1e-9  # (25)/(56) and the FoT of -||W||_2 bound the model from below
    # first order: along a small PSD direction the bound and the model agree
    D = SdrIterate(_random_cov(rng, n, m, 1.0), _random_cov(rng, n, m, 1.0),
                   _random_cov(rng, n, m, 1.0) if sensing else None)
    t = 1e-6
    near = SdrIterate(it0.W_a + t * D.W_a, it0.W_j + t * D.W_j, None if not sensing else it0.R + t * D.R)
    (d_sur, d_mer), = _surrogate_and_merit(small, cls, it0, [near], sensing)
    assert d_sur == pytest.approx(d_mer, rel=1e-3, abs=1e-12)


def test_alice_closed_form_is_the_bound_and_the_models_rate(small):
    rng = np.random.default_rng(2)
    alice, jack = fhf_paths(small)
    ua, uj = alice[1:], jack[1:]
    n, m = len(ua), small.antennas
    Wj = small.p_j_max_w * _random_cov(rng, n, m, rank=1)
    w, bound = alice_closed_form(small, ua, uj, Wj)
    model = evaluate_slots(small, ua, covariance(w), None, uj, Wj).secrecy_rate_bps_hz
    np.testing.assert_allclose(model, bound, rtol=1e-9, atol=1e-12)
    for _ in range(20):  # no covariance within the budget does better
        W = small.p_a_max_w * _random_cov(rng, n, m, trace=rng.uniform(0.1, 1.0))
        assert np.all(evaluate_slots(small, ua, W, None, uj, Wj).secrecy_rate_bps_hz <= bound + 1e-12)


def test_sdr_reaches_99_percent_of_the_closed_form_and_never_exceeds_it(small):
    """Issue 3 acceptance: N = 6, M = 2, P6 from MRT (no warm start), W_j at the SDR's own value."""
    sc = small.with_overrides({"solver.sca_max_iter": 200, "solver.sca_tol_bps_hz": 1e-7})
    alice, jack = fhf_paths(sc)
    ua, uj = alice[1:], jack[1:]
    wa0, wj0 = mrt_beams(sc, ua, uj)
    blk = sc_beams(sc, ua, uj, wa0, wj0, SolveStats())
    assert np.all(blk.accepted)
    _, bound = alice_closed_form(sc, ua, uj, blk.W_j)
    sdr = evaluate_slots(sc, ua, blk.W_a, None, uj, blk.W_j).secrecy_rate_bps_hz
    beam = evaluate_slots(sc, ua, covariance(blk.w_a), None, uj, blk.W_j).secrecy_rate_bps_hz
    assert np.all(bound > 0.5)  # a meaningful comparison
    assert np.all(sdr >= 0.99 * bound) and np.all(sdr <= bound + 1e-6)
    assert np.all(beam >= 0.99 * bound) and np.all(beam <= bound + 1e-6)
    assert np.max(blk.residual_a) < 1e-4 and np.max(blk.residual_j) < 1e-4


def test_block_never_lowers_a_slot_rate_and_warm_start_is_monotone(small):
    alice, jack = fhf_paths(small)
    ua, uj = alice[1:], jack[1:]
    wa0, wj0 = mrt_beams(small, ua, uj)
    r0 = evaluate_slots(small, ua, covariance(wa0), None, uj, covariance(wj0)).secrecy_rate_bps_hz
    wa1, wj1, r1 = alternating_warm_start(small, ua, uj, wa0, wj0)
    assert np.all(r1 >= r0)
    np.testing.assert_allclose(r1, evaluate_slots(small, ua, covariance(wa1), None, uj,
                                                  covariance(wj1)).secrecy_rate_bps_hz)
    blk = sc_beams(small, ua, uj, wa1, wj1, SolveStats())
    got = evaluate_slots(small, ua, covariance(blk.w_a), None, uj, covariance(blk.w_j)).secrecy_rate_bps_hz
    np.testing.assert_allclose(got, blk.rates_bps_hz, rtol=1e-12)
    assert np.all(got >= r1 - 1e-12)
    # Jack's best response never loses against the MRT-at-Eve beam it starts from
    wj2 = jack_best_response(small, ua, uj, wa1)
    r2 = evaluate_slots(small, ua, covariance(wa1), None, uj, covariance(wj2)).secrecy_rate_bps_hz
    r_mrt = evaluate_slots(small, ua, covariance(wa1), None, uj, covariance(wj0)).secrecy_rate_bps_hz
    assert np.all(r2 >= r_mrt - 1e-12)


def test_failed_slot_retries_then_names_the_slot(small, monkeypatch):
    """Each slot is its own conic problem: a failed slot is retried from a perturbed start, and a
    slot that fails twice is named (slot numbers 11..16, the third slot is 13)."""
    from planner.optim import beamforming as bf_mod

    alice, jack = fhf_paths(small)
    ua, uj = alice[1:], jack[1:]
    wa0, wj0 = mrt_beams(small, ua, uj)
    real = bf_mod.clarabel_solve

    def failing(calls_that_fail):
        calls = {"n": 0}

        def solve(*args):
            calls["n"] += 1
            return ("infeasible_inaccurate", None) if calls["n"] in calls_that_fail else real(*args)
        return solve

    # the third slot's first solve fails, its retry (the 7th call) works: the block recovers
    monkeypatch.setattr(bf_mod, "clarabel_solve", failing({3}))
    stats = SolveStats()
    blk = sc_beams(small, ua, uj, wa0, wj0, stats, slot_numbers=np.arange(11, 17))
    assert stats.failures["P6"] == 1 and np.all(np.isfinite(blk.rates_bps_hz))

    # it fails on the retry as well: SolverError names slot 13
    monkeypatch.setattr(bf_mod, "clarabel_solve", failing({3, 7}))
    with pytest.raises(SolverError, match=r"P6 beamforming: .* in slot 13"):
        sc_beams(small, ua, uj, wa0, wj0, SolveStats(), slot_numbers=np.arange(11, 17))


def test_direct_slot_problems_match_the_cvxpy_formulation(small):
    """The per-slot Clarabel data (reduced basis, free embedding) solve the same problem as the
    cvxpy formulation of all slots: the same objective value at both solutions."""
    from planner.optim.beamforming import solve_slots

    rng = np.random.default_rng(3)
    alice, jack = fhf_paths(small)
    ua, uj = alice[1:], jack[1:]
    n, m = small.n_slots, small.antennas
    for cls, sensing in ((ScBeamforming, False), (ScsBeamforming, True)):
        targets = np.arange(n) % small.n_targets if sensing else None
        ch = normalised_slots(small, ua, uj, targets)
        it = SdrIterate(_random_cov(rng, n, m, 0.5, rank=1), _random_cov(rng, n, m, 0.9, rank=1),
                        _random_cov(rng, n, m, 0.1) if sensing else None)
        prob = cls(n, m, ch.s_a.shape[1] if sensing else 0)
        prob.set_point(ch, it, math.log(2))
        assert solve_mod.solve_status(prob.problem) == "optimal"
        ref = float(prob.problem.value)
        new, status = solve_slots(cls, ch, it, math.log(2), SolveStats())
        assert set(status) == {"optimal"}
        for S, W in zip(prob._S_a, new.W_a):
            S.value = _S(W)
        for S, W in zip(prob._S_j, new.W_j):
            S.value = _S(W)
        if sensing:
            for S, W in zip(prob._S_r, new.R):
                S.value = _S(W)
            assert np.all(np.real(np.trace(new.W_a + new.R, axis1=1, axis2=2)) <= 1 + 1e-7)
        assert float(prob.problem.objective.value) == pytest.approx(ref, abs=1e-6)
