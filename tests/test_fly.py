"""Loopback UDP: `a2g-isac fly` against vehicles started on their own (the `run` code path without `run`),
and offboard control driven by plain pymavlink -- no project GCS code -- with the vehicle following.

Real processes and sockets on 127.0.0.1 only; every wait is bounded; every process is stopped.
"""

import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
MULTIROTOR = ["--param", "SIM_DYNAMICS=1", "--param", "MPC_XY_VEL_MAX=20.2", "--param", "MPC_ACC_HOR_MAX=10",
              "--param", "MPC_JERK_MAX=40"]


def a2g(*args, timeout=120):
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([PY, "-m", "sim.cli", *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                          env=env)


def _free_udp_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Vehicles:
    """`a2g-isac vehicle` processes listening on free loopback ports (udpin); stopped by close()."""

    def __init__(self):
        self.procs = []

    def start(self, sysid, start_enu, extra=()):
        port = _free_udp_port()
        cmd = [PY, "-m", "sim.cli", "vehicle", "--sysid", str(sysid), "--connect", f"udpin:127.0.0.1:{port}",
               "--home=-35.363261,149.165230,584", "--start=" + ",".join(str(float(c)) for c in start_enu),
               "--log-level", "WARNING", *extra]
        self.procs.append(subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                           stderr=subprocess.PIPE))
        return f"udpout:127.0.0.1:{port}"

    def close(self):
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture
def vehicles():
    v = Vehicles()
    yield v
    v.close()


def test_fly_streams_an_uploaded_plan_at_20_hz_and_verifies_it_from_the_onboard_logs(tmp_path, vehicles):
    r = a2g("plan", str(ROOT / "missions" / "case1-flyable.yaml"), "-o", str(tmp_path), "--scheme", "fhf", "--quiet")
    assert r.returncode == 0, r.stderr
    plan_path = tmp_path / "plan-fhf.json"
    doc = json.loads(plan_path.read_text())
    sc = doc["scenario"] if "scenario" in doc else None
    h_a = (sc or {}).get("uav", {}).get("h_a_m", 120)
    h_j = (sc or {}).get("uav", {}).get("h_j_m", 100)
    alice = vehicles.start(1, (0, 0, h_a), MULTIROTOR)
    jack = vehicles.start(2, (0, 0, h_j), MULTIROTOR)
    r = a2g("upload", str(plan_path), "--alice", alice, "--jack", jack, "--quiet", timeout=90)
    assert r.returncode == 0, r.stdout + r.stderr
    out = tmp_path / "fly"
    t = time.monotonic()
    r = a2g("fly", str(plan_path), "--alice", alice, "--jack", jack, "--control", "offboard", "-o", str(out),
            timeout=180)
    wall = time.monotonic() - t
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads((out / "report.json").read_text())
    assert rep["control"] == "offboard" and rep["verified_from"] == "onboard log" and rep["passed"]
    checks = {c["name"]: c for c in rep["verification"]["checks"]}
    for u in ("alice", "jack"):
        assert checks[f"slot_position_error_{u}"]["value"] <= 0.5
        assert checks[f"mission_readback_{u}"]["passed"] and checks[f"table_readback_{u}"]["passed"]
        # two independent vehicle clocks: TIMESYNC's error bound rtt / 2
        assert checks[f"timesync_{u}"]["value"] < 0.010 and "rtt / 2" in checks[f"timesync_{u}"]["detail"]
        assert rep["offboard_streams"][u]["rate_hz"] == 20.0
    assert rep["verification"]["asr_rel_error"] < 0.005
    print(f"fly took {wall:.1f} s")  # reported, not asserted: a busy machine may be slower


def test_fly_refuses_a_plan_the_vehicles_do_not_hold(tmp_path, vehicles):
    r = a2g("plan", str(ROOT / "missions" / "case1.yaml"), "-o", str(tmp_path), "--scheme", "fhf", "--quiet")
    assert r.returncode == 0, r.stderr
    alice = vehicles.start(1, (0, 0, 120))
    jack = vehicles.start(2, (0, 0, 100))
    r = a2g("fly", str(tmp_path / "plan-fhf.json"), "--alice", alice, "--jack", jack, "-o", str(tmp_path / "f"),
            timeout=120)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "mission" in r.stderr.lower() and "Traceback" not in r.stderr


def test_plain_pymavlink_drives_offboard_and_the_vehicle_follows(vehicles):
    """A ground station written against pymavlink alone: stream setpoints, switch to OFFBOARD, watch it fly."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    conn = vehicles.start(1, (0, 0, 30), ["--param", "SIM_DYNAMICS=1"])
    m = mavutil.mavlink_connection(conn, source_system=255, source_component=190)
    try:
        end = time.monotonic() + 30
        hb = None
        while hb is None and time.monotonic() < end:
            m.mav.heartbeat_send(6, 8, 0, 0, 4)
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        assert hb is not None, "no heartbeat"
        mav = m.mav
        mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.result == 0
        mask = 0b0000_1111_1111_1000  # position only (velocity, acceleration, yaw, yaw rate ignored)
        target_ned = (20.0, 10.0, -30.0)  # 20 m north, 10 m east, 30 m up
        t_start = time.monotonic()
        switched = False
        last_pos = None
        deadline = t_start + 25
        while time.monotonic() < deadline:
            now = time.monotonic()
            mav.set_position_target_local_ned_send(int((now - t_start) * 1000), 1, 1,
                                                   mavutil.mavlink.MAV_FRAME_LOCAL_NED, mask, *target_ned,
                                                   0, 0, 0, 0, 0, 0, 0, 0)
            if not switched and now - t_start > 1.5:  # PX4: stream ~1 s before switching
                mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                                      mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0, 0, 0, 0, 0)
                ack, ack_end = None, time.monotonic() + 3
                while ack is None and time.monotonic() < ack_end:  # keep streaming: OFFBOARD starts the loss timer
                    ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.05)
                    mav.set_position_target_local_ned_send(int((time.monotonic() - t_start) * 1000), 1, 1,
                                                           mavutil.mavlink.MAV_FRAME_LOCAL_NED, mask, *target_ned,
                                                           0, 0, 0, 0, 0, 0, 0, 0)
                assert ack is not None and ack.command == mavutil.mavlink.MAV_CMD_DO_SET_MODE and ack.result == 0
                switched = True
            msg = m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.05)
            if msg is not None:
                last_pos = (msg.x, msg.y, msg.z)
                if switched and math.dist(last_pos, target_ned) < 0.5:
                    break
            time.sleep(0.05)
        assert switched and last_pos is not None
        assert math.dist(last_pos, target_ned) < 0.5, last_pos
        hb, end = None, time.monotonic() + 5  # keep streaming while waiting: silence > COM_OF_LOSS_T = failsafe
        while hb is None and time.monotonic() < end:
            mav.set_position_target_local_ned_send(int((time.monotonic() - t_start) * 1000), 1, 1,
                                                   mavutil.mavlink.MAV_FRAME_LOCAL_NED, mask, *target_ned,
                                                   0, 0, 0, 0, 0, 0, 0, 0)
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
        assert hb is not None and hb.custom_mode == 6 << 16  # still OFFBOARD while the stream goes on
    finally:
        m.close()
