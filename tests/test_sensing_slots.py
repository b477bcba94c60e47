import numpy as np
import pytest

from planner.sensing_slots import select_sensing_slots, weighted_distance


def test_greedy_processes_targets_in_order_and_excludes_chosen():
    D = np.array([[1.0, 1.0], [2.0, 0.5], [3.0, 0.1], [0.5, 9.0], [9.0, 0.2]])
    # target 0 takes slots 3 (0.5) and 0 (1.0); target 1 then takes 2 (0.1) and 4 (0.2), not 0
    np.testing.assert_array_equal(select_sensing_slots(D, 2), [0, -1, 1, 0, 1])


def test_ties_go_to_the_lower_slot():
    D = np.ones((6, 2))
    np.testing.assert_array_equal(select_sensing_slots(D, 2), [0, 0, 1, 1, -1, -1])


def test_too_many_sensing_slots():
    with pytest.raises(ValueError):
        select_sensing_slots(np.ones((3, 2)), 2)


def test_weighted_distance_by_hand(case1):
    ua = np.array([[40.0, 60.0]])
    uj = np.array([[60.0, 60.0]])
    d = weighted_distance(case1, ua, uj)
    g = case1.targets_m[0]
    d_ak = np.sqrt(np.sum((ua[0] - g) ** 2) + 120**2)
    d_jk = np.sqrt(np.sum((uj[0] - g) ** 2) + 100**2)
    assert d[0, 0] == pytest.approx(0.5 * (d_ak + d_jk) + 0.5 * 120.0)  # d_ab = H_a above Bob
    single = weighted_distance(case1, ua, None)  # reading 8: d_jk dropped
    assert single[0, 0] == pytest.approx(0.5 * d_ak + 0.5 * 120.0)
