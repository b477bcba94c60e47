"""The optimising schemes (`fast`, `proposed`, `fhf_bf`) end to end on small instances."""

import json

import numpy as np
import pytest

from planner.beams import covariance
from planner.errors import InfeasibleSensingError
from planner.model import distance_m, evaluate_slots
from planner.plan import Plan
from planner.schemes import DEFAULT_SCHEMES, SCHEMES, get_scheme


@pytest.fixture(scope="module")
def plans(small):
    lines = []
    out = {name: get_scheme(name).plan(small, log=lines.append) for name in SCHEMES}
    return out, lines


def test_registry_defaults_to_fast_and_the_benchmarks():
    assert DEFAULT_SCHEMES == ("fast", "fhf_bf", "fhf", "single_uav")
    assert set(SCHEMES) == set(DEFAULT_SCHEMES) | {"proposed"}


def test_fast_at_least_as_good_as_proposed_on_the_small_instance(plans):
    assert plans[0]["fast"].asr_bps_hz >= plans[0]["proposed"].asr_bps_hz - 1e-9


@pytest.mark.parametrize("name", ["fast", "proposed", "fhf_bf"])
def test_plan_is_feasible_and_meets_gamma(plans, name):
    plan = plans[0][name]
    assert plan.violations() == []
    assert int(np.sum(plan.targets >= 0)) == plan.scenario.n_sensing
    assert plan.min_sensing_margin_db >= 0.0


@pytest.mark.parametrize("name", ["fast", "proposed", "fhf_bf"])
def test_asr_is_the_model_on_the_plans_own_beams_and_survives_json(plans, name):
    plan = plans[0][name]
    sc = plan.scenario
    direct = evaluate_slots(sc, plan.alice_m[1:], covariance(plan.w_a), plan.R_r, plan.jack_m[1:],
                            covariance(plan.w_j))
    assert plan.asr_bps_hz == pytest.approx(direct.asr_bps_hz, rel=1e-12)
    back = Plan.from_json(plan.to_json())
    assert back.asr_bps_hz == pytest.approx(plan.asr_bps_hz, rel=1e-12)
    np.testing.assert_allclose(back.w_a, plan.w_a)
    np.testing.assert_allclose(back.R_r, plan.R_r)
    np.testing.assert_array_equal(back.targets, plan.targets)
    assert back.violations() == []
    json.dumps(plan.solver, allow_nan=False)


def test_solver_statistics(plans):
    s = plans[0]["proposed"].solver
    for run in s["initial_trajectories"]:
        seq = [h["asr_bps_hz"] for h in run["asr_after_block"]]
        assert np.all(np.diff(seq) >= -1e-12)  # every BCD block is monotone
    assert {r["initial"] for r in s["initial_trajectories"]} == {"straight", "fhf"}
    assert s["sc_asr_bps_hz"] == max(r["asr_bps_hz"] for r in s["initial_trajectories"])
    # wall times are kept beside the plan, not in its file (the file is a function of the mission only)
    assert "stage_time_s" not in s and "wall_time_s" not in s
    timing = plans[0]["proposed"].timing
    assert set(timing["stage_time_s"]) == {"beamforming", "alice_trajectory", "jack_trajectory", "scs"}
    assert s["numerics"]["clarabel_settings"]["max_threads"] == 1
    assert s["conic_solves"]["P6"] >= 1 and s["conic_solves"]["P13"] >= 1
    assert s["conic_solves_total"] == sum(s["conic_solves"].values())
    assert len(s["rank_one_residual_w_a"]) == plans[0]["proposed"].n_slots
    assert max(s["rank_one_residual_w_a"] + s["rank_one_residual_w_j"]) < 1e-4
    lines = plans[1]
    assert any(ln.startswith("[proposed/straight] BCD  1: ASR") and "Jack" in ln for ln in lines)


def test_beamforming_never_loses_to_mrt_on_the_same_paths(plans):
    p = plans[0]
    np.testing.assert_allclose(p["fhf_bf"].alice_m, p["fhf"].alice_m)
    np.testing.assert_array_equal(p["fhf_bf"].targets, p["fhf"].targets)
    rb, rf = p["fhf_bf"].metrics.secrecy_rate_bps_hz, p["fhf"].metrics.secrecy_rate_bps_hz
    assert np.all(rb >= rf - 1e-9) and p["fhf_bf"].asr_bps_hz > p["fhf"].asr_bps_hz


def test_sensing_all_targets_option(small):
    sc = small.with_overrides({"sensing.constraint": "all", "ground.targets_m": [[20, 10], [30, -10]]})
    plan = get_scheme("fhf_bf").plan(sc)
    assert plan.violations() == [] and plan.min_sensing_margin_db >= 0.0
    assert plan.sensing_margins_db().size == 2 * sc.n_sensing


def test_unreachable_gamma_names_slot_target_and_best_gain(small):
    # Gamma = -7.33 dBm passes the mission check (every target can get -7.31 dBm somewhere
    # reachable) but not on the FHF path: the greedy gives target 1 slot 3, where at most
    # P_a M / d_ak^2 + P_j M / d_jk^2 = -7.37 dBm reach it
    sc = small.with_overrides({"sensing.gamma_dbm": -7.33})
    with pytest.raises(InfeasibleSensingError) as exc:
        get_scheme("fhf_bf").plan(sc)
    e = exc.value
    assert (e.slot, e.target) == (3, 1)
    from planner.schemes.benchmarks import fhf_paths

    a, j = fhf_paths(sc)
    g = sc.targets_m[1]
    best = sc.antennas * (sc.p_a_max_w / distance_m(a[3], sc.h_a_m, g) ** 2
                          + sc.p_j_max_w / distance_m(j[3], sc.h_j_m, g) ** 2)
    assert e.best_gain_w == pytest.approx(best, rel=1e-9)
    assert "slot 3 for target 1" in str(e) and "-7.37 dBm" in str(e) and e.best_gain_w < sc.gamma_w


@pytest.mark.parametrize("name", ["proposed", "fhf_bf"])
def test_asr_recomputed_from_the_plain_json_file(plans, name):
    plan = plans[0][name]
    doc = json.loads(plan.to_json())
    sc = plan.scenario

    def cplx(x):
        a = np.asarray(x, dtype=float)
        return a[..., 0] + 1j * a[..., 1]

    slots = doc["slots"]
    ua = np.array([[s["alice"]["x_m"], s["alice"]["y_m"]] for s in slots])
    uj = np.array([[s["jack"]["x_m"], s["jack"]["y_m"]] for s in slots])
    w_a, w_j = cplx([s["w_a"] for s in slots]), cplx([s["w_j"] for s in slots])
    R_r = cplx([s["R_r"] for s in slots])
    met = evaluate_slots(sc, ua, covariance(w_a), R_r, uj, covariance(w_j))
    assert doc["asr_bps_hz"] == pytest.approx(met.asr_bps_hz, rel=1e-12)
    np.testing.assert_allclose([s["secrecy_rate_bps_hz"] for s in slots], met.secrecy_rate_bps_hz, rtol=1e-12)
    assert doc["scheme"] == name and doc["summary"]["sensing_slots"] == sc.n_sensing
