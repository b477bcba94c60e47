"""Flown vs planned: recompute the flight with the planner's model and check every promise of the plan.

Like cvxportfolio's ``MarketSimulator``: the plan says what should happen; this module
takes what the ground station *received* -- position telemetry of each UAV, with the
vehicles' simulated ``time_boot_ms``, and the beamformer tables read back from the
vehicles -- samples the tracks at the slot times ``t0 + n dt`` (n = 0..N; linear
interpolation between telemetry samples, which fall exactly on the slot times when the
stream interval divides dt) and re-evaluates them with :mod:`planner`: a
:class:`planner.plan.Plan` is built from the *flown* positions and the *read-back* beams,
so secrecy rates (16)-(17), sensing gains (18), speeds (2), separation (3) and end points
(1) come from ``evaluate_slots`` / ``trajectory_report`` -- no second copy of a formula.

:func:`verify` returns an immutable :class:`VerificationReport`: one :class:`Check` per
promise with its value, tolerance and pass/fail (docs/sim.md lists them).
:func:`verify_flight` does the same for a :class:`Flight` (however it was flown) and adds
what only a flight record can tell (:func:`beam_slot_check`, :func:`failsafe_check`,
:func:`safety_checks`: a crash or a geofence breach in a vehicle's onboard log fails the
flight, naming the vehicle and the time).

This module holds the checks; the types they take and return -- :class:`FlownTrack`,
:class:`FlownBeams`, :class:`Flight`, :class:`Tolerances`, :class:`Check`,
:class:`VerificationReport` -- are in :mod:`sim.verify_types` (re-exported here).
"""

from __future__ import annotations

import math

import numpy as np

from planner.beams import covariance
from planner.model import trajectory_report
from planner.plan import Plan

from .verify_types import Check, Flight, FlownBeams, FlownTrack, Tolerances, VerificationReport

__all__ = ["FlownTrack", "FlownBeams", "Tolerances", "Check", "VerificationReport", "verify", "sample_track",
           "timing_errors", "along_track_timing_errors", "Flight", "verify_flight", "beam_slot_check", "failsafe_check",
           "safety_checks"]


def sample_track(track: FlownTrack, times_s) -> np.ndarray:
    """Positions (len(times), 3) at ``times_s`` by linear interpolation (NaN outside the telemetry's span)."""
    t = np.asarray(times_s, dtype=float)
    out = np.empty((len(t), 3))
    for k in range(3):
        out[:, k] = np.interp(t, track.t_s, track.enu_m[:, k], left=np.nan, right=np.nan)
    return out


def timing_errors(track: FlownTrack, planned_xy_m, slot_times_s, window_s: float, step_s: float = 1e-3,
                  quantum_m: float = 0.02) -> np.ndarray:
    """Per slot n = 0..N, when the flown track reached waypoint n, minus the slot time t0 + n dt.

    "Reached" is the first instant (within +-``window_s``) at which the along-leg progress
    on the incoming leg u[n-1] -> u[n] gets to the leg's length, i.e. the track crosses
    the plane through u[n] perpendicular to the leg.  This is well conditioned also where
    the UAV stops (the end point, a hover): the closest approach to a stop point is
    ill-defined when the waypoint is quantised to degE7 and telemetry samples are
    interpolated.  Waypoints and telemetry are degE7-quantised (< 1 cm per axis each), so
    the crossing is taken ``quantum_m`` before the leg's end and the time the remaining
    ``quantum_m`` takes at the leg's planned speed is added back.  Returns -window / +window when the crossing lies before / after the
    window, NaN for n = 0 and for zero-length legs (their timing is a departure, not an
    arrival; the position check covers them) and where there is no telemetry.
    """
    u = np.asarray(planned_xy_m, dtype=float)
    taus = np.arange(-window_s, window_s + step_s / 2, step_s)
    out = np.full(len(slot_times_s), np.nan)
    for i in range(1, len(u)):
        leg = u[i] - u[i - 1]
        length = float(np.linalg.norm(leg))
        if length < 1e-6:
            continue
        pos = sample_track(track, slot_times_s[i] + taus)[:, :2]
        if np.all(np.isnan(pos)):
            continue
        progress = (pos - u[i - 1]) @ (leg / length)
        goal = max(length - quantum_m, 0.5 * length)
        bias = (length - goal) / (length / (slot_times_s[i] - slot_times_s[i - 1]))
        done = np.flatnonzero(progress >= goal)
        if done.size == 0:
            out[i] = window_s
        elif done[0] == 0 and not np.isnan(progress[0]):
            out[i] = -window_s
        else:
            k = done[0]  # linear interpolation of the crossing between grid points k-1 and k
            p0, p1 = progress[k - 1], progress[k]
            frac = 0.0 if not np.isfinite(p0) or p1 == p0 else (goal - p0) / (p1 - p0)
            out[i] = (taus[k - 1] + frac * step_s if np.isfinite(p0) else taus[k]) + bias
    return out


def _reference(plan: Plan, uav: str):
    """The plan's continuous reference of ``uav``, or None (a plan without one)."""
    fn = getattr(plan, "reference", None)
    if fn is None:
        return None
    try:
        return fn(uav)
    except (KeyError, ValueError, AttributeError):
        return None


def along_track_timing_errors(track: FlownTrack, reference, t0_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Per slot n = 0..N, how late the flown track is on a smooth reference, and the reference speed.

    At t = t0 + n dt the flown position's error is projected on the reference's horizontal
    velocity: ``late = -(flown - ref) . v / |v|^2`` seconds (behind = late = positive).
    Where the reference is (nearly) at rest the value is NaN-free but meaningless; the
    caller masks it by the returned speed.
    """
    ts = reference.t_s
    pos, vel, _ = reference.sample(ts)
    flown = sample_track(track, t0_s + ts)
    v = vel[:, :2]
    speed = np.linalg.norm(v, axis=1)
    d = flown[:, :2] - pos[:, :2]
    with np.errstate(invalid="ignore", divide="ignore"):
        late = -np.sum(d * v, axis=1) / np.maximum(speed, 1e-9) ** 2
    return np.where(np.isfinite(late), late, np.nan), speed


def _max_gap(track: FlownTrack, t_lo: float, t_hi: float) -> float:
    """Longest stretch of [t_lo, t_hi] without a telemetry sample (inf if the span is not covered)."""
    t = track.t_s
    if len(t) == 0 or t[0] > t_lo + 1e-6 or t[-1] < t_hi - 1e-6:
        return math.inf
    inside = t[(t >= t_lo) & (t <= t_hi)]
    pts = np.concatenate([[t_lo], inside, [t_hi]])
    return float(np.max(np.diff(pts)))


def verify(plan: Plan, alice: FlownTrack, jack: FlownTrack | None, t0_s: float, beams: FlownBeams | None = None,
           tol: Tolerances = Tolerances(), mission_complete: dict | None = None, *,
           source: str = "telemetry") -> VerificationReport:
    """Check a flight against its plan (see the module docstring).

    ``t0_s``: the shared mission start in the vehicles' simulated time; slot n is at
    ``t0 + n dt``.  ``beams``: read back from the vehicles (default: the plan's own, when
    tables were not read).  ``mission_complete``: {"alice": bool, "jack": bool} as the
    vehicles reported (MISSION_CURRENT state COMPLETE).  ``source``: what the tracks are
    ("telemetry", or "onboard log": then the gap check is named ``log_gap_{uav}``).
    """
    sc = plan.scenario
    dt = sc.dt_s
    times = t0_s + sc.slot_times_s
    two = plan.jack_m is not None and jack is not None
    pos_tol = sc.acceptance_radius_m if tol.position_m is None else tol.position_m
    checks: list[Check] = []

    # -- telemetry coverage ------------------------------------------------------------------
    for who, tr in (("alice", alice), ("jack", jack if two else None)):
        if tr is None:
            continue
        prefix = "log" if source == "onboard log" else "telemetry"
        checks.append(Check(f"{prefix}_gap_{who}", _max_gap(tr, times[0], times[-1]), tol.telemetry_gap_frac_dt * dt,
                            "<=", "s", f"{len(tr)} samples ({source})"))
    a3 = sample_track(alice, times)
    j3 = sample_track(jack, times) if two else None
    a_xy = np.nan_to_num(a3[:, :2], nan=1e9)
    j_xy = None if j3 is None else np.nan_to_num(j3[:, :2], nan=1e9)

    # -- beams read back ---------------------------------------------------------------------
    fb = beams or FlownBeams.from_plan(plan)
    scale = max(float(np.max(np.abs(plan.w_a))), 1e-30)
    dev = float(np.max(np.abs(fb.w_a - plan.w_a))) / scale
    if two:
        dev = max(dev, float(np.max(np.abs(fb.w_j - plan.w_j))) / max(float(np.max(np.abs(plan.w_j))), 1e-30))
    rs = max(float(np.max(np.abs(plan.R_r))), 1e-30)
    dev = max(dev, float(np.max(np.abs(fb.R_r - plan.R_r))) / rs if np.any(plan.R_r) else float(np.max(np.abs(fb.R_r))))
    tgt_ok = bool(np.array_equal(np.asarray(fb.targets), plan.targets))
    # without read-back tables there is nothing to compare: the check fails (NaN) rather than
    # comparing the plan's beams with themselves
    checks.append(Check("beams_match_plan", dev if beams is not None else math.nan, tol.beam_rel, "<=", "rel",
                        ("read back from the vehicles" if beams is not None else "NOT read back: plan's beams used")
                        + ("" if tgt_ok else "; sensing targets differ")))
    if not tgt_ok:
        checks.append(Check("sensing_targets_match_plan", 0.0, 1.0, ">=", "", "table targets differ from the plan"))

    # -- the model on the flown positions and read-back beams (planner's functions) -------------
    flown = Plan(plan.scheme + "/flown", sc, a_xy, j_xy if two else None, covariance(fb.w_a),
                 covariance(fb.w_j), fb.R_r, fb.w_a, fb.w_j, np.asarray(fb.targets, dtype=int), {})
    r_plan, r_flown = plan.metrics.secrecy_rate_bps_hz, flown.metrics.secrecy_rate_bps_hz
    asr_p, asr_f = plan.asr_bps_hz, flown.asr_bps_hz
    checks.append(Check("asr_flown_vs_planned", abs(asr_f - asr_p) / max(abs(asr_p), 1e-12), tol.asr_rel, "<=", "rel",
                        f"planned {asr_p:.4f}, flown {asr_f:.4f} bps/Hz"))
    checks.append(Check("secrecy_rate_per_slot", float(np.max(np.abs(r_flown - r_plan))), tol.rate_abs_bps_hz, "<=",
                        "bps/Hz", "max |flown - planned| over slots"))
    m_plan, m_flown = plan.sensing_margins_db(), flown.sensing_margins_db()
    if m_plan.size:
        checks.append(Check("sensing_margin_min", float(np.min(m_flown)), -tol.sensing_margin_db, ">=", "dB",
                            f"planned min {float(np.min(m_plan)):.3f} dB; zeta >= Gamma in every sensing slot"))

    # -- trajectory promises (1)-(3) ------------------------------------------------------------
    tr = trajectory_report(sc, a_xy, j_xy if two else None)
    vlim = sc.v_max_mps * (1 + tol.speed_rel)
    checks.append(Check("max_speed_alice_slots", tr.max_speed_alice_mps, vlim, "<=", "m/s", "slot displacement / dt"))
    kind = "log" if source == "onboard log" else "telemetry"
    tel_a = _max_tel_speed(alice, times[0], times[-1])
    checks.append(Check(f"max_speed_alice_{kind}", tel_a, vlim, "<=", "m/s", f"{source} ground+climb speed"))
    if two:
        checks.append(Check("max_speed_jack_slots", tr.max_speed_jack_mps, vlim, "<=", "m/s", "slot displacement / dt"))
        checks.append(Check(f"max_speed_jack_{kind}", _max_tel_speed(jack, times[0], times[-1]), vlim, "<=", "m/s",
                            f"{source} ground+climb speed"))
        checks.append(Check("min_separation_3d", tr.min_separation_m, sc.d_min_m - tol.separation_m, ">=", "m",
                            f"d_min = {sc.d_min_m:g} m"))
    checks.append(Check("altitude_error_alice", _nanmax(np.abs(a3[:, 2] - sc.h_a_m)), tol.altitude_m, "<=", "m",
                        f"H_a = {sc.h_a_m:g} m"))
    if two:
        checks.append(Check("altitude_error_jack", _nanmax(np.abs(j3[:, 2] - sc.h_j_m)), tol.altitude_m, "<=",
                            "m", f"H_j = {sc.h_j_m:g} m"))
    checks.append(Check("start_point_alice", tr.start_error_alice_m, pos_tol, "<=", "m", "at t0"))
    checks.append(Check("end_point_alice", tr.end_error_alice_m, pos_tol, "<=", "m", "at t0 + T"))
    if two:
        checks.append(Check("start_point_jack", tr.start_error_jack_m, pos_tol, "<=", "m", "at t0"))
        checks.append(Check("end_point_jack", tr.end_error_jack_m, pos_tol, "<=", "m", "at t0 + T"))

    # -- slot positions and timing --------------------------------------------------------------
    terr = {}
    for who, xy, planned in (("alice", a_xy, plan.alice_m), ("jack", j_xy, plan.jack_m if two else None)):
        if planned is None:
            continue
        checks.append(Check(f"slot_position_error_{who}", float(np.max(np.linalg.norm(xy - planned, axis=1))), pos_tol,
                            "<=", "m", "max over n of |flown(t0 + n dt) - planned u[n]|"))
        track = alice if who == "alice" else jack
        ref = _reference(plan, who)
        if ref is not None and ref.kind != "linear":
            # a smooth reference: the along-track error at t0 + n dt divided by the reference speed
            te, speed = along_track_timing_errors(track, ref, t0_s)
            v_min = max(tol.timing_min_speed_mps, tol.timing_min_speed_frac_vmax * sc.v_max_mps)
            speed = np.where(speed >= v_min, speed, 0.0)
            how = f"along-track error / reference speed at t0 + n dt where the reference is >= {v_min:g} m/s"
        else:
            te = timing_errors(track, planned, times, 0.5 * dt)
            speed = np.concatenate([[0.0], np.linalg.norm(np.diff(planned, axis=0), axis=1) / dt])
            how = "arrival at each waypoint (crossing its leg's end plane) vs t0 + n dt"
        te = np.where(speed >= tol.timing_min_speed_mps, te, np.nan)  # hovers and crawls: position check only
        terr[who] = te
        checks.append(Check(f"slot_timing_error_{who}", float(np.nanmax(np.abs(te))) if np.any(np.isfinite(te)) else math.nan,
                            tol.timing_frac_dt * dt, "<=", "s", how))
    for who, done in (mission_complete or {}).items():
        checks.append(Check(f"mission_complete_{who}", 1.0 if done else 0.0, 1.0, ">=", "", "vehicle reported COMPLETE"))

    worst = None
    if sc.robust_eve:
        worst, more = _worst_case(plan, flown, tol)
        checks += more
    return VerificationReport(plan.scheme, tuple(checks), float(t0_s), float(asr_p), float(asr_f), r_plan.copy(),
                              r_flown.copy(), m_plan, m_flown, a3, j3, terr, worst)


def _worst_case(plan: Plan, flown: Plan, tol: Tolerances) -> tuple[dict, list[Check]]:
    """Several or uncertain Eves: the worst case over the disks of the plan and of the flight (both
    from :attr:`planner.plan.Plan.worst_case`), and the secrecy rate of the flight at hidden "true" Eve
    positions drawn (seeded) in the disks, which can never be below the flight's verified worst case."""
    from planner.eve_region import draw_true_eves, true_eve_rates

    sc = plan.scenario
    wp, wf = plan.worst_case, flown.worst_case
    true_m = draw_true_eves(sc, tol.true_eve_seed)
    rates = true_eve_rates(sc, flown, true_m)
    out = {"planned_asr_bps_hz": wp["worst_case_asr_bps_hz"], "planned_lower_bound_bps_hz": wp["worst_case_asr_lower_bound_bps_hz"],
           "flown_asr_bps_hz": wf["worst_case_asr_bps_hz"], "flown_lower_bound_bps_hz": wf["worst_case_asr_lower_bound_bps_hz"],
           "true_eve_seed": int(tol.true_eve_seed), "true_eves_m": true_m.tolist(),
           "true_eve_asr_bps_hz": float(np.mean(rates)), "true_eve_slot_rates_bps_hz": rates.tolist(),
           "flown_worst_eve_m": wf["worst_eve_m"]}
    p, f = wp["worst_case_asr_bps_hz"], wf["worst_case_asr_bps_hz"]
    low = np.asarray(wf["slot_rate_lower_bound_bps_hz"])
    checks = [Check("worst_case_asr_flown", abs(f - p) / max(abs(p), 1e-12), tol.asr_rel, "<=", "rel",
                    f"planned {p:.4f}, flown {f:.4f} bps/Hz over every Eve's disk"),
              Check("true_eve_rate_vs_worst_case", float(np.min(rates - low)), -1e-9, ">=", "bps/Hz",
                    f"hidden Eve(s) seed {tol.true_eve_seed}: flown ASR {np.mean(rates):.4f} bps/Hz; min over slots of "
                    "(rate at the true Eves - verified worst case)")]
    return out, checks


def _nanmax(x) -> float:
    """Max ignoring NaN; NaN (a failing check) when every value is NaN, without numpy's warning."""
    x = np.asarray(x, dtype=float)
    return float(np.max(x[np.isfinite(x)])) if np.any(np.isfinite(x)) else math.nan


def _max_tel_speed(track: FlownTrack, t_lo: float, t_hi: float) -> float:
    sel = (track.t_s >= t_lo - 1e-9) & (track.t_s <= t_hi + 1e-9)
    if not np.any(sel):
        return math.nan
    return float(np.max(np.linalg.norm(track.vel_mps[sel], axis=1)))


def beam_slot_check(log, uav: str, t0_s: float, dt_s: float, n_slots: int) -> Check:
    """The beam-table slot the vehicle applied against the schedule.

    ``log``: anything that answers ``slot_at(times_s)`` on the vehicle's clock -- a
    :class:`sim.flightlog.FlightLog` with its ``beam_slot`` column (our emulator) or the
    payload's :class:`sim.beamlog.BeamLog`.  Slot n (1..N) is the transmission at u[n],
    applied while the UAV flies the interval ((n - 1) dt, n dt] after t0; checked at the
    middle of each interval.  Value: number of slots whose applied beam-table slot differs.
    """
    if log is None or not len(log):
        return Check(f"beam_slot_schedule_{uav}", math.nan, 0.0, "<=", "slots", "no onboard log")
    mids = t0_s + (np.arange(1, n_slots + 1) - 0.5) * dt_s
    got = np.asarray(log.slot_at(mids)).astype(int)
    bad = np.flatnonzero(got != np.arange(1, n_slots + 1))
    what = "payload beam log" if hasattr(log, "switch_s") else "onboard log"
    detail = f"applied slot at mid-slot times, {n_slots} slots ({what})"
    if bad.size:
        detail += f"; first mismatch slot {bad[0] + 1}: applied {got[bad[0]]}"
    return Check(f"beam_slot_schedule_{uav}", float(bad.size), 0.0, "<=", "slots", detail)


def failsafe_check(uav: str, t0_s: float, t_end_s: float, log=None, offboard_mode: int | None = None,
                   left_offboard=()) -> Check:
    """Offboard control held from t0 to the end: seconds of [t0, t_end] the vehicle spent in another mode.

    From the onboard log's mode column when the offboard mode code is known, otherwise
    from the heartbeats the streamer saw (``left_offboard``: ((vehicle time, custom_mode), ...)).
    """
    name = f"offboard_held_{uav}"
    if log is not None and len(log) and offboard_mode is not None:
        sel = (log.t_s >= t0_s) & (log.t_s <= t_end_s)
        if not np.any(sel):
            return Check(name, math.nan, 0.0, "<=", "s", "the onboard log does not cover the flight")
        out = sel & (np.asarray(log.mode) != offboard_mode)
        value = float(np.count_nonzero(out) * log.period_s)
        if value > 0:
            i = int(np.flatnonzero(out)[0])
            return Check(name, value, 0.0, "<=", "s",
                         f"FAILSAFE: left offboard at t0 + {log.t_s[i] - t0_s:.2f} s (mode code {int(log.mode[i])}), "
                         "onboard log")
        return Check(name, 0.0, 0.0, "<=", "s", "offboard from t0 to the end (onboard log)")
    if left_offboard:
        t, mode = left_offboard[0]
        return Check(name, float(max(t_end_s - t, 0.0)), 0.0, "<=", "s",
                     f"FAILSAFE: heartbeat showed custom_mode {mode} at t0 + {t - t0_s:.2f} s")
    return Check(name, 0.0, 0.0, "<=", "s", "no heartbeat outside offboard while streaming")


def safety_checks(log, uav: str, t0_s: float) -> tuple[Check, ...]:
    """What the onboard log says about safety over the whole log: ``no_crash_{uav}`` and ``geofence_{uav}``.

    From the log's ``crashed`` and ``fence_breach`` columns (:class:`sim.flightlog.FlightLog`: our
    emulator's A2GV flags, ArduPilot's CRASH_CHECK and FAILSAFE_FENCE errors).
    ``no_crash``: 1 if the vehicle crashed (must be 0); ``geofence``: seconds spent outside
    the fence while armed and airborne (must be 0).  The detail names the vehicle and the
    first time (vehicle clock, and relative to t0).  No log: no checks (nothing to tell).
    """
    if log is None or not len(log):
        return ()
    t = np.asarray(log.t_s)
    out = []
    crashed = np.asarray(log.crashed)
    if np.any(crashed):
        i = int(np.flatnonzero(crashed)[0])
        out.append(Check(f"no_crash_{uav}", 1.0, 0.0, "<=", "", f"CRASH: {uav} crashed at t = {t[i]:.2f} s "
                         f"(t0 {t[i] - t0_s:+.2f} s) at ({log.pos_m[i][0]:.1f}, {log.pos_m[i][1]:.1f}) m, onboard log"))
    else:
        out.append(Check(f"no_crash_{uav}", 0.0, 0.0, "<=", "", "no crash in the onboard log"))
    outside = np.asarray(log.fence_breach)
    if np.any(outside):
        i = int(np.flatnonzero(outside)[0])
        out.append(Check(f"geofence_{uav}", float(np.count_nonzero(outside) * log.period_s), 0.0, "<=", "s",
                         f"GEOFENCE: {uav} breached its geofence at t = {t[i]:.2f} s (t0 {t[i] - t0_s:+.2f} s) "
                         f"at ({log.pos_m[i][0]:.1f}, {log.pos_m[i][1]:.1f}, {log.pos_m[i][2]:.1f}) m, onboard log"))
    else:
        out.append(Check(f"geofence_{uav}", 0.0, 0.0, "<=", "s", "inside the geofence (or none) throughout the log"))
    return tuple(out)


def verify_flight(plan: Plan, flight: Flight, tol: Tolerances | None = None) -> VerificationReport:
    """:func:`verify` on a :class:`Flight`, plus what only a flight record can tell.

    Offboard control: slot positions within 0.5 m (``Tolerances.position_m``), the
    applied beam slot against the schedule, offboard held from t0 to t0 + T (a failsafe
    fails the flight).  Any control, from the onboard logs: no crash, never outside the
    geofence (:func:`safety_checks`).  The live telemetry's longest gap is reported as an informational
    check when the tracks come from the onboard log: it never fails a run.
    """
    sc = plan.scenario
    if tol is None:
        tol = Tolerances(position_m=0.5, asr_rel=0.005) if flight.control == "offboard" else Tolerances()  # issue 10
    beams = FlownBeams.from_tables(plan, flight.tables["alice"], flight.tables.get("jack")) if flight.tables else None
    rep = verify(plan, flight.tracks["alice"], flight.tracks.get("jack"), flight.t0_s, beams, tol,
                 mission_complete=flight.complete if flight.control == "mission" else None, source=flight.source)
    extra = list(flight.checks)
    t_lo, t_hi = flight.t0_s, flight.t0_s + sc.t_s
    for uav in flight.uavs:
        log = flight.logs.get(uav)
        extra += safety_checks(log, uav, flight.t0_s)
        if flight.source == "onboard log":  # the payload's beam log where the log carries one, else its column
            beams = getattr(log, "beams", None)
            extra.append(beam_slot_check(beams if beams is not None else log, uav, flight.t0_s, sc.dt_s, sc.n_slots))
            tel = flight.telemetry.get(uav)
            if tel is not None:
                extra.append(Check(f"telemetry_gap_{uav}", _max_gap(tel, t_lo, t_hi), tol.telemetry_gap_frac_dt * sc.dt_s,
                                   "<=", "s", f"live telemetry, {len(tel)} samples (informational)", required=False))
        if flight.control == "offboard":
            left = tuple((flight.streams.get(uav) or {}).get("left_offboard") or ())
            extra.append(failsafe_check(uav, t_lo, t_hi, log, flight.offboard_mode, left))
    return rep.with_checks(*extra)
