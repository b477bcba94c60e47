"""Closed-form beams and per-slot bounds of the fast scheme against the model and brute force."""

import numpy as np
import pytest
from scipy.linalg import eigh
from scipy.optimize import minimize

from planner.beams import covariance
from planner.model import evaluate_slots
from planner.optim.fast_beams import (beams_at, lambda_max, sc_optimum, sc_upper_bound, scs_optimum, scs_upper_bound,
                                      slot_channels)
from planner.optim.rates import secrecy_rates


def _random_slots(sc, rng, n):
    a = rng.uniform([-40, -60], [140, 120], size=(n, 2))
    j = rng.uniform([-40, -60], [140, 120], size=(n, 2))
    return a, j


@pytest.fixture(scope="module", params=[2, 3, 4])
def inst(request, case1):
    sc = case1.with_overrides({"radio.antennas": request.param})
    rng = np.random.default_rng(100 + request.param)
    a, j = _random_slots(sc, rng, 6)
    return sc, a, j, rng


def test_lambda_max_is_the_generalised_eigenvalue():
    rng = np.random.default_rng(0)
    for m in (2, 3, 5):
        for _ in range(20):
            a = rng.normal(size=m) + 1j * rng.normal(size=m)
            b = rng.normal(size=m) + 1j * rng.normal(size=m)
            a *= rng.uniform(0.1, 30)
            b *= rng.uniform(0.1, 30)
            A = np.eye(m) + np.outer(a, a.conj())
            B = np.eye(m) + np.outer(b, b.conj())
            want = eigh(A, B, eigvals_only=True)[-1]
            al, be = np.vdot(a, a).real, np.vdot(b, b).real
            c2 = abs(np.vdot(a, b)) ** 2 / (al * be)
            assert lambda_max(al, be, c2) == pytest.approx(want, rel=1e-10)


def test_sc_optimum_beams_reproduce_the_model_rate(inst):
    sc, a, j, _ = inst
    ch = slot_channels(sc, a, j)
    u, r = sc_optimum(ch)
    w_a, w_j, R = beams_at(sc, ch, u)
    assert np.allclose(np.sum(np.abs(w_a) ** 2, 1), sc.p_a_max_w) and np.allclose(np.sum(np.abs(w_j) ** 2, 1), sc.p_j_max_w)
    met = evaluate_slots(sc, a, covariance(w_a), None, j, covariance(w_j))
    np.testing.assert_allclose(met.secrecy_rate_bps_hz, r, rtol=1e-10, atol=1e-12)
    assert np.all(R == 0)


def _beam(x, m, power):
    w = x[:m] + 1j * x[m:]
    return np.sqrt(power) * w / max(np.linalg.norm(w), 1e-300)


def _multistart_sc(sc, a, j, rng, starts=4):
    """Best rate per slot found by local search over both beams (full power) from random starts."""
    m = sc.antennas
    best = np.zeros(len(a))
    for i in range(len(a)):
        ua, uj = a[i:i + 1], j[i:i + 1]

        def neg(x):
            wa, wj = _beam(x[:2 * m], m, sc.p_a_max_w), _beam(x[2 * m:], m, sc.p_j_max_w)
            return -secrecy_rates(sc, ua, uj, covariance(wa[None]), covariance(wj[None]))[0]

        for _ in range(starts):
            res = minimize(neg, rng.normal(size=4 * m), method="Nelder-Mead",
                           options={"maxiter": 400 * m, "xatol": 1e-8, "fatol": 1e-10})
            best[i] = max(best[i], -res.fun)
    return best


def test_sc_bound_holds_and_closed_form_is_the_optimum_against_multistart(inst):
    sc, a, j, rng = inst
    ch = slot_channels(sc, a, j)
    _, r = sc_optimum(ch)
    ub = sc_upper_bound(ch)
    brute = _multistart_sc(sc, a[:2], j[:2], rng)
    assert np.all(brute <= ub[:2] + 1e-12)  # nothing beats the bound
    assert np.all(r <= ub + 1e-12)
    assert np.all(brute <= r[:2] + 1e-6)  # the closed form is at least as good as any local search
    assert np.all(ub - r < 5e-3)  # and the bound is tight


def test_random_beams_at_any_power_never_beat_the_sc_bound(inst):
    sc, a, j, rng = inst
    ch = slot_channels(sc, a, j)
    ub = sc_upper_bound(ch)
    m, k = sc.antennas, 4000
    wa = (rng.normal(size=(k, m)) + 1j * rng.normal(size=(k, m)))
    wa *= np.sqrt(sc.p_a_max_w * rng.uniform(0, 1, (k, 1))) / np.linalg.norm(wa, axis=1, keepdims=True)
    wj = (rng.normal(size=(k, m)) + 1j * rng.normal(size=(k, m)))
    wj *= np.sqrt(sc.p_j_max_w * rng.uniform(0, 1, (k, 1))) / np.linalg.norm(wj, axis=1, keepdims=True)
    for i in range(len(a)):
        r = secrecy_rates(sc, np.repeat(a[i:i + 1], k, 0), np.repeat(j[i:i + 1], k, 0), covariance(wa), covariance(wj))
        assert r.max() <= ub[i] + 1e-12


def test_scs_design_and_bound(inst):
    sc, a, j, rng = inst
    ch = slot_channels(sc, a, j)
    _, r_sc = sc_optimum(ch)
    u, w, p, r = scs_optimum(ch)
    ub = scs_upper_bound(ch)
    assert np.all(r >= r_sc - 1e-12)  # AN from Alice is optional
    w_a, w_j, R = beams_at(sc, ch, u, w, p)
    power = np.sum(np.abs(w_a) ** 2, 1) + np.real(np.trace(R, axis1=1, axis2=2))
    assert np.all(power <= sc.p_a_max_w * (1 + 1e-9))
    np.testing.assert_allclose(secrecy_rates(sc, a, j, covariance(w_a), covariance(w_j), R), r, rtol=1e-10, atol=1e-12)
    assert np.all(ub >= r) and np.all(ub - r < 0.6)  # rigorous, not always tight (docs/plan-format.md)
    # random designs with a random sensing covariance (any rank, any split of P_a) stay below the bound
    m, k = sc.antennas, 3000
    for i in range(len(a)):
        split = rng.uniform(0, 1, (k, 1))
        wa = rng.normal(size=(k, m)) + 1j * rng.normal(size=(k, m))
        wa *= np.sqrt(sc.p_a_max_w * split) / np.linalg.norm(wa, axis=1, keepdims=True)
        G = rng.normal(size=(k, m, m)) + 1j * rng.normal(size=(k, m, m))
        Rr = G @ np.conj(np.swapaxes(G, 1, 2))
        Rr *= (sc.p_a_max_w * (1 - split) / np.real(np.trace(Rr, axis1=1, axis2=2))[:, None])[..., None]
        wj = rng.normal(size=(k, m)) + 1j * rng.normal(size=(k, m))
        wj *= np.sqrt(sc.p_j_max_w) / np.linalg.norm(wj, axis=1, keepdims=True)
        rr = secrecy_rates(sc, np.repeat(a[i:i + 1], k, 0), np.repeat(j[i:i + 1], k, 0), covariance(wa),
                           covariance(wj), Rr)
        assert rr.max() <= ub[i] + 1e-12


def test_degenerate_geometries(case1):
    """No Jack; Bob and Eve at one angle from Jack (parallel channels); Alice above Bob."""
    sc = case1
    a = np.array([[40.0, 60.0], [10.0, 10.0], [60.0, 60.0]])
    j = np.array([[50.0, 60.0], [50.0, 60.0], [60.0, 60.0]])  # slot 0: Jack between Bob and Eve -> equal angles
    for jack in (None, j):
        ch = slot_channels(sc, a, jack)
        u, r = sc_optimum(ch)
        assert np.all(np.isfinite(r)) and np.all(sc_upper_bound(ch) >= r)
        w_a, w_j, _ = beams_at(sc, ch, u)
        assert np.all(np.isfinite(w_a)) and np.all(np.isfinite(w_j))
        if jack is not None:
            np.testing.assert_allclose(secrecy_rates(sc, a, jack, covariance(w_a), covariance(w_j)), r, atol=1e-9)
