"""On ArduPilot's own SITL (ArduCopter 4.5.7): run --autopilot ardupilot, the walkthrough of docs/ardupilot.md
against copters and payloads started by hand, and what reaches an autopilot's link.

The binary is found through $A2G_ARDUPILOT_SITL or ../shared/ardupilot-sitl/bin/arducopter (beside the
repository); without it every test here skips with the reason.  The copters run at --speedup 4, so a
flight (boot, take-off, the legs, T = 12 s, landing) takes about 90 s of wall time.
"""

from __future__ import annotations

import json
import os
import re
import select
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _sitl() -> Path | None:
    for p in (os.environ.get("A2G_ARDUPILOT_SITL"), ROOT.parent / "shared" / "ardupilot-sitl" / "bin" / "arducopter"):
        if p and Path(p).is_file() and os.access(p, os.X_OK):
            return Path(p)
    return None


SITL = _sitl()
pytestmark = pytest.mark.skipif(SITL is None, reason="no ArduCopter SITL binary ($A2G_ARDUPILOT_SITL or "
                                                     "../shared/ardupilot-sitl/bin/arducopter)")
SPEEDUP = 4


def _env():
    env = dict(os.environ, A2G_ARDUPILOT_SITL=str(SITL))
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    return env


def _no_sitl_left(workdir: Path) -> None:
    """No arducopter or payload process of this test is still running."""
    out = subprocess.run(["ps", "-eo", "pid,args"], capture_output=True, text=True).stdout
    left = [line for line in out.splitlines() if str(workdir) in line and ("arducopter" in line or "payload" in line)]
    assert not left, left


@pytest.fixture(scope="module")
def ardupilot_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ap-run") / "case1"
    cmd = [sys.executable, "-m", "sim.cli", "run", "missions/case1-ardupilot.yaml", "-o", str(out), "--autopilot",
           "ardupilot", "--sitl", str(SITL), "--speedup", str(SPEEDUP), "--no-other-mode-cost", "--quiet"]
    r = subprocess.run(cmd, cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=900)
    return r, out


#: what a flight at --speedup 4 on a loaded 2-core CI machine may fail: the tracking.  The GCS's wall-clock
#: jitter lasts 4x longer in vehicle time there (slots up to ~2.6 m off measured), so these tests judge every
#: other promise exactly and the tracking only grossly; the acceptance figures (1.0 m, 100 ms, 0.5 %) are
#: flown in real time by benchmarks/ardupilot_flights.py (docs/ardupilot.md, "Measured")
TRACKING = ("slot_position_error_", "slot_timing_error_", "max_speed_", "asr_flown_vs_planned")
#: a SITL at 4x that falls behind its rate (starved of CPU: it never catches up) flies setpoints meant for up to
#: ~0.45 s later (the stream's 0.2 s TIMESYNC resync plus half a slot) before the GCS re-anchors its clock: at
#: case1-ardupilot's 15 m/s that is 6.75 m on top of the 1.0 m tracking (4.39 m measured on an idle 2-core
#: machine).  A wrong frame, t0 or take-off is tens of metres off
GROSS = {"max_slot_position_error_m": 15.0 * 0.45 + 1.0, "max_slot_timing_error_s": 0.5}


def _judge_flight(rc: int, out: Path, report: Path, log: str) -> dict:
    """The flight's report: exit 0, or exit 1 with only tracking checks failed and the tracking within GROSS; the
    ASR within 2 %."""
    assert rc in (0, 1), log
    assert report.exists(), log
    rep = json.loads(report.read_text())
    failed = list(rep["failed"])
    assert (rc == 0) == rep["passed"] == (not failed), (rc, failed, log)
    assert all(f.startswith(TRACKING) for f in failed), (failed, log)
    pvf = rep["planned_vs_flown"]
    for key, limit in GROSS.items():
        assert pvf[key] <= limit, (key, pvf[key], log)
    assert abs(pvf["asr_rel_error"]) <= 0.02, (pvf["asr_rel_error"], log)
    assert rep["verified_from"] == "onboard log"
    return rep


def test_run_flies_case1_ardupilot_on_two_arducopter_sitl_copters(ardupilot_run):
    r, out = ardupilot_run
    rep = _judge_flight(r.returncode, out, out / "report.json", r.stdout[-4000:] + r.stderr[-3000:])
    assert rep["autopilot"] == {"alice": "ardupilot", "jack": "ardupilot"}
    checks = {c["name"]: c for c in rep["verification"]["checks"]}
    for u in ("alice", "jack"):
        assert checks[f"beam_slot_schedule_{u}"]["passed"]  # the payload's own log: every slot switched on time
        assert checks[f"mission_readback_{u}"]["passed"] and "as ardupilot stores them" in checks[f"mission_readback_{u}"]["detail"]
        assert checks[f"offboard_held_{u}"]["passed"] and checks[f"no_crash_{u}"]["passed"]
        assert set(rep["ground"]["params_set"][u]) == {"WPNAV_SPEED", "WPNAV_ACCEL", "PSC_JERK_XY", "ANGLE_MAX", "WPNAV_JERK"}
        assert (out / f"flightlog-{u}.BIN").stat().st_size > 100_000 and (out / f"beamlog-{u}.BIN").exists()
        assert list((out / f"sitl-{u}" / "logs").glob("*.BIN"))  # the copter's own full log stays in OUT
    assert checks["min_separation_3d"]["passed"] and checks["sensing_margin_min"]["passed"]
    assert rep["ground"]["approach"]["min_separation_m"] >= 20.0
    _no_sitl_left(out)


def _walkthrough() -> str:
    text = (ROOT / "docs" / "ardupilot.md").read_text()
    m = re.search(r"```sh\n(# the walkthrough \(tests/test_ardupilot_sitl\.py runs this block\)\n.*?)```", text, re.S)
    assert m, "docs/ardupilot.md has no walkthrough block"
    return m.group(1)


def test_the_walkthrough_flies_copters_and_payloads_started_by_hand(tmp_path):
    """docs/ardupilot.md's commands as they stand: SITL by hand, `a2g-isac payload` twice, plan, upload, fly."""
    out = tmp_path / "by-hand"
    env = dict(_env(), OUT=str(out), SPEEDUP=str(SPEEDUP))
    r = subprocess.run(["bash", "-euo", "pipefail", "-c", _walkthrough()], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=900)
    # fly is the block's last command: exit 1 with its report written is the flight's verdict, judged as above
    rep = _judge_flight(r.returncode, out, out / "fly" / "report.json", r.stdout[-4000:] + r.stderr[-3000:])
    assert all(rep["autopilot"][u] == "ardupilot" for u in ("alice", "jack"))
    _no_sitl_left(out)


class _Recorder:
    """A UDP relay GCS <-> autopilot that keeps the message id of every MAVLink 2 frame going to the autopilot."""

    def __init__(self, autopilot_port: int):
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", autopilot_port))  # SITL's SERIAL0 sends here (udpclient)
        self.gcs = self.sitl = None
        self.to_autopilot: list[int] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    @property
    def port(self) -> int:
        return self.front.getsockname()[1]

    def _run(self):
        while not self.stop.is_set():
            r, _, _ = select.select([self.front, self.back], [], [], 0.05)
            for s in r:
                data, addr = s.recvfrom(65535)
                if s is self.back:
                    self.sitl = addr
                    if self.gcs is not None:
                        self.front.sendto(data, self.gcs)
                else:
                    self.gcs = addr
                    i = 0
                    while i + 10 <= len(data):  # frames: 0xFD len incompat compat seq sys comp msgid(3)
                        if data[i] != 0xFD:
                            i += 1
                            continue
                        n = data[i + 1]
                        self.to_autopilot.append(data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16)
                        i += 12 + n + (13 if data[i + 2] & 1 else 0)
                    if self.sitl is not None:
                        self.back.sendto(data, self.sitl)

    def close(self):
        self.stop.set()
        self.thread.join(2.0)
        self.front.close()
        self.back.close()


def test_upload_sends_the_autopilot_only_common_dialect_and_it_stores_the_mission(tmp_path):
    """`a2g-isac upload` of a single-UAV plan through a recording relay: every frame that reached the autopilot is a
    common-dialect message (the table went to the payload's own link), and a plain pymavlink read-back of the
    autopilot's mission equals what ArduCopter stores for the upload."""
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common

    from mavlink_bridge.autopilots import profile_for
    from mavlink_bridge.items import MissionItem
    from mavlink_bridge.mission_encoding import encode_mission
    from planner.plan import load_plan
    from sim.sitl import free_instance, payload_port

    env = _env()
    r = subprocess.run([sys.executable, "-m", "sim.cli", "plan", "missions/case1-ardupilot.yaml", "-o", str(tmp_path),
                        "--scheme", "single_uav", "--quiet"], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    plan_file = tmp_path / "plan-single_uav.json"
    inst = free_instance(first=30)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    sitl_port = s.getsockname()[1]
    s.close()
    relay = _Recorder(sitl_port)
    pay = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    pay.bind(("127.0.0.1", 0))
    pay_port = pay.getsockname()[1]
    pay.close()
    work = tmp_path / "alice"
    work.mkdir()
    defaults = os.environ.get("A2G_ARDUPILOT_DEFAULTS") or str(SITL.parent.parent / "copter.parm")
    procs = [subprocess.Popen([str(SITL), "--model", "+", "--speedup", str(SPEEDUP), "--instance", str(inst), "--sysid", "1",
                               "--home", "-35.36344125,149.16523,584,0", "--defaults", defaults, "--wipe", "--serial0",
                               f"udpclient:127.0.0.1:{sitl_port}", "--serial1", "tcp:2"], cwd=work,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)]
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "sim.cli", "payload", "--sysid", "1", "--connect",
                                       f"udpout:127.0.0.1:{pay_port}", "--autopilot",
                                       f"tcp:127.0.0.1:{payload_port(inst)}", "--clock-rate", str(SPEEDUP)],
                                      cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      start_new_session=True))
        r = subprocess.run([sys.executable, "-m", "sim.cli", "upload", str(plan_file), "--alice",
                            f"udpout:127.0.0.1:{relay.port}", "--alice-payload", f"udpin:127.0.0.1:{pay_port}"],
                           cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
        assert "verified" in r.stdout
        sent = set(relay.to_autopilot)
        assert sent and sent <= set(common.mavlink_map), sorted(sent - set(common.mavlink_map))
        assert not any(i >= 10650000 for i in sent)
        # a plain pymavlink read-back through the relay
        m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{relay.port}", source_system=255, source_component=190)
        m.mav.heartbeat_send(6, 8, 0, 0, 4)
        m.wait_heartbeat(timeout=20)
        m.mav.mission_request_list_send(1, 1, 0)
        count = m.recv_match(type="MISSION_COUNT", blocking=True, timeout=10).count
        got = []
        for seq in range(count):
            m.mav.mission_request_int_send(1, 1, seq, 0)
            got.append(MissionItem.from_message(m.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=10)))
        m.mav.mission_ack_send(1, 1, 0, 0)
        m.close()
        plan = load_plan(plan_file)
        assert profile_for("ardupilot").compare_mission(encode_mission(plan, "alice", home_at_seq0=True), got,
                                                        skip_seq0=True) == []
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
        relay.close()
