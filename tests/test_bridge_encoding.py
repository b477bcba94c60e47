"""Geodesy, Plan -> timed mission items -> timed track, and beamformer tables from plans."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavlink_bridge.beam_table import (NO_TARGET, ROLE_INFORMATION, ROLE_JAMMING, ROLE_SENSING, BeamEntry, BeamTable,
                                       table_crc32, table_from_plan, validate_entry)
from mavlink_bridge.geodesy import Origin, deg_to_e7, enu2geodetic, enu_to_global, geodetic2enu, global_to_enu
from mavlink_bridge.items import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_WAYPOINT, MissionItem, compare_items
from mavlink_bridge.mission_encoding import (MissionFormatError, decode_mission, encode_mission, encode_track,
                                             uav_names)

CMAC = Origin(-35.363261, 149.165230, 584.0)


@pytest.fixture(scope="module")
def fhf_plan(case1):
    from planner.schemes import get_scheme

    return get_scheme("fhf").plan(case1)


@pytest.fixture(scope="module")
def sensing_plan(fhf_plan):
    """The FHF plan with a rank-2 sensing covariance in every SCS slot (so tables carry sensing beams)."""
    rng = np.random.default_rng(7)
    R = np.zeros_like(fhf_plan.R_r)
    for i in np.flatnonzero(fhf_plan.targets >= 0):
        B = rng.normal(size=(2, fhf_plan.scenario.antennas)) + 1j * rng.normal(size=(2, fhf_plan.scenario.antennas))
        R[i] = B.T @ B.conj()
    return dataclasses.replace(fhf_plan, R_r=R)


# --- geodesy ---------------------------------------------------------------------------------------
def test_origin_maps_to_zero_and_north_is_latitude():
    lat, lon, h = enu2geodetic(0.0, 0.0, 0.0, CMAC)
    assert (lat, lon, h) == pytest.approx((CMAC.lat_deg, CMAC.lon_deg, CMAC.alt_m), abs=1e-8)
    lat, lon, _ = enu2geodetic(0.0, 1000.0, 0.0, CMAC)
    assert lon == pytest.approx(CMAC.lon_deg, abs=1e-9)
    assert (lat - CMAC.lat_deg) * 110_950 == pytest.approx(1000.0, rel=2e-3)  # ~110.95 km per degree at 35 S


@settings(max_examples=200, deadline=None)
@given(lat0=st.floats(-80, 80), lon0=st.floats(-180, 180), alt0=st.floats(-100, 3000),
       e=st.floats(-2000, 2000), n=st.floats(-2000, 2000), u=st.floats(0, 500))
def test_enu_round_trip_through_degE7_is_below_1_cm(lat0, lon0, alt0, e, n, u):
    o = Origin(lat0, lon0, alt0)
    lat_e7, lon_e7, rel = enu_to_global(e, n, u, o)
    back = np.array(global_to_enu(lat_e7, lon_e7, rel, o))
    assert np.linalg.norm(back - [e, n, u]) < 0.01
    exact = np.array(geodetic2enu(*enu2geodetic(e, n, u, o), o))
    assert np.linalg.norm(exact - [e, n, u]) < 1e-6


def test_geodesy_is_vectorised():
    e = np.linspace(-100, 100, 7)
    lat, lon, rel = enu_to_global(e, -e, np.full(7, 120.0), CMAC)
    assert lat.shape == (7,) and lat.dtype == np.int64
    assert deg_to_e7(-35.3632610) == -353632610


# --- mission encoding ------------------------------------------------------------------------------
def _check_reproduces(track, xy, alt, times):
    assert track.n_slots == len(xy) - 1
    assert np.max(np.linalg.norm(track.xy_m - xy, axis=1)) < 0.01
    assert np.max(np.abs(track.enu_m[:, 2] - alt)) < 0.01
    assert np.max(np.abs(track.t_s - times)) < 1e-3


@pytest.mark.parametrize("home_at_seq0", [False, True])
@pytest.mark.parametrize("uav", ["alice", "jack"])
def test_case1_plan_encodes_and_decodes_to_1cm_and_1ms(fhf_plan, uav, home_at_seq0):
    sc = fhf_plan.scenario
    items = encode_mission(fhf_plan, uav, home_at_seq0=home_at_seq0)
    track = decode_mission(items, Origin.from_scenario(sc), home_at_seq0=home_at_seq0)
    xy, alt = (fhf_plan.alice_m, sc.h_a_m) if uav == "alice" else (fhf_plan.jack_m, sc.h_j_m)
    _check_reproduces(track, xy, alt, sc.slot_times_s)
    assert [it.seq for it in items] == list(range(len(items)))
    assert [it.current for it in items] == [1] + [0] * (len(items) - 1)
    assert all(it.autocontinue == 1 for it in items)
    wps = [it for it in items if it.command == MAV_CMD_NAV_WAYPOINT]
    assert len(wps) == sc.n_slots + 1 + (1 if home_at_seq0 else 0)
    if home_at_seq0:
        assert (items[0].frame, items[0].x, items[0].y, items[0].z) == (0, CMAC.lat_e7, CMAC.lon_e7, 584.0)
    for it in wps[1 if home_at_seq0 else 0:]:
        assert it.frame == 3 and math.isnan(it.param4) and it.param3 == 0
        assert 0.01 <= it.param2 <= sc.acceptance_radius_m
    speeds = [it.param2 for it in items if it.command == MAV_CMD_DO_CHANGE_SPEED]
    assert 0 < len(speeds) < sc.n_slots  # redundant speed changes are skipped
    assert max(speeds) <= sc.v_max_mps * 1.002


def test_hover_slots_are_exact_holds_without_speed_changes():
    xy = np.array([[0, 0], [10, 0], [10, 0], [10, 0], [20, 0]], dtype=float)
    items = encode_track(xy, 100.0, CMAC, 0.5, v_max_mps=20)
    cmds = [(it.command, it.param1) for it in items]
    # start, speed 20, wp1, hover, hover, wp4 (speed unchanged)
    assert [c for c, _ in cmds] == [16, 178, 16, 16, 16, 16]
    assert [p for c, p in cmds if c == 16] == [0.0, 0.0, 0.5, 0.5, 0.0]
    t = decode_mission(items, CMAC)
    _check_reproduces(t, xy, 100.0, np.arange(5) * 0.5)
    assert list(t.speed_mps) == pytest.approx([20, 0, 0, 20], rel=2e-3)


def test_speed_changes_appear_where_the_leg_speed_changes():
    xy = np.array([[0, 0], [5, 0], [10, 0], [20, 0], [30, 0], [31, 0]], dtype=float)
    items = encode_track(xy, 100.0, CMAC, 0.5, v_max_mps=20)
    speeds = [round(it.param2, 1) for it in items if it.command == MAV_CMD_DO_CHANGE_SPEED]
    assert speeds == [10.0, 20.0, 2.0]


@settings(max_examples=120, deadline=None)
@given(n=st.integers(1, 40), dt=st.sampled_from([0.1, 0.5, 1.0, 2.0]), lat0=st.floats(-70, 70),
       lon0=st.floats(-179, 179), alt=st.floats(5, 500), data=st.data())
def test_any_feasible_track_round_trips_to_1cm_and_1ms(n, dt, lat0, lon0, alt, data):
    v_max = 20.0
    legs = data.draw(st.lists(st.one_of(st.just(0.0), st.floats(0.05, 0.999 * v_max * dt)), min_size=n, max_size=n))
    heads = data.draw(st.lists(st.floats(-math.pi, math.pi), min_size=n, max_size=n))
    steps = np.array([[l * math.cos(h), l * math.sin(h)] for l, h in zip(legs, heads)])
    xy = np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])
    o = Origin(lat0, lon0, 100.0)
    items = encode_track(xy, alt, o, dt, v_max_mps=v_max)
    _check_reproduces(decode_mission(items, o), xy, alt, np.arange(n + 1) * dt)


def test_a_leg_faster_than_v_max_is_rejected_naming_the_slot():
    with pytest.raises(MissionFormatError, match=r"slot 2 needs (29\.99|30\.0)"):
        encode_track(np.array([[0, 0], [10, 0], [25, 0]], dtype=float), 100.0, CMAC, 0.5, v_max_mps=20)


def test_single_uav_plan_has_no_jack(fhf_plan):
    single = dataclasses.replace(fhf_plan, jack_m=None)
    assert uav_names(single) == ("alice",)
    with pytest.raises(MissionFormatError, match="single-UAV"):
        encode_mission(single, "jack")
    with pytest.raises(MissionFormatError, match="allowed"):
        encode_mission(single, "bob")


def test_decoder_accepts_frame_6_and_absolute_frames():
    xy = np.array([[0, 0], [10, 0]], dtype=float)
    items = encode_track(xy, 100.0, CMAC, 0.5)
    six = [dataclasses.replace(it, frame=6) if it.frame == 3 else it for it in items]
    amsl = [dataclasses.replace(it, frame=0, z=it.z + CMAC.alt_m) if it.frame == 3 else it for it in items]
    for variant in (six, amsl):
        _check_reproduces(decode_mission(variant, CMAC), xy, 100.0, [0, 0.5])


@pytest.mark.parametrize("bad, message", [
    (lambda its: [its[0], its[2]], "no DO_CHANGE_SPEED"),
    (lambda its: [dataclasses.replace(its[0], frame=1)] + list(its[1:]), "frame 1"),
    (lambda its: list(its) + [MissionItem(3, 3, 21)], "command 21"),
    (lambda its: [its[0], dataclasses.replace(its[1], param2=0.0), its[2]], "speed 0"),
    (lambda its: [], "no waypoints"),
])
def test_decoder_errors_name_the_item(bad, message):
    items = encode_track(np.array([[0, 0], [10, 0]], dtype=float), 100.0, CMAC, 0.5)
    with pytest.raises(MissionFormatError, match=message):
        decode_mission(bad(items), CMAC)


def test_compare_items_tolerates_degE7_rounding_and_frame_synonyms():
    a = encode_track(np.array([[0, 0], [10, 0]], dtype=float), 100.0, CMAC, 0.5)
    b = [dataclasses.replace(it, x=it.x + 1, frame=6 if it.frame == 3 else it.frame) for it in a]
    assert compare_items(a, b) == []
    c = [dataclasses.replace(it, x=it.x + 2) for it in a]
    assert "seq 0: x" in compare_items(a, c)[0]
    assert compare_items(a, a[:-1])[0].startswith("count")
    home = [dataclasses.replace(a[0], x=0)] + list(a[1:])
    assert compare_items(a, home, skip_seq0=True) == []


# --- beamformer tables -----------------------------------------------------------------------------
def test_alice_table_has_information_and_sensing_beams_jack_jamming(sensing_plan):
    p = sensing_plan
    alice, jack = table_from_plan(p, "alice"), table_from_plan(p, "jack")
    n_scs = int(np.sum(p.targets >= 0))
    assert len(alice.entries) == p.n_slots + 2 * n_scs
    assert len(jack.entries) == p.n_slots
    assert [e.seq for e in alice.entries] == list(range(len(alice.entries)))
    assert {e.role for e in jack.entries} == {ROLE_JAMMING}
    for i in range(p.n_slots):
        slot = i + 1
        np.testing.assert_allclose(alice.beams(slot, ROLE_INFORMATION)[0], p.w_a[i], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(jack.beams(slot, ROLE_JAMMING)[0], p.w_j[i], rtol=1e-6, atol=1e-6)
        scale = max(1.0, np.abs(p.R_r[i]).max())
        np.testing.assert_allclose(alice.covariance(slot, ROLE_SENSING) if p.targets[i] >= 0 else 0 * p.R_r[i],
                                   p.R_r[i], atol=1e-5 * scale)
        assert alice.target(slot) == p.targets[i]
    assert alice.entries[0].target in (NO_TARGET, int(p.targets[0]))
    assert alice.n_slots == p.n_slots and alice.slot_s == p.scenario.dt_s


def test_table_crc_is_over_float32_records_in_seq_order(sensing_plan):
    t = table_from_plan(sensing_plan, "alice")
    assert t.crc32 == table_crc32(t.entries)
    swapped = (t.entries[1].with_seq(0), t.entries[0].with_seq(1)) + t.entries[2:]
    assert table_crc32(swapped) != t.crc32
    e = t.entries[0]
    assert len(e.packed()) == 136
    nudged = BeamEntry(e.seq, e.slot, e.role, e.beam, e.target, e.n_antennas, (e.re[0] * (1 + 1e-6),) + e.re[1:], e.im)
    assert table_crc32((nudged,) + t.entries[1:]) != t.crc32


def test_entry_validation():
    ok = BeamEntry.from_weights(0, 1, ROLE_INFORMATION, 0, NO_TARGET, [1 + 1j, 2])
    assert validate_entry(ok) == 0 and ok.n_antennas == 2 and len(ok.re) == 16
    assert validate_entry(dataclasses.replace(ok, role=7)) == 6
    assert validate_entry(dataclasses.replace(ok, n_antennas=0)) == 5
    assert validate_entry(dataclasses.replace(ok, re=(math.nan,) + ok.re[1:])) == 5
    assert validate_entry(dataclasses.replace(ok, n_antennas=1)) == 5  # a weight beyond n_antennas
    with pytest.raises(ValueError, match="1..16"):
        BeamEntry.from_weights(0, 1, 0, 0, 0, np.ones(17))
    assert BeamTable(()).beams(1, 0).shape == (0, 1)
