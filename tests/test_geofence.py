"""planner.geofence: the outside-distance test, the half-planes, the projection, the shrunk-region data
and the parser's errors (known values by hand, round trips against brute force)."""

import numpy as np
import pytest

from planner.errors import ScenarioError
from planner.geofence import CHECK_TOL_M, parse_geofence

SQUARE = [[0, 0], [10, 0], [10, 10], [0, 10]]


@pytest.fixture(scope="module")
def square():
    return parse_geofence({"polygon_m": SQUARE, "margin_m": 1})


@pytest.fixture(scope="module")
def disc():
    return parse_geofence({"circle": {"center_m": [0, 0], "radius_m": 10}})


@pytest.mark.parametrize("xy, want", [
    ((5, 5), -5.0),  # centre: 5 m to every edge
    ((1, 5), -1.0),  # 1 m from the west edge
    ((10, 10), 0.0),  # a corner
    ((12, 5), 2.0),  # 2 m east of the east edge
    ((5, -3), 3.0),  # 3 m south
    ((13, 14), 5.0),  # beyond the corner (10, 10): a 3-4-5 triangle
    ((-6, 18), 10.0),  # beyond (0, 10): 6-8-10
])
def test_outside_m_of_a_square_by_hand(square, xy, want):
    assert float(square.outside_m(np.array(xy, float))) == pytest.approx(want, abs=1e-12)


@pytest.mark.parametrize("xy, want", [((0, 0), -10.0), ((6, 8), 0.0), ((0, 15), 5.0), ((-3, 4), -5.0)])
def test_outside_m_of_a_circle_by_hand(disc, xy, want):
    assert float(disc.outside_m(np.array(xy, float))) == pytest.approx(want, abs=1e-12)


def test_outside_m_of_polygon_and_circle_is_the_larger_and_vectorised():
    both = parse_geofence({"polygon_m": SQUARE, "circle": {"center_m": [0, 0], "radius_m": 8}})
    pts = np.array([[[5, 5], [1, 1]], [[12, 5], [9, 1]]], float)  # any leading shape
    got = both.outside_m(pts)
    assert got.shape == (2, 2)
    want = [[max(-5, np.hypot(5, 5) - 8), max(-1, np.hypot(1, 1) - 8)], [max(2, np.hypot(12, 5) - 8), max(-1, np.hypot(9, 1) - 8)]]
    assert got == pytest.approx(np.array(want), abs=1e-12)


@pytest.mark.parametrize("order", [1, -1])
def test_halfplanes_are_unit_outward_normals_whatever_the_input_orientation(order):
    f = parse_geofence({"polygon_m": SQUARE[::order]})
    A, b = f.halfplanes()
    assert np.linalg.norm(A, axis=1) == pytest.approx(np.ones(4))
    # counter-clockwise from (0, 0): south, east, north, west edges
    rows = {tuple(np.round(a, 12)): float(bb) for a, bb in zip(A, b)}
    assert rows == {(0.0, -1.0): 0.0, (1.0, 0.0): 10.0, (0.0, 1.0): 10.0, (-1.0, 0.0): 0.0}
    centroid = np.array([5.0, 5.0])
    assert np.all(A @ centroid < b)  # inside iff A u <= b
    assert np.all(np.sum(A * (centroid + 6 * A), axis=1) > b)  # each normal points out of its own half-plane


def test_project_keeps_inside_points_exactly(square, disc):
    rng = np.random.default_rng(3)
    pts = rng.uniform(1, 9, (200, 2))  # at least 1 m (the margin) inside the square
    assert np.array_equal(square.project(pts), pts)
    q = rng.uniform(-5, 5, (200, 2))
    q = q[np.linalg.norm(q, axis=1) < 7.9]  # 2 m (default margin) inside the disc
    assert np.array_equal(disc.project(q), q)


def test_project_lands_outside_points_on_the_shrunk_boundary_by_hand(square, disc):
    got = square.project(np.array([[15, 5], [15, 15], [5, -4], [0.5, 5]], float))
    assert got == pytest.approx(np.array([[9, 5], [9, 9], [5, 1], [1, 5]]), abs=1e-12)
    assert square.outside_m(got) == pytest.approx(np.full(4, -1.0), abs=1e-12)
    assert disc.project(np.array([[0.0, 20.0], [-30.0, 40.0]])) == pytest.approx(np.array([[0, 8], [-4.8, 6.4]]), abs=1e-12)
    assert square.project(np.array([12.0, 5.0]), margin_m=0.0) == pytest.approx([10.0, 5.0])


def test_project_is_the_nearest_point_even_in_acute_corners():
    """Against brute force on a fine grid, for a polygon with a 10-degree corner and a circle cut."""
    t = np.deg2rad(10)
    fences = [parse_geofence({"polygon_m": [[0, 0], [100, 0], [200 * np.cos(t), 200 * np.sin(t)]], "margin_m": 0.5}),
              parse_geofence({"polygon_m": [[0, 0], [100, 0], [120, 50], [30, 80]],
                              "circle": {"center_m": [60, 30], "radius_m": 50}, "margin_m": 3})]
    rng = np.random.default_rng(0)
    for f in fences:
        g = np.stack(np.meshgrid(np.linspace(-60, 260, 641), np.linspace(-60, 160, 441)), -1).reshape(-1, 2)
        inside = g[f.outside_m(g) <= -f.margin_m]
        q = rng.uniform(-80, 260, (60, 2))
        p = f.project(q)
        assert np.all(f.outside_m(p) <= -f.margin_m + 1e-9)
        brute = np.array([np.min(np.linalg.norm(inside - x, axis=1)) for x in q])
        assert np.all(np.linalg.norm(p - q, axis=1) <= brute + 1e-9)  # no grid point of the region is nearer
        # a projection onto a convex set is non-expansive: it never lengthens a leg
        assert np.all(np.linalg.norm(np.diff(p, axis=0), axis=1) <= np.linalg.norm(np.diff(q, axis=0), axis=1) + 1e-9)


def test_inner_region_is_the_same_set_as_outside_m(square):
    both = parse_geofence({"polygon_m": SQUARE, "circle": {"center_m": [5, 5], "radius_m": 6}, "margin_m": 1.5})
    pts = np.random.default_rng(1).uniform(-3, 13, (2000, 2))
    for f in (square, both):
        inner = f.inner(f.margin_m, scale_m=2.0)  # x = u / 2
        x = pts / 2.0
        ok = np.all(x @ inner.A.T <= inner.b, axis=1)
        if inner.has_circle:
            ok &= np.linalg.norm(x - inner.center, axis=1) <= inner.radius
        assert np.array_equal(ok, f.outside_m(pts) <= -f.margin_m)
    assert (square.inner(1.0).n_halfplanes, square.inner(1.0).has_circle) == (4, False)


def test_slot_violations_name_the_worst_slot_and_how_far(square):
    track = np.array([[5, 5], [9, 5], [9.5, 5], [12, 5], [5, 5]], float)
    (line,) = square.slot_violations(track, "Alice")
    assert "Alice" in line and "2 slot point(s)" in line and "worst slot 3" in line and "2.000 m outside" in line
    (line,) = square.slot_violations(track[:3], "Jack")
    assert "worst slot 2" in line and "only 0.500 m inside" in line
    assert square.slot_violations(track[:2] + [0, CHECK_TOL_M / 2], "Alice") == []


@pytest.mark.parametrize("value, path", [
    ("square", "mavlink.geofence"),
    ({"margin_m": 2}, "mavlink.geofence"),
    ({"polygon_m": SQUARE, "fence": 1}, "mavlink.geofence.fence"),
    ({"polygon_m": [[0, 0], [1, 1]]}, "mavlink.geofence.polygon_m"),
    ({"polygon_m": [[0, 0], [1, 1], [2, 2]]}, "mavlink.geofence.polygon_m"),  # degenerate
    ({"polygon_m": [[0, 0], [10, 0], [5, 2], [10, 10], [0, 10]]}, "mavlink.geofence.polygon_m"),  # not convex
    ({"polygon_m": [[0, 0], [10, 0], [0, 10], [10, 10]]}, "mavlink.geofence.polygon_m"),  # self-intersecting
    ({"polygon_m": [[0, 0], [10, "a"], [0, 10]]}, "mavlink.geofence.polygon_m[1]"),
    ({"circle": {"center_m": [0, 0]}}, "mavlink.geofence.circle"),
    ({"circle": {"center_m": [0, 0, 0], "radius_m": 5}}, "mavlink.geofence.circle.center_m"),
    ({"circle": {"center_m": [0, 0], "radius_m": 0}}, "mavlink.geofence.circle.radius_m"),
    ({"polygon_m": SQUARE, "margin_m": -1}, "mavlink.geofence.margin_m"),
    ({"polygon_m": SQUARE, "min_alt_m": 50, "max_alt_m": 40}, "mavlink.geofence.max_alt_m"),
    ({"polygon_m": SQUARE, "min_alt_m": True}, "mavlink.geofence.min_alt_m"),
])
def test_parse_errors_name_the_key(value, path):
    with pytest.raises(ScenarioError) as e:
        parse_geofence(value)
    assert e.value.path == path
    assert str(e.value).startswith(f"{path}: got ")


def test_the_scenario_refuses_a_start_point_too_close_to_the_fence(case1):
    with pytest.raises(ScenarioError) as e:
        case1.with_overrides({"mavlink.geofence": {"polygon_m": [[-1, -50], [150, -50], [150, 50], [-1, 50]]}})
    assert e.value.path == "uav.alice_start_m" and "only 1.00 m inside" in str(e.value)
