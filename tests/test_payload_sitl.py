"""The payload process against ArduPilot's own autopilot: ArduCopter SITL (``../shared/ardupilot-sitl``, or the
binary named by ``A2G_ARDUPILOT_SITL``), skipped with a reason when it is absent.

SITL runs detached in a temporary directory with ``--serial0 udpclient`` to the test's ground station and
``--serial1 tcp:2`` (its second serial port, TCP 5762 + 10 x instance) for the payload, on an instance whose
ports are free (other tests and flights run SITL copters on this machine too).  The payload must sync
its clock to SITL's TIMESYNC: its estimate of the autopilot clock is compared with the ground station's own
TIMESYNC map of the same autopilot.  No flying; SITL and the payload are stopped by PID in a finally.
"""

import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from mavlink_bridge.link import GroundStation, VehicleLink
from mavlink_bridge.payload_client import StatusWatchOp, read_payload_log
from mavlink_bridge.timesync import TimesyncOp

ROOT = Path(__file__).resolve().parents[1]
SYS = 7


def free_instance(first: int = 20, count: int = 40) -> int:
    """A SITL instance whose ports are free now: TCP 5760 + 10 I (+2, +3) and UDP 5501 + 10 I, 9005 + 10 I, all
    on 0.0.0.0 as SITL binds them (without SO_REUSEADDR, so a port in TIME_WAIT counts as taken).  Instances 0..19
    are left to flights and other tests; the search starts at a point given by the process id."""
    start = os.getpid() % count
    for k in range(count):
        inst = first + (start + k) % count
        socks = []
        try:
            for port, kind in ((5760, socket.SOCK_STREAM), (5762, socket.SOCK_STREAM), (5763, socket.SOCK_STREAM),
                               (5501, socket.SOCK_DGRAM), (9005, socket.SOCK_DGRAM)):
                socks.append(socket.socket(socket.AF_INET, kind))
                socks[-1].bind(("0.0.0.0", port + 10 * inst))
            return inst
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    pytest.skip(f"no free ArduCopter SITL instance in {first}..{first + count - 1}")


def sitl_binary() -> Path | None:
    path = Path(os.environ.get("A2G_ARDUPILOT_SITL") or ROOT.parent / "shared" / "ardupilot-sitl" / "bin" / "arducopter")
    return path if path.is_file() and os.access(path, os.X_OK) else None


SITL = sitl_binary()
pytestmark = pytest.mark.skipif(SITL is None, reason="ArduCopter SITL not found (set A2G_ARDUPILOT_SITL or build "
                                                     "../shared/ardupilot-sitl/bin/arducopter)")


def _stop(proc, sig=signal.SIGTERM, timeout_s=10.0):
    if proc is None or proc.poll() is not None:
        return None if proc is None else proc.returncode
    proc.send_signal(sig)
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait(5.0)


def test_the_payload_syncs_its_clock_to_arducopter_sitl(tmp_path):
    parm = SITL.parent.parent / "copter.parm"
    instance = free_instance()
    gcs = VehicleLink("sitl", "udpin:127.0.0.1:0", SYS, 1)
    pay = VehicleLink("payload", "udpin:127.0.0.1:0", SYS, 191)
    sitl = payload = None
    with open(tmp_path / "sitl.out", "w") as sitl_out, open(tmp_path / "payload.err", "w") as payload_err:
        try:
            sitl = subprocess.Popen(
                [str(SITL), "--model", "+", "--speedup", "1", "--instance", str(instance), "--sysid", str(SYS),
                 "--home", "-35.363261,149.165230,584,0", "--defaults", str(parm), "--wipe",
                 "--serial0", f"udpclient:127.0.0.1:{gcs.transport.local_port}", "--serial1", "tcp:2"],
                cwd=tmp_path, stdin=subprocess.DEVNULL, stdout=sitl_out, stderr=subprocess.STDOUT,
                start_new_session=True, close_fds=True)
            payload = subprocess.Popen(
                [sys.executable, "-m", "sim.cli", "payload", "--sysid", str(SYS),
                 "--connect", f"udpout:127.0.0.1:{pay.transport.local_port}",
                 "--autopilot", f"tcp:127.0.0.1:{5762 + 10 * instance}", "--log-dir", str(tmp_path / "logs")],
                cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=payload_err,
                start_new_session=True)
            with GroundStation([gcs, pay]) as gs:
                res = gs.run({"payload": [lambda: StatusWatchOp((SYS, 191), lambda s: s.clock_synced, timeout_s=25.0,
                                                                request_s=0.5)]}, deadline_s=40.0)
                synced = res["payload"][-1].outcome
                assert synced.ok, (synced.message(), (tmp_path / "payload.err").read_text()[-2000:])
                gs.pump(2.0)  # let the payload's window fill past its first samples
                sync = TimesyncOp((SYS, 1), samples=20, interval_s=0.05)
                watch = StatusWatchOp((SYS, 191), lambda s: s.clock_synced, timeout_s=5.0)
                res = gs.run({"sitl": [lambda: sync], "payload": [lambda: watch]}, deadline_s=20.0)
                assert all(r.outcome.ok for rs in res.values() for r in rs), {k: [r.outcome.message() for r in v]
                                                                              for k, v in res.items()}
            st = watch.status
            assert 0 < st.clock_rtt_us < 50_000  # TIMESYNC with SITL over TCP: a few ms (its 400 Hz loop)
            # the GCS's own map of SITL's boot clock, at the moment the STATUS arrived
            gcs_view_s = sync.result.clock.vehicle_s(st.received_s)
            bound_s = st.clock_rtt_us / 2e6 + sync.result.uncertainty_s + 0.005  # both estimates' bounds + transit
            assert -bound_s < gcs_view_s - st.autopilot_time_us / 1e6 < bound_s + 0.05, (
                gcs_view_s, st.autopilot_time_us / 1e6, bound_s)
            assert 1.0 < st.autopilot_time_us / 1e6 < 120.0  # SITL's boot clock: seconds since it started
        finally:
            rc_payload = _stop(payload)
            _stop(sitl)
            gcs.close()
            pay.close()
    assert rc_payload == 0
    (log,) = (tmp_path / "logs").glob("payload-sysid7-*.BIN")
    got = read_payload_log(log)
    assert len(got.clock) >= 5 and len(got.position) >= 5  # TIMESYNC replies and GLOBAL_POSITION_INT came
    lat = got.position[:, 1]
    assert ((lat == 0) | (abs(lat + 35.363261) < 1e-3)).all()  # 0 until SITL's EKF has a fix, then home
