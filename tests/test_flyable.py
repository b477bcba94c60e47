"""Flyable plans (issue "Flyable plans"): limits hold in every plan, checked from the plan file alone.

The checks here do not use planner.reference or planner.dynamics: they rebuild the cubic
Hermite segments from the positions and velocities the JSON file stores, so a bug in the
planner's own formulas cannot hide a breach.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, assume, given, settings
from hypothesis import strategies as st

from planner.errors import ScenarioError
from planner.plan import Plan
from planner.reference import Reference, spline_velocities
from planner.scenario import load_scenario, scenario_from_dict
from planner.schemes import SCHEMES

REL = 1e-6
ALL_SCHEMES = ("proposed", "fhf_bf", "fhf", "single_uav")


def _states(doc, uav):
    rows = [doc["start"][uav]] + [s[uav] for s in doc["slots"]]
    p = np.array([[r["x_m"], r["y_m"]] for r in rows])
    v = np.array([[r["vx_mps"], r["vy_mps"]] for r in rows])
    a = np.array([[r["ax_mps2"], r["ay_mps2"]] for r in rows])
    return p, v, a


def check_file_limits(text: str) -> dict:
    """Speed, acceleration, jerk, separation and boundary velocities from a plan file's JSON text."""
    doc = json.loads(text)
    sc = doc["scenario"]
    uav, dt = sc["uav"], sc["timing"]["dt_s"]
    vmax, amax, jmax = uav["v_max_mps"], uav.get("a_max_mps2"), uav.get("j_max_mps3")
    assert doc["version"] == 2 and doc["reference"]["kind"] == "cubic"
    who = ["alice"] + (["jack"] if doc["start"]["jack"] is not None else [])
    peaks = {}
    for u in who:
        p, v, a = _states(doc, u)
        p0, p1, v0, v1 = p[:-1], p[1:], v[:-1], v[1:]
        c2 = (3 * (p1 - p0) / dt - 2 * v0 - v1) / dt
        c3 = (2 * (p0 - p1) / dt + v0 + v1) / dt**2
        s = np.linspace(0, dt, 41)[:, None, None]
        vel = v0 + 2 * c2 * s + 3 * c3 * s**2  # (41, N, 2)
        acc = 2 * c2 + 6 * c3 * s
        speed = float(np.max(np.linalg.norm(vel, axis=-1)))
        accel = float(np.max(np.linalg.norm(acc, axis=-1)))
        jerk = float(np.max(np.linalg.norm(6 * c3, axis=-1)))
        # the stored accelerations are those of the segments, and continuous at the slot points (C2)
        np.testing.assert_allclose(acc[0], a[:-1], atol=1e-6 * max(amax or 1, 1))
        np.testing.assert_allclose(acc[-1], a[1:], atol=1e-6 * max(amax or 1, 1))
        assert speed <= vmax * (1 + REL), (u, speed, vmax)
        if amax is not None:
            assert accel <= amax * (1 + REL), (u, accel, amax)
        if jmax is not None:
            assert jerk <= jmax * (1 + REL), (u, jerk, jmax)
        for end, row in (("start", 0), ("end", -1)):
            want = np.array(uav.get(f"{u}_{end}_velocity_mps", [0.0, 0.0]), float)
            assert np.linalg.norm(v[row] - want) <= REL * vmax, (u, end, v[row], want)
            # no acceleration step where the reference meets the constant-velocity states outside [0, T]
            assert np.linalg.norm(a[row]) <= 1e-4 * max(amax or 0.0, 1.0), (u, end, a[row])
        peaks[u] = (speed, accel, jerk)
    if len(who) == 2:
        pa, _, _ = _states(doc, "alice")
        pj, _, _ = _states(doc, "jack")
        sep = np.sqrt(np.sum((pa[1:] - pj[1:]) ** 2, axis=1) + (uav["h_a_m"] - uav["h_j_m"]) ** 2)
        assert float(np.min(sep)) >= uav["d_min_m"] * (1 - REL), float(np.min(sep))
    return peaks


# --- unit checks of the reference (hand-checked numbers) -------------------------------------
def test_spline_rest_to_rest_two_slots_hand_checked():
    # 0 -> 10 m in two 1 s slots from rest to rest: v[1] = 3 (p2 - p0) / (4 h) = 7.5 m/s,
    # a(0) = (6 * 5 - 4 * 0 - 2 * 7.5) / 1 = 15 m/s^2, jerk on slot 1 = 12 * (0 - 5) + 6 * 7.5 = -15 m/s^3
    ref = Reference.build("cubic", [[0, 0], [5, 0], [10, 0]], 1.0, 50.0)
    assert ref.vel_mps[1].tolist() == [7.5, 0.0]
    assert ref.acc_mps2[:, 0].tolist() == [15.0, 0.0, -15.0]
    assert ref.jerk_mps3[:, 0].tolist() == [-15.0, -15.0]
    p, v, a = ref.sample([0.0, 0.5, 1.0, 2.0, 3.0])
    assert p[:, 0].tolist() == pytest.approx([0.0, 1.5625, 5.0, 10.0, 10.0])  # 7.5 s^2 - 2.5 s^3 = 1.875 - 0.3125
    assert p[:, 2].tolist() == [50.0] * 5 and v[-1].tolist() == [0.0, 0.0, 0.0]


def test_spline_velocities_are_c2_for_random_points():
    rng = np.random.default_rng(3)
    p = rng.uniform(-50, 50, (12, 2))
    ref = Reference.build("cubic", p, 0.5, 10.0, v_start=(1.0, -2.0), v_end=(0.5, 0.0))
    t = ref.t_s[1:-1]
    left = ref.sample(t - 1e-7)[2]
    right = ref.sample(t + 1e-7)[2]
    np.testing.assert_allclose(left, right, rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(ref.sample(ref.t_s)[0][:, :2], p, atol=1e-9)
    assert np.allclose(spline_velocities(p, 0.5, [1.0, -2.0], [0.5, 0.0])[[0, -1]], [[1.0, -2.0], [0.5, 0.0]])


def test_linear_reference_is_the_paper_path():
    ref = Reference.build("linear", [[0, 0], [10, 0], [10, 10]], 0.5, 100.0)
    p, v, a = ref.sample([0.25, 0.75, 5.0])
    assert p[:, :2].tolist() == [[5.0, 0.0], [10.0, 5.0], [10.0, 10.0]]
    assert v[:2, :2].tolist() == [[20.0, 0.0], [0.0, 20.0]] and not a.any()


# --- scenario keys ---------------------------------------------------------------------------
def test_absent_keys_keep_the_paper_scenario():
    sc = load_scenario("missions/case1.yaml")
    assert sc.a_max_mps2 is None and sc.j_max_mps3 is None and not sc.has_dynamics_limits
    assert "a_max_mps2" not in sc.raw["uav"] and "alice_start_velocity_mps" not in sc.raw["uav"]


@pytest.mark.parametrize("over, needle", [
    ({"uav.a_max_mps2": 2.0}, "T >= 15 s (30 slots)"),
    ({"uav.a_max_mps2": 5.0, "uav.j_max_mps3": 0.5}, "the jerk limit binds"),
    ({"uav.a_max_mps2": -1}, "uav.a_max_mps2: got -1"),
    ({"uav.j_max_mps3": "fast"}, "uav.j_max_mps3: got 'fast'"),
    ({"uav.alice_start_velocity_mps": [1, 0]}, "unless uav.a_max_mps2 or uav.j_max_mps3 is set"),
    ({"uav.a_max_mps2": 5.0, "uav.jack_end_velocity_mps": [30, 0]}, "at most uav.v_max_mps = 20 m/s"),
])
def test_limit_keys_are_validated_in_one_line(over, needle):
    sc = load_scenario("missions/case1.yaml")
    with pytest.raises(ScenarioError) as e:
        sc.with_overrides(over)
    assert needle in str(e.value) and "\n" not in str(e.value)


# --- every scheme honours the limits (property test, plan file only) ---------------------------
def _random_scenario(data):
    d = load_scenario("missions/case1.yaml").to_dict()
    n = data.draw(st.integers(6, 10), label="N")
    d["timing"] = {"t_s": n * 0.5, "dt_s": 0.5}
    reach = 20.0 * n * 0.5
    ends = {}
    for who in ("alice", "jack"):
        ang = data.draw(st.floats(-np.pi, np.pi), label=f"{who} heading")
        dist = data.draw(st.floats(0.0, 0.45 * reach), label=f"{who} distance")
        ends[who] = [round(dist * np.cos(ang), 2), round(dist * np.sin(ang), 2)]
    h_j = data.draw(st.sampled_from([100.0, 110.0]), label="H_j")
    jack_start = [0.0, 0.0]
    if h_j > 100.0:  # |H_a - H_j| < d_min: (3) binds; Jack starts 30 m south and ends 30 m south of Alice
        jack_start, ends["jack"] = [0.0, -30.0], [ends["alice"][0], ends["alice"][1] - 30.0]
    d["uav"].update({"alice_end_m": ends["alice"], "jack_end_m": ends["jack"], "jack_start_m": jack_start,
                     "h_j_m": h_j,
                     "a_max_mps2": data.draw(st.floats(3.0, 12.0), label="a_max")})
    if data.draw(st.booleans(), label="jerk limited"):
        d["uav"]["j_max_mps3"] = data.draw(st.floats(6.0, 30.0), label="j_max")
    if data.draw(st.booleans(), label="moving start"):
        d["uav"]["alice_start_velocity_mps"] = [data.draw(st.floats(-3, 3)), data.draw(st.floats(-3, 3))]
        d["uav"]["jack_end_velocity_mps"] = [data.draw(st.floats(-3, 3)), data.draw(st.floats(-3, 3))]
    d["ground"]["bob_m"] = [data.draw(st.floats(-60, 60)), data.draw(st.floats(-60, 60))]
    d["ground"]["eve_m"] = [data.draw(st.floats(-60, 60)), data.draw(st.floats(-60, 60))]
    d["ground"]["targets_m"] = d["ground"]["targets_m"][:1]
    d["sensing"]["delta_ns"] = 1
    d["radio"]["antennas"] = 2
    d["solver"].update({"bcd_max_iter": 2, "sca_max_iter": 4})
    try:
        return scenario_from_dict(d)
    except ScenarioError:
        return None


@settings(max_examples=5, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck),
          phases=(Phase.explicit, Phase.generate))  # each example plans four schemes: no shrinking
@given(st.data())
def test_every_scheme_keeps_the_limits_from_the_plan_file(data):
    sc = _random_scenario(data)
    assume(sc is not None)  # the scenario check refused it (unreachable end under the limits): draw another
    for name in ALL_SCHEMES:
        plan = SCHEMES[name]().plan(sc)
        text = plan.to_json()
        check_file_limits(text)
        assert json.loads(Plan.from_json(text).to_json()) == json.loads(text)  # (-0.0 == 0.0)
        assert plan.violations() == []


@pytest.fixture(scope="module")
def flyable_case1_fhf():
    sc = load_scenario("missions/case1-flyable.yaml")
    return {n: SCHEMES[n]().plan(sc) for n in ("fhf", "single_uav", "fhf_bf")}


def test_flyable_fhf_accelerates_cruises_brakes_and_reports_how(flyable_case1_fhf):
    plan = flyable_case1_fhf["fhf"]
    peaks = check_file_limits(plan.to_json())
    assert peaks["alice"][1] == pytest.approx(5.0, rel=1e-3)  # the acceleration limit is used, not exceeded
    info = plan.solver
    assert "cannot reach Bob" in info["fhf_note"] and info["fhf_alice"]["hover_slots"] is None
    s = plan.summary()
    assert s["max_accel_mps2"] <= 5.0 * (1 + REL) and s["max_jerk_mps3"] <= 10.0 * (1 + REL)


def test_flyable_fhf_hovers_when_the_node_is_reachable():
    sc = load_scenario("missions/case1-flyable.yaml").with_overrides({"ground.bob_m": [50.0, 10.0], "timing.t_s": 16})
    plan = SCHEMES["single_uav"]().plan(sc)
    a, b = plan.solver["fhf_alice"]["hover_slots"]
    assert b - a >= 6  # accelerate, cruise, brake, then several slots on top of Bob, then leave in time
    assert np.all(np.linalg.norm(plan.alice_m[a:b + 1] - [50.0, 10.0], axis=1) <= 1.0)
    assert "hovers over Bob" in plan.solver["fhf_note"]
    check_file_limits(plan.to_json())


def test_version_1_files_still_load():
    sc = load_scenario("missions/case1.yaml")
    plan = SCHEMES["fhf"]().plan(sc)
    doc = json.loads(plan.to_json())
    doc["version"] = 1
    doc.pop("reference")
    for row in [doc["start"]["alice"], doc["start"]["jack"]] + [s[u] for s in doc["slots"] for u in ("alice", "jack")]:
        for k in ("vx_mps", "vy_mps", "ax_mps2", "ay_mps2"):
            row.pop(k)
    assert Plan.from_dict(doc).asr_bps_hz == plan.asr_bps_hz


def test_version_2_velocities_must_match_the_positions(flyable_case1_fhf):
    doc = json.loads(flyable_case1_fhf["fhf"].to_json())
    doc["slots"][4]["jack"]["vy_mps"] += 0.5
    from planner.errors import PlanFormatError

    with pytest.raises(PlanFormatError, match=r"slots\[4\]\.jack\.vx_mps: .* is not the velocity"):
        Plan.from_dict(doc)
