"""What the verifier (:mod:`sim.verify`) takes and returns: flown tracks, beams and flights; checks and reports.

Inputs: :class:`FlownTrack` (one UAV's positions and velocities over time),
:class:`FlownBeams` (the beams read back from the vehicles, or the plan's own) and
:class:`Flight` (one flight of a plan, however it was flown: UDP ``run`` / ``fly`` or
lockstep).  Outputs: :class:`Check` (one promise: value, limit, pass/fail) and the
immutable :class:`VerificationReport` built from them; :class:`Tolerances` sets the
limits.  Plain frozen data, no planner maths (that is in :mod:`sim.verify`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from planner.plan import Plan

__all__ = ["FlownTrack", "FlownBeams", "Tolerances", "Check", "VerificationReport", "Flight", "ARDUPILOT_TOLERANCES"]


@dataclass(frozen=True)
class FlownTrack:
    """Telemetry of one UAV as received: ``t_s`` (K,) simulated time, ``enu_m`` (K, 3), ``vel_mps`` (K, 3).

    ENU metres relative to the scenario origin (z = altitude above home).
    """

    t_s: np.ndarray
    enu_m: np.ndarray
    vel_mps: np.ndarray

    def __post_init__(self):
        t = np.asarray(self.t_s, dtype=float)
        order = np.argsort(t, kind="stable")
        t, keep = np.unique(t[order], return_index=True)  # duplicates (repeated telemetry) collapse
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "enu_m", np.asarray(self.enu_m, dtype=float).reshape(-1, 3)[order][keep])
        object.__setattr__(self, "vel_mps", np.asarray(self.vel_mps, dtype=float).reshape(-1, 3)[order][keep])

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass(frozen=True)
class FlownBeams:
    """Beams read back from the vehicles: ``w_a``, ``w_j`` (N, M), ``R_r`` (N, M, M), ``targets`` (N,)."""

    w_a: np.ndarray
    w_j: np.ndarray
    R_r: np.ndarray
    targets: np.ndarray

    @classmethod
    def from_tables(cls, plan: Plan, alice_table, jack_table=None) -> "FlownBeams":
        """From :class:`mavlink_bridge.beam_table.BeamTable` objects (roles per the bridge)."""
        from mavlink_bridge.beam_table import ROLE_INFORMATION, ROLE_JAMMING, ROLE_SENSING

        n, m = plan.n_slots, plan.scenario.antennas
        w_a = np.zeros((n, m), complex)
        w_j = np.zeros((n, m), complex)
        R_r = np.zeros((n, m, m), complex)
        targets = np.full(n, -1, dtype=int)
        for i in range(n):
            b = alice_table.beams(i + 1, ROLE_INFORMATION)
            if len(b):
                w_a[i] = b[0]
            R_r[i] = alice_table.covariance(i + 1, ROLE_SENSING)
            targets[i] = alice_table.target(i + 1)
            if jack_table is not None:
                bj = jack_table.beams(i + 1, ROLE_JAMMING)
                if len(bj):
                    w_j[i] = bj[0]
        return cls(w_a, w_j, R_r, targets)

    @classmethod
    def from_plan(cls, plan: Plan) -> "FlownBeams":
        return cls(plan.w_a, plan.w_j, plan.R_r, plan.targets)


@dataclass(frozen=True)
class Tolerances:
    """Tolerances of the checks (docs/sim.md).  ``None`` for a position tolerance: the scenario's acceptance radius."""

    asr_rel: float = 0.01
    rate_abs_bps_hz: float = 0.05
    sensing_margin_db: float = 0.1
    speed_rel: float = 0.01
    separation_m: float = 0.05
    altitude_m: float = 0.1
    position_m: float | None = None
    timing_frac_dt: float = 0.1
    beam_rel: float = 1e-3  # the table carries float32 weights and R_r as its PSD eigen-beams
    timing_min_speed_mps: float = 1.0  # slower legs: timing is ill-conditioned, the position check covers them
    # smooth references: timing = along-track error / speed, checked where the reference moves at >= this
    # share of V_max (at 2.5 m/s a 0.13 m lag would already be 50 ms; the position check bounds the rest)
    timing_min_speed_frac_vmax: float = 0.25
    telemetry_gap_frac_dt: float = 0.5
    # uncertain Eves (ground.eve_uncertainty_m): seed of the hidden "true" Eve positions drawn uniformly
    # in their disks after the flight (planner.eve_region.draw_true_eves)
    true_eve_seed: int = 0


#: offboard flights on ArduCopter (docs/ardupilot.md): every slot within 1 m of its planned point (3-D), on time
#: within 100 ms (0.2 dt at dt = 0.5 s), the ASR within 0.5 %, speeds within 3 % of V_max (its position
#: controller overshoots a reference that flies at V_max by ~2 %; the plan itself keeps V_max, the gate checks
#: that) -- a real autopilot on a draggy airframe, not our emulator (0.5 m, 0.05 dt, 1 %)
ARDUPILOT_TOLERANCES = Tolerances(position_m=1.0, asr_rel=0.005, timing_frac_dt=0.2, altitude_m=1.0, speed_rel=0.03)


@dataclass(frozen=True)
class Check:
    """One verified promise: ``value`` compared with ``limit`` by ``op`` ("<=" or ">=")."""

    name: str
    value: float
    limit: float
    op: str
    unit: str
    detail: str = ""
    required: bool = True  # False: informational (reported, never fails the report)

    @property
    def passed(self) -> bool:
        if self.value is None or not math.isfinite(self.value):
            return False
        return self.value <= self.limit if self.op == "<=" else self.value >= self.limit

    def to_dict(self) -> dict:
        return {"name": self.name, "value": _num(self.value), "limit": _num(self.limit), "op": self.op, "unit": self.unit,
                "passed": self.passed, "required": self.required, "detail": self.detail}


@dataclass(frozen=True)
class VerificationReport:
    """The outcome of one verification: checks plus the per-slot arrays they were computed from."""

    scheme: str
    checks: tuple[Check, ...]
    t0_s: float
    planned_asr_bps_hz: float
    flown_asr_bps_hz: float
    planned_rates_bps_hz: np.ndarray
    flown_rates_bps_hz: np.ndarray
    planned_margins_db: np.ndarray
    flown_margins_db: np.ndarray
    alice_slots_enu_m: np.ndarray  # (N+1, 3) flown at the slot times
    jack_slots_enu_m: np.ndarray | None
    timing_errors_s: dict = field(default_factory=dict)
    worst_case: dict | None = None  # several or uncertain Eves: planned / flown worst case, hidden true Eves

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks if c.required)

    @property
    def failed(self) -> tuple[Check, ...]:
        """Required checks that failed (informational ones never count)."""
        return tuple(c for c in self.checks if c.required and not c.passed)

    @property
    def asr_rel_error(self) -> float:
        return abs(self.flown_asr_bps_hz - self.planned_asr_bps_hz) / max(abs(self.planned_asr_bps_hz), 1e-12)

    def check(self, name: str) -> Check:
        return next(c for c in self.checks if c.name == name)

    def with_checks(self, *extra: Check) -> "VerificationReport":
        from dataclasses import replace

        return replace(self, checks=self.checks + tuple(extra))

    def to_dict(self) -> dict:
        return {
            "scheme": self.scheme, "passed": self.passed, "t0_s": self.t0_s,
            "planned_asr_bps_hz": self.planned_asr_bps_hz, "flown_asr_bps_hz": self.flown_asr_bps_hz,
            "asr_rel_error": self.asr_rel_error,
            "checks": [c.to_dict() for c in self.checks],
            "slots": [{"n": i + 1, "planned_rate_bps_hz": float(self.planned_rates_bps_hz[i]),
                       "flown_rate_bps_hz": float(self.flown_rates_bps_hz[i])}
                      for i in range(len(self.planned_rates_bps_hz))],
            "sensing_margins_db": {"planned": [_num(v) for v in self.planned_margins_db],
                                   "flown": [_num(v) for v in self.flown_margins_db]},
            "flown_slots_enu_m": {"alice": self.alice_slots_enu_m.tolist(),
                                  "jack": None if self.jack_slots_enu_m is None else self.jack_slots_enu_m.tolist()},
            "timing_errors_s": {k: [_num(x) for x in v] for k, v in self.timing_errors_s.items()},
        } | ({} if self.worst_case is None else {"worst_case": self.worst_case})

    def table(self) -> str:
        head = f"{'check':<28} {'value':>12} {'':>2} {'limit':>12} {'unit':<8} result"
        rows = [head, "-" * len(head)]
        for c in self.checks:
            verdict = ("PASS" if c.passed else "FAIL") if c.required else ("info" if c.passed else "INFO")
            rows.append(f"{c.name:<28} {_fmt(c.value):>12} {c.op:>2} {_fmt(c.limit):>12} {c.unit:<8} "
                        f"{verdict}{'  ' + c.detail if c.detail else ''}")
        rows.append(f"ASR planned {self.planned_asr_bps_hz:.4f} bps/Hz, flown {self.flown_asr_bps_hz:.4f} bps/Hz "
                    f"({100 * self.asr_rel_error:.3f} % apart): {'ALL CHECKS PASS' if self.passed else 'FAILED'}")
        w = self.worst_case
        if w is not None:
            eves = "; ".join(f"[{x:.2f}, {y:.2f}]" for x, y in w["true_eves_m"])
            rows.append(f"worst case over the Eve disks: planned {w['planned_asr_bps_hz']:.4f} (>= "
                        f"{w['planned_lower_bound_bps_hz']:.4f}), flown {w['flown_asr_bps_hz']:.4f} (>= "
                        f"{w['flown_lower_bound_bps_hz']:.4f}) bps/Hz")
            rows.append(f"hidden true Eve (seed {w['true_eve_seed']}) at {eves} m: flown ASR "
                        f"{w['true_eve_asr_bps_hz']:.4f} bps/Hz")
        return "\n".join(rows)

    def __repr__(self) -> str:
        return (f"VerificationReport({self.scheme!r}: {len(self.checks)} checks, "
                f"{'passed' if self.passed else f'{len(self.failed)} failed'}; ASR planned "
                f"{self.planned_asr_bps_hz:.4f}, flown {self.flown_asr_bps_hz:.4f})")


def _num(v):
    return None if v is None or not math.isfinite(v) else float(v)


def _fmt(v) -> str:
    if v is None or not math.isfinite(v):
        return "n/a"
    return f"{v:.4g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"


@dataclass(frozen=True)
class Flight:
    """One flight of a plan, from any way of flying it (UDP `run`/`fly`, lockstep): what :func:`verify_flight` takes.

    ``control``: "mission" or "offboard"; ``dynamics``: "ideal", "multirotor" or None (not
    known: an external vehicle).  ``t0_s``: the shared start, on the clock of ``tracks``
    (Alice's vehicle clock; other vehicles' tracks are shifted onto it).  ``tracks``: uav ->
    :class:`FlownTrack` that is verified, from ``source`` ("onboard log", "telemetry",
    "lockstep").  ``tables``: uav -> beam table read back.  ``complete``: uav -> mission
    reported COMPLETE (mission control).  ``telemetry``: uav -> the live telemetry track
    (secondary: informational gap statistic).  ``logs``: uav -> :class:`sim.flightlog.FlightLog`
    (shifted like the tracks, with the payload's beam log in ``beams`` where there is one) or None.  ``streams`` / ``timesync``: uav -> dicts from the
    offboard streamer and TIMESYNC.  ``offboard_mode``: the log's mode code of the offboard
    mode (None: unknown, then the failsafe is judged from the heartbeats the streamer saw).
    ``checks``: extra checks made while flying (read-back, clock alignment).
    """

    control: str
    dynamics: str | None
    t0_s: float
    tracks: dict
    source: str
    tables: dict
    complete: dict = field(default_factory=dict)
    telemetry: dict = field(default_factory=dict)
    logs: dict = field(default_factory=dict)
    streams: dict = field(default_factory=dict)
    timesync: dict = field(default_factory=dict)
    offboard_mode: int | None = None
    checks: tuple = ()

    @property
    def uavs(self) -> tuple:
        return tuple(self.tracks)
