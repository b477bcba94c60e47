"""How close the coupled mission bound comes to the best plan: the certified gap per mission and over time.

    .venv/bin/python benchmarks/certified_gap.py [--missions case1 case2 ...] [--target 0.005] [--markdown]
                                                  [--out docs]

For each mission (a name in missions/ or missions/figures/, or a path), in a fresh process: plan it with
``fast``, then run the coupled mission bound (:func:`planner.bound_mission.coupled_bound`) against fast's
ASR with ``solver.certify_gap`` = --target and the default leaf budget, timing it.  Prints one row per
mission (fast ASR, the slot-decoupled bound, the coupled bound, certified gap, time) and writes
``OUT/certified_gap.csv`` (the table) and ``OUT/certified_gap_history.csv`` (mission, leaves bounded,
seconds, bound and gap after every refinement round), from which ``planner.figures.certified_gap`` draws
``OUT/figures/certified_gap.png``.  docs/performance.md and docs/results.md quote these files.
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# other geometries: a shipped mission with overrides (the ula3d arrays of missions/figures/trajectories_*_ula3d.yaml;
# Eve moved to the second Eve of benchmarks/robust_speed.py)
OTHER = {
    "case1-ula3d": ("case1", {"radio.array_model": "ula3d", "radio.alice_array_axis_deg": 90, "radio.jack_array_axis_deg": 0}),
    "case2-ula3d": ("case2", {"radio.array_model": "ula3d", "radio.alice_array_axis_deg": 90, "radio.jack_array_axis_deg": 0}),
    "case1-eve-80-20": ("case1", {"ground.eve_m": [80, 20]}),
}
DEFAULT = ["case1", "case2", "case1-flyable", "case2-flyable", "case1-ula3d", "case2-ula3d", "case1-eve-80-20"]


def _scenario(name: str):
    from planner.scenario import load_scenario

    base, over = OTHER.get(name, (name, {}))
    for p in (Path(base), ROOT / "missions" / f"{base}.yaml"):
        if p.is_file():
            sc = load_scenario(p)
            return sc.with_overrides(over) if over else sc
    raise SystemExit(f"{name}: no such mission")


def _one(name: str, target: float) -> dict:
    from planner.bound_mission import coupled_bound
    from planner.certificate import mission_upper_bound
    from planner.schemes import get_scheme

    sc = _scenario(name)
    plan = get_scheme("fast").plan(sc)
    asr = plan.asr_bps_hz
    t0 = time.perf_counter()
    marks = []

    def log(line):
        marks.append(time.perf_counter() - t0)

    cb = coupled_bound(sc, asr, target, log=log)
    dec = mission_upper_bound(sc)
    hist = [(int(n), marks[i] if i < len(marks) else cb.time_s, float(v)) for i, (n, v) in enumerate(cb.history)]
    return {"mission": name, "n_slots": sc.n_slots, "fast_asr": asr, "decoupled": dec, "coupled": cb.value_bps_hz,
            "bound": min(dec, cb.value_bps_hz), "time_s": cb.time_s, "rounds": cb.rounds, "leaves": cb.history[-1][0],
            "stopped": cb.stopped, "history": hist}


def _read_previous(out_dir: Path) -> dict:
    """The rows of OUT/certified_gap.csv and their histories, as _one returns them (for --append)."""
    rows = {}
    if not (out_dir / "certified_gap.csv").is_file():
        return rows
    with (out_dir / "certified_gap.csv").open() as f:
        for r in csv.DictReader(f):
            rows[r["mission"]] = {"mission": r["mission"], "n_slots": int(r["n_slots"]), "fast_asr": float(r["fast_asr_bps_hz"]),
                                  "decoupled": float(r["decoupled_bound_bps_hz"]), "coupled": float(r["coupled_bound_bps_hz"]),
                                  "bound": float(r["bound_bps_hz"]), "time_s": float(r["time_s"]), "rounds": int(r["rounds"]),
                                  "leaves": int(r["leaves"]), "stopped": r["stopped"], "history": []}
    if (out_dir / "certified_gap_history.csv").is_file():
        with (out_dir / "certified_gap_history.csv").open() as f:
            for r in csv.DictReader(f):
                if r["mission"] in rows:
                    rows[r["mission"]]["history"].append((int(r["leaves"]), float(r["time_s"]), float(r["bound_bps_hz"])))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--missions", nargs="+", default=DEFAULT)
    ap.add_argument("--target", type=float, default=0.005)
    ap.add_argument("--out", default=str(ROOT / "docs"))
    ap.add_argument("--markdown", action="store_true")
    ap.add_argument("--append", action="store_true", help="keep the other missions of OUT/certified_gap*.csv")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(_one(args.one, args.target)))
        return
    rows = []
    previous = _read_previous(Path(args.out)) if args.append else {}
    for name in args.missions:
        out = subprocess.run([sys.executable, __file__, "--one", name, "--target", str(args.target)],
                             capture_output=True, text=True, cwd=ROOT)
        if out.returncode:
            print(f"{name}: failed: {(out.stderr.strip().splitlines() or ['?'])[-1]}", file=sys.stderr)
            continue
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        r = rows[-1]
        previous[name] = r
        print(f"{name}: fast {r['fast_asr']:.4f}, bound {r['bound']:.4f}, gap {100 * (r['bound'] - r['fast_asr']) / r['fast_asr']:.2f} %"
              f" ({r['time_s']:.0f} s)", file=sys.stderr, flush=True)
    out_dir = Path(args.out)
    rows = [previous[k] for k in previous]  # every mission measured (--append: with the earlier runs' others)
    with (out_dir / "certified_gap.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["mission", "n_slots", "fast_asr_bps_hz", "decoupled_bound_bps_hz", "coupled_bound_bps_hz",
                    "bound_bps_hz", "certified_gap_percent", "time_s", "rounds", "leaves", "stopped"])
        for r in rows:
            w.writerow([r["mission"], r["n_slots"], f"{r['fast_asr']:.4f}", f"{r['decoupled']:.4f}", f"{r['coupled']:.4f}",
                        f"{r['bound']:.4f}", f"{100 * (r['bound'] - r['fast_asr']) / r['fast_asr']:.2f}",
                        f"{r['time_s']:.1f}", r["rounds"], r["leaves"], r["stopped"]])
    with (out_dir / "certified_gap_history.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["mission", "leaves", "time_s", "bound_bps_hz", "certified_gap_percent"])
        for r in rows:
            for n, t, v in r["history"]:
                b = min(v, r["decoupled"])
                w.writerow([r["mission"], n, f"{t:.2f}", f"{b:.4f}", f"{100 * (b - r['fast_asr']) / r['fast_asr']:.2f}"])
    from planner.figures.certified_gap import plot

    plot(out_dir / "certified_gap_history.csv", out_dir / "figures" / "certified_gap.png")
    print(f"machine: {platform.machine()}, Python {platform.python_version()}; target gap {100 * args.target:g} %, "
          "one fresh process per mission, the bound timed after fast's plan\n")
    head = "| mission | N | fast ASR | slot-decoupled bound | coupled bound | certified gap | time [s] | leaves | stopped |"
    print(head if args.markdown else head.replace("|", " "))
    if args.markdown:
        print("|---" * 9 + "|")
    for r in rows:
        gap = 100 * (r["bound"] - r["fast_asr"]) / r["fast_asr"]
        line = (f"| {r['mission']} | {r['n_slots']} | {r['fast_asr']:.4f} | {r['decoupled']:.4f} | {r['coupled']:.4f} | "
                f"{gap:.2f} % | {r['time_s']:.0f} | {r['leaves']} | {r['stopped']} |")
        print(line if args.markdown else line.replace("|", " "))


if __name__ == "__main__":
    main()
