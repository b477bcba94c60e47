"""QGC WPL 110 and QGroundControl .plan: export, import, round trips, bad files, `a2g-isac export`."""

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavlink_bridge.files import MissionFileError, export_plan_files, from_qgc_plan, from_wpl, to_qgc_plan, to_wpl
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
