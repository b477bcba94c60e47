"""The pre-flight gate: planner.safety's checks with hand-checked numbers, plan-file validation, and the
gate on the GCS path over loopback UDP (a refused plan leaves the vehicles empty)."""

import json

import numpy as np
import pytest

from planner.errors import PlanFormatError
from planner.plan import Plan, load_plan
from planner.safety import HARD_FLOOR_M, SafetyRefusal, check_plan_safe, safety_problems, unsafe_note
from planner.scenario import scenario_from_dict

M = 4


def _scenario(**over):
    """Equal altitudes, N = 2 slots of 1 s, V_max 50 m/s: straight legs that are easy to check by hand."""
    d = {"name": "gate", "uav": {"h_a_m": 100, "h_j_m": 100, "alice_start_m": [0, 0], "alice_end_m": [20, 0],
                                 "jack_start_m": [-16, 12], "jack_end_m": [40, 12], "v_max_mps": 50, "d_min_m": 20},
         "ground": {"bob_m": [50, 40], "eve_m": [55, 45], "targets_m": []},
         "timing": {"t_s": 2, "dt_s": 1}, "sensing": {"delta_ns": 0}}
    for k, v in over.items():
        sec, _, key = k.partition(".")
        d.setdefault(sec, {})[key] = v
    return scenario_from_dict(d)


def _plan(sc, alice, jack, scheme="fast"):
    n = sc.n_slots
    z2, z1 = np.zeros((n, M, M), complex), np.zeros((n, M), complex)
    return Plan(scheme, sc, np.array(alice, float), None if jack is None else np.array(jack, float),
                z2, z2, z2, z1, z1, np.full(n, -1))


def test_separation_between_slot_points_is_found_exactly():
    sc = _scenario()
    # relative position Jack - Alice: (-16, 12) -> (16, 12) on leg 1 (20 m at both ends), 12 m half-way
    plan = _plan(sc, [[0, 0], [10, 0], [20, 0]], [[-16, 12], [26, 12], [40, 12]])
    (p,) = safety_problems(plan)
    assert p.check == "separation" and p.value == pytest.approx(12.0) and p.t_s == pytest.approx(0.5)
    assert p.slot == 1 and not p.hard
    assert p.line() == "Alice-Jack: 3-D separation 12.00 m < d_min 20 m on the leg to slot 1 (t = 0.50 s)"
    assert unsafe_note(plan) == "unsafe: separation 12.00 m < 20 m on the leg to slot 1 (t = 0.50 s)"
    with pytest.raises(SafetyRefusal) as e:
        check_plan_safe(plan)
    assert "nothing was sent" in str(e.value) and "12.00 m" in str(e.value)
    assert check_plan_safe(plan, force=True) == [p]  # forced through, reported


def test_a_refusal_prints_its_head_line_then_every_problem_on_its_own_line():
    """The error line stays one line of <= 300 characters; the gate's problems follow, one per line
    (a report of more than MAX_DETAIL_LINES lines says how many more)."""
    from planner.errors import MAX_DETAIL_LINES, A2GError, error_lines

    fence = {"polygon_m": [[-30, -10], [45, -10], [45, 20], [-30, 20]], "margin_m": 1}
    sc = _scenario(**{"mavlink.geofence": fence})
    plan = _plan(sc, [[0, 0], [-5, -40], [20, 0]], [[-16, 12], [-20, 12], [40, 12]])
    with pytest.raises(SafetyRefusal) as e:
        check_plan_safe(plan, homes={"alice": (-1000.0, 0.0), "jack": (0.0, 0.0)})
    problems = e.value.problems
    lines = error_lines("upload", e.value)
    assert len(problems) == 3 and len(lines) == 4
    assert lines[0] == ("a2g-isac upload: error: refused: 3 safety problem(s), nothing was sent; --force sends it "
                        f"anyway (except a separation below 5 m): {problems[0].line()} (+2 more below)")[:300]
    assert lines[1:] == ["  " + p.line() for p in problems]
    assert {"Alice: outside the geofence by 30.00 m at slot 1 (t = 1.00 s)"} <= {p.line() for p in problems}

    many = A2GError("a report")
    many.details = tuple(f"line {i}\x1b" for i in range(MAX_DETAIL_LINES + 7))
    out = error_lines("upload", many)
    assert out[0] == "a2g-isac upload: error: a report" and out[1] == "  line 0\\x1b"
    assert len(out) == MAX_DETAIL_LINES + 2 and out[-1] == "  ... and 7 more"
    assert all(len(ln) <= 300 for ln in lines + out)


def test_separation_below_the_hard_floor_cannot_be_forced():
    sc = _scenario(**{"uav.jack_start_m": [-20, 3]})
    plan = _plan(sc, [[0, 0], [10, 0], [20, 0]], [[-20, 3], [30, 3], [40, 12]])  # 3 m half-way through leg 1
    (p,) = safety_problems(plan)
    assert p.value == pytest.approx(3.0) and p.hard and HARD_FLOOR_M == 5.0
    with pytest.raises(SafetyRefusal) as e:
        check_plan_safe(plan, force=True)
    assert "--force cannot override" in str(e.value)


def test_speed_home_distance_and_geofence_name_uav_slot_value_and_limit():
    fence = {"polygon_m": [[-30, -10], [45, -10], [45, 20], [-30, 20]], "margin_m": 1}
    sc = _scenario(**{"mavlink.geofence": fence})
    alice = [[0, 0], [-5, -40], [20, 0]]  # leg 1: 40.31 m in 1 s; slot 1 is 30 m south of the fence
    plan = _plan(sc, alice, [[-16, 12], [-20, 12], [40, 12]])  # Jack: 60 m on leg 2
    probs = {p.check: p for p in safety_problems(plan, homes={"alice": (-1000.0, 0.0), "jack": (0.0, 0.0)})}
    assert set(probs) == {"speed", "geofence", "home"}
    assert probs["speed"].uav == "Jack" and probs["speed"].value == pytest.approx(60.0) and probs["speed"].slot == 2
    assert probs["geofence"].uav == "Alice" and probs["geofence"].value == pytest.approx(30.0)
    assert probs["geofence"].line() == "Alice: outside the geofence by 30.00 m at slot 1 (t = 1.00 s)"
    assert probs["home"].uav == "Alice" and probs["home"].value == pytest.approx(1020.0) and probs["home"].slot == 2
    assert "mavlink.max_home_distance_m 1000 m" in probs["home"].line()


def test_geofence_altitude_outside_is_a_scenario_error():
    from planner.errors import ScenarioError

    with pytest.raises(ScenarioError, match="uav.h_a_m"):
        _scenario(**{"mavlink.geofence": {"circle": {"center_m": [10, 0], "radius_m": 100}, "max_alt_m": 90}})


def test_shipped_plans_are_safe(case1):
    from planner.schemes import get_scheme

    for name in ("fhf", "single_uav"):
        plan = get_scheme(name).plan(case1)
        assert safety_problems(plan, homes={"alice": (0.0, 0.0), "jack": (0.0, 0.0)}) == []


# --- plan files --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fhf_doc(case1):
    from planner.schemes import get_scheme

    return json.loads(get_scheme("fhf").plan(case1).to_json())


def _load(doc, tmp_path):
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(doc))
    return load_plan(path)


def _edit(doc, fn):
    d = json.loads(json.dumps(doc))
    fn(d)
    return d


def test_a_plan_shifted_1000_km_is_refused_at_load(fhf_doc, tmp_path):
    def shift(d):
        for row in [d["start"]] + d["slots"]:
            row["alice"]["x_m"] += 1.0e6

    with pytest.raises(PlanFormatError, match=r"start\.alice: .* is 1000000\.000 m from the scenario's uav\.alice_start_m"):
        _load(_edit(fhf_doc, shift), tmp_path)


@pytest.mark.parametrize("edit, match", [
    (lambda d: d["slots"][3]["w_a"][0].__setitem__(0, float("nan")), r"slots\[3\]\.w_a: non-finite"),
    (lambda d: d["slots"][3]["w_j"][0].__setitem__(0, 1e300), r"slots\[3\]\.w_j: beam power .* at most P_j\^max"),
    (lambda d: d["start"].__setitem__("jack", None), r"start\.jack: null in a 'fhf' plan"),
    (lambda d: d.__setitem__("scheme", "warp_drive"), r"scheme: got 'warp_drive'"),
    (lambda d: d["slots"][5].__setitem__("target", 99), r"slots\[5\]\.target: got 99; allowed: null or an index in \[0, 3\]"),
    (lambda d: d["slots"][5].__setitem__("target", -5), r"slots\[5\]\.target: got -5"),
    (lambda d: d["slots"][7]["jack"].__setitem__("alt_m", 30.0), r"slots\[7\]\.jack\.alt_m: got 30\.0; allowed: .* uav\.h_j_m = 100 m"),
    (lambda d: d["slots"][-1]["alice"].__setitem__("x_m", 90.0), r"slots\[19\]\.alice: .* uav\.alice_end_m"),
])
def test_bad_plan_files_name_the_field(fhf_doc, tmp_path, edit, match):
    with pytest.raises(PlanFormatError, match=match):
        _load(_edit(fhf_doc, edit), tmp_path)


# --- the gate on the GCS path (loopback UDP) -----------------------------------------------------------
def test_upload_refuses_a_collision_course_and_sends_nothing(tmp_path, capsys):
    from sim.cli import main
    from tests.test_bridge_loopback import SimVehicle

    sc = _scenario()
    plan = _plan(sc, [[0, 0], [10, 0], [20, 0]], [[-16, 12], [26, 12], [40, 12]])
    path = tmp_path / "plan.json"
    path.write_text(plan.to_json())
    alice, jack = SimVehicle(sc.alice_sysid, sc), SimVehicle(sc.jack_sysid, sc)
    try:
        fast = ["--timeout", "0.2", "--item-timeout", "0.05", "--quiet"]
        assert main(["upload", str(path), "--alice", alice.conn, "--jack", jack.conn] + fast) == 2
        err = capsys.readouterr().err
        assert "refused: 1 safety problem(s), nothing was sent" in err
        assert "3-D separation 12.00 m < d_min 20 m on the leg to slot 1" in err and "Traceback" not in err
        assert alice.vehicle.mission_server.items() == () and jack.vehicle.mission_server.items() == ()
        assert main(["upload", str(path), "--alice", alice.conn, "--jack", jack.conn, "--force"] + fast) == 0
        out = capsys.readouterr().out
        assert "warning: sent despite (--force): Alice-Jack: 3-D separation 12.00 m" in out
        assert len(alice.vehicle.mission_server.items()) > 0
    finally:
        alice.close()
        jack.close()


def test_upload_refuses_a_plan_far_from_the_home_the_vehicle_reports(case1, tmp_path, capsys):
    from sim.cli import main
    from tests.test_bridge_loopback import SimVehicle

    from planner.schemes import get_scheme

    plan = get_scheme("fhf").plan(case1)
    path = tmp_path / "plan.json"
    path.write_text(plan.to_json())
    away = case1.with_overrides({"origin.lat_deg": case1.origin_lat_deg + 0.1})  # the vehicles' home: 11 km north
    alice, jack = SimVehicle(case1.alice_sysid, away), SimVehicle(case1.jack_sysid, away)
    try:
        assert main(["upload", str(path), "--alice", alice.conn, "--jack", jack.conn, "--timeout", "0.2",
                     "--item-timeout", "0.05", "--quiet"]) == 2
        err = capsys.readouterr().err
        assert "Alice: home 1" in err and "> mavlink.max_home_distance_m 1000 m" in err and "Jack: home" in err
        assert alice.vehicle.mission_server.items() == () and jack.vehicle.mission_server.items() == ()
    finally:
        alice.close()
        jack.close()


# --- consistent pairs ----------------------------------------------------------------------------------
def test_a_failed_upload_leaves_the_old_pair_and_fly_refuses_to_start(case1, tmp_path, capsys):
    from mavlink_bridge.mission_encoding import encode_mission
    from mavlink_bridge.uploader import UploadError, upload_plan
    from sim.cli import main
    from tests.test_bridge_loopback import FAST, SimVehicle, _targets

    from planner.schemes import get_scheme

    plan_a = get_scheme("fhf").plan(case1)
    plan_b = get_scheme("fhf").plan(case1.with_overrides({"ground.eve_m": [70.0, 60.0]}))  # Jack hovers elsewhere
    alice, jack = SimVehicle(case1.alice_sysid, case1), SimVehicle(case1.jack_sysid, case1)
    try:
        targets = _targets(case1, alice.conn, jack.conn)
        rep_a = upload_plan(plan_a, targets, timeouts=FAST)
        id_a = rep_a.vehicle("jack").plan_id
        jack_table_a = jack.vehicle.table_server.table
        jack.vehicle.mission_server.max_speed_mps = 1.0  # Jack now rejects plan B's DO_CHANGE_SPEED items
        with pytest.raises(UploadError) as e:
            upload_plan(plan_b, targets, timeouts=FAST)
        lines = "\n".join(e.value.report.lines())
        assert "Jack (sysid 2): keeps its previous mission and table: this plan's table is only staged" in lines
        assert "Alice (sysid 1): holds this plan" in lines and "do not fly this pair" in lines
        # Jack: the whole old pair, never the new table with the old mission
        assert jack.vehicle.mission_server.items() == encode_mission(plan_a, "jack")
        assert jack.vehicle.table_server.table == jack_table_a and jack.vehicle.tables == jack_table_a.entries
        assert jack.vehicle.table_server.plan_id == id_a != alice.vehicle.table_server.plan_id
        path = tmp_path / "plan-b.json"
        path.write_text(plan_b.to_json())
        assert main(["fly", str(path), "--alice", alice.conn, "--jack", jack.conn, "-o", str(tmp_path / "fly"),
                     "--quiet"]) == 1
        err = capsys.readouterr().err
        assert "Jack (sysid 2): pair verify: the vehicle's mission and table are plan" in err and "Traceback" not in err
        assert not alice.vehicle.armed and not jack.vehicle.armed
    finally:
        alice.close()
        jack.close()


def test_plan_marks_unsafe_plans_in_its_summary_and_csv(tmp_path, capsys):
    import csv

    from sim.cli import main

    mission = tmp_path / "collide.yaml"
    mission.write_text("""name: collide
uav: {h_a_m: 120, h_j_m: 120, alice_start_m: [0, 0], alice_end_m: [100, 0], jack_start_m: [0, 30],
      jack_end_m: [100, 30], v_max_mps: 20, d_min_m: 20}
ground: {bob_m: [50, 40], eve_m: [55, 45], targets_m: [[20, 10], [70, -10]]}
timing: {t_s: 10, dt_s: 0.5}
origin: {lat_deg: -35.363261, lon_deg: 149.165230, alt_m: 584}
""")
    assert main(["plan", str(mission), "-o", str(tmp_path / "out"), "--scheme", "fhf", "single_uav", "--quiet"]) == 0
    out = capsys.readouterr().out
    # FHF hovers Alice over Bob and Jack over Eve, 7.07 m apart at the same altitude; the legs dip to 7.03 m
    assert "fhf: unsafe: separation 7.03 m < 20 m on the leg to slot 14" in out
    assert "single_uav: unsafe" not in out
    rows = {r["scheme"]: r for r in csv.DictReader((tmp_path / "out" / "summary.csv").open())}
    assert rows["fhf"]["safety"].startswith("unsafe: separation 7.03 m") and rows["single_uav"]["safety"] == "ok"


@pytest.mark.parametrize("limits", [{}, {"a_max_mps2": 5, "j_max_mps3": 10}])
def test_fast_keeps_separation_between_slot_points_too(tmp_path, limits):
    """Equal altitudes: (3) at the slot points alone let fast's legs dip to 19.10 m; the leg rows keep d_min."""
    from planner.schemes import get_scheme

    d = {"name": "collide", "uav": {"h_a_m": 120, "h_j_m": 120, "alice_start_m": [0, 0], "alice_end_m": [100, 0],
                                    "jack_start_m": [0, 30], "jack_end_m": [100, 30], "v_max_mps": 20, "d_min_m": 20,
                                    **limits},
         "ground": {"bob_m": [50, 40], "eve_m": [55, 45], "targets_m": [[20, 10], [70, -10]]},
         "timing": {"t_s": 10, "dt_s": 0.5}}
    plan = get_scheme("fast").plan(scenario_from_dict(d))
    assert [p for p in safety_problems(plan) if p.check == "separation"] == []
    assert plan.asr_bps_hz > 7.0


# --- the geofence over MAVLink -------------------------------------------------------------------------
FENCE = {"polygon_m": [[-60, -80], [180, -80], [180, 100], [-60, 100]], "max_alt_m": 150, "min_alt_m": 10}


@pytest.fixture(scope="module")
def fenced_plan(case1):
    from planner.schemes import get_scheme

    return get_scheme("fhf").plan(case1.with_overrides({"mavlink.geofence": FENCE}))


def test_a_fence_round_trips_through_upload_and_download(fenced_plan):
    from mavlink_bridge.fence import fence_from_items, fence_items
    from mavlink_bridge.geodesy import Origin
    from mavlink_bridge.uploader import upload_plan
    from tests.test_bridge_loopback import FAST, SimVehicle, _targets

    sc = fenced_plan.scenario
    alice, jack = SimVehicle(sc.alice_sysid, sc), SimVehicle(sc.jack_sysid, sc)
    try:
        report = upload_plan(fenced_plan, _targets(sc, alice.conn, jack.conn), timeouts=FAST)
        assert report.ok, report.lines()
        origin = Origin.from_scenario(sc)
        for v, rep in ((alice, report.vehicle("alice")), (jack, report.vehicle("jack"))):
            stored = v.vehicle.mission_server.items(1)  # mission_type FENCE
            assert stored == fence_items(sc.geofence, origin) and rep.downloaded_fence == stored
            back = fence_from_items(rep.downloaded_fence, origin)
            assert np.allclose(back.polygon_m, sc.geofence.polygon_m, atol=0.02)
            assert v.vehicle.params["FENCE_ALT_MAX"] == 150 and v.vehicle.params["FENCE_ALT_MIN"] == 10
        assert "4 fence items" in "\n".join(report.lines())
    finally:
        alice.close()
        jack.close()


def test_mavproxy_reads_the_uploaded_fence_back(fenced_plan, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    pytest.importorskip("MAVProxy")
    mavproxy = Path(sys.executable).with_name("mavproxy.py")
    if not mavproxy.exists():
        pytest.skip("mavproxy.py not installed")
    from mavlink_bridge.uploader import upload_plan
    from tests.test_bridge_loopback import FAST, SimVehicle, _targets
    from tests.test_run_udp import _Console

    sc = fenced_plan.scenario
    alice, jack = SimVehicle(sc.alice_sysid, sc), SimVehicle(sc.jack_sysid, sc)
    mp = None
    try:
        assert upload_plan(fenced_plan, _targets(sc, alice.conn, jack.conn), timeouts=FAST).ok
        # MAVProxy as a second ground station of Alice (her udpin endpoint answers every peer)
        mp = subprocess.Popen([sys.executable, str(mavproxy), f"--master={alice.conn}", "--nowait", "--no-state",
                               "--source-system=200"], cwd=tmp_path, stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1)
        con = _Console(mp)
        assert con.wait_for("online system 1", 30), "".join(con.lines)
        con.send("fence list")
        assert con.wait_for("5001", 20), "".join(con.lines)  # MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION rows
        rows = [line for line in con.lines if line.startswith("5001 ")]
        assert len(rows) == 4, "".join(con.lines)
    finally:
        if mp is not None:
            try:
                con.send("exit")
            except (BrokenPipeError, OSError):
                pass
            try:
                mp.wait(5)
            except subprocess.TimeoutExpired:
                mp.kill()
                mp.wait()
        alice.close()
        jack.close()


def test_pymavlink_sees_a_mission_16000_km_away_refused_with_denied_and_statustext(case1):
    """A first waypoint 16,000 km away (uploaded with the mission protocol over UDP): MISSION_START is DENIED
    with PX4's STATUSTEXT, seen by a plain pymavlink ground station, and the vehicle stays where it is."""
    import time

    from pymavlink import mavutil

    from mavlink_bridge.link import GroundStation, VehicleLink
    from mavlink_bridge.mission import upload_op
    from tests.test_bridge_loopback import FAST, SimVehicle
    from tests.test_vehicle_safety import far_mission

    alice = SimVehicle(case1.alice_sysid, case1)
    conn = None
    try:
        with GroundStation([VehicleLink("alice", alice.conn, 1)]) as gs:
            res = gs.run({"alice": [lambda: upload_op(far_mission(alice.vehicle), (1, 1), timeouts=FAST)]})
            assert res["alice"][-1].outcome.ok
        conn = mavutil.mavlink_connection(alice.conn, source_system=250, source_component=190)
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)

        def ack_of(command, *params, deadline_s=10.0):
            texts = []
            conn.mav.command_long_send(1, 1, command, 0, *(list(params) + [0] * (7 - len(params))))
            end = time.monotonic() + deadline_s
            while time.monotonic() < end:
                msg = conn.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=0.5)
                if msg is None:
                    continue
                if msg.get_type() == "STATUSTEXT":  # MAVLink 2 chunks: same id, chunk_seq 0, 1, ...
                    if texts and getattr(msg, "id", 0) and texts[-1][2] == msg.id:
                        texts[-1] = (texts[-1][0], texts[-1][1] + msg.text, msg.id)
                    else:
                        texts.append((msg.severity, msg.text, getattr(msg, "id", 0)))
                elif msg.command == command:
                    end = min(end, time.monotonic() + 0.5)  # a STATUSTEXT may follow the ACK
                    result = msg.result
            return result, [(sev, text) for sev, text, _ in texts]

        assert ack_of(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == mavutil.mavlink.MAV_RESULT_ACCEPTED
        result, texts = ack_of(mavutil.mavlink.MAV_CMD_MISSION_START)
        assert result == mavutil.mavlink.MAV_RESULT_DENIED
        assert (mavutil.mavlink.MAV_SEVERITY_CRITICAL,
                "Mission rejected: first waypoint too far away: 16000.0 km > 900 m") in texts
        assert not alice.vehicle.started
    finally:
        if conn is not None:
            conn.close()
        alice.close()


def test_upload_of_bad_plan_files_exits_2_and_sends_nothing(fhf_doc, case1, tmp_path, capsys):
    from sim.cli import main
    from tests.test_bridge_loopback import SimVehicle

    def shift(d):
        for row in [d["start"]] + d["slots"]:
            row["alice"]["x_m"] += 1.0e6

    edits = {"shifted 1000 km": shift,
             "NaN beam": lambda d: d["slots"][3]["w_a"][0].__setitem__(0, float("nan")),
             "start.jack null": lambda d: d["start"].__setitem__("jack", None)}
    alice, jack = SimVehicle(case1.alice_sysid, case1), SimVehicle(case1.jack_sysid, case1)
    try:
        for name, fn in edits.items():
            path = tmp_path / "plan.json"
            path.write_text(json.dumps(_edit(fhf_doc, fn)))
            code = main(["upload", str(path), "--alice", alice.conn, "--jack", jack.conn, "--quiet", "--force"])
            err = capsys.readouterr().err
            assert code == 2, (name, err)
            assert err.count("\n") == 1 and "Traceback" not in err, err  # one line
            assert alice.vehicle.mission_server.items() == () and jack.vehicle.mission_server.items() == ()
            assert alice.vehicle.table_server.table is None and jack.vehicle.table_server.table is None
    finally:
        alice.close()
        jack.close()
