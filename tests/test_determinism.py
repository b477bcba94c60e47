"""A plan is a function of the mission file only: byte-identical plan JSON whatever the process
solved before, in which order, serially, in threads, in forked children or in a fresh process.

(The issue: the same fhf_bf point gave 6.912616 on a Dask worker and 6.912857 in a process pool,
because cvxpy's warm start kept each compiled problem's Clarabel solver, whose equilibration
came from the first data it had seen.)
"""

import json
import os
import subprocess
import sys

import pytest

from planner import parallel
from planner.schemes import get_scheme

from .conftest import MISSIONS, ROOT

# a reduced case 1 that still runs P6, P8, P10 (BCD from both initial trajectories) and P13
OVERRIDES = {"timing.t_s": 3, "uav.alice_end_m": [50, 0], "uav.jack_end_m": [50, 0], "radio.antennas": 2,
             "sensing.delta_ns": 1, "solver.bcd_max_iter": 4}
# another mission with the same problem shapes, planned in between (shares the compiled problems)
OTHER = {**OVERRIDES, "ground.eve_m": [30, 45], "radio.p_j_max_dbm": 28}

SCRIPT = """
import json, sys
from planner.scenario import load_scenario
from planner.schemes import get_scheme
sc = load_scenario(sys.argv[1]).with_overrides(json.loads(sys.argv[2]))
sys.stdout.write(json.dumps({s: get_scheme(s).plan(sc).to_json() for s in ("proposed", "fhf_bf")}))
"""


@pytest.fixture(scope="module")
def mission(case1):
    return case1.with_overrides(OVERRIDES)


def _plans(sc):
    return {s: get_scheme(s).plan(sc).to_json() for s in ("proposed", "fhf_bf")}


def test_same_bytes_whatever_was_solved_before(case1, mission, monkeypatch):
    first = _plans(mission)
    other = case1.with_overrides(OTHER)
    between = _plans(other)
    assert between["proposed"] != first["proposed"]  # a different mission, really
    again = _plans(mission)
    assert again == first
    solver = json.loads(first["proposed"])["solver"]
    assert solver["conic_solves"]["P6"] > 0 and solver["conic_solves"]["P8"] > 0
    assert solver["conic_solves"]["P10"] > 0 and solver["conic_solves"]["P13"] > 0
    assert solver["numerics"]["clarabel_settings"]["max_threads"] == 1
    assert "wall_time_s" not in solver and "stage_time_s" not in solver
    # the BCD runs of the initial trajectories: serial, in threads, in forked children
    monkeypatch.setattr(parallel, "cores", lambda: 1)
    serial = get_scheme("proposed").plan(mission).to_json()
    monkeypatch.setattr(parallel, "cores", lambda: 2)
    monkeypatch.setattr(parallel, "can_fork", lambda: False)
    threads = get_scheme("proposed").plan(mission).to_json()
    assert serial == threads == first["proposed"]


def test_a_fresh_process_gives_the_same_bytes(mission):
    here = _plans(mission)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "2"}
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(MISSIONS / "case1.yaml"), json.dumps(OVERRIDES)],
                         capture_output=True, text=True, cwd=ROOT, env=env, check=True, timeout=300)
    assert json.loads(out.stdout) == here


def test_flyable_plans_do_not_depend_on_what_was_solved_before():
    """The flyable paths (planner.flyable, planner.dynamics) and the flyable trajectory blocks are cvxpy
    problems compiled once per shape: each solve has a fresh Clarabel solver too."""
    from planner.scenario import load_scenario

    base = load_scenario(MISSIONS / "case1-flyable.yaml")
    small = {"timing.t_s": 6, "uav.alice_end_m": [30, 0], "uav.jack_end_m": [30, 0], "radio.antennas": 2,
             "sensing.delta_ns": 1, "solver.bcd_max_iter": 3}
    sc = base.with_overrides(small)
    first = _plans(sc)
    _plans(base.with_overrides({**small, "ground.eve_m": [30, 45]}))
    assert _plans(sc) == first
