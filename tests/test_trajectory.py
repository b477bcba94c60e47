import numpy as np
import pytest

from planner.trajectory import closest_reachable_points, fhf_trajectory, straight_trajectory


def test_straight_line_constant_speed():
    u = straight_trajectory([0, 0], [100, 0], 20)
    assert u.shape == (21, 2)
    np.testing.assert_allclose(np.diff(u, axis=0), np.tile([5.0, 0.0], (20, 1)))


def test_fhf_case1_alice_flies_hovers_flies():
    """Bob at [40, 60] is 72.1 m away: 8 slots at 10 m/slot; leaving for [100, 0] (84.9 m) takes 9."""
    u = fhf_trajectory([0, 0], [100, 0], [40, 60], 20, 10.0)
    steps = np.linalg.norm(np.diff(u, axis=0), axis=1)
    np.testing.assert_allclose(steps[:7], 10.0)  # full speed towards Bob
    hover = np.all(np.isclose(u, [40, 60]), axis=1)
    assert np.flatnonzero(hover).tolist() == [8, 9, 10, 11]  # as long as possible
    np.testing.assert_allclose(steps[12:], 10.0)  # full speed to the end ...
    np.testing.assert_allclose(u[-1], [100, 0])  # ... arriving exactly at slot N
    assert np.all(steps <= 10.0 + 1e-9)


def test_fhf_unreachable_node_gets_as_close_as_possible():
    # node 200 m off the straight line; only 150 m of flight in total
    u = fhf_trajectory([0, 0], [100, 0], [50, 200], 15, 10.0)
    steps = np.linalg.norm(np.diff(u, axis=0), axis=1)
    assert np.all(steps <= 10.0 + 1e-9)
    np.testing.assert_allclose(u[[0, -1]], [[0, 0], [100, 0]])
    apex = u[np.argmax(u[:, 1])]
    # the best point: the ellipse |p - s| + |p - e| <= 150 apex at x = 50, y = sqrt(75^2 - 50^2)
    assert apex[1] == pytest.approx(np.sqrt(75**2 - 50**2), rel=0.05)


@pytest.mark.parametrize("seed", range(20))
def test_fhf_respects_speed_and_ends_and_lens_bounds_reach(seed):
    rng = np.random.default_rng(seed)
    s, e = rng.uniform(-100, 100, 2), rng.uniform(-100, 100, 2)
    n = int(rng.integers(5, 40))
    d = np.linalg.norm(e - s) / n * rng.uniform(1.0, 3.0)
    node = rng.uniform(-300, 300, 2)
    u = fhf_trajectory(s, e, node, n, d)
    steps = np.linalg.norm(np.diff(u, axis=0), axis=1)
    assert np.all(steps <= d * (1 + 1e-9) + 1e-9)
    np.testing.assert_allclose(u[0], s)
    np.testing.assert_allclose(u[-1], e)
    # every per-slot projection lies in its slot's reachable lens and is at least as close as FHF
    lens = closest_reachable_points(s, e, node, n, d)
    k = np.arange(n + 1)
    assert np.all(np.linalg.norm(lens - s, axis=1) <= k * d * (1 + 1e-9) + 1e-9)
    assert np.all(np.linalg.norm(lens - e, axis=1) <= (n - k) * d * (1 + 1e-9) + 1e-9)
    assert np.all(np.linalg.norm(lens - node, axis=1) <= np.linalg.norm(u - node, axis=1) + 1e-9)
