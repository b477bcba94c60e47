"""Fly missions on ArduCopter SITL with `run --autopilot ardupilot`, and the same plans on our emulator's ArduPilot
profile, and print what was flown against what was planned, and emulator against SITL, per slot.

    .venv/bin/python benchmarks/ardupilot_flights.py [--missions case1-ardupilot case2-ardupilot case1-flyable
        case2-flyable] [--speedup 1] [--out DIR] [--csv docs/figures/ardupilot_flights.csv]
        [--png docs/figures/ardupilot_flights.png]

Needs the SITL binary ($A2G_ARDUPILOT_SITL or --sitl).  For every mission: `a2g-isac run MISSION
--autopilot ardupilot` (default parameters of copter.parm; the GCS sets only the limits the streamed
reference needs), then `a2g-isac run MISSION --dynamics arducopter` on our emulator with the same plan
scheme (the emulator flies planner.tracking's model of ArduCopter, the GCS streams the same compensated
reference).  Columns: flown vs planned ASR, the largest per-slot distance of the flown point at
t0 + n dt from the planned one and the timing error (SITL), the peak horizontal thrust the plan needs
against what the airframe gives in hover with altitude held (the envelope; less at speed, where the rotors'
inflow costs thrust), and the largest per-slot distance emulator vs SITL.  ``--reuse`` rebuilds the table and the
figure from the flights already in ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _run(args, out: Path, extra, reuse: bool = False) -> dict:
    if reuse and (out / "report.json").exists():  # a flight already flown: its report says how it ended
        rep = json.loads((out / "report.json").read_text())
        return {"exit": 0 if rep.get("passed") else 1, "report": rep, "stderr": ""}
    cmd = [sys.executable, "-m", "sim.cli", "run", f"missions/{args}.yaml", "-o", str(out), "--no-other-mode-cost",
           "--quiet", *extra]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=1800)
    rep = json.loads((out / "report.json").read_text()) if (out / "report.json").exists() else {}
    return {"exit": r.returncode, "report": rep, "stderr": r.stderr[-2000:]}


def _slots(out: Path, uav: str, rep: dict):
    """Flown slot points (N+1, 2), the flight verified from the log, on the reference vehicle's clock."""
    from mavlink_bridge.geodesy import Origin
    from planner.plan import load_plan
    from sim.flightlog import read_flight_log

    plan = load_plan(next(out.glob("plan-*.json")))
    sc = plan.scenario
    log = read_flight_log((out / f"flightlog-{uav}.BIN").read_bytes(), origin=Origin.from_scenario(sc))
    pos = log.estimate_pos_m if log.autopilot == "ardupilot" and log.estimate_pos_m is not None else log.pos_m
    ok = np.all(np.isfinite(pos), axis=1)
    shift = rep["timesync"]["alice"]["offset_s"] - rep["timesync"][uav]["offset_s"]
    t = log.t_s[ok] + shift
    times = rep["t0_s"] + sc.slot_times_s
    return np.stack([np.interp(times, t, pos[ok, k]) for k in range(2)], axis=1), plan


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--missions", nargs="+", default=["case1-ardupilot", "case2-ardupilot", "case1-flyable",
                                                      "case2-flyable", "case1-ardupilot@mission"],
                    help="mission names; NAME@mission flies it in mission mode (AUTO, ArduCopter's own navigator; "
                         "no emulator run)")
    ap.add_argument("--speedup", type=float, default=1.0,
                    help="SITL speed-up (1: real time, as a vehicle flies; at 4 the GCS's wall-clock jitter is 4x longer in "
                         "vehicle time)")
    ap.add_argument("--sitl", default=os.environ.get("A2G_ARDUPILOT_SITL"))
    ap.add_argument("--out", default="out/ardupilot-flights")
    ap.add_argument("--csv", default=None, help="also write the table here")
    ap.add_argument("--reuse", action="store_true", help="read the flights already in --out instead of flying them again")
    ap.add_argument("--png", default=None, help="also plot every slot's horizontal error here (SITL and emulator)")
    args = ap.parse_args(argv)
    if not args.sitl:
        print("needs the ArduCopter SITL binary: --sitl PATH or $A2G_ARDUPILOT_SITL", file=sys.stderr)
        return 2
    from planner.tracking import ARDUCOPTER_SITL, thrust_demand

    rows, curves = [], {}
    for entry in args.missions:
        mission, _, control = entry.partition("@")
        control = control or "offboard"
        base = Path(args.out) / entry.replace("@", "-")
        sitl = _run(mission, base / "sitl", ["--autopilot", "ardupilot", "--sitl", args.sitl, "--speedup",
                                              f"{args.speedup:g}", "--control", control], args.reuse)
        emu = _run(mission, base / "emulator", ["--dynamics", "arducopter"], args.reuse) if control == "offboard" else None
        rs, re_ = sitl["report"], (emu or {}).get("report")
        if not rs or (emu is not None and not re_):
            print(f"{entry}: a run produced no report: {sitl['stderr'] or emu['stderr']}", file=sys.stderr)
            continue
        diff, need = (0.0 if emu else float("nan")), 0.0
        for u in ("alice", "jack"):
            fs, plan = _slots(base / "sitl", u, rs)
            ref = plan.reference(u)
            planned = ref.sample(plan.scenario.slot_times_s)[0][:, :2]
            curves.setdefault(entry, {})[f"{u} SITL"] = np.linalg.norm(fs - planned, axis=1)
            if emu:
                fe, _ = _slots(base / "emulator", u, re_)
                diff = max(diff, float(np.max(np.linalg.norm(fs - fe, axis=1))))
                curves[entry][f"{u} emulator"] = np.linalg.norm(fe - planned, axis=1)
            tt = np.arange(0.0, plan.scenario.t_s, 0.01)
            _, vel, acc = ref.sample(tt)
            need = max(need, float(np.max(thrust_demand(ARDUCOPTER_SITL, vel[:, :2], acc[:, :2]))))
        p = rs["planned_vs_flown"]
        pe = re_["planned_vs_flown"] if re_ else {"max_slot_position_error_m": float("nan")}
        rows.append({"mission": mission, "control": control, "speedup": args.speedup, "exit": sitl["exit"], "planned_asr": p["planned_asr_bps_hz"],
                     "flown_asr": p["flown_asr_bps_hz"], "asr_change_pct": 100.0 * (p["flown_asr_bps_hz"] / p["planned_asr_bps_hz"] - 1.0),
                     "max_slot_error_m": p["max_slot_position_error_m"],
                     "max_timing_error_ms": 1e3 * p["max_slot_timing_error_s"],
                     "emulator_max_slot_error_m": pe["max_slot_position_error_m"],
                     "emulator_vs_sitl_max_m": diff, "thrust_needed_mps2": need,
                     "airframe_accel_max_mps2": ARDUCOPTER_SITL.althold_accel_max_mps2,
                     "failed": ";".join(rs.get("failed") or [])})
        r = rows[-1]
        print(f"{entry}: exit {r['exit']}, ASR {r['planned_asr']:.4f} -> {r['flown_asr']:.4f} "
              f"({r['asr_change_pct']:+.3f} %), slots <= {r['max_slot_error_m']:.2f} m, timing <= "
              f"{r['max_timing_error_ms']:.0f} ms; emulator vs SITL <= {r['emulator_vs_sitl_max_m']:.2f} m; "
              f"needs {need:.1f} of {ARDUCOPTER_SITL.althold_accel_max_mps2:.1f} m/s^2", flush=True)
    print()
    print("| mission | control | exit | planned ASR | flown ASR | change | max slot error | max timing error | emulator vs SITL | "
          "thrust needed / airframe |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['mission']} | {r['control']} | {r['exit']} | {r['planned_asr']:.4f} | {r['flown_asr']:.4f} | {r['asr_change_pct']:+.3f} % "
              f"| {r['max_slot_error_m']:.2f} m | {r['max_timing_error_ms']:.0f} ms | {r['emulator_vs_sitl_max_m']:.2f} m | "
              f"{r['thrust_needed_mps2']:.1f} / {r['airframe_accel_max_mps2']:.1f} m/s^2 |")
    if args.csv and rows:
        with open(args.csv, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            for r in rows:
                w.writerow({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in r.items()})
    if args.png and curves:
        _plot(curves, args.png, args.speedup)
    return 0


def _plot(curves: dict, path: str, speedup: float) -> None:
    """One panel per flight: each slot's horizontal distance from its planned point, SITL and emulator."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(curves), figsize=(3.6 * len(curves), 3.2), squeeze=False)
    for ax, (entry, lines) in zip(axes[0], curves.items()):
        for name, err in lines.items():
            ax.plot(np.arange(len(err)), err, "-" if "SITL" in name else ":", label=name, lw=1.3,
                    color="tab:blue" if name.startswith("alice") else "tab:orange")
        ax.axhline(1.0, color="k", lw=0.7, ls="--", label="1.0 m (acceptance)")
        ax.set_title(entry.replace("@mission", " (mission mode)"), fontsize=9)
        ax.set_xlabel("slot n")
        ax.set_ylim(bottom=0.0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6.5)
    axes[0][0].set_ylabel("|flown - planned| at t0 + n dt (m)")
    fig.suptitle(f"ArduCopter 4.5.7 SITL (x{speedup:g}) and our emulator's ArduPilot profile", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
