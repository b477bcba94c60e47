"""Plan JSON: lossless round trip, documented structure, ASR consistent with the model."""

import json

import numpy as np
import pytest

from planner.beams import covariance
from planner.errors import PlanFormatError
from planner.model import evaluate_slots
from planner.plan import Plan, load_plan
from planner.scenario import scenario_from_dict
from planner.schemes import get_scheme


@pytest.fixture(scope="module", params=["fhf", "single_uav"])
def plan(request, case1):
    return get_scheme(request.param).plan(case1)


def test_round_trip_is_lossless(plan, tmp_path):
    text = plan.to_json()
    back = Plan.from_json(text)
    assert back.to_json() == text
    for name in ("alice_m", "W_a", "W_j", "R_r", "w_a", "w_j", "targets"):
        np.testing.assert_array_equal(getattr(back, name), getattr(plan, name))
    assert (back.jack_m is None) == (plan.jack_m is None)
    path = plan.save(tmp_path / "p.json")
    assert load_plan(path).to_json() == text


def _cplx(x):
    a = np.asarray(x, dtype=float)
    return a[..., 0] + 1j * a[..., 1]


def test_file_asr_equals_model_on_the_files_own_positions_and_beams(plan):
    """Read the file as plain JSON (not through Plan) and evaluate the model on it."""
    doc = json.loads(plan.to_json())
    sc = scenario_from_dict(doc["scenario"])
    s = doc["slots"]
    ua = np.array([[x["alice"]["x_m"], x["alice"]["y_m"]] for x in s])
    uj = None if s[0]["jack"] is None else np.array([[x["jack"]["x_m"], x["jack"]["y_m"]] for x in s])
    w_a = np.array([_cplx(x["w_a"]) for x in s])
    w_j = np.array([_cplx(x["w_j"]) for x in s])
    R_r = np.array([_cplx(x["R_r"]) for x in s])
    m = evaluate_slots(sc, ua, covariance(w_a), R_r, uj, None if uj is None else covariance(w_j))
    assert doc["asr_bps_hz"] == pytest.approx(m.asr_bps_hz, rel=1e-12)
    assert doc["asr_bps_hz"] == pytest.approx(np.mean([x["secrecy_rate_bps_hz"] for x in s]), rel=1e-12)
    np.testing.assert_allclose([x["sinr_bob"] for x in s], m.sinr_bob, rtol=1e-12)
    np.testing.assert_allclose([x["sensing_gain_w"] for x in s], m.sensing_gain_w, rtol=1e-12)


def test_structure_follows_plan_format_doc(plan):
    doc = json.loads(plan.to_json())
    assert doc["format"] == "a2g-isac-plan" and doc["version"] == 2
    assert {"scheme", "asr_bps_hz", "summary", "scenario", "solver", "start", "reference", "slots"} <= set(doc)
    assert doc["reference"]["kind"] == "linear"  # no dynamics limits in this scenario: the paper's legs
    sc = plan.scenario
    assert len(doc["slots"]) == sc.n_slots
    start = doc["start"]["alice"]
    assert {k: start[k] for k in ("x_m", "y_m", "alt_m")} == {"x_m": 0.0, "y_m": 0.0, "alt_m": 120.0}
    assert (start["vx_mps"], start["vy_mps"]) == pytest.approx(tuple(plan.alice_m[1] - plan.alice_m[0]) / np.float64(sc.dt_s))
    for i, s in enumerate(doc["slots"]):
        assert s["n"] == i + 1 and s["t_s"] == pytest.approx((i + 1) * sc.dt_s)
        assert s["phase"] in ("SC", "SCS")
        assert (s["target"] is None) == (s["phase"] == "SC")
        assert set(s["alice"]) == {"x_m", "y_m", "alt_m", "vx_mps", "vy_mps", "ax_mps2", "ay_mps2"}
        for key in ("W_a", "W_j", "R_r"):
            assert np.shape(s[key]) == (4, 4, 2)
        for key in ("w_a", "w_j"):
            assert np.shape(s[key]) == (4, 2)
        assert len(s["sensing_gain_w"]) == sc.n_targets
    assert sum(s["phase"] == "SCS" for s in doc["slots"]) == sc.n_sensing
    if plan.scheme == "single_uav":
        assert all(s["jack"] is None for s in doc["slots"]) and doc["start"]["jack"] is None
        assert np.all(np.asarray(doc["slots"][0]["W_j"]) == 0)


def test_benchmark_plans_are_feasible(plan):
    assert plan.violations() == []
    assert plan.min_sensing_margin_db >= 0


@pytest.mark.parametrize("edit,msg", [
    (lambda d: d.update(format="other"), "format"),
    (lambda d: d.update(version=99), "version"),
    (lambda d: d.pop("slots"), "slots: missing"),
    (lambda d: d["slots"].pop(), "slots: 19 entries"),
    (lambda d: d["slots"][3].update(n=7), r"slots\[3\].n"),
    (lambda d: d["slots"][0].update(w_a=[[1, 2, 3]]), "w_a"),
    (lambda d: d["slots"][2].pop("alice"), r"slots\[2\].alice"),
    (lambda d: d.update(start=[1, 2]), "start"),
    (lambda d: d["slots"][1].update(target="x"), "target"),
])
def test_malformed_files_are_rejected(case1, edit, msg):
    doc = json.loads(get_scheme("fhf").plan(case1).to_json())
    edit(doc)
    with pytest.raises(PlanFormatError, match=msg):
        Plan.from_dict(doc)
    with pytest.raises(PlanFormatError, match="not JSON"):
        Plan.from_json("{")
