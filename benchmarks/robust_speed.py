"""Uncertain and multiple Eves: what robustness costs in planning time and what it buys in worst case.

    .venv/bin/python benchmarks/robust_speed.py [--mission missions/case1.yaml] [--radius 10]
        [--eves "80,20"] [--schemes fast fhf_bf] [--repeat 3]

For each scheme, three plans, each in a fresh Python process (times measured inside it, around
``plan()``; the median of ``--repeat`` processes, since one run on a shared 2-core machine
varies by 30 %): the nominal plan (the paper's single known Eve); the robust plan with Eve anywhere
within ``--radius`` m; and the robust plan with that radius and the further Eves of ``--eves``.
Printed per scheme: planning times and their ratio to the nominal plan (the target of issue
"Beyond the paper's channel": within 5x with r = 10 m and two Eves), the worst-case ASR over
the disks of the robust plans and of the nominal plan judged on the same disks, and the
largest error of the verified worst case.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, sys, time
from planner.plan import Plan
from planner.scenario import load_scenario
from planner.schemes import get_scheme
mission, scheme, over, judge = sys.argv[1], sys.argv[2], json.loads(sys.argv[3]), json.loads(sys.argv[4])
sc = load_scenario(mission).with_overrides(over)
t = time.perf_counter(); p = get_scheme(scheme).plan(sc); dt = time.perf_counter() - t
if judge:
    sc = sc.with_overrides(judge)
    p = Plan(p.scheme, sc, p.alice_m, p.jack_m, p.W_a, p.W_j, p.R_r, p.w_a, p.w_j, p.targets)
w = p.worst_case
print(json.dumps({"time_s": dt, "asr": p.asr_bps_hz, "worst": None if w is None else w["worst_case_asr_bps_hz"],
                  "error": None if w is None else w["max_error_bps_hz"]}))
"""


def run(mission, scheme, over, judge=None, repeat: int = 1) -> dict:
    """One plan per fresh process, ``repeat`` times: the median time (the plans are identical)."""
    runs = []
    for _ in range(repeat):
        out = subprocess.run([sys.executable, "-c", CHILD, mission, scheme, json.dumps(over), json.dumps(judge or {})],
                             cwd=ROOT, capture_output=True, text=True, timeout=600)
        if out.returncode:
            raise SystemExit(f"{scheme}: the planning process failed:\n{out.stderr[-2000:]}")
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    if any(r["asr"] != runs[0]["asr"] or r["worst"] != runs[0]["worst"] for r in runs):
        raise SystemExit(f"{scheme}: the same mission planned differently in two processes")
    return {**runs[0], "time_s": statistics.median(r["time_s"] for r in runs)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default="missions/case1.yaml")
    ap.add_argument("--radius", type=float, default=10.0)
    ap.add_argument("--eves", default="80,20", help="further Eves as x,y;x,y")
    ap.add_argument("--schemes", nargs="+", default=["fast", "fhf_bf", "fhf", "proposed"])
    ap.add_argument("--repeat", type=int, default=3, help="fresh processes per timed plan (median)")
    a = ap.parse_args()
    eves = [[float(v) for v in xy.split(",")] for xy in a.eves.split(";") if xy]
    disk = {"ground.eve_uncertainty_m": a.radius}
    two = {**disk, "ground.eves_m": eves}
    print(f"{a.mission}: r = {a.radius:g} m; further Eves {eves}; each plan in a fresh process, median of {a.repeat}")
    head = (f"{'scheme':<10} {'nominal s':>9} {'r s':>7} {'r+Eves s':>8} {'ratio':>6} | worst case, r: {'nominal':>8} "
            f"{'robust':>8} | r + Eves: {'nominal':>8} {'robust':>8} | {'max err':>7}")
    print(head)
    print("-" * len(head))
    for s in a.schemes:
        nom = run(a.mission, s, {}, repeat=a.repeat)
        nom_r, nom_2 = run(a.mission, s, {}, disk), run(a.mission, s, {}, two)
        rob_r, rob_2 = run(a.mission, s, disk, repeat=a.repeat), run(a.mission, s, two, repeat=a.repeat)
        ratio = rob_2["time_s"] / max(nom["time_s"], 1e-9)
        print(f"{s:<10} {nom['time_s']:>9.2f} {rob_r['time_s']:>7.2f} {rob_2['time_s']:>8.2f} {ratio:>5.1f}x | "
              f"{'':>14}{nom_r['worst']:>8.4f} {rob_r['worst']:>8.4f} | {'':>10}{nom_2['worst']:>8.4f} {rob_2['worst']:>8.4f} | "
              f"{max(rob_r['error'], rob_2['error']):>7.4f}")
    print("ratio: planning time with the disk and the further Eves over the nominal plan's (target <= 5x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
