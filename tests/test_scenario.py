"""Mission files: the shipped cases load in SI units; every validation rule names key, value, allowed."""

import math

import numpy as np
import pytest
import yaml

from planner.errors import ScenarioError
from planner.scenario import load_scenario, scenario_from_dict
from planner.scenario_schema import render_markdown

from .conftest import MISSIONS, ROOT


def base():
    return yaml.safe_load((MISSIONS / "case1.yaml").read_text())


def test_case1_in_si_units(case1):
    sc = case1
    assert sc.n_slots == 20 and sc.n_targets == 4 and sc.n_sensing == 8
    assert sc.p_a_max_w == pytest.approx(1.0)
    assert sc.p_j_max_w == pytest.approx(10 ** -0.5)
    assert sc.noise_bob_w == pytest.approx(1e-11) and sc.noise_eve_w == pytest.approx(1e-11)
    assert sc.beta == pytest.approx(1e-3)
    assert sc.phi_jb == pytest.approx(0.01) and sc.phi_rb == pytest.approx(0.01)
    assert sc.phi_je == 1.0 and sc.phi_re == 1.0
    assert sc.gamma_w == pytest.approx(1e-5)
    assert sc.d_max_m == pytest.approx(10.0)
    np.testing.assert_array_equal(sc.eve_m, [60, 60])


def test_case2_geometry(case2):
    assert case2.n_targets == 6 and case2.n_sensing == 12  # reading 6: K * delta_ns, not Table I's 8
    np.testing.assert_array_equal(case2.eve_m, [40, -60])


@pytest.mark.parametrize("name", ["case1", "case2"])
def test_targets_are_the_recorded_seeded_draw(name):
    sc = load_scenario(MISSIONS / f"{name}.yaml")
    draw = np.random.default_rng(sc.target_seed).uniform([0, -50], [100, 50], size=(sc.n_targets, 2))
    np.testing.assert_allclose(sc.targets_m, np.round(draw, 2))


def test_round_trip_through_dict_and_overrides(case1):
    again = scenario_from_dict(case1.to_dict())
    assert again.to_dict() == case1.to_dict()
    assert again.p_j_max_w == case1.p_j_max_w
    lower = case1.with_overrides({"radio.p_a_max_w": 0.1})
    assert lower.p_a_max_w == 0.1 and "p_a_max_dbm" not in lower.raw["radio"]


def test_defaults_filled_in():
    d = base()
    del d["radio"]["antennas"], d["solver"]
    sc = scenario_from_dict(d)
    assert sc.antennas == 4 and sc.raw["radio"]["antennas"] == 4
    assert sc.initial_trajectories == ("straight", "fhf")


def bad(path, value, delete=False):
    d = base()
    *secs, key = path.split(".")
    node = d
    for s in secs:
        node = node.setdefault(s, {})
    if delete:
        del node[key]
    else:
        node[key] = value
    return d


CASES = [
    # (path, value, expected key in message, substring of "allowed")
    ("radio.p_a_max_dbm", "thirty", "radio.p_a_max_dbm", "finite number"),  # wrong type
    ("radio.antennas", 4.5, "radio.antennas", "integer"),
    ("radio.antennas", True, "radio.antennas", "integer"),
    ("radio.antennas", 0, "radio.antennas", "[1, 16]"),
    ("radio.p_a_max_dbm", -40, "radio.p_a_max_dbm", "[-30, 60]"),
    ("radio.p_a_max_dbm", float("nan"), "radio.p_a_max_dbm", "finite"),
    ("radio.p_a_max_dbm", float("inf"), "radio.p_a_max_dbm", "finite"),
    ("radio.phi_jb_db", 3.0, "radio.phi_jb_db", "[-200, 0]"),
    ("uav.h_a_m", -1, "uav.h_a_m", "(0, 10000]"),
    ("uav.v_max_mps", 0, "uav.v_max_mps", "(0, 200]"),
    ("sensing.tau", 1.5, "sensing.tau", "[0, 1]"),
    ("sensing.constraint", "some", "sensing.constraint", "assigned, all"),
    ("ground.bob_m", [1, 2, 3], "ground.bob_m", "[x, y]"),
    ("ground.eve_m", "here", "ground.eve_m", "[x, y]"),
    ("ground.targets_m", [[1, 2], [3]], "ground.targets_m[1]", "[x, y]"),
    ("ground.bob_m", [1e6, 0], "ground.bob_m", "100 km"),
    ("timing.dt_s", 0.3, "timing.t_s", "whole multiple"),
    ("sensing.delta_ns", 6, "sensing.delta_ns", "K * delta_ns <= N"),  # N_s = 24 > N = 20
    ("uav.alice_end_m", [300, 0], "uav.alice_end_m", "within N * v_max * dt = 200 m"),  # unreachable
    ("uav.jack_end_m", [0, 250], "uav.jack_end_m", "within"),
    ("uav.d_min_m", 25, "uav.d_min_m", "end points"),
    ("sensing.gamma_dbm", 0, "sensing.gamma_dbm", "largest"),  # beyond any reachable gain
    ("mavlink.jack_sysid", 1, "mavlink.jack_sysid", "different"),
    ("mavlink.home_at_seq0", "yes", "mavlink.home_at_seq0", "true or false"),
    ("solver.initial_trajectories", ["spiral"], "solver.initial_trajectories", "straight, fhf"),
    ("origin.lat_deg", 91, "origin.lat_deg", "[-90, 90]"),
    ("radio.colour", "red", "radio.colour", "one of the keys"),  # unknown nested key
    ("extras", {"a": 1}, "extras", "top-level keys"),  # unknown section
    ("radio", 5, "radio", "mapping"),
]


@pytest.mark.parametrize("path,value,key,allowed", CASES, ids=[f"{c[0]}={c[1]!r}" for c in CASES])
def test_validation_rules(path, value, key, allowed):
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(bad(path, value))
    msg = str(ei.value)
    assert ei.value.path == key, msg
    assert msg.startswith(key + ":"), msg
    assert "got" in msg and allowed in msg, msg
    assert "\n" not in msg


def test_negative_power_in_watts():
    d = base()
    del d["radio"]["p_a_max_dbm"]
    d["radio"]["p_a_max_w"] = -1.0
    with pytest.raises(ScenarioError, match=r"radio.p_a_max_w: got -1.0; allowed: a finite number in \(0, 1000\] W"):
        scenario_from_dict(d)


def test_two_spellings_of_one_field():
    d = base()
    d["radio"]["p_a_max_w"] = 1.0
    with pytest.raises(ScenarioError, match="only one of p_a_max_dbm, p_a_max_w"):
        scenario_from_dict(d)


def test_missing_required_key():
    with pytest.raises(ScenarioError, match=r"^ground.bob_m: got '<missing>'"):
        scenario_from_dict(bad("ground.bob_m", None, delete=True))


def test_gamma_error_names_the_bound():
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(bad("sensing.gamma_dbm", 0))
    # every case-1 target can be overflown in time, so the bound is both UAVs straight above
    # it with full power on it: P_a M / H_a^2 + P_j M / H_j^2 = 4.04e-4 W = -3.93 dBm
    bound = 1.0 * 4 / 120**2 + 10 ** -0.5 * 4 / 100**2
    assert f"{10 * math.log10(bound) + 30:.2f} dBm" == "-3.93 dBm"
    assert "at most -3.93 dBm" in str(ei.value)


def test_file_errors(tmp_path):
    with pytest.raises(ScenarioError, match="<file>"):
        load_scenario(tmp_path / "nope.yaml")
    p = tmp_path / "broken.yaml"
    p.write_text("name: x\nradio: [1, 2\n")
    with pytest.raises(ScenarioError, match="syntax error at line"):
        load_scenario(p)
    p.write_text("- 1\n- 2\n")
    with pytest.raises(ScenarioError, match="mapping"):
        load_scenario(p)
    p.write_text(yaml.safe_dump(bad("radio.antennas", 99)))
    with pytest.raises(ScenarioError) as ei:
        load_scenario(p)
    assert str(ei.value).startswith(str(p) + ": radio.antennas: got 99")


def test_docs_scenario_md_is_generated_from_the_schema():
    assert (ROOT / "docs" / "scenario.md").read_text() == render_markdown() + "\n", \
        "regenerate: python -m planner.scenario_schema > docs/scenario.md"
