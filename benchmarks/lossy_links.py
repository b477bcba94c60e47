"""Upload + verify of a whole plan to both emulated vehicles through lossy UDP relays on 127.0.0.1.

    PYTHONPATH=. .venv/bin/python benchmarks/lossy_links.py [--trials 10] [--loss 0,10,20,30]
        [--dup 5] [--reorder 5] [--scheme fast] [--mission missions/case1.yaml] [--seed 1]

For every loss rate and trial: two of ``sim``'s emulated vehicles (threads, each on
``udpin:127.0.0.1:<free port>``, the spec's timers: 1.5 s, 0.25 s for item waits, 5 retries),
one :class:`LossyUdpRelay` per vehicle, and :func:`mavlink_bridge.uploader.upload_plan` with
the spec's timeouts -- the exact path of ``a2g-isac upload`` (home request, table and mission
uploads, both downloads and the compare), timed from the call to its return.  After each run
the data the vehicles *store* is compared with the plan (mission items exactly as encoded,
table entries, the pair's plan id): a run that reports success with anything else stored is
counted as "wrong".

The relay treats each direction alike, each datagram independently (one seeded
``random.Random`` per relay): dropped with probability ``--loss``; otherwise delayed by
2-10 ms with probability ``--reorder`` (later datagrams overtake it), and sent a second
time 0-5 ms later with probability ``--dup``.  It also counts the *repeated* messages it is
given (same sender, message id and payload as one it already carried in that direction,
before its own duplication): GCS -> vehicle, any message but HEARTBEAT, i.e. the ground
station's retransmissions and its answers to repeated requests; vehicle -> GCS, the
transfer requests (MISSION_REQUEST_INT / MISSION_REQUEST / A2G_BEAM_TABLE_REQUEST), i.e. the
vehicle's re-requests.  Counting on the wire makes the numbers comparable across versions
of the ground station.

Printed: one line per trial, then per loss rate: trials, successes, median and max time,
repeated GCS messages and vehicle re-requests (mean per trial), repeated operations (the
ground station's whole-operation repeats), runs with wrong stored data, and the smoothed
RTT the ground station ended with.  Everything runs in this one process (GIL shared by the
ground station, two vehicles and two relays); the machine may be shared with other jobs.
"""

from __future__ import annotations

import argparse
import heapq
import os
import random
import select
import socket
import statistics
import struct
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

__all__ = ["LossyUdpRelay", "SimVehicle", "run_trial", "main"]

HEARTBEAT_ID = 0
REQUEST_IDS = frozenset({51, 40})  # MISSION_REQUEST_INT, MISSION_REQUEST (+ the dialect's table request)


def _frame_key(data: bytes):
    """(sysid, compid, msgid, payload) of a MAVLink 2 (or 1) frame, or None; the header's seq is left out."""
    if len(data) >= 10 and data[0] == 0xFD:
        n = data[1]
        return data[5], data[6], data[7] | data[8] << 8 | data[9] << 16, bytes(data[10:10 + n])
    if len(data) >= 6 and data[0] == 0xFE:
        n = data[1]
        return data[3], data[4], data[5], bytes(data[6:6 + n])
    return None


class LossyUdpRelay:
    """GCS <-> relay <-> vehicle on 127.0.0.1: seeded loss, duplication and reordering, per datagram.

    ``conn``: the connection string the ground station uses (``udpout:127.0.0.1:<front port>``);
    the relay forwards to ``127.0.0.1:vehicle_port`` and answers the last GCS address it heard.
    ``stats``: datagrams in, dropped, duplicated, reordered; ``repeats``: {"gcs": n, "vehicle": n}.
    """

    def __init__(self, vehicle_port: int, *, loss: float = 0.0, dup: float = 0.0, reorder: float = 0.0,
                 seed: int = 1, request_ids=REQUEST_IDS):
        self.rng = random.Random(seed)
        self.loss, self.dup, self.reorder = float(loss), float(dup), float(reorder)
        self.request_ids = frozenset(request_ids)
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.vehicle = ("127.0.0.1", int(vehicle_port))
        self.gcs = None
        self.stats = {"in": 0, "dropped": 0, "duplicated": 0, "reordered": 0}
        self.repeats = {"gcs": 0, "vehicle": 0}
        self._seen = {"gcs": set(), "vehicle": set()}
        self._held: list = []  # heap of (release time, n, socket, data, destination)
        self._n = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True, name="lossy-relay")
        self.thread.start()

    @property
    def conn(self) -> str:
        return f"udpout:127.0.0.1:{self.front.getsockname()[1]}"

    def _count_repeat(self, side: str, data: bytes) -> None:
        key = _frame_key(data)
        if key is None or key[2] == HEARTBEAT_ID:
            return
        if side == "vehicle" and key[2] not in self.request_ids:
            return
        seen = self._seen[side]
        if key in seen:
            self.repeats[side] += 1
        else:
            seen.add(key)

    def _later(self, delay_s: float, sock, data, dest) -> None:
        self._n += 1
        heapq.heappush(self._held, (time.monotonic() + delay_s, self._n, sock, data, dest))

    def _forward(self, sock, data, dest) -> None:
        self.stats["in"] += 1
        rng = self.rng
        if rng.random() < self.loss:
            self.stats["dropped"] += 1
            return
        if rng.random() < self.reorder:
            self.stats["reordered"] += 1
            self._later(rng.uniform(0.002, 0.010), sock, data, dest)
        else:
            self._send(sock, data, dest)
        if rng.random() < self.dup:
            self.stats["duplicated"] += 1
            self._later(rng.uniform(0.0, 0.005), sock, data, dest)

    @staticmethod
    def _send(sock, data, dest) -> None:
        try:
            sock.sendto(data, dest)
        except OSError:
            pass

    def _run(self) -> None:
        while not self.stop.is_set():
            now = time.monotonic()
            while self._held and self._held[0][0] <= now:
                _, _, sock, data, dest = heapq.heappop(self._held)
                self._send(sock, data, dest)
            wait = 0.05 if not self._held else max(0.0, min(0.05, self._held[0][0] - now))
            r, _, _ = select.select([self.front, self.back], [], [], wait)
            for s in r:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                if s is self.front:
                    self.gcs = addr
                    self._count_repeat("gcs", data)
                    self._forward(self.back, data, self.vehicle)
                elif self.gcs is not None:
                    self._count_repeat("vehicle", data)
                    self._forward(self.front, data, self.gcs)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5.0)
        self.front.close()
        self.back.close()


class SimVehicle:
    """``sim``'s emulated vehicle (sim.vehicle.Vehicle + sim.endpoint.run_endpoint) in a thread on
    udpin:127.0.0.1:<free port>, with the spec's timers unless ``timeouts`` says otherwise."""

    def __init__(self, sysid: int, scenario, *, timeouts=None, home_at_seq0: bool = False):
        from mavlink_bridge import dialect
        from mavlink_bridge.beam_table import BeamTableServer
        from mavlink_bridge.mission_protocol import MissionServer, Timeouts
        from sim.endpoint import EndpointOptions, run_endpoint
        from sim.vehicle import Vehicle, VehicleConfig

        timeouts = timeouts or Timeouts()
        cfg = VehicleConfig(sysid=sysid, home_lat_deg=scenario.origin_lat_deg, home_lon_deg=scenario.origin_lon_deg,
                            home_alt_m=scenario.origin_alt_m, home_at_seq0=home_at_seq0)
        ms = MissionServer(sysid, 1, home_at_seq0=home_at_seq0, timeouts=timeouts)
        ms.set_home(int(round(scenario.origin_lat_deg * 1e7)), int(round(scenario.origin_lon_deg * 1e7)),
                    scenario.origin_alt_m)
        ts = BeamTableServer(sysid, 191, timeouts=timeouts)
        self.vehicle = Vehicle(cfg, dialect.load(), mission_server=ms, table_server=ts, sim_now=0.0,
                               wall_now=time.monotonic())
        self.stop = threading.Event()
        opened = threading.Event()
        self.port = None

        def ready(conn):
            self.port = conn.port.getsockname()[1]
            opened.set()

        self.thread = threading.Thread(target=run_endpoint, args=(self.vehicle, EndpointOptions("udpin:127.0.0.1:0"),
                                                                  self.stop, ready), daemon=True, name=f"vehicle-{sysid}")
        self.thread.start()
        if not opened.wait(5.0):
            raise RuntimeError("vehicle did not open its socket")

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5.0)


def _table_request_id() -> int:
    from mavlink_bridge import dialect

    return int(dialect.load().MAVLINK_MSG_ID_A2G_BEAM_TABLE_REQUEST)


def stored_problems(plan, targets, vehicles: dict) -> list[str]:
    """What the vehicles store that is not this plan (empty: both hold exactly the plan)."""
    from mavlink_bridge.uploader import paired_payloads

    expected = paired_payloads(plan, targets)
    out = []
    for t in targets:
        v = vehicles[t.name].vehicle
        p = expected[t.name]
        if tuple(v.mission_server.items()) != tuple(p.mission):
            out.append(f"{t.name}: stored mission differs")
        table = getattr(v.table_server, "table", None)
        if table is None or tuple(table.entries) != tuple(p.table.entries):
            out.append(f"{t.name}: stored table differs")
        elif table.plan_id != p.table.plan_id:
            out.append(f"{t.name}: stored plan id {table.plan_id:08x} != {p.table.plan_id:08x}")
    return out


def run_trial(plan, *, loss: float, dup: float, reorder: float, seed: int, timeouts=None,
              vehicle_timeouts=None, deadline_s: float | None = 300.0) -> dict:
    """One upload + verify of ``plan`` to two fresh vehicles through two relays; returns a dict of results."""
    from mavlink_bridge.link import GroundStation
    from mavlink_bridge.mission_protocol import Timeouts
    from mavlink_bridge.uploader import VehicleTarget, open_links, upload_plan

    sc = plan.scenario
    made = []
    try:
        vehicles, relays = {}, {}
        ids = REQUEST_IDS | {_table_request_id()}
        for k, (name, sysid) in enumerate((("alice", sc.alice_sysid), ("jack", sc.jack_sysid))):
            vehicles[name] = SimVehicle(sysid, sc, timeouts=vehicle_timeouts)
            made.append(vehicles[name])
            relays[name] = LossyUdpRelay(vehicles[name].port, loss=loss, dup=dup, reorder=reorder,
                                         seed=seed * 2 + k, request_ids=ids)
            made.append(relays[name])
        targets = [VehicleTarget("alice", relays["alice"].conn, sc.alice_sysid),
                   VehicleTarget("jack", relays["jack"].conn, sc.jack_sysid)]
        links = open_links(targets)
        gs = GroundStation(links)
        t0 = time.monotonic()
        try:
            report = upload_plan(plan, targets, timeouts=timeouts or Timeouts(), gs=gs, raise_on_error=False,
                                 deadline_s=deadline_s)
        finally:
            elapsed = time.monotonic() - t0
            gs.close()
        problems = stored_problems(plan, targets, vehicles)
        srtt = [getattr(getattr(link, "rtt", None), "srtt", None) for link in links]
        return {
            "ok": report.ok, "elapsed_s": elapsed, "wrong": bool(report.ok and problems), "problems": problems,
            "errors": [e for v in report.vehicles for e in v.errors],
            "gcs_repeats": sum(r.repeats["gcs"] for r in relays.values()),
            "vehicle_repeats": sum(r.repeats["vehicle"] for r in relays.values()),
            "op_repeats": sum(max(0, v.attempts - len(v.jobs)) for v in report.vehicles),
            "dropped": sum(r.stats["dropped"] for r in relays.values()),
            "datagrams": sum(r.stats["in"] for r in relays.values()),
            "srtt_ms": [None if s is None else 1e3 * s for s in srtt],
        }
    finally:
        for thing in reversed(made):
            thing.close()


def _fmt_rtt(values) -> str:
    vals = [v for v in values if v is not None]
    return f"{statistics.median(vals):.2f}" if vals else "-"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mission", default="missions/case1.yaml")
    ap.add_argument("--scheme", default="fast", help="planning scheme (default fast, `a2g-isac plan`'s first)")
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--loss", default="0,10,20,30", help="loss rates in %% per datagram, comma-separated")
    ap.add_argument("--dup", type=float, default=5.0, help="duplication in %% (default 5)")
    ap.add_argument("--reorder", type=float, default=5.0, help="reordering in %% (default 5)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--deadline", type=float, default=300.0, help="overall deadline of one upload (s)")
    args = ap.parse_args(argv)

    from planner.scenario import load_scenario
    from planner.schemes import get_scheme

    plan = get_scheme(args.scheme).plan(load_scenario(ROOT / args.mission))
    losses = [float(x) for x in args.loss.split(",") if x.strip()]
    print(f"# {args.mission}, scheme {args.scheme}; dup {args.dup:g} %, reorder {args.reorder:g} %, "
          f"{args.trials} trials per loss rate; {os.cpu_count()} CPUs, load average "
          + " ".join(f"{x:.2f}" for x in os.getloadavg()), flush=True)
    rows = []
    for loss in losses:
        runs = []
        for trial in range(args.trials):
            seed = args.seed * 100_000 + int(round(loss * 100)) * 100 + trial
            r = run_trial(plan, loss=loss / 100, dup=args.dup / 100, reorder=args.reorder / 100, seed=seed,
                          deadline_s=args.deadline)
            runs.append(r)
            note = "" if r["ok"] else "  FAILED: " + " | ".join(r["errors"])[:300]
            if r["wrong"]:
                note += "  WRONG STORED DATA: " + "; ".join(r["problems"])
            print(f"loss {loss:4.0f} %  trial {trial:2d}: {'ok' if r['ok'] else 'FAIL'} {r['elapsed_s']:6.2f} s, "
                  f"{r['gcs_repeats']} GCS repeats, {r['vehicle_repeats']} vehicle re-requests, "
                  f"{r['op_repeats']} op repeats, {r['dropped']}/{r['datagrams']} dropped, "
                  f"srtt {_fmt_rtt(r['srtt_ms'])} ms{note}", flush=True)
        times = [r["elapsed_s"] for r in runs]
        rows.append((loss, len(runs), sum(r["ok"] for r in runs), statistics.median(times), max(times),
                     statistics.mean(r["gcs_repeats"] for r in runs), statistics.mean(r["vehicle_repeats"] for r in runs),
                     sum(r["op_repeats"] for r in runs), sum(r["wrong"] for r in runs),
                     _fmt_rtt([s for r in runs for s in r["srtt_ms"]])))
    print()
    print("| loss | trials | ok | median s | max s | GCS repeats / trial | vehicle re-requests / trial "
          "| op repeats | wrong stored | srtt ms |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for loss, n, ok, med, mx, gr, vr, opr, wrong, srtt in rows:
        print(f"| {loss:g} % | {n} | {ok} | {med:.2f} | {mx:.2f} | {gr:.1f} | {vr:.1f} | {opr} | {wrong} | {srtt} |")
    return 0 if all(r[2] == r[1] and r[8] == 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
