"""Flyable versions of the reference trajectories (straight, fly-hover-fly) under dynamics limits.

Used only when ``uav.a_max_mps2`` or ``uav.j_max_mps3`` is set; the paper's own paths
(:mod:`planner.trajectory`) are kept otherwise.  Each is one small SOCP over the slot
points and knot velocities of the C2 spline with the constraints of
:func:`planner.dynamics.spline_constraints` (compiled once per shape, DPP):

* **straight**: the flyable track closest (least squares over the slots) to the
  constant-speed straight line; from hover to hover it accelerates, cruises and brakes
  along the line.
* **fly-hover-fly**: minimise sum_n |u[n] - node|, the sum over slots of the distance to
  the node: the UAV accelerates towards the node, cruises, brakes, hovers on it as many
  slots as the limits allow and leaves in time to reach its end point.  When the limits
  do not let it reach the node it passes as close as they allow; the plan's solver
  statistics say which (``fhf_*`` entries).
* **separation**: Jack's track keeps d_min (3) from Alice's at the slot points, through
  the same linearisation as P10 (an inner approximation, re-linearised a few times).

Positions are normalised by D = V_max dt and velocities by V_max inside the solver.
"""

from __future__ import annotations

from functools import lru_cache

import cvxpy as cp
import numpy as np

from .dynamics import limits_for, spline_constraints, track_feasible
from .errors import SolverError
from .trajectory import straight_trajectory

__all__ = ["flyable_straight", "flyable_fhf", "flyable_paths", "degradation_note"]

_EPS_SMOOTH = 1e-4  # tie-break towards small velocities (a unique hover among equal-distance solutions)
_SEP_ROUNDS = 4
HOVER_RADIUS_M = 1.0  # "over the node": within this horizontal distance (braking overshoot included)


def _longest_run(mask: np.ndarray) -> list[int] | None:
    """[first, last] slot of the longest run of True (None if there is none)."""
    best, start = None, None
    for i, m in enumerate(list(mask) + [False]):
        if m and start is None:
            start = i
        elif not m and start is not None:
            if best is None or i - 1 - start > best[1] - best[0]:
                best = [start, i - 1]
            start = None
    return best


class _FlyableTrack:
    """min objective(U) s.t. spline limits, fixed ends and boundary velocities, linearised separation."""

    def __init__(self, n_slots: int, use_a: bool, use_j: bool, objective: str):
        k = n_slots - 1
        self.U = cp.Variable((k, 2))
        self.V = cp.Variable((n_slots + 1, 2))
        self.p = {"start": cp.Parameter(2), "end": cp.Parameter(2), "v0": cp.Parameter(2), "v1": cp.Parameter(2),
                  "goal": cp.Parameter((k, 2)), "sep_g": cp.Parameter((k, 2)), "sep_c": cp.Parameter(k)}
        self.a = cp.Parameter(nonneg=True) if use_a else None
        self.j = cp.Parameter(nonneg=True) if use_j else None
        p = self.p
        P = cp.vstack([cp.reshape(p["start"], (1, 2), order="C"), self.U, cp.reshape(p["end"], (1, 2), order="C")])
        cons = [self.V[0] == p["v0"], self.V[-1] == p["v1"],
                cp.sum(cp.multiply(p["sep_g"], self.U), axis=1) >= p["sep_c"]]
        cons += spline_constraints(P, self.V, self.a, self.j)
        if objective == "project":
            obj = cp.sum_squares(self.U - p["goal"])
        else:  # "hover": distance to the node per slot (goal rows all equal the node)
            obj = cp.sum(cp.norm(self.U - p["goal"], 2, axis=1)) + _EPS_SMOOTH * cp.sum_squares(self.V)
        self.problem = cp.Problem(cp.Minimize(obj), cons)

    def solve(self, sc, uav: str, goal_m: np.ndarray, other_m: np.ndarray | None, what: str) -> np.ndarray:
        lim = limits_for(sc, uav)
        D, vm, n = sc.d_max_m, sc.v_max_mps, sc.n_slots
        start, end = getattr(sc, f"{uav}_start_m"), getattr(sc, f"{uav}_end_m")
        p = self.p
        p["start"].value, p["end"].value = start / D, end / D
        p["v0"].value, p["v1"].value = lim.v_start_mps / vm, lim.v_end_mps / vm
        p["goal"].value = goal_m / D
        if self.a is not None:
            self.a.value = lim.a_max_mps2 * sc.dt_s / vm
        if self.j is not None:
            self.j.value = lim.j_max_mps3 * sc.dt_s**2 / vm
        dh2 = (sc.h_a_m - sc.h_j_m) ** 2
        sep = other_m is not None and dh2 < sc.d_min_m**2
        p["sep_g"].value, p["sep_c"].value = np.zeros((n - 1, 2)), -np.ones(n - 1)
        track = None
        for rnd in range(_SEP_ROUNDS if sep else 1):
            self.problem.solve(solver=cp.CLARABEL, warm_start=False)  # a fresh solver: no history (optim.solve)
            if self.problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or self.U.value is None:
                raise SolverError(f"{what} ({uav}): Clarabel status {self.problem.status!r} on the flyable track "
                                  f"(limits a_max {sc.a_max_mps2}, j_max {sc.j_max_mps3})")
            cand = np.vstack([start, self.U.value * D, end])
            if not track_feasible(cand, sc.dt_s, lim):
                raise SolverError(f"{what} ({uav}): the solver's track breaks the dynamics limits beyond tolerance")
            track = cand
            if not sep:
                break
            x, y = cand[1:-1] / D, other_m[1:-1] / D
            gap2 = np.sum((x - y) ** 2, 1) * D**2 + dh2
            if np.all(gap2 >= sc.d_min_m**2 * (1 - 1e-9)):
                break
            if rnd == _SEP_ROUNDS - 1:
                n_bad = int(np.argmin(gap2)) + 1
                raise SolverError(f"{what} ({uav}): separation {np.sqrt(gap2[n_bad - 1]):.2f} m < d_min = "
                                  f"{sc.d_min_m:g} m at slot {n_bad} after {_SEP_ROUNDS} linearisations of (3)")
            off = x - y
            tiny = np.linalg.norm(off, axis=1) < 1e-6  # on top of each other: push sideways of the leg
            off[tiny] = np.array([0.0, 1e-3])
            g = 2.0 * off
            p["sep_g"].value = g
            p["sep_c"].value = (sc.d_min_m**2 - dh2) / D**2 - np.sum(off**2, 1) + np.sum(g * x, 1)
        return track


@lru_cache(maxsize=32)
def _problem(n_slots: int, use_a: bool, use_j: bool, objective: str) -> _FlyableTrack:
    return _FlyableTrack(n_slots, use_a, use_j, objective)


def _get(sc, objective):
    return _problem(sc.n_slots, sc.a_max_mps2 is not None, sc.j_max_mps3 is not None, objective)


def flyable_straight(sc, uav: str, other_m: np.ndarray | None = None) -> np.ndarray:
    """The flyable track (N+1, 2) closest to the straight line from start to end."""
    line = straight_trajectory(getattr(sc, f"{uav}_start_m"), getattr(sc, f"{uav}_end_m"), sc.n_slots)
    return _get(sc, "project").solve(sc, uav, line[1:-1], other_m, "straight start")


def flyable_fhf(sc, uav: str, node_m, other_m: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
    """Fly-hover-fly towards ``node_m`` under the limits; returns the track and how it went."""
    goal = np.broadcast_to(np.asarray(node_m, float), (sc.n_slots - 1, 2))
    track = _get(sc, "hover").solve(sc, uav, np.array(goal), other_m, "FHF")
    dist = np.linalg.norm(track - np.asarray(node_m, float), axis=1)
    info = {"node_m": np.asarray(node_m, float).tolist(), "closest_m": float(np.min(dist)),
            "closest_slot": int(np.argmin(dist)), "hover_slots": _longest_run(dist <= HOVER_RADIUS_M)}
    return track, info


def flyable_paths(sc) -> tuple[np.ndarray, np.ndarray, dict]:
    """FHF tracks of Alice (towards Bob) and Jack (towards Eve, keeping d_min from Alice) under the limits."""
    alice, ia = flyable_fhf(sc, "alice", sc.bob_m)
    jack, ij = flyable_fhf(sc, "jack", sc.eve_m, other_m=alice)
    return alice, jack, {"fhf_alice": ia, "fhf_jack": ij}


def degradation_note(info: dict) -> str:
    """One line saying how an FHF path under limits differs from the paper's (for logs and the plan)."""
    parts = []
    for who, node in (("alice", "Bob"), ("jack", "Eve")):
        i = info.get(f"fhf_{who}")
        if i is None:
            continue
        if i["hover_slots"] is None:
            parts.append(f"{who} cannot reach {node} under the limits (closest {i['closest_m']:.2f} m at slot "
                         f"{i['closest_slot']})")
        else:
            a, b = i["hover_slots"]
            parts.append(f"{who} hovers over {node} (within {HOVER_RADIUS_M:g} m) in slots {a}..{b}")
    return "; ".join(parts)
