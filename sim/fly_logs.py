"""The onboard logs of a flight and the tracks verification judges (step 7 of :func:`sim.fly.fly_plan`).

:func:`download_logs` fetches each vehicle's newest DataFlash log over the LOG_* protocol (whole from our
emulated vehicles; the mission's window of it from an autopilot whose log covers the take-off and the landing,
:func:`sim.log_window.fetch_window`) and each payload component's beam log; :func:`tracks` puts them on the
reference vehicle's clock and picks what is verified (the log; the live telemetry only where there is none).
``s`` is the :class:`sim.fly._Session`.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from .procs import RunError

__all__ = ["download_logs", "tracks", "truth_checks"]


def download_logs(s, t0):
    """Each vehicle's newest onboard log over the LOG_* protocol, read (None where unavailable): whole from our
    emulated vehicles, the mission's window of it (:func:`sim.log_window.fetch_window`) from an autopilot
    whose log covers the take-off and the landing too; and each payload component's beam log."""
    from mavlink_bridge.log_client import LogFetchOp

    from .flightlog import read_beam_log, read_flight_log
    from .log_window import fetch_window

    t = time.monotonic()
    raw, beams, windows = {}, {}, {}
    whole = [u for u in s.uavs if not s.profile(u).boots_on_ground]
    payloads = list(s.uavs)  # every vehicle's payload component keeps a beam log
    ops = {}

    def factory(key, make_op):
        def make():
            ops[key] = make_op()
            return ops[key]
        return make
    jobs = {u: [factory(u, lambda u=u: LogFetchOp(s.tgt(u)))] for u in whole}
    for u in payloads:  # on a shared link, after the vehicle's own log
        jobs.setdefault(s.plink(u), []).append(factory(("payload", u), lambda u=u: LogFetchOp(s.ptgt(u))))
    res = s.gs.run(jobs, on_message=s.feed, deadline_s=300.0) if jobs else {}
    s.check_alive()
    for key, op in ops.items():
        o = op.outcome
        u = key[1] if isinstance(key, tuple) else key
        if o is not None and o.ok:
            (beams if isinstance(key, tuple) else raw)[u] = o.data
        else:
            who = s.targets[u].payload_label + "'s beam log" if isinstance(key, tuple) else f"{u}: onboard log"
            s.log(f"[fly] {who} download failed: {o.message() if o else 'nothing ran'}")
    for u in s.uavs:
        if u in whole:
            continue

        def run(op, u=u):
            r = s.gs.run({u: [lambda: op]}, on_message=s.feed, attempts=1, deadline_s=300.0)[u]
            return r[-1].outcome
        try:
            raw[u], windows[u] = fetch_window(run, s.tgt(u), t0[u] - 5.0, t0[u] + s.sc.t_s + 5.0)
        except ValueError as e:
            s.log(f"[fly] {u}: onboard log download failed: {e}")
    out = {}
    for u in s.uavs:
        if u not in raw:
            out[u] = None
            continue
        try:
            out[u] = read_flight_log(raw[u], origin=s.origin)
            if u in beams:
                out[u] = dataclasses.replace(out[u], beams=read_beam_log(beams[u]))
        except ValueError as e:
            s.log(f"[fly] {u}: onboard log not readable: {e}")
            out[u] = None
    if raw:
        of = ", ".join(f"{u} {w['size_bytes'] / 2**20:.1f} MiB" for u, w in windows.items())
        s.log(f"[fly] downloaded {len(raw)} onboard log(s), {sum(len(b) for b in raw.values()) / 1024:.0f} KiB"
                 + (f" (the mission's window of {of})" if windows else "")
                 + (f" and {len(beams)} beam log(s)" if beams else "") + f", in {time.monotonic() - t:.2f} s")
    return out, {**raw, **{f"{u}-payload": b for u, b in beams.items()}}


def tracks(s, logs, t0, t0_ref):
    shift = {u: t0_ref - t0[u] for u in s.uavs}  # onto the reference vehicle's clock
    telemetry = {u: _shift_track(s.recs[u].track(), shift[u]) for u in s.uavs}
    if logs and all(logs.get(u) is not None for u in s.uavs):
        logs = {u: _as_flown(logs[u].shifted(shift[u])) for u in s.uavs}  # its payload's beam log too
        return {u: logs[u].track() for u in s.uavs}, telemetry, logs, "onboard log"
    if s.opts.require_logs:
        missing = [s.targets[u].label for u in s.uavs if logs.get(u) is None]
        raise RunError(f"downloading the onboard logs: none from {', '.join(missing)} (verification needs the "
                       "vehicles' own logs; the live telemetry may have gaps)")
    if s.opts.download_logs:
        s.log("[fly] warning: no onboard logs; verifying from the live telemetry")
    return telemetry, telemetry, logs, "telemetry"


def truth_checks(logs, t0_s: float, T: float) -> list:
    """Informational: how far a simulator's truth was from the autopilot's estimate over [t0, t0 + T] (the
    estimate is what is verified for ArduPilot; docs/ardupilot.md)."""
    from .verify_types import Check

    out = []
    for u, log in (logs or {}).items():
        if log is None or log.truth_pos_m is None or log.estimate_pos_m is None or log.autopilot != "ardupilot":
            continue
        sel = (log.t_s >= t0_s) & (log.t_s <= t0_s + T)
        d = (log.estimate_pos_m - log.truth_pos_m)[sel]
        d = d[np.all(np.isfinite(d), axis=1)]
        if not len(d):
            continue
        out.append(Check(f"truth_vs_estimate_{u}", float(np.max(np.hypot(d[:, 0], d[:, 1]))), math.inf, "<=", "m",
                         f"SITL truth (SIM2) vs ArduPilot's estimate (POS), horizontal; vertical up to "
                         f"{float(np.max(np.abs(d[:, 2]))):.2f} m (barometric altitude); informational", required=False))
    return out


def _as_flown(log):
    """The track verification judges: an autopilot's own estimate (ArduPilot's POS: what it flew by) where its log
    also carries a simulator's truth (SITL's SIM2, whose barometric altitude differs from the EKF's by ~4 %; issue
    "Wind and the airframe as it is" judges secrecy on the truth); our emulator's truth (= its estimate) else."""
    if log.autopilot == "ardupilot" and log.estimate_pos_m is not None and np.any(np.isfinite(log.estimate_pos_m)):
        ok = np.all(np.isfinite(log.estimate_pos_m), axis=1)
        return dataclasses.replace(log, pos_m=log.estimate_pos_m, source="estimate").window_rows(ok)
    return log


def _shift_track(track, shift_s: float):
    if not shift_s:
        return track
    from .verify_types import FlownTrack

    return FlownTrack(track.t_s + shift_s, track.enu_m, track.vel_mps)
