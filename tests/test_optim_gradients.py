"""The trajectory linearisation (35)-(37), (45)-(47) against finite differences of the model."""

import numpy as np
import pytest

from planner.beams import covariance
from planner.model import evaluate_slots
from planner.optim.rates import raw_secrecy_rate, secrecy_rates
from planner.optim.gradients import gain_and_gradient, rate_and_gradients


def _random_beams(rng, n, m, power):
    w = rng.normal(size=(n, m)) + 1j * rng.normal(size=(n, m))
    return w * np.sqrt(power) / np.linalg.norm(w, axis=1, keepdims=True)


@pytest.fixture(scope="module")
def setup(case1):
    rng = np.random.default_rng(7)
    n, m = 6, case1.antennas
    ua, uj = rng.uniform(-20, 120, (n, 2)), rng.uniform(-20, 120, (n, 2))
    Wa = covariance(_random_beams(rng, n, m, case1.p_a_max_w))
    Wj = covariance(_random_beams(rng, n, m, case1.p_j_max_w))
    return case1, ua, uj, Wa, Wj


def test_rate_is_the_models_rate(setup):
    sc, ua, uj, Wa, Wj = setup
    rate, _, _ = rate_and_gradients(sc, ua, uj, Wa, Wj)
    np.testing.assert_allclose(rate, raw_secrecy_rate(sc, ua, uj, Wa, Wj), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("who", ["alice", "jack"])
def test_gradient_matches_central_differences_of_the_model(setup, who):
    sc, ua, uj, Wa, Wj = setup
    _, ga, gj = rate_and_gradients(sc, ua, uj, Wa, Wj)
    grad = ga if who == "alice" else gj
    h = 1e-4  # metres
    fd = np.zeros_like(grad)
    for c in range(2):
        e = np.zeros(2)
        e[c] = h
        if who == "alice":
            hi, lo = raw_secrecy_rate(sc, ua + e, uj, Wa, Wj), raw_secrecy_rate(sc, ua - e, uj, Wa, Wj)
        else:
            hi, lo = raw_secrecy_rate(sc, ua, uj + e, Wa, Wj), raw_secrecy_rate(sc, ua, uj - e, Wa, Wj)
        fd[:, c] = (hi - lo) / (2 * h)
    assert np.max(np.abs(grad)) > 1e-4  # a non-trivial check
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-7 * np.max(np.abs(grad)))


def test_isotropic_beam_gradient_by_hand():
    # W = I: a^H W a = M for every direction, so g = M / d^2 and dg/du = -2 M (u - v) / d^4
    u = np.array([[30.0, 40.0]])
    g, grad = gain_and_gradient(u, 100.0, np.zeros(2), np.eye(4)[None], 4, 0.5)
    d2 = 30.0**2 + 40.0**2 + 100.0**2
    assert g[0] == pytest.approx(4 / d2)
    np.testing.assert_allclose(grad[0], -2 * 4 * np.array([30.0, 40.0]) / d2**2, rtol=1e-12)


def test_rate_helpers_agree_with_evaluate_slots(setup):
    sc, ua, uj, Wa, Wj = setup
    R = 0.1 * Wa
    met = evaluate_slots(sc, ua, Wa, R, uj, Wj)
    np.testing.assert_allclose(secrecy_rates(sc, ua, uj, Wa, Wj, R), met.secrecy_rate_bps_hz, rtol=1e-14)
    raw = np.log2(1 + met.sinr_bob) - np.log2(1 + met.sinr_eve)
    np.testing.assert_allclose(raw_secrecy_rate(sc, ua, uj, Wa, Wj, R), raw, rtol=1e-14, atol=1e-14)
