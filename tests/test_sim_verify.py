"""sim.verify: a lockstep flight of a plan passes every check; each kind of deviation fails its check."""

import dataclasses
import json

import numpy as np
import pytest

from sim.lockstep import fly_lockstep
from sim.verify import FlownBeams, FlownTrack, verify


@pytest.fixture(scope="module")
def plan(case1):
    from planner.schemes import get_scheme

    return get_scheme("fhf").plan(case1)


@pytest.fixture(scope="module")
def flight(plan):
    return fly_lockstep(plan)


def run_verify(plan, flight, **kw):
    beams = kw.pop("beams", FlownBeams.from_tables(plan, flight.tables["alice"], flight.tables["jack"]))
    tracks = kw.pop("tracks", flight.tracks)
    return verify(plan, tracks["alice"], tracks["jack"], kw.pop("t0", flight.t0_s), beams,
                  mission_complete=flight.complete, **kw)


def test_ideal_flight_passes_every_check_and_flown_asr_equals_planned(plan, flight):
    rep = run_verify(plan, flight)
    assert rep.passed, rep.table()
    assert rep.asr_rel_error < 1e-4
    assert rep.check("slot_timing_error_alice").value <= 0.005
    assert rep.check("min_separation_3d").value >= plan.scenario.d_min_m - 0.05
    json.dumps(rep.to_dict(), allow_nan=False)
    with pytest.raises(dataclasses.FrozenInstanceError):
        rep.checks = ()


def test_late_start_fails_the_timing_and_position_checks(plan, flight):
    rep = run_verify(plan, flight, t0=flight.t0_s - 0.2)
    assert not rep.check("slot_timing_error_alice").passed
    assert not rep.check("start_point_alice").passed or not rep.check("slot_position_error_alice").passed


def test_beams_that_differ_from_the_plan_fail_the_beam_and_rate_checks(plan, flight):
    good = FlownBeams.from_tables(plan, flight.tables["alice"], flight.tables["jack"])
    bad = FlownBeams(good.w_a * 0.5, good.w_j, good.R_r, good.targets)
    rep = run_verify(plan, flight, beams=bad)
    assert not rep.check("beams_match_plan").passed
    assert not rep.check("asr_flown_vs_planned").passed


def test_a_track_that_speeds_fails_the_speed_check(plan, flight):
    a = flight.tracks["alice"]
    fast = FlownTrack(a.t_s, a.enu_m, a.vel_mps * 1.5)
    rep = run_verify(plan, flight, tracks={"alice": fast, "jack": flight.tracks["jack"]})
    assert not rep.check("max_speed_alice_telemetry").passed


def test_missing_telemetry_fails_the_coverage_check(plan, flight):
    a = flight.tracks["alice"]
    keep = (a.t_s < flight.t0_s + 3) | (a.t_s > flight.t0_s + 6)
    holes = FlownTrack(a.t_s[keep], a.enu_m[keep], a.vel_mps[keep])
    rep = run_verify(plan, flight, tracks={"alice": holes, "jack": flight.tracks["jack"]})
    assert not rep.check("telemetry_gap_alice").passed


def test_acceleration_limit_costs_timing_and_the_report_says_so(plan):
    f = fly_lockstep(plan, accel_max_mps2=5.0)
    rep = run_verify(plan, f)
    assert not rep.passed
    assert not rep.check("slot_timing_error_alice").passed
    assert rep.check("max_speed_alice_telemetry").passed  # slower, never faster


def test_duplicate_and_unordered_telemetry_is_tolerated():
    tr = FlownTrack([1.0, 0.0, 1.0, 2.0], np.arange(12.0).reshape(4, 3), np.zeros((4, 3)))
    assert list(tr.t_s) == [0.0, 1.0, 2.0]


def test_ardupilot_tolerances_report_the_per_slot_rate_and_judge_the_position(plan, flight):
    """A track 0.8 m off (east) everywhere: inside ArduPilot's 1.0 m, outside our emulator's 0.5 m; the per-slot
    secrecy rate is the same figure either way, reported (informational) under ARDUPILOT_TOLERANCES."""
    from sim.verify_types import ARDUPILOT_TOLERANCES, Tolerances

    tracks = {u: FlownTrack(t.t_s, t.enu_m + np.array([0.8, 0.0, 0.0]), t.vel_mps) for u, t in flight.tracks.items()}
    ap = run_verify(plan, flight, tracks=tracks, tol=ARDUPILOT_TOLERANCES)
    rate = ap.check("secrecy_rate_per_slot")
    assert not rate.required and rate.passed and rate.value > 0, rate
    assert ap.check("slot_position_error_alice").passed and 0.79 < ap.check("slot_position_error_alice").value < 0.81
    emu = run_verify(plan, flight, tracks=tracks, tol=Tolerances(position_m=0.5))
    assert emu.check("secrecy_rate_per_slot").required and emu.check("secrecy_rate_per_slot").value == rate.value
    assert not emu.check("slot_position_error_alice").passed
