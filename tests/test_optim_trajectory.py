"""Trust-region trajectory blocks (P8, P10) and BCD (Algorithm 1) on small instances."""

import numpy as np
import pytest

from planner.beams import covariance
from planner.model import trajectory_report
from planner.optim.bcd import mrt_beams, run_bcd
from planner.optim.solve import SolveStats
from planner.optim.trajectory import AliceTrajectory, JackTrajectory
from planner.schemes import get_scheme
from planner.schemes.proposed import initial_tracks


@pytest.fixture(scope="module")
def crossing(case1):
    """(3) binds: H_a - H_j = 10 m < d_min = 30 m, Bob on Jack's line and Eve on Alice's; M = 1, so
    only distances matter (no null steering) and each UAV is drawn towards the other's line."""
    return case1.with_overrides({
        "uav.h_a_m": 110, "uav.h_j_m": 100, "uav.d_min_m": 30, "uav.alice_end_m": [100, 0],
        "uav.jack_start_m": [0, 40], "uav.jack_end_m": [100, 40], "ground.bob_m": [50, 40],
        "ground.eve_m": [50, 0], "ground.targets_m": [[50, 20]], "timing.t_s": 6, "radio.antennas": 1,
        "sensing.delta_ns": 1})


@pytest.mark.parametrize("cls", [AliceTrajectory, JackTrajectory])
def test_trajectory_block_is_monotone_and_feasible(small, cls):
    alice, jack = initial_tracks(small, "straight")
    w_a, w_j = mrt_beams(small, alice[1:], jack[1:])
    Wa, Wj = covariance(w_a), covariance(w_j)
    prob = cls.compiled(small.n_slots)
    assert prob.problem.is_dcp(dpp=True) and prob is cls.compiled(small.n_slots)
    mine, other = (alice, jack) if cls is AliceTrajectory else (jack, alice)
    before = prob._asr(small, mine, other, Wa, Wj)
    step = prob.optimise(small, mine, other, Wa, Wj, SolveStats())
    assert step.asr_bps_hz > before and step.accepted >= 1
    new_a, new_j = (step.track_m, jack) if cls is AliceTrajectory else (alice, step.track_m)
    rep = trajectory_report(small, new_a, new_j)
    assert rep.max_speed_alice_mps <= small.v_max_mps * (1 + 1e-6)
    assert rep.max_speed_jack_mps <= small.v_max_mps * (1 + 1e-6)
    assert rep.end_error_alice_m < 1e-9 and rep.end_error_jack_m < 1e-9
    assert rep.start_error_alice_m < 1e-9 and rep.start_error_jack_m < 1e-9


@pytest.mark.parametrize("init", ["straight", "fhf"])
def test_bcd_asr_never_decreases(small, init):
    a0, j0 = initial_tracks(small, init)
    res = run_bcd(small, init, a0, j0, SolveStats())
    seq = [h["asr_bps_hz"] for h in res.asr_after_block]
    assert len(seq) == 1 + 3 * res.iterations
    assert np.all(np.diff(seq) >= -1e-12)
    assert seq[-1] > seq[0] and seq[-1] == pytest.approx(res.asr_bps_hz)


def test_separation_binds_and_holds(crossing):
    lines = []
    plan = get_scheme("proposed").plan(crossing, log=lines.append)
    assert plan.violations() == []
    runs = {r["initial"]: r for r in plan.solver["initial_trajectories"]}
    assert "violates (3)" in runs["fhf"]["skipped"]  # the FHF paths cross
    assert runs["straight"]["skipped"] is None
    assert any("skipped" in ln for ln in lines)
    # the optimiser pulls the UAVs towards each other until (3) is active
    assert plan.trajectory.min_separation_m == pytest.approx(crossing.d_min_m, abs=0.5)
    assert plan.trajectory.min_separation_m >= crossing.d_min_m * (1 - 1e-6)
