"""Plan case 1 and case 2 with every scheme in one run and compare them: ASR, the certificate's
bound, wall time, time per stage and solver work, and each scheme's time as a ratio of fast's.

    .venv/bin/python benchmarks/plan_speed.py [missions/case1.yaml ...] [--markdown]

Each mission is planned in a fresh Python process (as `a2g-isac plan` would run it), so
the times include imports and cvxpy's one-off compilation (which the first SDR scheme
pays).  Then the targets of issue "Fast, certified, deterministic planning": fast >=
proposed in ASR with fast's planning time <= 2 s (inside the process), proposed's case 1
in <= 10 s, and `a2g-isac plan case1 --scheme fast fhf_bf fhf single_uav` in <= 5 s wall
as one process.  The latest output goes to docs/performance.md, section "Planning speed".
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCHEMES = ("fast", "proposed", "fhf_bf", "fhf", "single_uav")
STAGES = ("beamforming", "alice_trajectory", "jack_trajectory", "scs")
TARGETS = {"fast_s": 2.0, "proposed_case1_s": 10.0, "cli_case1_s": 5.0}


def _one(mission: str) -> dict:
    """Plan one mission with every scheme in this process; JSON-able results."""
    from planner.scenario import load_scenario
    from planner.schemes import get_scheme

    t0 = time.perf_counter()
    sc = load_scenario(mission)
    rows = []
    for name in SCHEMES:
        t = time.perf_counter()
        plan = get_scheme(name).plan(sc)
        wall = time.perf_counter() - t
        s, tm = plan.solver, plan.timing
        stages = tm.get("stage_time_s") or s.get("stage_time_s", {})
        rows.append({"scheme": name, "asr": plan.asr_bps_hz, "wall_s": wall,
                     "bound": plan.certificate["upper_bound_bps_hz"],
                     "mission_bound": plan.certificate["mission_upper_bound_bps_hz"],
                     "stages": {k: float(stages.get(k, 0.0)) for k in STAGES},
                     "bcd_iterations": s.get("bcd_iterations_total", 0),
                     "solves": s.get("conic_solves", {}), "violations": plan.violations(),
                     "failures": s.get("solver_failures_retried", {}),
                     "initial": [(r["initial"], r["asr_bps_hz"], r["bcd_iterations"])
                                 for r in s.get("initial_trajectories", [])]})
    return {"mission": sc.name, "total_s": time.perf_counter() - t0, "rows": rows}


def _cli_wall(mission: str) -> float:
    """Wall time of `a2g-isac plan MISSION --scheme fast fhf_bf fhf single_uav` as one process."""
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "sim.cli", "plan", mission, "-o", d, "--quiet", "--scheme", "fast",
                        "fhf_bf", "fhf", "single_uav"], check=True, capture_output=True, cwd=ROOT)
        return time.perf_counter() - t0


def _run_fresh(mission: str) -> dict:
    out = subprocess.run([sys.executable, __file__, "--one", mission], capture_output=True, text=True,
                         cwd=ROOT, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _table(res: dict, markdown: bool) -> list[str]:
    head = ["scheme", "ASR [bps/Hz]", "bound here", "wall [s]", "x fast", "beamforming [s]", "Alice traj [s]",
            "Jack traj [s]", "SCS [s]", "BCD iter", "conic solves (P6/P8/P10/P13)"]
    fast = next(r["wall_s"] for r in res["rows"] if r["scheme"] == "fast")
    lines = []
    if markdown:
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    else:
        lines.append("  ".join(f"{h:>12}" for h in head))
    for r in res["rows"]:
        st, sv = r["stages"], r["solves"]
        solves = "/".join(str(sv.get(k, 0)) for k in ("P6", "P8", "P10", "P13")) if sv else "-"
        cells = [r["scheme"], f"{r['asr']:.4f}", f"{r['bound']:.4f}", f"{r['wall_s']:.2f}", f"{r['wall_s'] / fast:.2f}"] + \
                [f"{st[k]:.2f}" for k in STAGES] + [str(r["bcd_iterations"]), solves]
        lines.append(("| " + " | ".join(cells) + " |") if markdown else "  ".join(f"{c:>12}" for c in cells))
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
          "each mission in a fresh process (times include imports and cvxpy compilation)")
    ok = True
    for mission in args.missions:
        res = _run_fresh(mission)
        print()
        print(f"{res['mission']}: all five schemes in {res['total_s']:.1f} s")
        print()
        for line in _table(res, args.markdown):
            print(line)
        rows = {r["scheme"]: r for r in res["rows"]}
        for r in res["rows"]:
            if r["initial"]:
                print(f"  {r['scheme']} initial trajectories: " + ", ".join(
                    f"{n} {a:.4f} bps/Hz ({k} BCD iterations)" for n, a, k in r["initial"]))
            if r["failures"]:
                print(f"  {r['scheme']} solver failures (retried): {r['failures']}")
            if r["violations"]:
                ok = False
                print(f"  {r['scheme']} VIOLATES: {r['violations']}")
            if r["asr"] > r["bound"] or r["bound"] > r["mission_bound"]:
                ok = False
                print(f"  {r['scheme']} BREAKS ITS CERTIFICATE: {r['asr']} > {r['bound']} or > {r['mission_bound']}")
        better = rows["fast"]["asr"] >= rows["proposed"]["asr"]
        quick = rows["fast"]["wall_s"] <= TARGETS["fast_s"]
        ok &= better and quick
        print(f"  fast >= proposed: {'yes' if better else 'NO'} ({rows['fast']['asr']:.4f} vs {rows['proposed']['asr']:.4f}); "
              f"fast in <= {TARGETS['fast_s']:.0f} s: {'met' if quick else 'MISSED'} ({rows['fast']['wall_s']:.2f} s)")
        order = ["proposed", "fhf_bf", "fhf", "single_uav"]
        print("  ordering proposed > fhf_bf > fhf > single_uav: "
              + ("yes" if all(rows[a]["asr"] > rows[b]["asr"] for a, b in zip(order, order[1:])) else "no"))
        if res["mission"] == "case1":
            p = rows["proposed"]["wall_s"]
            met = p <= TARGETS["proposed_case1_s"]
            cli = _cli_wall(mission)
            met_cli = cli <= TARGETS["cli_case1_s"]
            ok &= met and met_cli
            print(f"  target: proposed case 1 in <= {TARGETS['proposed_case1_s']:.0f} s: {'met' if met else 'MISSED'} "
                  f"({p:.1f} s)")
            print(f"  target: `a2g-isac plan case1 --scheme fast fhf_bf fhf single_uav` in <= "
                  f"{TARGETS['cli_case1_s']:.0f} s wall: {'met' if met_cli else 'MISSED'} ({cli:.1f} s)")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
