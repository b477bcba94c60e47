"""Plan case 1 and case 2 with all four schemes and report ASR, time per stage and solver work.

    .venv/bin/python benchmarks/plan_speed.py [missions/case1.yaml ...] [--markdown]

Each mission is planned in a fresh Python process (as `a2g-isac plan` would run it), so
the times include cvxpy's one-off compilation of every problem shape.  Per scheme: the
ASR, the wall time and its split into the stages beamforming (P6 and its warm start),
Alice's trajectory (P8), Jack's trajectory (P10) and SCS (greedy + P13), the BCD
iterations (summed over the initial trajectories) and the conic solves per subproblem.
Then the checks of issue 3: case 1 in <= 30 s for all four schemes, and
ASR(proposed) > ASR(fhf_bf) > ASR(fhf) > ASR(single_uav).  The latest output goes to
docs/performance.md, section "Planning speed".
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET_S = 30.0
STAGES = ("beamforming", "alice_trajectory", "jack_trajectory", "scs")


def _one(mission: str) -> dict:
    """Plan one mission with the default schemes in this process; JSON-able results."""
    from planner.scenario import load_scenario
    from planner.schemes import DEFAULT_SCHEMES, get_scheme

    t0 = time.perf_counter()
    sc = load_scenario(mission)
    rows = []
    for name in DEFAULT_SCHEMES:
        t = time.perf_counter()
        plan = get_scheme(name).plan(sc)
        wall = time.perf_counter() - t
        s = plan.solver
        rows.append({"scheme": name, "asr": plan.asr_bps_hz, "wall_s": wall,
                     "stages": {k: s.get("stage_time_s", {}).get(k, 0.0) for k in STAGES},
                     "bcd_iterations": s.get("bcd_iterations_total", 0),
                     "solves": s.get("conic_solves", {}), "violations": plan.violations(),
                     "failures": s.get("solver_failures_retried", {}),
                     "initial": [(r["initial"], r["asr_bps_hz"], r["bcd_iterations"])
                                 for r in s.get("initial_trajectories", [])]})
    return {"mission": sc.name, "total_s": time.perf_counter() - t0, "rows": rows}


def _run_fresh(mission: str) -> dict:
    out = subprocess.run([sys.executable, __file__, "--one", mission], capture_output=True, text=True,
                         cwd=ROOT, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _table(res: dict, markdown: bool) -> list[str]:
    head = ["scheme", "ASR [bps/Hz]", "wall [s]", "beamforming [s]", "Alice traj [s]", "Jack traj [s]",
            "SCS [s]", "BCD iter", "conic solves (P6/P8/P10/P13)"]
    lines = []
    if markdown:
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    else:
        lines.append(f"{head[0]:<11}{head[1]:>13}{head[2]:>10}{head[3]:>17}{head[4]:>16}{head[5]:>15}"
                     f"{head[6]:>9}{head[7]:>10}  {head[8]}")
    for r in res["rows"]:
        st, sv = r["stages"], r["solves"]
        solves = "/".join(str(sv.get(k, 0)) for k in ("P6", "P8", "P10", "P13")) if sv else "-"
        cells = [r["scheme"], f"{r['asr']:.4f}", f"{r['wall_s']:.2f}"] + [f"{st[k]:.2f}" for k in STAGES] + \
                [str(r["bcd_iterations"]), solves]
        if markdown:
            lines.append("| " + " | ".join(cells) + " |")
        else:
            lines.append(f"{cells[0]:<11}{cells[1]:>13}{cells[2]:>10}{cells[3]:>17}{cells[4]:>16}{cells[5]:>15}"
                         f"{cells[6]:>9}{cells[7]:>10}  {cells[8]}")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("missions", nargs="*", default=[str(ROOT / "missions/case1.yaml"), str(ROOT / "missions/case2.yaml")])
    ap.add_argument("--markdown", action="store_true", help="print markdown tables (for docs/performance.md)")
    ap.add_argument("--one", metavar="MISSION", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(_one(args.one)))
        return
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
          "each mission in a fresh process (times include cvxpy compilation)")
    ok = True
    for mission in args.missions:
        res = _run_fresh(mission)
        print()
        print(f"{res['mission']}: all four schemes in {res['total_s']:.1f} s")
        print()
        for line in _table(res, args.markdown):
            print(line)
        asr = {r["scheme"]: r["asr"] for r in res["rows"]}
        for r in res["rows"]:
            if r["initial"]:
                print(f"  {r['scheme']} initial trajectories: " + ", ".join(
                    f"{n} {a:.4f} bps/Hz ({k} BCD iterations)" for n, a, k in r["initial"]))
            if r["failures"]:
                print(f"  {r['scheme']} solver failures (retried): {r['failures']}")
            if r["violations"]:
                ok = False
                print(f"  {r['scheme']} VIOLATES: {r['violations']}")
        order = ["proposed", "fhf_bf", "fhf", "single_uav"]
        ordered = all(asr[a] > asr[b] for a, b in zip(order, order[1:]))
        ok &= ordered
        print(f"  ordering proposed > fhf_bf > fhf > single_uav: {'yes' if ordered else 'NO'}")
        if res["mission"] == "case1":
            fast = res["total_s"] <= TARGET_S
            ok &= fast
            print(f"  target: case 1 in <= {TARGET_S:.0f} s: {'met' if fast else 'MISSED'} ({res['total_s']:.1f} s)")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
