"""QGC WPL 110 and QGroundControl .plan: export, import, round trips, bad files, `a2g-isac export`."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavlink_bridge.files import (MissionFileError, export_plan_files, fence_from_qgc_plan, from_qgc_plan, from_wpl,
                                 to_qgc_plan, to_wpl)
from mavlink_bridge.items import MissionItem
from mavlink_bridge.mission_encoding import encode_mission

HOME = dict(home_lat_deg=-35.363261, home_lon_deg=149.16523, home_alt_m=584.0)


@pytest.fixture(scope="module")
def plan(case1):
    from planner.schemes import get_scheme

    return get_scheme("fhf").plan(case1)


@pytest.mark.parametrize("home_at_seq0", [False, True])
@pytest.mark.parametrize("uav", ["alice", "jack"])
def test_wpl_round_trip_is_exact(plan, uav, home_at_seq0):
    items = encode_mission(plan, uav, home_at_seq0=home_at_seq0)
    text = to_wpl(items)
    lines = text.splitlines()
    assert lines[0] == "QGC WPL 110" and len(lines) == len(items) + 1
    assert all(len(l.split("\t")) == 12 for l in lines[1:])
    assert from_wpl(text) == items


@pytest.mark.parametrize("home_at_seq0", [False, True])
def test_qgc_plan_round_trip_is_exact(plan, home_at_seq0):
    items = encode_mission(plan, "alice", home_at_seq0=home_at_seq0)
    doc = to_qgc_plan(items, home_at_seq0=home_at_seq0, **HOME)
    text = json.dumps(doc)
    assert "NaN" not in text  # NaN is written as null
    m = doc["mission"]
    assert doc["fileType"] == "Plan" and m["version"] == 2 and m["firmwareType"] == (3 if home_at_seq0 else 12)
    assert m["plannedHomePosition"] == [HOME["home_lat_deg"], HOME["home_lon_deg"], HOME["home_alt_m"]]
    assert len(m["items"]) == len(items) - (1 if home_at_seq0 else 0)  # home is never an item in .plan
    assert [i["doJumpId"] for i in m["items"]] == list(range(1, len(m["items"]) + 1))
    first = m["items"][0]
    assert first["type"] == "SimpleItem" and first["params"][3] is None and first["AltitudeMode"] == 1
    back = from_qgc_plan(text, home_at_seq0=home_at_seq0)
    assert back == items


_item = st.builds(
    MissionItem, seq=st.just(0), frame=st.sampled_from([0, 2, 3, 6]), command=st.sampled_from([16, 19, 21, 22, 178]),
    current=st.integers(0, 1), autocontinue=st.integers(0, 1),
    param1=st.floats(width=32, allow_infinity=False), param2=st.floats(width=32, allow_infinity=False),
    param3=st.floats(width=32, allow_infinity=False), param4=st.floats(width=32, allow_infinity=False),
    x=st.integers(-900_000_000, 900_000_000), y=st.integers(-1_800_000_000, 1_800_000_000),
    z=st.floats(-1e4, 1e5, width=32))


@settings(max_examples=150, deadline=None)
@given(st.lists(_item, min_size=1, max_size=12))
def test_any_items_survive_wpl(items):
    items = tuple(MissionItem(**{**it.__dict__, "seq": i}) for i, it in enumerate(items))
    assert from_wpl(to_wpl(items)) == items


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=400))
def test_wpl_parser_fails_only_with_a_clear_error(text):
    try:
        from_wpl("QGC WPL 110\n" + text)
    except MissionFileError as e:
        assert str(e).startswith("WPL: line")


@pytest.mark.parametrize("text, message", [
    ("", "line 1"),
    ("QGC WPL 100\n", "expected 'QGC WPL 110'"),
    ("QGC WPL 110\n0\t1\t3\t16\n", "line 2: 4 fields"),
    ("QGC WPL 110\n1\t1\t3\t16\t0\t0\t0\t0\t1\t1\t1\t1\n", "seq 1; expected 0"),
    ("QGC WPL 110\n0\t1\t3\t16\t0\t0\t0\t0\t95\t1\t1\t1\n", "out of range"),
    ("QGC WPL 110\n0\t1\t3\tx\t0\t0\t0\t0\t1\t1\t1\t1\n", "line 2"),
])
def test_bad_wpl_files_are_named(text, message):
    with pytest.raises(MissionFileError, match=message):
        from_wpl(text)


def test_wpl_comments_and_mission_planner_home_quirk():
    text = ("QGC WPL 110\n# written by hand\n0\t1\t0\t0\t0\t0\t0\t0\t-35.36\t149.16\t584\t1\n\n"
            "1\t0\t3\t16\t0\t0\t0\tnan\t-35.361\t149.161\t120\t1\n")
    items = from_wpl(text)
    assert [it.command for it in items] == [16, 16] and math.isnan(items[1].param4)
    assert items[1].x == -353610000


@pytest.mark.parametrize("doc, message", [
    ("{", "not JSON"),
    ({"fileType": "Other"}, "fileType"),
    ({"fileType": "Plan", "mission": {"version": 1}}, "mission.version"),
    ({"fileType": "Plan", "mission": {"version": 2, "items": [{"type": "ComplexItem"}]}}, "only SimpleItem"),
    ({"fileType": "Plan", "mission": {"version": 2, "items": [{"type": "SimpleItem", "params": [1]}]}}, "items\\[0\\]"),
])
def test_bad_plan_files_are_named(doc, message):
    with pytest.raises(MissionFileError, match=message):
        from_qgc_plan(doc)


def test_cli_export_writes_one_file_per_uav(plan, tmp_path, capsys):
    from sim.cli import main

    path = tmp_path / "plan.json"
    path.write_text(plan.to_json())
    assert main(["export", str(path), "--format", "wpl", "-o", str(tmp_path / "w")]) == 0
    assert main(["export", str(path), "--format", "qgc-plan", "-o", str(tmp_path / "q"), "--home-at-seq0"]) == 0
    out = capsys.readouterr().out.split()
    assert [p.rsplit("/", 1)[1] for p in out] == ["case1-fhf-alice.waypoints", "case1-fhf-jack.waypoints",
                                                  "case1-fhf-alice.plan", "case1-fhf-jack.plan"]
    wpl = from_wpl((tmp_path / "w" / "case1-fhf-jack.waypoints").read_text())
    assert wpl == encode_mission(plan, "jack", home_at_seq0=False)
    qgc = from_qgc_plan((tmp_path / "q" / "case1-fhf-alice.plan").read_text(), home_at_seq0=True)
    assert qgc == encode_mission(plan, "alice", home_at_seq0=True)
    assert main(["export", str(tmp_path / "missing.json"), "--format", "wpl", "-o", str(tmp_path)]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert export_plan_files(plan, tmp_path / "x", "wpl", home_at_seq0=True)[0].exists()
    with pytest.raises(MissionFileError, match="allowed"):
        export_plan_files(plan, tmp_path, "kml")


# --- geoFence in the .plan file ------------------------------------------------------------------
FENCE = {"polygon_m": [[-300, -300], [400, -300], [400, 300], [-300, 300]],
         "circle": {"center_m": [50, 0], "radius_m": 450}, "max_alt_m": 150}


@pytest.fixture(scope="module")
def fenced_plan(case1):
    from planner.schemes import get_scheme

    return get_scheme("fhf").plan(case1.with_overrides({"mavlink.geofence": FENCE}))


def test_no_fence_keeps_the_empty_geofence_section(plan):
    doc = to_qgc_plan(encode_mission(plan, "alice"), **HOME)
    assert doc["geoFence"] == {"circles": [], "polygons": [], "version": 2}
    assert fence_from_qgc_plan(doc) is None
    assert list(doc) == ["fileType", "version", "groundStation", "geoFence", "rallyPoints", "mission"]


def test_fence_in_qgc_format_and_back(fenced_plan, tmp_path):
    from mavlink_bridge.geodesy import Origin, enu2geodetic

    sc = fenced_plan.scenario
    origin = Origin.from_scenario(sc)
    paths = export_plan_files(fenced_plan, tmp_path, "qgc-plan")
    doc = json.loads(paths[0].read_text())
    gf = doc["geoFence"]
    # QGroundControl's keys (GeoFenceController::save, QGCFencePolygon/QGCFenceCircle::saveToJson)
    assert set(gf) == {"circles", "polygons", "version"} and gf["version"] == 2
    (poly,), (circ,) = gf["polygons"], gf["circles"]
    assert set(poly) == {"inclusion", "polygon", "version"} and poly["inclusion"] is True and poly["version"] == 1
    assert set(circ) == {"circle", "inclusion", "version"} and circ["inclusion"] is True and circ["version"] == 1
    assert set(circ["circle"]) == {"center", "radius"} and circ["circle"]["radius"] == 450
    # vertices: ENU around the scenario origin -> [lat, lon], in the polygon's (counter-clockwise) order
    lat, lon, _ = enu2geodetic(np.array([-300.0, 400, 400, -300]), np.array([-300.0, -300, 300, 300]), np.zeros(4), origin)
    np.testing.assert_allclose(poly["polygon"], np.stack([lat, lon], axis=1), atol=1e-7, rtol=0)
    assert poly["polygon"][0][0] < sc.origin_lat_deg and poly["polygon"][2][1] > sc.origin_lon_deg  # SW first, NE third
    assert doc["mission"]["plannedHomePosition"][:2] == [sc.origin_lat_deg, sc.origin_lon_deg]
    # and back: the .plan file's fence is the scenario's, within 1e-7 deg (and a millimetre)
    back = fence_from_qgc_plan(paths[0].read_text())
    again = to_qgc_plan([], geofence=back, **{"home_lat_deg": sc.origin_lat_deg, "home_lon_deg": sc.origin_lon_deg,
                                             "home_alt_m": sc.origin_alt_m})["geoFence"]
    np.testing.assert_allclose(again["polygons"][0]["polygon"], poly["polygon"], atol=1e-7, rtol=0)
    np.testing.assert_allclose(again["circles"][0]["circle"]["center"], circ["circle"]["center"], atol=1e-7, rtol=0)
    np.testing.assert_allclose(back.polygon_m, sc.geofence.polygon_m, atol=1e-3)
    np.testing.assert_allclose(back.circle_center_m, sc.geofence.circle_center_m, atol=1e-3)
    assert back.circle_radius_m == 450 and back.max_alt_m is None  # QGC's fence has no altitude limits
    # the mission import is unaffected by the fence
    assert from_qgc_plan(paths[0].read_text()) == encode_mission(fenced_plan, "alice", home_at_seq0=False)


def test_fence_written_by_qgroundcontrol_is_read(fenced_plan):
    """A hand-written file as QGC saves it: clockwise vertices, extra keys, a breach return point."""
    sc = fenced_plan.scenario
    doc = to_qgc_plan(encode_mission(fenced_plan, "alice"), home_lat_deg=sc.origin_lat_deg,
                      home_lon_deg=sc.origin_lon_deg, home_alt_m=sc.origin_alt_m, geofence=sc.geofence)
    doc["groundStation"] = "QGroundControl"
    doc["geoFence"]["polygons"][0]["polygon"].reverse()
    doc["geoFence"]["polygons"][0]["polygonOffsets"] = {}
    doc["geoFence"]["breachReturn"] = [sc.origin_lat_deg, sc.origin_lon_deg, 50]
    back = fence_from_qgc_plan(json.dumps(doc))
    np.testing.assert_allclose(back.polygon_m[[0, 2]].sum(axis=0), [100, 0], atol=1e-3)  # opposite corners
    assert back.outside_m([[0.0, 0.0]])[0] < 0


@pytest.mark.parametrize("edit, message", [
    (lambda g: g.update(version=3), "geoFence.version"),
    (lambda g: g["polygons"].append(g["polygons"][0]), "at most one inclusion polygon"),
    (lambda g: g["polygons"][0].update(inclusion=False), "exclusion zones"),
    (lambda g: g["polygons"][0].update(polygon=[[1, 2], [3]]), "polygon\\[1\\]"),
    (lambda g: g["polygons"][0].update(polygon=[[95, 2], [1, 2], [1, 3]]), "lat"),
    (lambda g: g["circles"][0].update(circle={"center": [0, 0]}), "circle"),
    (lambda g: g["polygons"][0]["polygon"].insert(1, g["polygons"][0]["polygon"][2]), "convex"),
])
def test_bad_fences_are_named(fenced_plan, edit, message):
    sc = fenced_plan.scenario
    doc = to_qgc_plan([], home_lat_deg=sc.origin_lat_deg, home_lon_deg=sc.origin_lon_deg,
                      home_alt_m=sc.origin_alt_m, geofence=sc.geofence)
    edit(doc["geoFence"])
    with pytest.raises(MissionFileError, match=message):
        fence_from_qgc_plan(doc, source="f.plan")
    from_qgc_plan({**doc, "mission": {**doc["mission"], "items": []}})  # the mission import never fails on it


def test_old_or_missing_fence_sections_mean_no_fence(plan):
    doc = to_qgc_plan(encode_mission(plan, "alice"), **HOME)
    assert fence_from_qgc_plan({**doc, "geoFence": {"polygon": [[1, 2]], "version": 1}}) is None
    del doc["geoFence"]
    assert fence_from_qgc_plan(doc) is None
