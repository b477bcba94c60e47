"""How planning cost grows with the mission: fast and proposed over N slots and M antennas.

    .venv/bin/python benchmarks/scaling.py [--n 20 40 80 160] [--m 4 8 16] [--schemes fast proposed]
                                           [--timeout 600] [--markdown]

Case 1 with dt = 0.5 s fixed, so N = 2 T (T = N / 2 seconds; the reachable area grows with
T) and radio.antennas = M.  Every point is planned in a fresh Python process (imports and
cvxpy compilation included, as `a2g-isac plan` pays them) under a wall-clock timeout;
the process reports the planning time measured inside it, its peak resident memory, the
ASR and the certificate's bound at the plan's positions.  Prints one table per scheme
and, for fast, the ratio of its time at the largest N to its time at the smallest
(issue target: <= 10 at N = 160 against N = 20); cells add the certificate's time (both bounds).
``--long``: fast at N = 1,000, 3,600 and 7,200 (issue "Certified near-global optimality": fast plus
both certificates within 60 s and 2 GB at N = 7,200).  docs/performance.md records the output.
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


def _one(scheme: str, n: int, m: int) -> dict:
    import resource

    from planner.scenario import load_scenario
    from planner.schemes import get_scheme

    sc = load_scenario(ROOT / "missions" / "case1.yaml").with_overrides({"timing.t_s": n / 2, "radio.antennas": m})
    t0 = time.perf_counter()
    plan = get_scheme(scheme).plan(sc)
    planning = time.perf_counter() - t0
    t1 = time.perf_counter()
    cert = plan.certificate  # both bounds (the slot bound at the plan's positions and the mission bound)
    certifying = time.perf_counter() - t1
    return {"scheme": scheme, "n": n, "m": m, "time_s": planning, "certificate_s": certifying, "asr": plan.asr_bps_hz,
            "bound": cert["upper_bound_bps_hz"], "mission_bound": cert["mission_upper_bound_bps_hz"],
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            "violations": plan.violations()}


def _fresh(scheme: str, n: int, m: int, timeout: float) -> dict:
    t0 = time.perf_counter()
    try:
        out = subprocess.run([sys.executable, __file__, "--one", scheme, str(n), str(m)], capture_output=True,
                             text=True, cwd=ROOT, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"scheme": scheme, "n": n, "m": m, "timeout": timeout}
    if out.returncode != 0:
        return {"scheme": scheme, "n": n, "m": m, "error": (out.stderr.strip().splitlines() or ["?"])[-1][:200]}
    res = json.loads(out.stdout.strip().splitlines()[-1])
    res["process_s"] = time.perf_counter() - t0
    return res


def _cell(r: dict) -> str:
    if "timeout" in r:
        return f"> {r['timeout']:.0f} s"
    if "error" in r:
        return "error"
    return (f"{r['time_s']:.2f} s + {r['certificate_s']:.2f} s, {r['peak_rss_mb']:.0f} MB, {r['asr']:.4f} "
            f"(<= {r['bound']:.4f}, any <= {r['mission_bound']:.4f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[20, 40, 80, 160])
    ap.add_argument("--m", type=int, nargs="+", default=[4, 8, 16])
    ap.add_argument("--schemes", nargs="+", default=["fast", "proposed"])
    ap.add_argument("--timeout", type=float, default=600.0, help="per point, seconds (default 600)")
    ap.add_argument("--markdown", action="store_true")
    ap.add_argument("--long", action="store_true",
                    help="long missions: fast alone, M = 4, N = 1000, 3600, 7200 (an hour of 0.5 s slots); issue target "
                         "fast + both certificates <= 60 s and <= 2 GB at N = 7200")
    ap.add_argument("--one", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.long:
        args.n, args.m, args.schemes = [1000, 3600, 7200], [4], ["fast"]
    if args.one:
        scheme, n, m = args.one[0], int(args.one[1]), int(args.one[2])
        print(json.dumps(_one(scheme, n, m)))
        return
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; case 1 with "
          f"dt = 0.5 s (T = N / 2), one fresh process per point, timeout {args.timeout:.0f} s; cells: planning time "
          "inside the process, peak RSS, ASR (<= the certificate's bound at the plan's positions) [bps/Hz]")
    results = {}
    for scheme in args.schemes:
        for m in args.m:
            for n in args.n:
                r = _fresh(scheme, n, m, args.timeout)
                results[scheme, n, m] = r
                print(f"  {scheme} N={n} M={m}: {_cell(r)}", file=sys.stderr, flush=True)
                if r.get("violations"):
                    print(f"  {scheme} N={n} M={m} VIOLATES: {r['violations']}")
    for scheme in args.schemes:
        print()
        print(f"{scheme}:")
        head = ["M \\ N"] + [str(n) for n in args.n]
        if args.markdown:
            print("| " + " | ".join(head) + " |")
            print("|" + "---|" * len(head))
        for m in args.m:
            cells = [str(m)] + [_cell(results[scheme, n, m]) for n in args.n]
            print(("| " + " | ".join(cells) + " |") if args.markdown else "  ".join(f"{c:<44}" for c in cells))
        if scheme == "fast":
            for m in args.m:
                lo, hi = results[scheme, args.n[0], m], results[scheme, args.n[-1], m]
                if "time_s" in lo and "time_s" in hi:
                    ratio = hi["time_s"] / lo["time_s"]
                    print(f"  M={m}: time at N={args.n[-1]} / time at N={args.n[0]} = {ratio:.1f} "
                          f"({'within' if ratio <= 10 else 'ABOVE'} the target of 10)")
            if args.long:
                r = results.get((scheme, 7200, 4), {})
                if "time_s" in r:
                    tot = r["time_s"] + r["certificate_s"]
                    print(f"  N=7200: fast + both certificates {tot:.1f} s ({'met' if tot <= 60 else 'NOT met'}: <= 60 s), "
                          f"peak RSS {r['peak_rss_mb']:.0f} MB ({'met' if r['peak_rss_mb'] <= 2048 else 'NOT met'}: <= 2 GB)")


if __name__ == "__main__":
    main()
