"""Every scheme keeps its slot points inside the geofence shrunk by its margin (``mavlink.geofence``),
and plans without a fence use the fence-free programmes (no extra rows: the same plans as before)."""

import dataclasses

import numpy as np
import pytest

from planner.beams import covariance
from planner.geofence import CHECK_TOL_M
from planner.model import trajectory_report
from planner.optim.bcd import mrt_beams
from planner.optim.fast_search import lattice_paths
from planner.optim.fast_socp import TrackProgram
from planner.optim.solve import OPTIMAL, SolveStats, clarabel_solve
from planner.optim.trajectory import AliceTrajectory, JackTrajectory
from planner.schemes import get_scheme
from planner.schemes.benchmarks import fhf_paths
from planner.schemes.proposed import initial_tracks
from planner.trajectory import fhf_in_fence

NORTH_40 = {"polygon_m": [[-100, -100], [200, -100], [200, 40], [-100, 40]]}  # nothing north of y = 40 m
CIRCLE_52 = {"circle": {"center_m": [50, 0], "radius_m": 52}}  # start and end exactly 2 m (the margin) inside
NORTH_10 = {"polygon_m": [[-50, -50], [150, -50], [150, 10], [-50, 10]]}  # binds for the flyable plans (y <= 16 m free)


@pytest.fixture(scope="module")
def fences(case1):
    from planner.scenario import load_scenario
    from tests.conftest import MISSIONS

    flyable = load_scenario(MISSIONS / "case1-flyable.yaml")
    return {"north40": case1.with_overrides({"mavlink.geofence": NORTH_40}),
            "circle52": case1.with_overrides({"mavlink.geofence": CIRCLE_52}),
            "flyable_north10": flyable.with_overrides({"mavlink.geofence": NORTH_10})}


_PLANS: dict = {}


def _plan(fences, scheme, fence):
    if (scheme, fence) not in _PLANS:
        _PLANS[scheme, fence] = get_scheme(scheme).plan(fences[fence])
    return _PLANS[scheme, fence]


def _worst_outside_m(plan) -> float:
    f = plan.scenario.geofence
    return max(float(np.max(f.outside_m(track))) for track in (plan.alice_m, plan.jack_m) if track is not None)


@pytest.mark.parametrize("scheme, fence", [
    ("fast", "north40"), ("fast", "circle52"), ("proposed", "north40"), ("fhf_bf", "north40"),
    ("fhf", "north40"), ("fhf", "circle52"), ("single_uav", "north40"), ("single_uav", "circle52"),
    ("fast", "flyable_north10"), ("fhf", "flyable_north10"), ("single_uav", "flyable_north10"),
])
def test_every_scheme_keeps_every_slot_point_margin_inside(fences, scheme, fence):
    plan = _plan(fences, scheme, fence)
    f = plan.scenario.geofence
    for track in (plan.alice_m, plan.jack_m):
        if track is not None:
            assert np.all(f.outside_m(track) <= -f.margin_m + CHECK_TOL_M)
    # the fence binds: the plan presses against the shrunk boundary (the fence-free plans fly through it)
    assert _worst_outside_m(plan) >= -f.margin_m - 0.01
    assert plan.violations() == []


@pytest.mark.parametrize("scheme", ["fast", "fhf", "single_uav"])
def test_the_fence_free_plans_leave_the_fence(fences, case1, scheme):
    """So the previous test means something: without the fence these plans fly outside it."""
    free = get_scheme(scheme).plan(case1)
    fenced = dataclasses.replace(free, scenario=fences["north40"])
    assert _worst_outside_m(fenced) > 10.0
    bad = fenced.violations()
    assert any(v.startswith("Alice leaves the geofence") and "worst slot" in v and "m outside the fence" in v
               for v in bad)
    assert any(v.startswith("Jack leaves the geofence") for v in bad) == (scheme != "single_uav")


def test_fenced_asr_is_below_the_fence_free_asr(fences, case1):
    """A smaller feasible set: on case 1 fast loses a little (9.85 -> 9.80 bps/Hz north of 40 m)."""
    free, fenced = get_scheme("fast").plan(case1), _plan(fences, "fast", "north40")
    assert fenced.asr_bps_hz < free.asr_bps_hz
    assert fenced.asr_bps_hz > free.asr_bps_hz - 0.2


def test_a_plan_with_a_fence_is_the_same_byte_for_byte(fences):
    again = get_scheme("fast").plan(fences["north40"])
    assert again.to_json() == _plan(fences, "fast", "north40").to_json()


# --- without a fence: the fence-free programmes ------------------------------------------------
def test_without_a_fence_the_programmes_have_no_fence_rows(case1, fences, small):
    free = TrackProgram(case1)
    assert free.A_fence is None and free.b_fence is None
    k = case1.n_slots - 1
    poly, circle = TrackProgram(fences["north40"]), TrackProgram(fences["circle52"])
    assert poly.A_fence.shape == (2 * k * 4, free.nv) and poly.n_soc == free.n_soc  # 4 edges x slots x UAVs
    assert circle.A_fence is None and circle.n_soc == free.n_soc + 2 * k  # one cone per slot and UAV
    # the kinematic rows come first and are the same data
    assert (circle.A_soc[: 3 * free.n_soc] != free.A_soc).nnz == 0
    assert np.array_equal(circle.b_soc[: 3 * free.n_soc], free.b_soc)
    # P8/P10: the fence-free compiled problems and data are the ones of a fence-free shape
    assert AliceTrajectory.for_scenario(case1) is AliceTrajectory.compiled(case1.n_slots)
    prob = JackTrajectory.compiled(small.n_slots)
    assert prob._fence(small) == {}
    v = _block_data(small, prob)
    q, A, b, cones = prob.direct_data(v, 0.5)
    n_sep = 0  # reading 11 (H_a - H_j = d_min): no separation rows
    assert A.shape[0] == n_sep + 3 * ((small.n_slots - 1) + small.n_slots) and len(cones) == 2 * small.n_slots - 1


def test_removing_the_fence_key_gives_the_fence_free_plan(case1, fences):
    plain = get_scheme("fhf").plan(case1)
    back = get_scheme("fhf").plan(fences["north40"].with_overrides({"mavlink.geofence": None}))
    assert back.to_json() == plain.to_json()
    assert "fhf_geofence" not in plain.solver and "fhf_geofence" in _plan(fences, "fhf", "north40").solver


# --- the pieces ----------------------------------------------------------------------------
def _block_data(sc, prob):
    """Problem data of Jack's first trust-region step from the straight start (as optimise builds them)."""
    alice, jack = initial_tracks(sc, "straight")
    D = sc.d_max_m
    rng = np.random.default_rng(7)
    v = {"start": sc.jack_start_m / D, "end": sc.jack_end_m / D, "rho": rng.normal(size=(sc.n_slots - 1, 2)),
         "u_t": jack[1:-1] / D, "sep_g": np.zeros((sc.n_slots - 1, 2)), "sep_c": -np.ones(sc.n_slots - 1)}
    return {**v, **prob._limits(sc), **prob._fence(sc)}


def test_p10_direct_data_with_a_fence_match_the_cvxpy_formulation(small):
    """The Clarabel rows of the fence (edges after the separation rows, circle after the speed cones)
    against the cvxpy reference formulation, on a fence that cuts the trust region."""
    sc = small.with_overrides({"mavlink.geofence": {
        "polygon_m": [[-10, -20], [60, -20], [60, 3], [-10, 3]], "circle": {"center_m": [25, 0], "radius_m": 28}}})
    edges = len(sc.geofence.polygon_m)
    prob = JackTrajectory(sc.n_slots, fence_edges=edges, fence_circle=True)  # a fresh one, not the cache
    assert prob is not JackTrajectory.for_scenario(sc) and JackTrajectory.for_scenario(sc).fence_edges == edges
    v = _block_data(sc, prob)
    v["rho"] = np.tile([0.3, 1.0], (sc.n_slots - 1, 1))  # pulls north, into the fence
    q, A, b, cones = prob.direct_data(v, 0.8)
    status, x = clarabel_solve(q, A, b, cones)
    assert status == OPTIMAL
    cvx = prob.problem
    for key, val in {**v, "psi": 0.8}.items():
        prob.p[key].value = val
    cvx.solve(solver="CLARABEL")
    assert np.allclose(x.reshape(-1, 2), prob.U.value, atol=1e-6)
    u = x.reshape(-1, 2) * sc.d_max_m
    assert np.max(sc.geofence.outside_m(u)) == pytest.approx(-sc.geofence.margin_m, abs=1e-3)  # the fence binds


def test_flyable_trajectory_block_keeps_the_fence(fences):
    """P10 with the C2-spline cones (cvxpy, compiled per fence shape) from the flyable straight start."""
    sc = fences["flyable_north10"]
    alice, jack = initial_tracks(sc, "straight")
    w_a, w_j = mrt_beams(sc, alice[1:], jack[1:])
    prob = JackTrajectory.for_scenario(sc)
    assert prob.fence_edges == 4 and prob.limited
    step = prob.optimise(sc, jack, alice, covariance(w_a), covariance(w_j), SolveStats(), max_iter=6)
    assert step.accepted >= 1
    assert np.all(sc.geofence.outside_m(step.track_m) <= -sc.geofence.margin_m + CHECK_TOL_M)


def test_the_lattice_only_proposes_paths_inside_the_fence(case1, fences):
    for sc, inside in ((case1, False), (fences["north40"], True)):
        a0, j0 = fhf_paths(sc)
        a, j, _ = lattice_paths(sc, a0, j0)
        out = fences["north40"].geofence.outside_m(np.vstack([a, j]))
        assert (np.max(out) <= -2.0 + CHECK_TOL_M) == inside


def test_flyable_reference_between_slot_points_stays_inside_the_fence(fences):
    """The margin covers the spline's bulge between slot points: sampled 64 times per slot, the
    continuous reference of the flyable plans stays inside the fence itself (measured: at most
    about 3 cm beyond the shrunk fence, against a 2 m margin).  Not a guarantee of the planner:
    the pre-flight gate checks the continuous reference."""
    for scheme in ("fast", "fhf"):
        plan = _plan(fences, scheme, "flyable_north10")
        sc, f = plan.scenario, plan.scenario.geofence
        t = np.linspace(0.0, sc.t_s, 64 * sc.n_slots + 1)
        for uav in plan.uavs:
            pos = plan.reference(uav).sample(t)[0][:, :2]
            bulge = float(np.max(f.outside_m(pos))) + f.margin_m
            assert bulge < 0.1 and float(np.max(f.outside_m(pos))) < 0.0


# --- the fixed paths and separation (3) --------------------------------------------------------
@pytest.fixture(scope="module")
def together(case1):
    """(3) binds (H_a - H_j = 10 m, d_min = 30 m); Bob and Eve lie north of the fence y <= 40 m, 30 m apart,
    and both project onto the same fence point (50, 38): projecting the FHF paths breaks d_min."""
    return case1.with_overrides({
        "uav.h_a_m": 110, "uav.h_j_m": 100, "uav.d_min_m": 30, "uav.jack_start_m": [0, -40],
        "uav.jack_end_m": [100, -40], "ground.bob_m": [50, 100], "ground.eve_m": [50, 70],
        "ground.targets_m": [[50, 20]], "sensing.delta_ns": 1, "mavlink.geofence": NORTH_40})


def test_a_projection_that_breaks_separation_is_repaired(together):
    sc = together
    n, d = sc.n_slots, sc.d_max_m
    naive_a = fhf_in_fence(sc, sc.alice_start_m, sc.alice_end_m, sc.bob_m, n, d)
    naive_j = fhf_in_fence(sc, sc.jack_start_m, sc.jack_end_m, sc.eve_m, n, d)
    assert trajectory_report(sc, naive_a, naive_j).min_separation_m < sc.d_min_m - 10  # what projecting alone gives
    free = dataclasses.replace(get_scheme("fhf").plan(sc.with_overrides({"mavlink.geofence": None})), scenario=sc)
    assert free.trajectory.min_separation_m >= sc.d_min_m  # the fence-free FHF keeps (3)
    lines = []
    plan = get_scheme("fhf").plan(sc, log=lines.append)
    assert plan.solver["fhf_geofence"]["separation"].startswith("restored")
    assert any("separation restored" in ln for ln in lines)
    assert np.array_equal(plan.alice_m, naive_a)  # Alice keeps her projected FHF; Jack gives way
    assert plan.trajectory.min_separation_m >= sc.d_min_m * (1 - 1e-6)
    assert plan.violations() == []


def test_fhf_that_breaks_separation_without_the_fence_too_says_so(case1):
    """The FHF benchmark does not plan (3); when its fence-free paths break it already, the fence is not blamed."""
    sc = case1.with_overrides({
        "uav.h_a_m": 110, "uav.h_j_m": 100, "uav.d_min_m": 30, "uav.jack_start_m": [0, 40], "uav.jack_end_m": [100, 40],
        "ground.bob_m": [50, 40], "ground.eve_m": [50, 0], "ground.targets_m": [[50, 20]], "timing.t_s": 6,
        "radio.antennas": 1, "sensing.delta_ns": 1,
        "mavlink.geofence": {"polygon_m": [[-50, -50], [150, -50], [150, 45], [-50, 45]]}})
    plan = get_scheme("fhf").plan(sc)
    assert plan.solver["fhf_geofence"]["separation"].startswith("broken with or without the geofence")
    assert any("separation" in v for v in plan.violations())


def test_a_fenced_plan_file_reads_back_with_its_fence(fences):
    from planner.plan import Plan

    plan = _plan(fences, "fhf", "north40")
    back = Plan.from_json(plan.to_json())
    assert back.scenario.geofence is not None and back.violations() == []
    assert back.to_json() == plan.to_json()
