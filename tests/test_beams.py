import numpy as np
import pytest

from planner.beams import add_least_sensing_power, covariance, extract_beam, mrt_beam, sensing_beams
from planner.errors import InfeasibleSensingError
from planner.model import sensing_gain, steering_vector


def test_mrt_has_full_power_and_aligns():
    h = np.array([[1 + 1j, 2, -1j]])
    w = mrt_beam(h, 2.0)
    assert np.linalg.norm(w) ** 2 == pytest.approx(2.0)
    assert abs(np.vdot(h[0], w[0])) ** 2 == pytest.approx(2.0 * np.linalg.norm(h) ** 2)


def test_extract_beam_recovers_rank_one():
    rng = np.random.default_rng(3)
    w = rng.normal(size=(5, 4)) + 1j * rng.normal(size=(5, 4))
    got, res = extract_beam(covariance(w))
    np.testing.assert_allclose(covariance(got), covariance(w), atol=1e-10)
    np.testing.assert_allclose(res, 0.0, atol=1e-10)
    # a rank-two covariance reports lambda2 / lambda1
    W = np.diag([3.0, 1.0, 0.0]).astype(complex)
    _, r = extract_beam(W)
    assert r == pytest.approx(1 / 3)


def test_sensing_beams_reproduce_covariance():
    rng = np.random.default_rng(4)
    B = rng.normal(size=(2, 4)) + 1j * rng.normal(size=(2, 4))
    R = B.T @ B.conj()
    beams = sensing_beams(R)
    assert beams.shape == (2, 4)
    np.testing.assert_allclose(beams.T @ beams.conj(), R, atol=1e-10)
    assert sensing_beams(np.zeros((4, 4))).shape == (0, 4)


def _one_slot(case1, gamma_dbm):
    sc = case1.with_overrides({"sensing.gamma_dbm": gamma_dbm})
    ua = np.array([[40.0, 60.0]])  # above Bob, target 3 at [31.18, -7.67] far off the beam
    w = mrt_beam(steering_vector(ua, sc.h_a_m, sc.bob_m, 4), sc.p_a_max_w)
    return sc, ua, w


def test_least_sensing_power_meets_gamma_exactly(case1):
    sc, ua, w = _one_slot(case1, -7.0)  # MRT gives -7.72 dBm there, the most is -6.78
    w_a, R_r = add_least_sensing_power(sc, ua, w, np.array([2]))
    zeta = sensing_gain(ua, sc.h_a_m, sc.targets_m, covariance(w_a), R_r, 4, 0.5)
    assert zeta[0, 2] == pytest.approx(sc.gamma_w, rel=1e-9)  # the least power: Gamma exactly
    p_s = np.real(np.trace(R_r[0]))
    assert 0 < p_s < sc.p_a_max_w
    assert np.linalg.norm(w_a) ** 2 + p_s == pytest.approx(sc.p_a_max_w)  # budget fully used
    np.testing.assert_allclose(w_a[0] / np.linalg.norm(w_a), w[0] / np.linalg.norm(w))  # MRT direction kept


def test_no_sensing_power_when_mrt_suffices(case1):
    sc, ua, w = _one_slot(case1, -30.0)
    w_a, R_r = add_least_sensing_power(sc, ua, w, np.array([2]))
    assert np.all(R_r == 0) and np.allclose(w_a, w)


def test_infeasible_gamma_names_slot_target_and_best_gain(case1):
    sc, ua, w = _one_slot(case1, -20.0)
    sc = sc.with_overrides({"radio.p_a_max_dbm": -10.0})  # 0.1 mW
    w = w * np.sqrt(sc.p_a_max_w)
    with pytest.raises(InfeasibleSensingError) as ei:
        add_least_sensing_power(sc, ua, w, np.array([2]))
    e = ei.value
    d2 = np.sum((ua[0] - sc.targets_m[2]) ** 2) + 120.0**2
    assert (e.slot, e.target) == (1, 2)
    assert e.best_gain_w == pytest.approx(sc.p_a_max_w * 4 / d2)
    assert "slot 1" in str(e) and "target 2" in str(e) and "dBm" in str(e)


def test_all_targets_option_meets_every_target(case1):
    sc, ua, w = _one_slot(case1, -7.7)
    sc = sc.with_overrides({"sensing.constraint": "all"})  # MRT misses -7.7 dBm at targets 2 and 3
    w_a, R_r = add_least_sensing_power(sc, ua, w, np.array([0]))
    zeta = sensing_gain(ua, sc.h_a_m, sc.targets_m, covariance(w_a), R_r, 4, 0.5)
    assert np.all(zeta[0] >= sc.gamma_w * (1 - 1e-7))
    assert 0.5 < np.real(np.trace(R_r[0])) < 0.8
    assert np.real(np.trace(R_r[0])) + np.linalg.norm(w_a) ** 2 == pytest.approx(sc.p_a_max_w)
