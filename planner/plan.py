"""The Plan: what a scheme decided, per slot, and its JSON file (docs/plan-format.md).

A :class:`Plan` stores the raw per-slot arrays (positions, beam covariances, extracted
beams, sensing assignment); every figure of merit is derived from them with
:mod:`planner.model`, so a plan read back from JSON reports exactly what the model
gives on the file's own positions and beams.

Which beams are "transmitted": the extracted rank-one beams ``w_a``/``w_j`` (as the
MAVLink beamformer tables carry them) and the sensing covariance ``R_r`` (sent as its
``M_s`` eigen-beams).  ``W_a``/``W_j`` are the SDR solutions kept for diagnosis; for
the MRT benchmarks they equal ``w w^H``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from .beams import covariance
from .errors import PlanFormatError
from .reference import CUBIC, LINEAR, Reference
from .safe_load import MAX_PLAN_BYTES, InputError, parse_json, read_text
from .dynamics import dynamics_report, dynamics_violations, limits_for
from .model import SlotMetrics, TrajectoryReport, constraint_violations, evaluate_slots, trajectory_report
from .scenario import Scenario, scenario_from_dict
from .units import ratio_to_db

__all__ = ["Plan", "FORMAT", "VERSION", "READ_VERSIONS", "load_plan"]

FORMAT = "a2g-isac-plan"
VERSION = 2
READ_VERSIONS = (1, 2)  # version 1: no velocities, accelerations or reference section


@dataclass(frozen=True, eq=False)
class Plan:
    """One scheme's plan for a scenario.

    ``alice_m``/``jack_m``: horizontal tracks (N+1, 2), row 0 the start u[0] and row n
    slot n (``jack_m`` is None for single-UAV).  ``W_a``, ``W_j``, ``R_r``: (N, M, M)
    complex; ``w_a``, ``w_j``: (N, M) complex; ``targets``: (N,) target index per slot
    (-1 in SC slots).  ``solver``: JSON-able statistics of the scheme.
    """

    scheme: str
    scenario: Scenario
    alice_m: np.ndarray
    jack_m: np.ndarray | None
    W_a: np.ndarray
    W_j: np.ndarray
    R_r: np.ndarray
    w_a: np.ndarray
    w_j: np.ndarray
    targets: np.ndarray
    solver: dict = field(default_factory=dict)
    # wall-clock times of the planning run: reported, never written to the plan file (same input, same bytes)
    timing: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        n, m = self.scenario.n_slots, self.scenario.antennas
        checks = {"alice_m": (self.alice_m, (n + 1, 2)), "W_a": (self.W_a, (n, m, m)), "W_j": (self.W_j, (n, m, m)),
                  "R_r": (self.R_r, (n, m, m)), "w_a": (self.w_a, (n, m)), "w_j": (self.w_j, (n, m)),
                  "targets": (self.targets, (n,))}
        if self.jack_m is not None:
            checks["jack_m"] = (self.jack_m, (n + 1, 2))
        for name, (arr, shape) in checks.items():
            if np.shape(arr) != shape:
                raise PlanFormatError(f"{name}: shape {np.shape(arr)}, expected {shape}")

    # --- derived ---------------------------------------------------------------------------
    @property
    def n_slots(self) -> int:
        return self.scenario.n_slots

    @property
    def alice_slots_m(self) -> np.ndarray:
        """Alice's positions in the transmission slots n = 1..N, (N, 2)."""
        return self.alice_m[1:]

    @property
    def jack_slots_m(self) -> np.ndarray | None:
        return None if self.jack_m is None else self.jack_m[1:]

    @property
    def phases(self) -> list[str]:
        return ["SCS" if t >= 0 else "SC" for t in self.targets]

    @cached_property
    def metrics(self) -> SlotMetrics:
        """The model on the transmitted beams (w_a, w_j, R_r) and positions."""
        jack = self.jack_slots_m
        return evaluate_slots(self.scenario, self.alice_slots_m, covariance(self.w_a), self.R_r,
                              jack, None if jack is None else covariance(self.w_j))

    @property
    def asr_bps_hz(self) -> float:
        return self.metrics.asr_bps_hz

    def reference(self, uav: str) -> Reference:
        """The continuous reference of ``uav`` ("alice" | "jack") between its slot points (:mod:`planner.reference`)."""
        sc = self.scenario
        if uav == "alice":
            track, alt, v0, v1 = self.alice_m, sc.h_a_m, sc.alice_start_velocity_mps, sc.alice_end_velocity_mps
        elif uav == "jack" and self.jack_m is not None:
            track, alt, v0, v1 = self.jack_m, sc.h_j_m, sc.jack_start_velocity_mps, sc.jack_end_velocity_mps
        else:
            raise ValueError(f"uav: got {uav!r}; this {self.scheme} plan has " + ("alice, jack" if self.jack_m is not None else "alice"))
        return Reference.build(CUBIC if sc.has_dynamics_limits else LINEAR, track, sc.dt_s, alt, v0, v1)

    @cached_property
    def trajectory(self) -> TrajectoryReport:
        return trajectory_report(self.scenario, self.alice_m, self.jack_m)

    @property
    def uavs(self) -> tuple[str, ...]:
        return ("alice",) if self.jack_m is None else ("alice", "jack")

    @cached_property
    def worst_case(self) -> dict | None:
        """The verified worst case over every Eve's disk (:func:`planner.eve_region.worst_leakage`), or
        None for the paper's single, exactly known Eve.  Per slot: the secrecy rate at the worst Eve
        position found (``slot_rate_bps_hz``, attained there), a rate no position of any disk can push
        the slot below (``slot_rate_lower_bound_bps_hz``), and where that worst Eve sits."""
        sc = self.scenario
        if not sc.robust_eve:
            return None
        from .beams import covariance
        from .eve_region import worst_leakage
        from .model import channel, sinr

        jack = self.jack_slots_m
        W_a, W_j = covariance(self.w_a), None if jack is None else covariance(self.w_j)
        wl = worst_leakage(sc, self.alice_slots_m, W_a, self.R_r, jack, W_j)
        M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
        h_jb = None if jack is None else channel(jack, sc.h_j_m, sc.bob_m, M, s, beta, axis=sc.jack_axis)
        h_ab = channel(self.alice_slots_m, sc.h_a_m, sc.bob_m, M, s, beta, axis=sc.alice_axis)
        g_b = sinr(h_ab, W_a, sc.noise_bob_w, h_jb, W_j,
                   sc.phi_jb, self.R_r, sc.phi_rb)
        bob = np.log2(1.0 + g_b)
        rate, low = np.maximum(bob - wl.value_bps_hz, 0.0), np.maximum(bob - wl.bound_bps_hz, 0.0)
        return {"worst_case_asr_bps_hz": float(np.mean(rate)), "worst_case_asr_lower_bound_bps_hz": float(np.mean(low)),
                "max_error_bps_hz": float(np.max(rate - low)),
                "slot_rate_bps_hz": rate.tolist(), "slot_rate_lower_bound_bps_hz": low.tolist(),
                "worst_eve_m": wl.where_m.tolist(), "worst_eve_index": wl.eve_index.tolist(),
                "eves_m": sc.all_eves_m.tolist(), "radii_m": sc.eve_radii_m.tolist(),
                "method": "branch and bound over boxes of each Eve's disk (docs/plan-format.md, worst_case)"}

    @cached_property
    def certificate(self) -> dict:
        """Upper bounds on the ASR at the plan's positions and over every feasible design, and the
        plan's gaps to them (:mod:`planner.certificate`); derived from the plan, never read from a file."""
        from .certificate import certificate

        return certificate(self)

    @cached_property
    def dynamics(self) -> dict:
        """Peak speed, acceleration and jerk of each UAV's continuous reference (:func:`planner.dynamics.dynamics_report`)."""
        return {u: dynamics_report(self.reference(u)) for u in self.uavs}

    def violations(self) -> list[str]:
        """Violations of (1)-(3), the power budgets, the dynamics limits and the geofence (slot points at
        least its margin inside; :meth:`planner.geofence.Geofence.slot_violations`), empty for a feasible plan."""
        jack = self.jack_m
        out = constraint_violations(self.scenario, self.alice_m, covariance(self.w_a), self.R_r,
                                    jack, None if jack is None else covariance(self.w_j))
        if self.scenario.has_dynamics_limits:
            for u in self.uavs:
                out += dynamics_violations(self.reference(u), limits_for(self.scenario, u), u.capitalize())
        if self.scenario.geofence is not None:
            for u, track in (("Alice", self.alice_m), ("Jack", jack)):
                if track is not None:
                    out += self.scenario.geofence.slot_violations(track, u)
        return out

    def sensing_margins_db(self) -> np.ndarray:
        """10 log10(zeta / Gamma) for each constrained (slot, target) pair of the SCS slots."""
        zeta = self.metrics.sensing_gain_w
        rows = np.flatnonzero(self.targets >= 0)
        if rows.size == 0:
            return np.zeros(0)
        if self.scenario.sensing_constraint == "all":
            vals = zeta[rows].ravel()
        else:
            vals = zeta[rows, self.targets[rows]]
        return ratio_to_db(vals / self.scenario.gamma_w)

    @property
    def min_sensing_margin_db(self) -> float | None:
        m = self.sensing_margins_db()
        return float(np.min(m)) if m.size else None

    def summary(self) -> dict:
        tr = self.trajectory
        speeds = [tr.max_speed_alice_mps] + ([tr.max_speed_jack_mps] if tr.max_speed_jack_mps is not None else [])
        dyn = self.dynamics.values()
        cubic = self.scenario.has_dynamics_limits
        # linear (ideal) plans: the velocity jump at a slot point over dt is the acceleration they imply
        acc = max(d.max_accel_mps2 if cubic else d.max_velocity_jump_mps / self.scenario.dt_s for d in dyn)
        if cubic:  # the continuous peak (between slot points too), not only the chords
            speeds = [d.max_speed_sampled_mps for d in dyn]
        return {"scheme": self.scheme, "asr_bps_hz": self.asr_bps_hz, "max_speed_mps": max(speeds),
                "max_accel_mps2": acc, "max_jerk_mps3": max(d.max_jerk_mps3 for d in dyn) if cubic else None,
                "min_separation_m": tr.min_separation_m, "min_sensing_margin_db": self.min_sensing_margin_db,
                "sensing_slots": int(np.sum(self.targets >= 0))}

    def __repr__(self) -> str:
        s = self.summary()
        sep = "n/a" if s["min_separation_m"] is None else f"{s['min_separation_m']:.2f} m"
        mar = "n/a" if s["min_sensing_margin_db"] is None else f"{s['min_sensing_margin_db']:.2f} dB"
        return (f"Plan({self.scheme!r} for {self.scenario.name!r}: ASR {s['asr_bps_hz']:.4f} bps/Hz, "
                f"max speed {s['max_speed_mps']:.2f} m/s, max accel {s['max_accel_mps2']:.2f} m/s^2, "
                f"min separation {sep}, min sensing margin {mar})")

    # --- JSON --------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        sc, met = self.scenario, self.metrics
        t = sc.slot_times_s

        refs = {u: self.reference(u) for u in self.uavs}
        states = {u: (r.vel_mps, r.acc_mps2) for u, r in refs.items()}

        def pos(xy, alt, uav=None, n=None):
            d = {"x_m": float(xy[0]), "y_m": float(xy[1]), "alt_m": float(alt)}
            if uav is not None:
                v, a = states[uav][0][n], states[uav][1][n]
                d.update({"vx_mps": float(v[0]), "vy_mps": float(v[1]), "ax_mps2": float(a[0]), "ay_mps2": float(a[1])})
            return d

        slots = []
        for i in range(self.n_slots):
            slots.append({
                "n": i + 1,
                "t_s": float(t[i + 1]),
                "phase": "SCS" if self.targets[i] >= 0 else "SC",
                "target": int(self.targets[i]) if self.targets[i] >= 0 else None,
                "alice": pos(self.alice_m[i + 1], sc.h_a_m, "alice", i + 1),
                "jack": None if self.jack_m is None else pos(self.jack_m[i + 1], sc.h_j_m, "jack", i + 1),
                "W_a": _enc(self.W_a[i]), "W_j": _enc(self.W_j[i]), "R_r": _enc(self.R_r[i]),
                "w_a": _enc(self.w_a[i]), "w_j": _enc(self.w_j[i]),
                "sinr_bob": float(met.sinr_bob[i]), "sinr_eve": float(met.sinr_eve[i]),
                "secrecy_rate_bps_hz": float(met.secrecy_rate_bps_hz[i]),
                "sensing_gain_w": [float(v) for v in met.sensing_gain_w[i]],
            })
        return {
            "format": FORMAT,
            "version": VERSION,
            "scheme": self.scheme,
            "asr_bps_hz": self.asr_bps_hz,
            "summary": _jsonable(self.summary()),
            "certificate": _jsonable(self.certificate),
            "scenario": sc.to_dict(),
            "solver": _jsonable(self.solver),
            "start": {"alice": pos(self.alice_m[0], sc.h_a_m, "alice", 0),
                      "jack": None if self.jack_m is None else pos(self.jack_m[0], sc.h_j_m, "jack", 0)},
            "reference": {"kind": refs["alice"].kind, "dt_s": sc.dt_s,
                          "interpolant": _INTERPOLANT[refs["alice"].kind],
                          "jerk_mps3": {u: _jsonable(r.jerk_mps3) for u, r in refs.items()}},
            "slots": slots,
        } | ({} if self.worst_case is None else {"worst_case": _jsonable(self.worst_case)})

    def to_json(self) -> str:
        return plan_text(self.to_dict())

    def save(self, path: str | Path) -> Path:
        p = Path(path)
        p.write_text(self.to_json() + "\n", encoding="utf-8")
        return p

    @classmethod
    def from_dict(cls, doc: dict) -> "Plan":
        _check_doc(doc)
        sc = scenario_from_dict(doc["scenario"], source="plan.scenario", check_reachability=False)
        slots = doc["slots"]
        if len(slots) != sc.n_slots:
            raise PlanFormatError(f"slots: {len(slots)} entries, but the scenario has N = {sc.n_slots} slots")
        start = doc["start"]
        if not isinstance(start, dict) or not all(isinstance(x, dict) for x in slots):
            raise PlanFormatError("start, slots[*]: expected JSON objects")

        def xy(p, where):
            try:
                return [float(p["x_m"]), float(p["y_m"])]
            except (TypeError, KeyError, ValueError):
                raise PlanFormatError(f"{where}: expected {{x_m, y_m, alt_m}}, got {p!r}") from None

        alice = np.array([xy(start.get("alice"), "start.alice")]
                         + [xy(s.get("alice"), f"slots[{i}].alice") for i, s in enumerate(slots)])
        has_jack = start.get("jack") is not None
        jack = (np.array([xy(start.get("jack"), "start.jack")]
                         + [xy(s.get("jack"), f"slots[{i}].jack") for i, s in enumerate(slots)]) if has_jack else None)

        def stack(key):
            try:
                return np.array([_dec(s[key]) for s in slots])
            except (TypeError, KeyError, ValueError, IndexError):
                raise PlanFormatError(f"slots[*].{key}: expected nested [re, im] pairs") from None

        try:
            targets = np.array([-1 if s.get("target") is None else int(s["target"]) for s in slots], dtype=int)
        except (TypeError, ValueError):
            raise PlanFormatError("slots[*].target: expected an integer or null") from None
        _check_scheme(doc["scheme"], has_jack)
        arrays = {k: stack(k) for k in ("W_a", "W_j", "R_r", "w_a", "w_j")}
        plan = cls(doc["scheme"], sc, alice, jack, arrays["W_a"], arrays["W_j"], arrays["R_r"], arrays["w_a"],
                   arrays["w_j"], targets, doc.get("solver", {}))
        _check_against_scenario(plan, start, slots)
        if doc["version"] >= 2:
            _check_states(plan, start, slots)
        return plan

    @classmethod
    def from_json(cls, text: str) -> "Plan":
        """Parse with :func:`planner.safe_load.parse_json` (nesting, huge integers, duplicate keys, strings)."""
        try:
            doc = parse_json(text)
        except json.JSONDecodeError as e:
            raise PlanFormatError(f"not JSON: {e.msg} at line {e.lineno}") from None
        except InputError as e:
            raise PlanFormatError(str(e)) from None
        with np.errstate(all="ignore"):  # inf * 1j in a bad beam is reported by the checks, not as a warning
            return cls.from_dict(doc)


def load_plan(path: str | Path) -> Plan:
    """Read a plan.json file (raises :class:`PlanFormatError` on a malformed file).

    At most :data:`planner.safe_load.MAX_PLAN_BYTES` are read, as UTF-8 (:func:`planner.safe_load.read_text`)."""
    p = Path(path)
    try:
        doc = parse_json(read_text(p, MAX_PLAN_BYTES, "plan file"))
    except OSError as e:
        raise PlanFormatError(f"{p}: cannot read ({e.strerror})") from None
    except InputError as e:  # size, encoding, nesting, huge integers, duplicate keys, strings
        raise PlanFormatError(f"{p}: {e}") from None
    except json.JSONDecodeError as e:
        raise PlanFormatError(f"not JSON: {e.msg} at line {e.lineno}") from None
    with np.errstate(all="ignore"):  # inf * 1j in a bad beam is reported by the checks, not as a warning
        return Plan.from_dict(doc)


def _check_doc(doc) -> None:
    if not isinstance(doc, dict):
        raise PlanFormatError("top level: expected a JSON object")
    if doc.get("format") != FORMAT:
        raise PlanFormatError(f"format: got {doc.get('format')!r}; allowed: {FORMAT!r}")
    if doc.get("version") not in READ_VERSIONS or isinstance(doc.get("version"), bool):
        raise PlanFormatError(f"version: got {doc.get('version')!r}; allowed: {', '.join(map(str, READ_VERSIONS))}")
    for key in ("scheme", "scenario", "start", "slots"):
        if key not in doc:
            raise PlanFormatError(f"{key}: missing")
    if not isinstance(doc["slots"], list):
        raise PlanFormatError("slots: expected a list")
    for i, s in enumerate(doc["slots"]):
        if not isinstance(s, dict) or s.get("n") != i + 1:
            raise PlanFormatError(f"slots[{i}].n: expected {i + 1}")
        t = s.get("target")  # an index (numpy int64) or null: not 2.5, inf or 1e300
        if t is not None and (isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t)
                              or t != int(t) or abs(t) > 2**62):
            raise PlanFormatError(f"slots[{i}].target: expected an integer or null, got {t!r}")


def _check_scheme(scheme, has_jack: bool) -> None:
    from .schemes import SCHEMES, SINGLE_UAV_SCHEMES  # lazy: the schemes import this module

    base = scheme.split("/")[0] if isinstance(scheme, str) else None
    if base not in SCHEMES:
        raise PlanFormatError(f"scheme: got {scheme!r}; allowed: {', '.join(SCHEMES)}")
    if has_jack == (base in SINGLE_UAV_SCHEMES):
        raise PlanFormatError(f"start.jack: {'a position' if has_jack else 'null'} in a {base!r} plan; allowed: "
                              + ("null (single-UAV scheme)" if has_jack else "Jack's start position (a two-UAV scheme)"))


_POS_TOL_M = 1e-6
_POWER_TOL = 1e-6


def _check_against_scenario(plan: "Plan", start: dict, slots: list) -> None:
    """The plan file against its own scenario: finite numbers, start and end points, altitudes, target
    indices, beams within the power budgets (so within the beam table's float32 encoding)."""
    sc = plan.scenario
    tracks = {"alice": plan.alice_m} if plan.jack_m is None else {"alice": plan.alice_m, "jack": plan.jack_m}
    for u, track in tracks.items():
        bad = np.flatnonzero(~np.all(np.isfinite(track), axis=1))
        if bad.size:
            n = int(bad[0])
            raise PlanFormatError(f"{'start' if n == 0 else f'slots[{n - 1}]'}.{u}: non-finite position "
                                  f"{track[n].tolist()}; allowed: finite metres")
        for end, row in (("start", 0), ("end", -1)):
            want = getattr(sc, f"{u}_{end}_m")
            err = float(np.linalg.norm(track[row] - want))
            if not err <= _POS_TOL_M:
                where = "start" if row == 0 else f"slots[{len(slots) - 1}]"
                raise PlanFormatError(f"{where}.{u}: {track[row].tolist()} m is {err:.3f} m from the scenario's "
                                      f"uav.{u}_{end}_m {want.tolist()}; allowed: the scenario's {end} point")
        h = sc.h_a_m if u == "alice" else sc.h_j_m
        key = "h_a_m" if u == "alice" else "h_j_m"
        for i, row in enumerate([start.get(u)] + [s_.get(u) for s_ in slots]):
            alt = row.get("alt_m", h) if isinstance(row, dict) else h
            try:
                ok = abs(float(alt) - h) <= _POS_TOL_M
            except (TypeError, ValueError):
                ok = False
            if not ok:
                where = "start" if i == 0 else f"slots[{i - 1}]"
                raise PlanFormatError(f"{where}.{u}.alt_m: got {alt!r}; allowed: the scenario's fixed altitude "
                                      f"uav.{key} = {h:g} m")
    k = sc.n_targets
    bad = np.flatnonzero((plan.targets < -1) | (plan.targets >= k))
    if bad.size:
        n = int(bad[0])
        raise PlanFormatError(f"slots[{n}].target: got {int(plan.targets[n])}; allowed: null or an index in "
                              f"[0, {k - 1}] (the scenario has K = {k} targets)" if k else
                              f"slots[{n}].target: got {int(plan.targets[n])}; allowed: null (no targets)")
    for key in ("W_a", "W_j", "R_r", "w_a", "w_j"):
        arr = getattr(plan, key)
        bad = np.flatnonzero(~np.all(np.isfinite(arr.reshape(len(arr), -1)), axis=1))
        if bad.size:
            raise PlanFormatError(f"slots[{int(bad[0])}].{key}: non-finite beam values; allowed: finite numbers")
    with np.errstate(over="ignore"):  # 1e300 squared is inf: too much power either way
        pa, pj = np.sum(np.abs(plan.w_a) ** 2, axis=1), np.sum(np.abs(plan.w_j) ** 2, axis=1)
        pr = np.real(np.trace(plan.R_r, axis1=1, axis2=2)) + pa
    budgets = (("w_a", pa, sc.p_a_max_w, "P_a^max"), ("w_j", pj, sc.p_j_max_w, "P_j^max"),
               ("R_r", pr, sc.p_a_max_w, "P_a^max (w_a and R_r together)"))
    for key, power, limit, name in budgets:
        bad = np.flatnonzero(power > limit * (1 + _POWER_TOL))
        if bad.size:
            n = int(bad[np.argmax(power[bad])])
            raise PlanFormatError(f"slots[{n}].{key}: beam power {power[n]:.6g} W; allowed: at most {name} = "
                                  f"{limit:.6g} W")


_INTERPOLANT = {
    LINEAR: "straight legs at constant velocity between slot points; the slot's velocity is that of the leg arriving there",
    CUBIC: "on [t_n, t_n+1]: the cubic Hermite segment of the position and velocity at both slot points "
           "(a C2 spline: acceleration continuous, jerk constant per interval)",
}


def _check_states(plan: Plan, start: dict, slots: list) -> None:
    """Version 2: the stored velocities/accelerations must be the ones the positions imply (one truth)."""
    sc = plan.scenario
    for u in plan.uavs:
        ref = plan.reference(u)
        rows = [start.get(u)] + [s.get(u) for s in slots]
        for what, keys, want, scale in (("velocity", ("vx_mps", "vy_mps"), ref.vel_mps, sc.v_max_mps),
                                        ("acceleration", ("ax_mps2", "ay_mps2"), ref.acc_mps2, None)):
            try:
                got = np.array([[float(r[k]) for k in keys] for r in rows])
            except (TypeError, KeyError, ValueError):
                raise PlanFormatError(f"slots[*].{u}.{keys[0]}: missing or not a number (plan version 2)") from None
            tol = 1e-6 * max(scale or float(np.max(np.abs(want), initial=0.0)), 1.0)
            bad = np.flatnonzero(np.any(~np.isfinite(got) | (np.abs(got - want) > tol), axis=1))
            if bad.size:
                n = int(bad[0])
                raise PlanFormatError(f"slots[{n - 1}].{u}.{keys[0]}: {got[n].tolist()} is not the {what} "
                                      f"{want[n].tolist()} that the positions imply ({ref.kind} reference)"
                                      if n > 0 else f"start.{u}.{keys[0]}: {got[n].tolist()} is not the {what} "
                                      f"{want[n].tolist()} that the positions imply")


def plan_text(doc) -> str:
    """The plan file's text: ``json.dumps(doc, indent=1)`` except that a list of numbers, or of lists of
    numbers (a [re, im] pair, a row of a covariance), is written on one line.  The file is a fifth of
    the size and written 4x faster (a one-hour mission of 7,200 slots: 28 MB in 4 s before), and the
    same document always gives the same bytes.  Non-finite numbers are refused (``allow_nan=False``)."""
    out: list[str] = []
    _emit(doc, 0, out)
    return "".join(out)


_SCALARS = (int, float, bool, type(None))


def _flat(x) -> bool:
    """A list written on one line: numbers only, or lists of numbers only (and not empty lists)."""
    return all(isinstance(v, _SCALARS) or (isinstance(v, list) and v and all(isinstance(w, _SCALARS) for w in v))
               for v in x)


def _emit(x, level: int, out: list) -> None:
    if isinstance(x, dict):
        if not x:
            out.append("{}")
            return
        pad = "\n" + " " * (level + 1)
        out.append("{")
        for i, (k, v) in enumerate(x.items()):
            out.append(("," if i else "") + pad + json.dumps(str(k)) + ": ")
            _emit(v, level + 1, out)
        out.append("\n" + " " * level + "}")
    elif isinstance(x, list) and x and not _flat(x):
        pad = "\n" + " " * (level + 1)
        out.append("[")
        for i, v in enumerate(x):
            out.append(("," if i else "") + pad)
            _emit(v, level + 1, out)
        out.append("\n" + " " * level + "]")
    else:  # a scalar, a string, an empty or a flat list: the C encoder
        out.append(json.dumps(x, allow_nan=False))


def _enc(a: np.ndarray):
    """Complex array -> nested [re, im] pairs."""
    return np.stack([a.real, a.imag], axis=-1).tolist()


def _dec(x) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.shape[-1] != 2:
        raise ValueError("not [re, im] pairs")
    return arr[..., 0] + 1j * arr[..., 1]


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    return x
