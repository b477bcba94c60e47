"""The lattice programme's pieces and the refinement's constraints (the fast scheme)."""

import numpy as np
import pytest
from scipy.ndimage import maximum_filter

from planner.dynamics import limits_for, track_feasible
from planner.model import trajectory_report
from planner.optim.fast_search import _disk_max, _disk_offsets, lattice_paths, refine, slot_rates_star
from planner.optim.fast_socp import TrackProgram
from planner.scenario import load_scenario
from planner.schemes.benchmarks import fhf_paths

from .conftest import MISSIONS


@pytest.mark.parametrize("radius", [0.5, 1.0, 2.5, 3.7])
def test_disk_max_is_the_maximum_filter(radius):
    rng = np.random.default_rng(int(radius * 10))
    V = rng.normal(size=(30, 41))
    V[rng.uniform(size=V.shape) < 0.2] = -np.inf
    off = _disk_offsets(radius)
    r = int(np.max(np.abs(off)))
    fp = np.zeros((2 * r + 1, 2 * r + 1), bool)
    fp[off[:, 0] + r, off[:, 1] + r] = True
    assert np.array_equal(_disk_max(V, off), maximum_filter(V, footprint=fp, mode="constant", cval=-np.inf))
    assert np.all(np.hypot(off[:, 0], off[:, 1]) <= radius + 1e-9)


@pytest.mark.parametrize("mission", ["case1.yaml", "case1-flyable.yaml"])
def test_lattice_start_and_refinement_keep_every_constraint(mission):
    sc = load_scenario(MISSIONS / mission)
    prog = TrackProgram(sc)
    a0, j0 = fhf_paths(sc)
    a, j, info = lattice_paths(sc, a0, j0)
    assert info["macro_steps"] == min(20, sc.n_slots)
    pa, pj = prog.project(a, j)
    res = refine(sc, prog, pa, pj, max_iter=8)
    for alice, jack in ((pa, pj), (res.alice_m, res.jack_m)):
        rep = trajectory_report(sc, alice, jack)
        assert rep.max_speed_alice_mps <= sc.v_max_mps * (1 + 1e-6)
        assert rep.max_speed_jack_mps <= sc.v_max_mps * (1 + 1e-6)
        assert rep.min_separation_m >= sc.d_min_m * (1 - 1e-6)
        assert rep.start_error_alice_m < 1e-9 and rep.end_error_jack_m < 1e-9
        if sc.has_dynamics_limits:
            assert track_feasible(alice, sc.dt_s, limits_for(sc, "alice"))
            assert track_feasible(jack, sc.dt_s, limits_for(sc, "jack"))
    start = float(np.mean(slot_rates_star(sc, pa[1:], pj[1:])[0]))
    assert res.rate_bps_hz >= start  # SCA accepts only steps that raise R*
