"""Missions that differ only in their sensing keys share one SC design (Algorithm 1): the plan made
from a reused design is byte-identical to the plan made from scratch."""

import planner.schemes.proposed as proposed
from planner.schemes import get_scheme

# every key Algorithm 1 does not read, changed at once (and the name)
SENSING_ONLY = {"name": "other", "sensing.gamma_dbm": -25.0, "sensing.delta_ns": 1, "sensing.tau": 0.3,
                "ground.targets_m": [[20.0, -5.0], [35.0, 12.0]], "radio.phi_rb_db": -10.0, "radio.phi_re_db": -3.0}


def test_the_key_ignores_exactly_the_sensing_keys(small):
    key = proposed.sc_design_key(small)
    assert proposed.sc_design_key(small.with_overrides(SENSING_ONLY)) == key
    for path, value in {"radio.phi_jb_db": -10.0, "radio.p_a_max_dbm": 28.0, "ground.eve_m": [45.0, 30.0],
                        "timing.t_s": 3.5, "solver.bcd_max_iter": 3, "uav.d_min_m": 15.0}.items():
        assert proposed.sc_design_key(small.with_overrides({path: value})) != key, path


def test_a_reused_sc_design_gives_the_same_plan_bytes_as_planning_from_scratch(small):
    other = small.with_overrides(SENSING_ONLY)
    scheme = get_scheme("proposed")
    lines = []
    with proposed.shared_sc_designs():
        first = scheme.plan(small)
        with proposed.shared_sc_designs():  # nested: still the same designs
            reused = scheme.plan(other, log=lines.append)
        assert len(proposed._SC_DESIGNS) == 1
    assert not proposed._SC_DESIGNS  # forgotten when the block ends
    assert reused.timing.get("sc_design_reused") is True and "sc_design_reused" not in first.timing
    assert any("SC design (Algorithm 1) reused" in ln for ln in lines)
    assert reused.timing["stage_time_s"]["beamforming"] == 0.0  # no BCD beam block ran for it
    fresh = scheme.plan(other)  # outside a block: Algorithm 1 runs
    assert "sc_design_reused" not in fresh.timing
    assert reused.to_json() == fresh.to_json()
    assert reused.solver["initial_trajectories"] == first.solver["initial_trajectories"]
