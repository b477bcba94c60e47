"""The `a2g-isac payload` process on real UDP sockets (127.0.0.1 only): a fake autopilot on a boot clock of its
own, the payload as a subprocess, and a GroundStation that uploads a plan's table, schedules it, waits and
downloads the payload's DataFlash log.  Every loop and wait is bounded in time; processes are stopped by PID.
"""

import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from mavlink_bridge import dialect
from mavlink_bridge.beam_table import download_op, upload_op
from mavlink_bridge.link import GroundStation, VehicleLink
from mavlink_bridge.log_client import LogFetchOp
from mavlink_bridge.payload import A2G_MSG_IDS
from mavlink_bridge.payload_client import ScheduleOp, StatusWatchOp, read_payload_log
from mavlink_bridge.transfer_results import Timeouts

ROOT = Path(__file__).resolve().parents[1]
M = dialect.load()
SYS = 4
BOOTED_S = 42.125  # the fake autopilot booted this long before the test started its clock


class FakeAutopilot:
    """A UDP autopilot (thread): boot clock = monotonic - its epoch; answers TIMESYNC and SET_MESSAGE_INTERVAL,
    streams GLOBAL_POSITION_INT at 10 Hz and HEARTBEAT at 1 Hz to whoever talked to it last."""

    def __init__(self):
        self.epoch = time.monotonic() - BOOTED_S
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.codec, self.rx = dialect.codec(SYS, 1), dialect.codec(0, 0)
        self.received, self.peer, self.position = [], None, False
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def clock_s(self, mono=None):
        return (time.monotonic() if mono is None else mono) - self.epoch

    def _send(self, msg):
        if self.peer is not None:
            self.sock.sendto(dialect.pack(self.codec, msg), self.peer)

    def _serve(self):
        next_pos = next_hb = 0.0
        while not self.stop.is_set():
            r, _, _ = select.select([self.sock], [], [], 0.01)
            if r:
                data, self.peer = self.sock.recvfrom(65535)
                now = time.monotonic()
                for msg in dialect.parse(self.rx, data):
                    self.received.append(msg)
                    if msg.get_type() == "TIMESYNC" and msg.tc1 == 0:
                        self._send(M.MAVLink_timesync_message(int(self.clock_s(now) * 1e9), msg.ts1))
                    elif msg.get_type() == "COMMAND_LONG" and msg.command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
                        self.position |= int(msg.param1) == 33
                        self._send(M.MAVLink_command_ack_message(msg.command, 0, 0, 0, msg.get_srcSystem(),
                                                                 msg.get_srcComponent()))
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 1.0
                self._send(M.MAVLink_heartbeat_message(2, 3, 0, 0, 3, 3))
            if self.position and now >= next_pos:
                next_pos = now + 0.1
                self._send(M.MAVLink_global_position_int_message(int(self.clock_s(now) * 1e3), -353632610,
                                                                 1491652300, 584000, 0, 0, 0, 0, 0))

    def close(self):
        self.stop.set()
        self.thread.join(5.0)
        self.sock.close()


@pytest.fixture(scope="module")
def plan_table():
    from planner.scenario import load_scenario
    from planner.schemes import get_scheme

    from mavlink_bridge.uploader import paired_payloads, plan_targets

    plan = get_scheme("fhf").plan(load_scenario(ROOT / "missions" / "case1-flyable.yaml"))
    payloads = paired_payloads(plan, plan_targets(plan, "udpout:127.0.0.1:1", "udpout:127.0.0.1:2"))
    return payloads["alice"].table


def start_payload(tmp_path, gcs_port, autopilot, *extra):
    err = open(tmp_path / "payload.err", "w")
    cmd = [sys.executable, "-m", "sim.cli", "payload", "--sysid", str(SYS), "--connect", f"udpout:127.0.0.1:{gcs_port}",
           "--autopilot", autopilot, "--log-dir", str(tmp_path / "logs"), *extra]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err, stdin=subprocess.DEVNULL,
                            start_new_session=True), err


def stop(proc, timeout_s=10.0):
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:  # pragma: no cover
        proc.kill()
        proc.wait(5.0)
        raise


def test_payload_process_syncs_switches_on_the_autopilots_clock_and_serves_its_log(tmp_path, plan_table):
    table = plan_table
    ap = FakeAutopilot()
    link = VehicleLink("payload", "udpin:127.0.0.1:0", SYS, 191)
    proc, err = start_payload(tmp_path, link.transport.local_port, f"udpout:127.0.0.1:{ap.port}")
    timeouts = Timeouts(default_s=0.5, item_s=0.1, retries=5)
    try:
        with GroundStation([link]) as gs:
            res = gs.run({"payload": [lambda: upload_op(table, (SYS, 191), timeouts=timeouts),
                                      lambda: StatusWatchOp((SYS, 191), lambda s: s.clock_synced and s.table_present,
                                                            timeout_s=10.0, request_s=0.2),
                                      lambda: download_op((SYS, 191), timeouts=timeouts)]}, deadline_s=30.0)
            outcomes = [r.outcome for r in res["payload"]]
            assert [o.ok for o in outcomes] == [True, True, True], [o.message() for o in outcomes]
            status = outcomes[1].meta["status"]
            assert status.plan_id == table.plan_id and 0 < status.clock_rtt_us < 20_000
            down = outcomes[2]
            assert down.items == table.entries and down.meta["plan_id"] == table.plan_id
            assert down.meta["mission_crc32"] == table.mission_crc32 != 0

            # the payload's estimate of the autopilot clock, against the fake autopilot's own
            watch = StatusWatchOp((SYS, 191), timeout_s=2.0)
            gs.run({"payload": [lambda: watch]}, deadline_s=5.0)
            lag_ms = (ap.clock_s(watch.status.received_s) - watch.status.autopilot_time_us / 1e6) * 1e3
            bound_ms = watch.status.clock_rtt_us / 2e3 + 0.05  # the estimate errs by at most half its round trip
            assert -bound_ms < lag_ms < 100.0 + bound_ms, (lag_ms, bound_ms)  # and was sent before it was received

            # a schedule whose t0 has passed: slots 15..20 of 20 remain, switches 0.1, 0.6, ... 2.6 s from now
            dt, n = table.slot_s, table.n_slots
            t0_s = ap.clock_s() + 0.6 - (n - 4) * dt
            sched = ScheduleOp((SYS, 191), table.plan_id, t0_s, dt, n, timeouts=timeouts)
            assert gs.run({"payload": [lambda: sched]}, deadline_s=5.0)["payload"][-1].outcome.ok
            gs.pump(3.0)
            res = gs.run({"payload": [lambda: LogFetchOp((SYS, 191), timeouts=timeouts)]}, deadline_s=30.0)
            fetched = res["payload"][-1].outcome
            assert fetched.ok, fetched.message()
        assert stop(proc) == 0
    finally:
        if proc.poll() is None:
            stop(proc)
        ap.close()
        err.close()

    path = tmp_path / "download.BIN"
    path.write_bytes(fetched.data)
    log = read_payload_log(path)
    t0_us = int(round(t0_s * 1e6))
    sw = log.switches(table.plan_id, t0_us)
    assert sw[:, 1].tolist() == [15, 16, 17, 18, 19, 20, -1]
    bounds = t0_us + np.arange(15, n + 1) * int(round(dt * 1e6))
    # each switch just after its boundary on the payload's estimate of the autopilot clock: typically 0.1-0.2 ms
    # late (the loop wakes at the boundary); a 2-core machine shared with other work may hold a process for tens of ms
    late_ms = (sw[1:, 0] - bounds) / 1e3
    assert (late_ms > 0).all() and np.median(late_ms) < 3.0 and late_ms.max() < 100.0, late_ms
    # ... and that estimate is the fake autopilot's clock: its true offset from the shared monotonic clock is known,
    # and the min-RTT sample's midpoint errs by at most half its round trip
    offset_error_us = log.clock[:, 1] - (-ap.epoch) * 1e6
    assert (np.abs(offset_error_us) <= log.clock[:, 2] / 2 + 50).all() and np.abs(offset_error_us[-1]) < 5000, (
        offset_error_us, log.clock[:, 2])
    assert len(log.position) > 10
    # the log kept on disk is the one served (the download is the snapshot of that moment)
    (on_disk,) = (tmp_path / "logs").glob("payload-sysid4-*.BIN")
    assert on_disk.read_bytes().startswith(fetched.data)
    # only the common dialect went to the autopilot
    assert ap.received and not [m.get_type() for m in ap.received if m.get_msgId() in A2G_MSG_IDS]
    assert {m.get_type() for m in ap.received} <= {"HEARTBEAT", "TIMESYNC", "COMMAND_LONG"}


def test_a_payload_whose_autopilot_cannot_be_reached_exits_1_naming_the_step(tmp_path):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]  # bound, not listening: connections are refused
    try:
        proc, err = start_payload(tmp_path, 9, f"tcp:127.0.0.1:{port}")
        rc = proc.wait(20.0)
        err.close()
    finally:
        s.close()
    text = (tmp_path / "payload.err").read_text().strip().splitlines()
    assert rc == 1 and text[-1].startswith("a2g-isac payload: error: opening the autopilot link: tcp:127.0.0.1:")
    assert "cannot connect" in text[-1]


def test_bad_arguments_exit_2_with_one_line(tmp_path):
    proc, err = start_payload(tmp_path, 14550, "tcp:127.0.0.1:notaport")
    assert proc.wait(20.0) == 2
    err.close()
    (line,) = (tmp_path / "payload.err").read_text().strip().splitlines()
    assert line.startswith("a2g-isac payload: error: --autopilot: connection 'tcp:127.0.0.1:notaport'")
    assert os.listdir(tmp_path) == ["payload.err"]  # nothing created


def test_one_link_through_a_router_carries_both_sides_and_run_payload_stops_on_its_event():
    from mavlink_bridge.payload_process import PayloadOptions, run_payload

    ap = FakeAutopilot()  # plays the router: the payload's only link, with the autopilot behind it
    conn = f"udpout:127.0.0.1:{ap.port}"
    stop, counters = threading.Event(), {}
    thread = threading.Thread(target=lambda: counters.update(run_payload(PayloadOptions(SYS, conn, conn), stop)),
                              daemon=True)
    thread.start()
    try:
        end = time.monotonic() + 10.0
        synced = []
        while time.monotonic() < end and not synced:
            synced = [m for m in list(ap.received) if m.get_type() == "A2G_BEAM_STATUS" and m.flags & 1]
            time.sleep(0.05)
    finally:
        stop.set()
        thread.join(5.0)
        ap.close()
    assert synced and not thread.is_alive()
    assert counters["autopilot_messages"] > 0 and counters["gcs_messages"] == 0  # everything came from (SYS, 1)
    assert abs(synced[-1].autopilot_time_us / 1e6 - ap.clock_s()) < 1.0


def test_with_a_signing_key_the_payload_obeys_only_signed_requests(tmp_path, plan_table):
    from mavlink_bridge.payload_process import PayloadOptions, run_payload
    from mavlink_bridge.signing import Signing

    key = bytes(range(32))
    ap = FakeAutopilot()
    signed = VehicleLink("signed", "udpin:127.0.0.1:0", SYS, 191, signing=Signing(key))
    unsigned = VehicleLink("unsigned", "udpin:127.0.0.1:0", SYS, 191)
    stop, threads, cores = threading.Event(), [], {}
    for link in (signed, unsigned):
        opts = PayloadOptions(SYS, f"udpout:127.0.0.1:{link.transport.local_port}", f"udpout:127.0.0.1:{ap.port}",
                              signing_key=key, signing_state=str(tmp_path / f"{link.name}.state"))
        threads.append(threading.Thread(target=run_payload, args=(opts, stop),
                                        kwargs={"ready": lambda core, links, n=link.name: cores.update({n: core})},
                                        daemon=True))
        threads[-1].start()
    fast = Timeouts(default_s=0.3, item_s=0.05, retries=2)
    try:
        with GroundStation([signed, unsigned]) as gs:
            res = gs.run({name: [lambda: upload_op(plan_table, (SYS, 191), timeouts=fast)]
                          for name in ("signed", "unsigned")}, deadline_s=15.0, attempts=1)
    finally:
        stop.set()
        for t in threads:
            t.join(5.0)
        ap.close()
    assert res["signed"][-1].outcome.ok and cores["signed"].plan_id == plan_table.plan_id
    # an unsigned GCS still hears the payload (its frames are signed, not secret) but cannot give it a table
    assert not res["unsigned"][-1].outcome.ok and cores["unsigned"].table is None
    assert unsigned.heard_target and unsigned.target_signs
