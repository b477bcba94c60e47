"""The emulated vehicle's geofence: built from the fence the mission server stores, enforced in flight and at start.

Sans-IO on the Wire of tests/test_vehicle_safety.py; the last test uploads the fence with
plain pymavlink over loopback UDP (the mission protocol with mission_type = 1).
"""

import math
import os
import struct
import threading
import time

import numpy as np
import pytest

from mavlink_bridge import dialect
from mavlink_bridge.items import MissionItem
from mavlink_bridge.mission_protocol import FENCE, TransferClient
from sim.geofence import BREACH_BOUNDARY, BREACH_MAXALT, fence_from_items
from sim.local_frame import LocalFrame
from sim.verify import safety_checks
from tests.test_vehicle_safety import HOME, Wire, statustexts, vehicle, waypoint

m = dialect.load()
GEOFENCE = m.MAV_SYS_STATUS_GEOFENCE
# a U in the local frame: two arms (x < 20 and x > 80) joined below y = 10; the notch 20 < x < 80, y > 10 is outside
U = [(-20, -20), (120, -20), (120, 60), (80, 60), (80, 10), (20, 10), (20, 60), (-20, 60)]
AUTO_MISSION = (m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 4)


def fence_items(v, corners=U, command=m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, count=None, seq0=0):
    out = []
    for i, (e, n) in enumerate(corners):
        lat, lon = v.frame.to_global(e, n)
        out.append(MissionItem(seq0 + i, m.MAV_FRAME_GLOBAL, command, param1=len(corners) if count is None else count,
                               x=round(lat * 1e7), y=round(lon * 1e7), mission_type=1))
    return out


def circle_item(v, seq, e, n, radius, command=m.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION):
    lat, lon = v.frame.to_global(e, n)
    return MissionItem(seq, m.MAV_FRAME_GLOBAL, command, param1=radius, x=round(lat * 1e7), y=round(lon * 1e7),
                       mission_type=1)


def sys_status_fence(w):
    w.take("SYS_STATUS")
    w.step(1.0)
    s = w.take("SYS_STATUS")[-1]
    return (bool(s.onboard_control_sensors_present & GEOFENCE), bool(s.onboard_control_sensors_enabled & GEOFENCE),
            bool(s.onboard_control_sensors_health & GEOFENCE))


def start(w, items):
    w.upload(items)
    assert w.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    w.inbox.clear()
    return w.command(m.MAV_CMD_MISSION_START)


# ------------------------------------------------------------------------------ the pure fence
def test_polygon_and_circle_zones_measure_how_far_outside():
    f = LocalFrame(*HOME)
    v = vehicle()
    fence = fence_from_items(fence_items(v) + [circle_item(v, 8, 200.0, 0.0, 30.0)], f.to_local, alt_max_m=50.0)
    assert [z.label for z in fence.zones] == ["polygon (items 0-7)", "circle (item 8)"] and not fence.errors
    assert fence.breach((0.0, 0.0, 30.0)) is None and fence.breach((200.0, 20.0, 30.0)) is None
    b = fence.breach((50.0, 40.0, 30.0))  # the middle of the notch: 30 m from its three sides
    assert b.breach_type == BREACH_BOUNDARY and b.what == "polygon (items 0-7)" and b.distance_m == pytest.approx(30, abs=0.02)
    b = fence.breach((245.0, 0.0, 30.0))  # nearest zone: the circle, 15 m outside
    assert b.what == "circle (item 8)" and b.distance_m == pytest.approx(15.0, abs=0.02)
    assert fence.breach((0.0, 0.0, 52.5)).text == "altitude max 50 m, 2.5 m above"
    many = fence.violations(np.array([[0, 0, 30], [50, 40, 30], [0, 0, 60]], dtype=float))
    assert [None if b is None else b.breach_type for b in many] == [None, BREACH_BOUNDARY, BREACH_MAXALT]


def test_fence_items_that_form_no_zone_are_reported():
    v = vehicle()
    bad = fence_items(v, U[:3], count=5) + [circle_item(v, 3, 0, 0, -1.0)]
    fence = fence_from_items(bad, v.frame.to_local)
    assert not fence.zones and len(fence.errors) == 4 and "circle radius -1 m" in fence.errors[-1]


# ------------------------------------------------------------------------------ in the vehicle
def test_no_fence_means_no_geofence_in_sys_status():
    w = Wire(vehicle())
    assert sys_status_fence(w) == (False, False, False)
    assert w.take("FENCE_STATUS") == []


def test_a_mission_inside_the_fence_flies_normally():
    w = Wire(vehicle(MPC_XY_CRUISE=10.0))
    w.upload(fence_items(w.v), FENCE)
    assert ("Geofence stored: 1 zones" in [t for _, t in w.texts()])
    assert sys_status_fence(w) == (True, True, True)
    assert start(w, [waypoint(0, w.v, 0.0, 40.0, 30.0), waypoint(1, w.v, 0.0, -10.0, 30.0),  # down the left arm,
                     waypoint(2, w.v, 100.0, -10.0, 30.0), waypoint(3, w.v, 110.0, 50.0, 30.0)]  # across, up the right
                 ) == m.MAV_RESULT_ACCEPTED
    w.step(0.05, 600)  # 251 m at 10 m/s
    assert w.take("MISSION_CURRENT")[-1].mission_state == m.MISSION_STATE_COMPLETE
    assert w.v.mode.name == "AUTO.MISSION" and not w.v.failsafes
    assert not any(t.startswith("Geofence") for _, t in w.texts())
    assert w.take("FENCE_STATUS")[-1].breach_status == 0
    assert not w.v.flightlog.snapshot().fence_breach.any()


def test_mission_start_is_refused_when_a_waypoint_lies_outside_the_fence():
    w = Wire(vehicle())
    w.upload(fence_items(w.v), FENCE)
    assert start(w, [waypoint(0, w.v, 0.0, 40.0, 30.0), waypoint(1, w.v, 50.0, 40.0, 30.0)]) == m.MAV_RESULT_DENIED
    (sev, text), = w.texts()
    assert sev == m.MAV_SEVERITY_CRITICAL
    assert text.startswith("Mission rejected: waypoint 1 outside geofence: polygon (items 0-7), 30.0 m outside")
    assert not w.v.started
    w.send(m.MAVLink_param_set_message(1, 1, b"FENCE_ENABLE", 0, m.MAV_PARAM_TYPE_REAL32))
    assert w.command(m.MAV_CMD_MISSION_START) == m.MAV_RESULT_ACCEPTED  # the fence is off
    assert sys_status_fence(w) == (True, False, True)


@pytest.mark.parametrize("dynamics", [0, 1])
def test_leaving_the_fence_in_flight_brakes_to_a_hold_outside_it(dynamics):
    w = Wire(vehicle(SIM_DYNAMICS=dynamics))
    w.upload(fence_items(w.v), FENCE)
    # both waypoints are inside the U (the start check passes); the leg between them crosses the notch
    assert start(w, [waypoint(0, w.v, 0.0, 40.0, 30.0), waypoint(1, w.v, 100.0, 40.0, 30.0)]) == m.MAV_RESULT_ACCEPTED
    w.step(0.05, 600)  # 30 s
    v = w.v
    texts = [t for _, t in w.texts()]
    breach = [t for t in texts if t.startswith("Geofence breached")]
    assert len(breach) == 1 and breach[0].startswith("Geofence breached: polygon (items 0-7), 0.")
    assert "Geofence action: hold" in texts
    assert v.mode.name == "AUTO.LOITER" and [k for _, k in v.failsafes] == ["geofence"]
    assert v.flight.vel_mps == (0.0, 0.0, 0.0) and 19.99 < v.flight.pos_m[0] < 25.0  # braked past x = 20 (degE7)
    st = w.take("FENCE_STATUS")[-1]
    assert (st.breach_status, st.breach_count, st.breach_type) == (1, 1, m.FENCE_BREACH_BOUNDARY)
    assert sys_status_fence(w) == (True, True, False)
    log = v.flightlog.snapshot()
    t_out = log.t_s[np.argmax(log.fence_breach)]
    assert st.breach_time == pytest.approx(t_out * 1000, abs=1)
    assert np.all(log.mode[log.t_s > t_out] == 4)  # the log's geofence-hold mode code
    check = [c for c in safety_checks(log, "alice", 1.0) if c.name == "geofence_alice"][0]
    assert not check.passed and f"alice breached its geofence at t = {t_out:.2f} s" in check.detail
    here = v.flight.pos_m
    w.step(0.05, 100)
    assert v.flight.pos_m == here  # it holds there
    assert w.command(m.MAV_CMD_DO_SET_MODE, *AUTO_MISSION) == m.MAV_RESULT_ACCEPTED  # the pilot may fly on
    w.step(0.05, 600)
    assert w.take("MISSION_CURRENT")[-1].mission_state == m.MISSION_STATE_COMPLETE and len(v.failsafes) == 1


def test_the_ceiling_and_an_exclusion_circle():
    w = Wire(vehicle())
    w.upload([circle_item(w.v, 0, 0.0, 0.0, 500.0), circle_item(w.v, 1, 60.0, 0.0, 10.0,
                                                               m.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION)], FENCE)
    w.send(m.MAVLink_param_set_message(1, 1, b"FENCE_ALT_MAX", 40.0, m.MAV_PARAM_TYPE_REAL32))
    assert start(w, [waypoint(0, w.v, 30.0, 0.0, 60.0)]) == m.MAV_RESULT_DENIED
    assert w.texts()[-1][1] == "Mission rejected: waypoint 0 outside geofence: altitude max 40 m, 20.0 m above"
    assert w.command(m.MAV_CMD_MISSION_START) == m.MAV_RESULT_DENIED
    w.upload([waypoint(0, w.v, 100.0, 0.0, 30.0)])  # the leg runs through the exclusion circle
    assert w.command(m.MAV_CMD_MISSION_START) == m.MAV_RESULT_ACCEPTED
    w.step(0.05, 300)
    assert [t for _, t in w.texts() if t.startswith("Geofence breached")][0].startswith(
        "Geofence breached: exclusion circle (item 1), 0.")
    assert w.v.mode.name == "AUTO.LOITER" and 49.99 < w.v.flight.pos_m[0] < 50.2
    w = Wire(vehicle())
    w.upload([circle_item(w.v, 0, 0.0, 0.0, 500.0)], FENCE)
    assert start(w, [waypoint(0, w.v, 0.0, 100.0, 30.0)]) == m.MAV_RESULT_ACCEPTED
    w.step(0.05, 40)
    w.send(m.MAVLink_param_set_message(1, 1, b"FENCE_ALT_MAX", 20.0, m.MAV_PARAM_TYPE_REAL32))  # now too high
    w.step(0.05, 2)
    assert [t for _, t in w.texts() if t.startswith("Geofence breached")] == [
        "Geofence breached: altitude max 20 m, 10.0 m above at t=%.2f s" % w.v.failsafes[-1][0]]
    assert w.take("FENCE_STATUS")[-1].breach_type == m.FENCE_BREACH_MAXALT and w.v.mode.name == "AUTO.LOITER"


def test_fence_action_0_only_reports_and_other_actions_are_refused():
    w = Wire(vehicle())
    w.upload(fence_items(w.v), FENCE)
    w.send(m.MAVLink_param_set_message(1, 1, b"FENCE_ACTION", 2, m.MAV_PARAM_TYPE_REAL32))
    value = w.take("PARAM_VALUE")[-1].param_value  # INT32, bytewise
    assert struct.unpack("<i", struct.pack("<f", value))[0] == 4  # RTL / land are not implemented: refused
    w.send(m.MAVLink_param_set_message(1, 1, b"FENCE_ACTION", 0, m.MAV_PARAM_TYPE_REAL32))
    assert start(w, [waypoint(0, w.v, 0.0, 40.0, 30.0), waypoint(1, w.v, 100.0, 40.0, 30.0)]) == m.MAV_RESULT_ACCEPTED
    w.step(0.05, 600)
    assert w.take("MISSION_CURRENT")[-1].mission_state == m.MISSION_STATE_COMPLETE
    assert len([t for _, t in w.texts() if t.startswith("Geofence breached")]) == 1
    log = w.v.flightlog.snapshot()
    outside = log.t_s[log.fence_breach]
    assert outside[-1] - outside[0] == pytest.approx(60.0 / 5.0, abs=0.1)  # the notch is 60 m wide, 5 m/s
    assert w.take("FENCE_STATUS")[-1].breach_status == 0  # back inside


def test_an_invalid_or_cleared_fence():
    w = Wire(vehicle())
    w.upload(fence_items(w.v, U[:4], count=6), FENCE)
    texts = [t for _, t in w.texts()]
    assert "Geofence invalid: fence item 0: polygon of 6 vertices is not 6 consecutive items" in texts
    assert sys_status_fence(w) == (True, False, False)
    w.upload(fence_items(w.v), FENCE)
    assert sys_status_fence(w) == (True, True, True)
    op = TransferClient.clear(FENCE, (1, 1))
    out = op.start(w.t)
    for s in out.send:
        w.send(s)
    assert w.v.fence_items == () and not w.v.fence.present
    assert sys_status_fence(w) == (False, False, False)


# ------------------------------------------------------------------------------ over UDP with pymavlink
def _upload(gcs, items, mission_type, deadline):
    """The MAVLink mission protocol by hand (MISSION_COUNT -> MISSION_REQUEST_INT ... -> MISSION_ACK)."""
    gcs.mav.mission_count_send(1, 1, len(items), mission_type)
    while time.monotonic() < deadline:
        msg = gcs.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True, timeout=0.2)
        if msg is None:
            continue
        if msg.get_type() == "MISSION_ACK":
            assert (msg.type, msg.mission_type) == (m.MAV_MISSION_ACCEPTED, mission_type)
            return
        it = items[msg.seq]
        gcs.mav.mission_item_int_send(1, 1, it.seq, it.frame, it.command, 0, 1, it.param1, it.param2, it.param3,
                                      it.param4, it.x, it.y, it.z, mission_type)
    raise AssertionError("upload timed out")


def test_a_fence_uploaded_over_udp_holds_a_mission_that_leaves_it():
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    from sim.endpoint import EndpointOptions, run_endpoint

    v = vehicle()
    stop, opened, port = threading.Event(), threading.Event(), []

    def ready(conn):
        port.append(conn.port.getsockname()[1])
        opened.set()

    th = threading.Thread(target=run_endpoint, args=(v, EndpointOptions("udpin:127.0.0.1:0", speedup=20.0), stop, ready),
                          daemon=True)
    th.start()
    gcs = None
    try:
        assert opened.wait(5.0), "vehicle did not open its socket"
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port[0]}", source_system=255, source_component=190,
                                         dialect="common")
        gcs.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        deadline = time.monotonic() + 20.0
        _upload(gcs, fence_items(v), m.MAV_MISSION_TYPE_FENCE, deadline)
        _upload(gcs, [waypoint(0, v, 0.0, 40.0, 30.0), waypoint(1, v, 100.0, 40.0, 30.0)], m.MAV_MISSION_TYPE_MISSION,
                deadline)
        for cmd, p1 in ((m.MAV_CMD_COMPONENT_ARM_DISARM, 1), (m.MAV_CMD_MISSION_START, 0)):
            gcs.mav.command_long_send(1, 1, cmd, 0, p1, 0, 0, 0, 0, 0, 0)
            ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=5.0)
            assert ack is not None and (ack.command, ack.result) == (cmd, m.MAV_RESULT_ACCEPTED)
        texts, hold, status = [], False, None
        while time.monotonic() < deadline and not (hold and status is not None and status.breach_status == 1):
            msg = gcs.recv_match(type=["STATUSTEXT", "HEARTBEAT", "FENCE_STATUS"], blocking=True, timeout=0.2)
            if msg is None:
                continue
            if msg.get_type() == "STATUSTEXT":
                texts.append(msg)
            elif msg.get_type() == "FENCE_STATUS":
                status = msg
            elif msg.get_srcSystem() == 1:
                hold = hold or msg.custom_mode == (4 << 16) | (3 << 24)  # AUTO.LOITER
        assert hold and status.breach_type == m.FENCE_BREACH_BOUNDARY
        breached = [t for _, t in statustexts(texts) if t.startswith("Geofence breached")]
        assert len(breached) == 1 and breached[0].startswith("Geofence breached: polygon (items 0-7), 0.")
    finally:
        stop.set()
        th.join(5.0)
        if gcs is not None:
            gcs.close()
    assert not th.is_alive()
    assert v.mode.name == "AUTO.LOITER" and 19.99 < v.flight.pos_m[0] < 20.3
    assert math.isclose(v.flight.pos_m[1], 40.0, abs_tol=0.05)
