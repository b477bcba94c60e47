"""The physics model against numbers worked out by hand."""

import numpy as np
import pytest

from planner.beams import covariance, mrt_beam
from planner.model import (channel, constraint_violations, distance_m, evaluate_slots, secrecy_rate,
                           sensing_gain, sinr, steering_vector, trajectory_report)


def dirichlet2(m, delta):
    """|sum_{i<m} exp(j delta i)|^2, the array factor worked out by hand."""
    return np.sin(m * delta / 2) ** 2 / np.sin(delta / 2) ** 2


def test_steering_straight_above_is_alternating():
    a = steering_vector(np.array([40.0, 60.0]), 120.0, np.array([40.0, 60.0]), 4, 0.5)
    np.testing.assert_allclose(a, [1, -1, 1, -1], atol=1e-12)


def test_steering_phase_follows_cos_theta():
    # 50 m east of the node at 120 m: d = 130, cos = 12/13, phase step pi * 12/13
    a = steering_vector(np.array([50.0, 0.0]), 120.0, np.array([0.0, 0.0]), 3, 0.5)
    np.testing.assert_allclose(np.angle(a[1]), np.pi * 12 / 13, atol=1e-12)
    np.testing.assert_allclose(a[2], np.exp(2j * np.pi * 12 / 13), atol=1e-12)


def test_distance_and_channel_gain():
    assert distance_m(np.array([30.0, 40.0]), 120.0, np.zeros(2)) == pytest.approx(130.0)
    h = channel(np.array([30.0, 40.0]), 120.0, np.zeros(2), 4, 0.5, 1e-3)
    np.testing.assert_allclose(np.abs(h), np.sqrt(1e-3) / 130.0)


def test_vectorised_shapes():
    u = np.random.default_rng(0).uniform(-50, 50, size=(7, 2))
    assert steering_vector(u, 100.0, np.zeros(2), 5).shape == (7, 5)
    g = np.array([[0.0, 0.0], [10.0, 5.0], [3.0, 3.0]])
    W = np.broadcast_to(np.eye(5), (7, 5, 5))
    assert sensing_gain(u, 100.0, g, W, None, 5, 0.5).shape == (7, 3)


def test_fhf_hover_slot_case1_by_hand(case1):
    """Case 1 hover slot: Alice above Bob [40, 60], Jack above Eve [60, 60], MRT beams."""
    ua, uj = np.array([[40.0, 60.0]]), np.array([[60.0, 60.0]])
    P_a, P_j, beta, sigma2 = 1.0, 10 ** (-0.5), 1e-3, 1e-11
    w_a = mrt_beam(channel(ua, 120, case1.bob_m, 4, 0.5, beta), P_a)
    w_j = mrt_beam(channel(uj, 100, case1.eve_m, 4, 0.5, beta), P_j)
    m = evaluate_slots(case1, ua, covariance(w_a), None, uj, covariance(w_j))
    # Bob: signal P_a M beta / 120^2; AN leaks through phi_jb = 0.01 with the array factor
    # of Jack's beam (towards Eve below it, cos = 1) seen from Bob (cos = 100 / 101.98)
    s_b = P_a * 4 * beta / 120**2
    i_b = 0.01 * beta / (100**2 + 20**2) * P_j / 4 * dirichlet2(4, np.pi * (1 - 100 / np.hypot(20, 100)))
    # Eve: Alice's beam towards Bob seen from Eve; Jack's AN at full array gain, phi_je = 1
    s_e = P_a * beta / (120**2 + 20**2) / 4 * dirichlet2(4, np.pi * (1 - 120 / np.hypot(20, 120)))
    i_e = P_j * 4 * beta / 100**2
    assert m.sinr_bob[0] == pytest.approx(s_b / (i_b + sigma2), rel=1e-12)
    assert m.sinr_eve[0] == pytest.approx(s_e / (i_e + sigma2), rel=1e-12)
    assert m.sinr_bob[0] == pytest.approx(227.5725, rel=1e-6)
    assert m.sinr_eve[0] == pytest.approx(2.131630, rel=1e-6)
    assert m.secrecy_rate_bps_hz[0] == pytest.approx(np.log2(1 + 227.5724943) - np.log2(1 + 2.1316299), rel=1e-7)
    assert m.secrecy_rate_bps_hz[0] == pytest.approx(6.18959, abs=1e-5)


def test_secrecy_rate_is_clipped_at_zero():
    np.testing.assert_array_equal(secrecy_rate(np.array([1.0, 3.0]), np.array([3.0, 1.0])), [0.0, 1.0])


def test_sinr_terms():
    h = np.array([1.0, 0.0])
    W = np.diag([2.0, 0.0])
    assert sinr(h, W, 1.0) == pytest.approx(2.0)
    # sensing residual phi_r h^H R h and jamming phi_j h_j^H W_j h_j in the denominator (15)
    assert sinr(h, W, 1.0, h_j=np.array([0.0, 1.0]), W_j=np.diag([0.0, 3.0]), phi_j=0.5,
                R_r=np.diag([4.0, 0.0]), phi_r=0.25) == pytest.approx(2.0 / (1 + 1.5 + 1.0))


def test_sensing_gain_beam_on_target_from_above():
    """A beam P a a^H / M straight above the target: zeta = P M / H^2 (18)."""
    g = np.array([[10.0, -5.0]])
    ua = np.array([[10.0, -5.0]])
    a = steering_vector(ua, 120.0, g[0], 4)
    W = covariance(a) / 4 * 1.0
    zeta = sensing_gain(ua, 120.0, g, W, np.zeros_like(W), 4, 0.5)
    assert zeta[0, 0] == pytest.approx(4 / 120**2)
    # Jack's AN adds its own distance-normalised beampattern gain
    uj = np.array([[10.0, 15.0]])
    aj = steering_vector(uj, 100.0, g[0], 4)
    zeta2 = sensing_gain(ua, 120.0, g, W, None, 4, 0.5, uj, 100.0, covariance(aj) / 4 * 0.5)
    assert zeta2[0, 0] == pytest.approx(4 / 120**2 + 0.5 * 4 / (100**2 + 20**2))


def test_constraint_checks_catch_speed_separation_power(case1):
    # 10 m apart vertically: (3) can bind (reading 11)
    sc = case1.with_overrides({"uav.h_j_m": 110.0, "uav.jack_end_m": [100.0, 20.0]})
    n = sc.n_slots
    alice = np.linspace(sc.alice_start_m, sc.alice_end_m, n + 1)
    jack = np.linspace(sc.jack_start_m, sc.jack_end_m, n + 1)
    jack[1:-1] = alice[1:-1]  # straight above each other: 10 m < d_min = 20 m
    W = np.zeros((n, 4, 4), complex)
    v = constraint_violations(sc, alice, W, None, jack, W)
    assert any("separation" in s for s in v)
    rep = trajectory_report(sc, alice, jack)
    assert rep.min_separation_m == pytest.approx(10.0)
    assert rep.max_speed_alice_mps == pytest.approx(10.0)  # 100 m in 20 slots of 0.5 s
    fast = alice.copy()
    fast[5] += [15.0, 0.0]
    assert any("Alice max speed" in s for s in constraint_violations(sc, fast, W))
    hot = np.broadcast_to(np.eye(4) * 0.5, (n, 4, 4))  # 2 W > 1 W
    assert any("Alice power" in s for s in constraint_violations(sc, alice, hot))
    assert constraint_violations(case1, alice, W) == []
