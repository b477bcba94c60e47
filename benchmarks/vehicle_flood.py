"""How much an `a2g-isac vehicle` costs under the datagrams that used to wedge it.

    .venv/bin/python benchmarks/vehicle_flood.py [--scenario idle,rate,tlm200,senders] [--seconds 5]
        [--senders 20000] [--speedup 1] [--pythonpath DIR]

Each scenario starts one vehicle process (``python -m sim.cli vehicle --sysid 1 --connect
udpin:127.0.0.1:PORT``) and a ground-station socket that sends it a GCS HEARTBEAT every
second (so it is a peer), then:

* ``idle``: nothing else (the baseline);
* ``rate``: one unsigned REQUEST_DATA_STREAM (all streams, 65535 Hz);
* ``tlm200``: the vehicle started with ``--telemetry-hz 200 --speedup 50`` (the documented
  maximum SIM_TLM_HZ at the speedup `run` once used);
* ``senders``: ``--senders`` distinct loopback addresses (127.0.x.y, one socket each, opened,
  used for one HEARTBEAT and closed) each send one datagram, paced (250 per 10 ms).

After a 1 s settle it measures, over ``--seconds`` of wall time: the vehicle's CPU seconds per
second (``/proc/PID/stat`` utime + stime), its resident memory at the end (``VmRSS``), and
what the ground station receives (HEARTBEATs and all datagrams per second).  Then SIGTERM and
the time until the process has exited (SIGKILL after 5 s: "killed").  ``--pythonpath`` runs
another tree's code (e.g. a ``git archive`` of an older commit) for before/after numbers.
Linux only (``/proc``).
"""

from __future__ import annotations

import argparse
import os
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("idle", "rate", "tlm200", "senders")
CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def _codec():
    sys.path.insert(0, str(ROOT))
    from mavlink_bridge import dialect

    return dialect, dialect.codec(255, 190)


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime, stime (fields 14, 15 of the man page)


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def _start_vehicle(port: int, extra: list, pythonpath: str):
    env = dict(os.environ, PYTHONPATH=pythonpath)
    cmd = [sys.executable, "-m", "sim.cli", "vehicle", "--sysid", "1", "--connect", f"udpin:127.0.0.1:{port}",
           "--log-level", "WARNING", *extra]
    p = subprocess.Popen(cmd, cwd=pythonpath, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE)
    end = time.monotonic() + 60.0
    buf = b""
    while time.monotonic() < end and b"ready" not in buf and p.poll() is None:
        r, _, _ = select.select([p.stderr], [], [], 0.2)
        if r:
            buf += os.read(p.stderr.fileno(), 4096)
    if b"ready" not in buf:
        p.kill()
        p.wait()
        raise RuntimeError(f"vehicle did not start: {buf.decode(errors='replace')[-500:]}")
    return p


def _drain(sock, m, dialect, counts: dict) -> None:
    while True:
        try:
            data = sock.recv(65535)
        except BlockingIOError:
            return
        counts["datagrams"] += 1
        for msg in dialect.parse(m, data):
            if msg.get_type() == "HEARTBEAT":
                counts["heartbeats"] += 1


def _senders(n: int, frame: bytes, dest) -> None:
    """One datagram from each of ``n`` addresses, 250 at a time with 10 ms pauses (so the vehicle's
    socket buffer, a few hundred datagrams, does not drop most of them)."""
    for i in range(n):
        if i and i % 250 == 0:
            time.sleep(0.01)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind((f"127.0.{1 + i // 250}.{2 + i % 250}", 0))
            s.sendto(frame, dest)
        except OSError:
            pass
        finally:
            s.close()


def run_scenario(name: str, seconds: float, n_senders: int, speedup: float, pythonpath: str) -> dict:
    dialect, gcs = _codec()
    m = dialect.load()
    extra = ["--speedup", f"{speedup:g}"]
    if name == "tlm200":
        extra = ["--speedup", "50", "--telemetry-hz", "200"]
    port = _free_port()
    dest = ("127.0.0.1", port)
    p = _start_vehicle(port, extra, pythonpath)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    hb = lambda: dialect.pack(gcs, m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))
    counts = {"datagrams": 0, "heartbeats": 0}
    try:
        sock.sendto(hb(), dest)
        if name == "rate":
            sock.sendto(dialect.pack(gcs, m.MAVLink_request_data_stream_message(1, 1, 0, 65535, 1)), dest)
        elif name == "senders":
            _senders(n_senders, hb(), dest)
        t_settle = time.monotonic() + 1.0
        next_hb = time.monotonic() + 1.0
        while time.monotonic() < t_settle:
            _drain(sock, gcs, dialect, counts)
            time.sleep(0.01)
        counts = {"datagrams": 0, "heartbeats": 0}
        cpu0, t0 = _cpu_s(p.pid), time.monotonic()
        while time.monotonic() < t0 + seconds:
            if time.monotonic() >= next_hb:
                sock.sendto(hb(), dest)
                next_hb += 1.0
            _drain(sock, gcs, dialect, counts)
            time.sleep(0.01)
        dt = time.monotonic() - t0
        cpu = (_cpu_s(p.pid) - cpu0) / dt
        rss = _rss_mb(p.pid)
        t_term = time.monotonic()
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(5.0)
            stop = f"{time.monotonic() - t_term:.2f} s"
        except subprocess.TimeoutExpired:
            stop = "killed (> 5 s)"
        return {"scenario": name, "cpu_s_per_s": cpu, "rss_mb": rss, "hb_per_s": counts["heartbeats"] / dt,
                "rx_per_s": counts["datagrams"] / dt, "sigterm_exit": stop}
    finally:
        sock.close()
        if p.poll() is None:
            p.kill()
        p.wait()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default=",".join(SCENARIOS), help=f"comma-separated subset of {', '.join(SCENARIOS)}")
    ap.add_argument("--seconds", type=float, default=5.0, help="measurement window per scenario (wall seconds)")
    ap.add_argument("--senders", type=int, default=20_000, help="distinct sender addresses (scenario senders)")
    ap.add_argument("--speedup", type=float, default=1.0, help="vehicle --speedup (except tlm200: 50)")
    ap.add_argument("--pythonpath", default=str(ROOT), help="tree whose sim/ and mavlink_bridge/ the vehicle runs")
    args = ap.parse_args(argv)
    names = [s.strip() for s in args.scenario.split(",") if s.strip()]
    bad = [s for s in names if s not in SCENARIOS]
    if bad:
        ap.error(f"--scenario: got {', '.join(bad)}; allowed: {', '.join(SCENARIOS)}")
    print(f"{'scenario':10} {'CPU-s/s':>8} {'RSS MB':>7} {'HB/s at GCS':>12} {'rx/s at GCS':>12}  SIGTERM -> exit")
    for name in names:
        r = run_scenario(name, args.seconds, args.senders, args.speedup, args.pythonpath)
        print(f"{r['scenario']:10} {r['cpu_s_per_s']:8.2f} {r['rss_mb']:7.0f} {r['hb_per_s']:12.2f} "
              f"{r['rx_per_s']:12.1f}  {r['sigterm_exit']}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
