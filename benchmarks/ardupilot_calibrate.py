"""Fit the airframe model of planner.tracking to ArduCopter SITL flights (what ARDUCOPTER_SITL holds).

    .venv/bin/python benchmarks/ardupilot_calibrate.py RUN_DIR [RUN_DIR ...] [--out FILE.json]

Each RUN_DIR is the output of ``a2g-isac run MISSION --autopilot ardupilot`` (report.json, gcs.tlog with
every setpoint the GCS sent, flightlog-<uav>.BIN with the mission's window of ArduCopter's own log).  For
every UAV the setpoints are read back from the tlog (in the vehicle's own local frame, advanced between
messages with their velocity and acceleration as GUIDED does), the model (planner.tracking.track) is
flown with them, and the airframe's numbers --
drag per axis, momentum drag, thrust lag, lean limit and the *effective* controller gains (the
model's cascade is simpler than AC_PosControl's, so its best gains are not the vehicle's PSC_* values)
-- are fitted by Nelder-Mead to the squared horizontal distance between the model and ArduPilot's
estimate (POS) over [t0 - 1 s, t0 + T + 1 s].  Prints the fit, the largest per-slot model-vs-SITL
distance of each flight before and after, and writes the fitted airframe as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: what is fitted: the airframe's physics, the estimate's lag and the effective velocity-loop gains (filters and limits are the
#: vehicle's own, read from its log; the structure is ArduCopter's, planner/tracking_model.py)
FIELDS = ("drag_per_m", "momentum_drag_per_s", "thrust_lag_s", "estimate_lag_s", "pos_p", "vel_p", "vel_i", "vel_d")


def _setpoints(tlog: Path, sysid: int):
    """(t_s, pos (K, 2), vel, acc) ENU in the vehicle's local frame of every SET_POSITION_TARGET_LOCAL_NED to ``sysid``."""
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(tlog))
    rows = []
    while True:
        x = m.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")
        if x is None:
            break
        if x.target_system == sysid:
            rows.append((x.time_boot_ms / 1000.0, x.y, x.x, x.vy, x.vx, x.afy, x.afx))  # NED -> ENU (east, north)
    r = np.array(rows)
    return r[:, 0], r[:, 1:3], r[:, 3:5], r[:, 5:7]


def _held(t, ts, p, v, a):
    """Commands on the grid ``t``: the latest setpoint advanced with its own velocity and acceleration."""
    k = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 1)
    tau = np.clip(t - ts[k], 0.0, None)[:, None]
    return p[k] + v[k] * tau + 0.5 * a[k] * tau ** 2, v[k] + a[k] * tau, a[k]


#: ArduCopter parameters the GCS sets per flight -> Airframe fields (and scale): the shaper's and lean limits
LIMIT_PARAMS = {"WPNAV_ACCEL": ("shaper_accel_mps2", 0.01), "PSC_JERK_XY": ("jerk_max_mps3", 1.0),
                "ATC_ACCEL_P_MAX": ("angle_accel_max_dps2", 0.01), "ANGLE_MAX": ("lean_max_deg", 0.01)}


def _limits(binlog: Path, t0: float) -> dict:
    """{Airframe field: value} of :data:`LIMIT_PARAMS` in force at ``t0`` (the PARM records of the onboard log)."""
    from pymavlink import DFReader

    f, got = DFReader.DFReader_binary(str(binlog)), {}
    while True:
        m = f.recv_match(type="PARM")
        if m is None:
            break
        if m.Name in LIMIT_PARAMS and m.TimeUS / 1e6 <= t0:
            name, scale = LIMIT_PARAMS[m.Name]
            got[name] = float(m.Value) * scale
    return got


def flights(run_dirs):
    """[(name, command (t, p, v, a), flown (t, en), slot times, planned slot points)] of every UAV of every run,
    in each vehicle's own local frame and boot clock."""
    from mavlink_bridge.geodesy import Origin
    from planner.plan import load_plan
    from sim.flightlog import read_flight_log

    out = []
    for d in map(Path, run_dirs):
        plan = load_plan(next(d.glob("plan-*.json")))
        rep = json.loads((d / "report.json").read_text())
        sc = plan.scenario
        mission = Origin.from_scenario(sc)
        for u in (("alice", "jack") if plan.jack_m is not None else ("alice",)):
            local = Origin(*rep["ground"]["local_origin"][u])
            sysid = sc.alice_sysid if u == "alice" else sc.jack_sysid
            ts, p, v, a = _setpoints(d / "gcs.tlog", sysid)
            t0 = rep["t0_s"] + rep["timesync"][u]["offset_s"] - rep["timesync"]["alice"]["offset_s"]  # its own clock
            t = np.arange(t0 - 1.0, t0 + sc.t_s + 1.0 + 1e-9, 0.01)
            cp, cv, ca = _held(t, ts, p, v, a)
            raw = (d / f"flightlog-{u}.BIN").read_bytes()
            log = read_flight_log(raw, origin=local)
            est = log.estimate_pos_m
            ok = np.all(np.isfinite(est), axis=1)
            sel = ok & (log.t_s >= t[0]) & (log.t_s <= t[-1])
            from sim.fly_guided import frame_map

            planned = plan.reference(u).sample(sc.slot_times_s)[0]
            to_local = frame_map(mission, local)
            planned = (planned if to_local is None else to_local(planned))[:, :2]
            out.append((f"{d.parent.name if d.name == 'sitl' else d.name}/{u}", (t, cp, cv, ca),
                        (log.t_s[sel], est[sel, :2]), t0 + sc.slot_times_s, planned, _limits(d / f"flightlog-{u}.BIN", t0)))
    return out


def errors(af, data):
    from planner.tracking import track

    cost, worst = 0.0, []
    for name, (t, p, v, a), (tl, flown), slots, planned, limits in data:
        r = track(replace(af, **limits), t, p, v, a)
        model = np.stack([np.interp(tl, t, r["pos"][:, k]) for k in range(2)], axis=1)
        cost += float(np.mean(np.sum((model - flown) ** 2, axis=1)))
        ms = np.stack([np.interp(slots, t, r["pos"][:, k]) for k in range(2)], axis=1)
        fs = np.stack([np.interp(slots, tl, flown[:, k]) for k in range(2)], axis=1)
        worst.append((name, float(np.max(np.linalg.norm(ms - fs, axis=1))),
                      float(np.max(np.linalg.norm(fs - planned, axis=1)))))
    return cost / max(len(data), 1), worst


def main(argv=None) -> int:
    from scipy.optimize import minimize

    from planner.tracking import ARDUCOPTER_SITL

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="output directories of run --autopilot ardupilot")
    ap.add_argument("--out", default=None, help="write the fitted airframe here (JSON)")
    ap.add_argument("--iterations", type=int, default=300)
    ap.add_argument("--fields", default=",".join(FIELDS), help="comma-separated Airframe fields to fit")
    args = ap.parse_args(argv)
    data = flights(args.runs)
    fields = tuple(args.fields.split(","))
    base = ARDUCOPTER_SITL
    c0, w0 = errors(base, data)

    def cost(x):
        try:
            af = replace(base, **dict(zip(fields, map(float, x))))
        except ValueError:
            return 1e9
        return errors(af, data)[0]
    x0 = [getattr(base, f) for f in fields]
    res = minimize(cost, x0, method="Nelder-Mead", options={"maxiter": args.iterations, "xatol": 1e-4, "fatol": 1e-6})
    fit = replace(base, **dict(zip(fields, (round(float(x), 4) for x in res.x))))
    c1, w1 = errors(fit, data)
    print(f"{len(data)} flights; mean squared model-vs-SITL distance {c0:.4f} -> {c1:.4f} m^2")
    print(f"{'flight':32s} {'model-SITL before':>18s} {'after':>8s} {'SITL-plan':>10s}  (max over slots, m)")
    for (name, b, flown), (_, a, _) in zip(w0, w1):
        print(f"{name:32s} {b:18.3f} {a:8.3f} {flown:10.3f}")
    print("fitted: " + ", ".join(f"{f}={getattr(fit, f):g}" for f in fields))
    if args.out:
        Path(args.out).write_text(json.dumps(fit.to_dict(), indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
