"""Loopback UDP layer: `a2g-isac run` end to end, a garbage flood, signing, and MAVProxy as a ground station.

Real processes and sockets on 127.0.0.1 only; every wait is bounded; every process is stopped.
"""

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from mavlink_bridge import dialect
from mavlink_bridge.link import GroundStation, VehicleLink
from mavlink_bridge.mission_protocol import Timeouts

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable


def a2g(*args, timeout=120, cwd=None):
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([PY, "-m", "sim.cli", *args], capture_output=True, text=True, timeout=timeout, cwd=cwd or ROOT,
                          env=env)


def _report(out):
    return json.loads((out / "report.json").read_text())


def _tlog_types(path):
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    dialect.register_with_mavutil()  # pymavlink's own tools then decode the table messages too
    log = mavutil.mavlink_connection(str(path))
    types = set()
    for _ in range(200_000):
        msg = log.recv_match()
        if msg is None:
            break
        types.add(msg.get_type())
    return types


@pytest.fixture(scope="module")
def offboard_run(tmp_path_factory):
    """One offboard flight of case1-flyable on the multirotor (the defaults) with 20 % of the setpoint
    datagrams dropped: shared by every assertion about offboard `run` (a flight takes T = 10 s at 1x).

    At 50 Hz: PX4 holds the last setpoint, so each lost one ages the setpoint in use by a period;
    at 20 Hz with 20 % loss the lag reaches ~0.55 m at 18 m/s (docs/sim.md), at 50 Hz ~0.2 m.
    The clean 20 Hz default is flown by tests/test_fly.py."""
    out = tmp_path_factory.mktemp("offboard") / "case1-flyable"
    t = time.monotonic()
    r = a2g("run", str(ROOT / "missions" / "case1-flyable.yaml"), "-o", str(out), "--scheme", "fhf",
            "--drop-setpoints", "0.2", "--setpoint-rate", "50", timeout=300)
    return r, out, time.monotonic() - t


def test_offboard_run_passes_from_the_onboard_logs_with_a_fifth_of_the_setpoints_dropped(offboard_run):
    r, out, wall = offboard_run
    assert r.returncode == 0, r.stdout + r.stderr
    rep = _report(out)
    assert rep["control"] == "offboard" and rep["dynamics"] == "multirotor" and rep["speedup"] == 1.0
    assert rep["verified_from"] == "onboard log" and rep["passed"] and rep["failsafe"] is None
    ver = rep["verification"]
    assert ver["asr_rel_error"] < 0.01
    checks = {c["name"]: c for c in ver["checks"]}
    for u in ("alice", "jack"):
        assert checks[f"slot_position_error_{u}"]["value"] <= 0.5
        assert checks[f"slot_position_error_{u}"]["limit"] == 0.5
        assert checks[f"beam_slot_schedule_{u}"]["passed"] and checks[f"offboard_held_{u}"]["passed"]
        assert checks[f"timesync_{u}"]["value"] < 0.010
        assert checks[f"log_gap_{u}"]["value"] <= 0.021  # 50 Hz onboard log
        assert not checks[f"telemetry_gap_{u}"]["required"]  # the live telemetry can no longer fail a run
        s = rep["offboard_streams"][u]
        assert s["rate_hz"] == 50.0 and s["offboard_acked_s"] < rep["t0_s"] and not s["failsafe"]
        assert 0.12 < s["dropped"] / (s["sent"] + s["dropped"]) < 0.28
        assert abs(rep["timesync"][u]["error_s"]) < 0.010
        from sim.flightlog import read_flight_log

        flog = read_flight_log((out / f"flightlog-{u}.BIN").read_bytes())  # the log since arming, 50 Hz
        assert flog.period_s == 0.02 and float(np.max(np.diff(flog.t_s))) <= 0.021 and flog.armed.all()
        assert len(flog) >= 10.0 / 0.02  # covers at least the T = 10 s flight
    assert "TIMESYNC alice: offset" in r.stdout
    assert rep["other_mode_cost"]["control"] == "mission"
    assert {"SET_POSITION_TARGET_LOCAL_NED", "TIMESYNC", "LOG_ENTRY", "LOG_DATA", "MISSION_ITEM_INT",
            "A2G_BEAM_TABLE_ENTRY"} <= _tlog_types(out / "gcs.tlog")
    print(f"run took {wall:.1f} s")  # reported, not asserted: a busy machine may be slower


def test_offboard_stream_cut_longer_than_com_of_loss_t_fails_safe_to_hold_and_the_run_fails(tmp_path):
    out = tmp_path / "cut"
    r = a2g("run", str(ROOT / "missions" / "case1-flyable.yaml"), "-o", str(out), "--scheme", "fhf",
            "--cut-stream", "3", "--no-other-mode-cost", timeout=300)
    assert r.returncode == 1, r.stdout + r.stderr
    rep = _report(out)
    assert not rep["passed"] and set(rep["failsafe"]) == {"alice", "jack"}
    assert "FAILSAFE" in rep["failsafe"]["alice"] and "onboard log" in rep["failsafe"]["alice"]
    assert "FAILSAFE alice" in r.stdout
    for u in ("alice", "jack"):
        s = rep["offboard_streams"][u]
        assert s["failsafe"] and s["cut"] > 100  # cut at t0 + 3 s for good: ~8 s of setpoints never sent
        # left offboard after COM_OF_LOSS_T (1 s) of silence
        assert 3.9 <= s["left_offboard"][0][0] - rep["t0_s"] <= 4.6


def test_mission_control_on_the_ideal_point_mass_passes(tmp_path):
    out = tmp_path / "mission"
    r = a2g("run", str(ROOT / "missions" / "case1.yaml"), "-o", str(out), "--scheme", "fhf", "--control", "mission",
            "--dynamics", "ideal", "--no-other-mode-cost", timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    rep = _report(out)
    assert rep["control"] == "mission" and rep["speedup"] == 10.0 and rep["verified_from"] == "onboard log"
    ver = rep["verification"]
    assert ver["passed"] and ver["asr_rel_error"] < 1e-3
    checks = {c["name"]: c for c in ver["checks"]}
    assert checks["mission_complete_alice"]["passed"] and checks["slot_timing_error_jack"]["value"] < 0.01
    for f in ("plan-fhf.json", "gcs.tlog", "flown-tracks.png", "flown-rates.png"):
        assert (out / f).stat().st_size > 0
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "MISSION_ITEM_INT", "MISSION_ACK", "COMMAND_ACK",
            "A2G_BEAM_TABLE_ENTRY", "A2G_BEAM_TABLE_ACK"} <= _tlog_types(out / "gcs.tlog")


def test_run_rejects_an_unknown_scheme_with_a_one_line_error(tmp_path):
    r = a2g("run", str(ROOT / "missions" / "case1.yaml"), "-o", str(tmp_path), "--scheme", "nope")
    assert r.returncode == 2 and "--scheme" in r.stderr and "Traceback" not in r.stderr
    r = a2g("run", str(ROOT / "missions" / "case1.yaml"), "-o", str(tmp_path), "--control", "mission",
            "--drop-setpoints", "0.2")
    assert r.returncode == 2 and "--drop-setpoints" in r.stderr and "Traceback" not in r.stderr
    r = a2g("run", str(ROOT / "missions" / "case1.yaml"), "-o", str(tmp_path), "--cut-stream", "x")
    assert r.returncode == 2 and "--cut-stream" in r.stderr


class Vehicle:
    """One `a2g-isac vehicle` process sending to a GCS link of ours (udpout -> our udpin)."""

    def __init__(self, link_port, sysid=1, extra=()):
        cmd = [PY, "-m", "sim.cli", "vehicle", "--sysid", str(sysid), "--connect", f"udpout:127.0.0.1:{link_port}",
               "--speedup", "20", "--start=0,0,50", "--log-level", "WARNING", *extra]
        self.p = subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE)

    def stop(self):
        if self.p.poll() is None:
            self.p.terminate()
            try:
                self.p.wait(5)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()
        return self.p.returncode


def _mission():
    from mavlink_bridge.items import MissionItem

    return [MissionItem(i, 3, 16, param2=0.5, x=int(-353632610 + 300 * i), y=1491652300, z=50.0) for i in range(5)]


def test_ten_thousand_garbage_datagrams_do_not_stop_the_vehicle(tmp_path):
    from mavlink_bridge import mission

    link = VehicleLink("v", "udpin:127.0.0.1:0", 1)
    v = Vehicle(link.transport.local_port)
    try:
        with GroundStation([link]) as gs:
            gs.pump(15.0, until=lambda: link.ready)
            assert link.ready, "no heartbeat"
            peer = link.transport.peer
            rng = np.random.default_rng(5)
            good = dialect.pack(dialect.codec(255, 190), dialect.load().MAVLink_mission_count_message(1, 1, 3, 0))
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            t_end = time.monotonic() + 60
            for i in range(10_000):
                kind = i % 4
                if kind == 0:
                    data = bytes(rng.integers(0, 256, int(rng.integers(1, 400)), dtype=np.uint8))
                elif kind == 1:  # a valid frame with flipped bits
                    b = bytearray(good)
                    b[int(rng.integers(0, len(b)))] ^= 1 << int(rng.integers(0, 8))
                    data = bytes(b)
                elif kind == 2:  # truncated
                    data = good[: int(rng.integers(1, len(good)))]
                else:  # MAVLink 2 header with random id / length / payload
                    data = b"\xfd" + bytes(rng.integers(0, 256, int(rng.integers(9, 280)), dtype=np.uint8))
                sock.sendto(data, peer)
                if i % 200 == 0:
                    gs.pump(0.005)
                assert time.monotonic() < t_end
            sock.close()
            seen = []
            gs.pump(3.0, on_message=lambda n, m: seen.append(m.get_type()), until=lambda: "HEARTBEAT" in seen)
            assert "HEARTBEAT" in seen
            res = gs.run({"v": [lambda: mission.upload_op(_mission(), (1, 1))]}, deadline_s=30)
            assert res["v"][-1].outcome.ok, res["v"][-1].outcome.message()
        assert v.p.poll() is None, "vehicle died"
    finally:
        code = v.stop()
        err = v.p.stderr.read().decode()
    assert code == 0, err
    assert "Traceback" not in err


def test_a_signed_vehicle_obeys_only_signed_commands(tmp_path):
    from mavlink_bridge.command import arm_op
    from mavlink_bridge.signing import Signing

    key = bytes(range(32))
    kf = tmp_path / "key.bin"
    kf.write_bytes(key)
    unsigned = VehicleLink("v", "udpin:127.0.0.1:0", 1)
    v = Vehicle(unsigned.transport.local_port, extra=("--signing-key", str(kf)))
    try:
        with GroundStation([unsigned]) as gs:
            gs.pump(15.0, until=lambda: unsigned.ready)
            assert unsigned.ready  # heartbeats flow even to a GCS without the key
            fast = Timeouts(default_s=0.3, item_s=0.1, retries=1)
            res = gs.run({"v": [lambda: arm_op((1, 1), timeouts=fast)]}, deadline_s=10)
            assert not res["v"][-1].outcome.ok  # no ACK to an unsigned command
        v.stop()
        signed = VehicleLink("s", "udpin:127.0.0.1:0", 1, signing=Signing(key, 0))
        v = Vehicle(signed.transport.local_port, extra=("--signing-key", str(kf)))
        with GroundStation([signed]) as gs:
            gs.pump(15.0, until=lambda: signed.ready)
            res = gs.run({"s": [lambda: arm_op((1, 1))]}, deadline_s=20)
            assert res["s"][-1].outcome.ok, res["s"][-1].outcome.message()
    finally:
        v.stop()


def _free_udp_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class _Console:
    """MAVProxy's stdout, read by a thread; wait_for() polls it with a deadline."""

    def __init__(self, proc):
        self.lines = []
        self.proc = proc
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line)

    def wait_for(self, text, timeout=20.0, since=0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any(text in line for line in self.lines[since:]):
                return True
            time.sleep(0.05)
        return False

    def send(self, cmd):
        self.proc.stdin.write(cmd + "\n")
        self.proc.stdin.flush()


WPL = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t-35.363261\t149.165230\t584.000000\t1
1\t0\t3\t22\t0\t0\t0\t0\t-35.363261\t149.165230\t30.000000\t1
2\t0\t3\t178\t1\t8\t-1\t0\t0\t0\t0\t1
3\t0\t3\t16\t0\t1\t0\t0\t-35.362900\t149.165600\t30.000000\t1
4\t0\t3\t16\t2\t1\t0\t0\t-35.362700\t149.165900\t40.000000\t1
"""


def _wpl_rows(text):
    rows = [line.split() for line in text.strip().splitlines()[1:]]
    return np.array([[float(x) for x in r] for r in rows])


def test_mavproxy_loads_lists_arms_starts_and_sees_the_vehicle_move(tmp_path):
    pytest.importorskip("MAVProxy")
    mavproxy = Path(PY).with_name("mavproxy.py")
    if not mavproxy.exists():
        pytest.skip("mavproxy.py not installed")
    port = _free_udp_port()
    (tmp_path / "mission.txt").write_text(WPL)
    veh = subprocess.Popen([PY, "-m", "sim.cli", "vehicle", "--sysid", "1", "--connect", f"udpout:127.0.0.1:{port}",
                            "--speedup", "10", "--log-level", "WARNING"], cwd=ROOT, stdin=subprocess.DEVNULL,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    mp = subprocess.Popen([PY, str(mavproxy), f"--master=udpin:127.0.0.1:{port}", "--nowait", "--no-state"],
                          cwd=tmp_path, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True, bufsize=1)
    con = _Console(mp)
    try:
        assert con.wait_for("online system 1", 30), "".join(con.lines)
        con.send(f"wp load {tmp_path / 'mission.txt'}")
        assert con.wait_for("ACCEPTED", 20), "".join(con.lines)
        con.send(f"wp save {tmp_path / 'back.txt'}")
        assert con.wait_for("Saved 5 waypoints", 20), "".join(con.lines)
        assert np.allclose(_wpl_rows((tmp_path / "back.txt").read_text()), _wpl_rows(WPL), atol=1e-6)
        con.send("status GLOBAL_POSITION_INT")
        con.send("arm throttle")
        assert con.wait_for("ARM_DISARM: ACCEPTED", 15), "".join(con.lines)
        con.send("long MISSION_START 0 0")
        assert con.wait_for("MISSION_START: ACCEPTED", 15), "".join(con.lines)
        assert con.wait_for("waypoint 3", 30), "".join(con.lines)  # MAVProxy announces MISSION_CURRENT changes
        n0 = len(con.lines)
        con.send("status GLOBAL_POSITION_INT")
        assert con.wait_for("lat :", 10, since=n0), "".join(con.lines)
        start_lat = -353632610
        lats = [int(line.split("lat :")[1].split(",")[0]) for line in con.lines[n0:] if "lat :" in line]
        assert lats and lats[-1] != start_lat  # it moved
    finally:
        try:
            con.send("exit")
        except (BrokenPipeError, OSError):
            pass
        for p in (mp, veh):
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.terminate()
                try:
                    p.wait(5)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        if veh.poll() is None:
            veh.terminate()


def _children(pid):
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc")
def test_ctrl_c_during_run_stops_both_vehicles(tmp_path):
    import signal

    p = subprocess.Popen([PY, "-m", "sim.cli", "run", str(ROOT / "missions" / "case1.yaml"), "-o", str(tmp_path),
                          "--scheme", "fhf", "--speedup", "1"], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        kids = []
        end = time.monotonic() + 60
        while time.monotonic() < end and len(kids) < 2:
            kids = _children(p.pid)
            time.sleep(0.1)
        assert len(kids) == 2, "vehicles not started"
        time.sleep(3.0)  # inside the flight at real-time speed
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, err
    time.sleep(0.2)
    assert not [k for k in kids if Path(f"/proc/{k}").exists() and "Z" not in (Path(f"/proc/{k}") / "stat").read_text().split()[2]]


def test_readme_main_job_case1_flyable_with_the_defaults_passes(tmp_path):
    """The README's first command: the fast scheme, offboard control, multirotor dynamics, 20 Hz
    (issue "Real flight": flown ASR within 0.5 % of planned, every slot within 0.5 m and 50 ms)."""
    out = tmp_path / "out"
    r = a2g("run", str(ROOT / "missions" / "case1-flyable.yaml"), "-o", str(out), "--no-other-mode-cost", timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    rep = _report(out)
    ver = rep["verification"]
    assert rep["scheme"] == "fast" and ver["passed"]
    assert ver["asr_rel_error"] < 0.005
    checks = {c["name"]: c for c in ver["checks"]}
    for u in ("alice", "jack"):
        assert checks[f"slot_position_error_{u}"]["value"] <= 0.5
        assert checks[f"slot_timing_error_{u}"]["value"] <= 0.05
        assert checks[f"offboard_held_{u}"]["value"] == 0
    plan = json.loads((out / "plan-fast.json").read_text())
    assert plan["version"] == 2 and plan["reference"]["kind"] == "cubic"
    assert plan["summary"]["max_accel_mps2"] <= 5.0 * (1 + 1e-6) and plan["summary"]["max_jerk_mps3"] <= 10.0 * (1 + 1e-6)
