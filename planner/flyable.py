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
* **geofence** (``mavlink.geofence``, when set): every interior slot point inside the fence
  shrunk by its margin (:func:`planner.geofence.planning_margin_m`; one linear row per
  polygon edge and slot, one second-order cone per slot for a circle), and the FHF node is
  the point of the shrunk fence closest to Bob/Eve (:func:`planner.trajectory.fence_node`),
  so a node outside the fence is replaced by the nearest point the UAV may hover over.
  Without a fence the problems are the same as before it existed.

:func:`separated_track` is the same problem for the paper's ideal kinematics too (only the
speed cones (2)): the fixed benchmark paths use it when projecting them onto the geofence
brought the UAVs closer than d_min.

Positions are normalised by D = V_max dt and velocities by V_max inside the solver.
"""

from __future__ import annotations

from functools import lru_cache

import cvxpy as cp
import numpy as np

from .dynamics import _SOLVE_MARGIN, limits_for, spline_constraints, track_feasible
from .errors import SolverError
from .geofence import CHECK_TOL_M, planning_margin_m
from .trajectory import fence_node, straight_trajectory

__all__ = ["flyable_straight", "flyable_fhf", "flyable_paths", "degradation_note", "separated_track"]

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
    """min objective(U) s.t. spline limits (or, without limits, the speed cones (2)), fixed ends and
    boundary velocities, linearised separation, and the shrunk geofence when it has edges/a circle."""

    def __init__(self, n_slots: int, use_a: bool, use_j: bool, objective: str, fence_edges: int = 0,
                 fence_circle: bool = False):
        k = n_slots - 1
        self.limited = use_a or use_j
        self.U = cp.Variable((k, 2))
        self.p = {"start": cp.Parameter(2), "end": cp.Parameter(2),
                  "goal": cp.Parameter((k, 2)), "sep_g": cp.Parameter((k, 2)), "sep_c": cp.Parameter(k)}
        self.a = cp.Parameter(nonneg=True) if use_a else None
        self.j = cp.Parameter(nonneg=True) if use_j else None
        p = self.p
        P = cp.vstack([cp.reshape(p["start"], (1, 2), order="C"), self.U, cp.reshape(p["end"], (1, 2), order="C")])
        if self.limited:
            self.V = cp.Variable((n_slots + 1, 2))
            p.update({"v0": cp.Parameter(2), "v1": cp.Parameter(2)})
            cons = [self.V[0] == p["v0"], self.V[-1] == p["v1"],
                    cp.sum(cp.multiply(p["sep_g"], self.U), axis=1) >= p["sep_c"]]
            cons += spline_constraints(P, self.V, self.a, self.j)
        else:  # the paper's kinematics: |u[n] - u[n-1]| <= D (units of D, solver margin as the spline cones)
            self.V = None
            cons = [cp.sum(cp.multiply(p["sep_g"], self.U), axis=1) >= p["sep_c"],
                    cp.norm(P[1:] - P[:-1], 2, axis=1) <= _SOLVE_MARGIN]
        if fence_edges:
            p.update({"fence_A": cp.Parameter((fence_edges, 2)), "fence_b": cp.Parameter(fence_edges)})
            cons.append(p["fence_A"] @ self.U.T <= cp.reshape(p["fence_b"], (fence_edges, 1), order="C") @ np.ones((1, self.U.shape[0])))
        if fence_circle:
            p.update({"fence_c": cp.Parameter(2), "fence_r": cp.Parameter(nonneg=True)})
            cons.append(cp.norm(self.U - np.ones((self.U.shape[0], 1)) @ cp.reshape(p["fence_c"], (1, 2), order="C"), 2, axis=1)
                        <= p["fence_r"])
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
        if self.limited:
            p["v0"].value, p["v1"].value = lim.v_start_mps / vm, lim.v_end_mps / vm
        p["goal"].value = goal_m / D
        fence = sc.geofence
        if fence is not None:
            inner = fence.inner(planning_margin_m(fence, D), D)
            if inner.n_halfplanes:
                p["fence_A"].value, p["fence_b"].value = inner.A, inner.b
            if inner.has_circle:
                p["fence_c"].value, p["fence_r"].value = inner.center, inner.radius
        if self.a is not None:
            self.a.value = lim.a_max_mps2 * sc.dt_s / vm
        if self.j is not None:
            self.j.value = lim.j_max_mps3 * sc.dt_s**2 / vm
        dh2 = (sc.h_a_m - sc.h_j_m) ** 2
        sep = other_m is not None and dh2 < sc.d_min_m**2
        p["sep_g"].value, p["sep_c"].value = np.zeros((n - 1, 2)), -np.ones(n - 1)
        track = None
        for rnd in range(_SEP_ROUNDS if sep else 1):
            self.problem.solve(solver=cp.CLARABEL, warm_start=False)  # a fresh solver: the data alone decide
            if self.problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or self.U.value is None:
                raise SolverError(f"{what} ({uav}): Clarabel status {self.problem.status!r} on the flyable track "
                                  f"(limits a_max {sc.a_max_mps2}, j_max {sc.j_max_mps3})")
            cand = np.vstack([start, self.U.value * D, end])
            if self.limited and not track_feasible(cand, sc.dt_s, lim):
                raise SolverError(f"{what} ({uav}): the solver's track breaks the dynamics limits beyond tolerance")
            legs = np.linalg.norm(np.diff(cand, axis=0), axis=1)
            if not self.limited and np.any(legs > D * (1 + 1e-6) + 1e-6):
                raise SolverError(f"{what} ({uav}): the solver's track breaks V_max beyond tolerance "
                                  f"(slot {int(np.argmax(legs)) + 1})")
            if fence is not None and (bad := fence.slot_violations(cand, uav.capitalize(), CHECK_TOL_M)):
                raise SolverError(f"{what} ({uav}): the solver's track leaves the geofence beyond tolerance: {bad[0]}")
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
def _problem(n_slots: int, use_a: bool, use_j: bool, objective: str, fence_edges: int = 0,
             fence_circle: bool = False) -> _FlyableTrack:
    return _FlyableTrack(n_slots, use_a, use_j, objective, fence_edges, fence_circle)


def _get(sc, objective):
    f = sc.geofence
    edges = 0 if f is None or f.polygon_m is None else len(f.polygon_m)
    return _problem(sc.n_slots, sc.a_max_mps2 is not None, sc.j_max_mps3 is not None, objective, edges,
                    f is not None and f.circle_center_m is not None)


def separated_track(sc, uav: str, goal_m: np.ndarray, other_m: np.ndarray) -> np.ndarray:
    """The track (N+1, 2) of ``uav`` closest (least squares over the slots) to ``goal_m`` (N+1, 2) that
    keeps the kinematics (the limits, or (2) without them), the geofence and d_min (3) from ``other_m``."""
    return _get(sc, "project").solve(sc, uav, np.asarray(goal_m, float)[1:-1], other_m, "separation")


def flyable_straight(sc, uav: str, other_m: np.ndarray | None = None) -> np.ndarray:
    """The flyable track (N+1, 2) closest to the straight line from start to end."""
    line = straight_trajectory(getattr(sc, f"{uav}_start_m"), getattr(sc, f"{uav}_end_m"), sc.n_slots)
    return _get(sc, "project").solve(sc, uav, line[1:-1], other_m, "straight start")


def flyable_fhf(sc, uav: str, node_m, other_m: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
    """Fly-hover-fly towards ``node_m`` under the limits; returns the track and how it went.

    Under a geofence the UAV heads for :func:`planner.trajectory.fence_node` instead (``info["fence_moved_m"]``:
    how far that is from ``node_m``)."""
    node = fence_node(sc, node_m)
    goal = np.broadcast_to(node, (sc.n_slots - 1, 2))
    track = _get(sc, "hover").solve(sc, uav, np.array(goal), other_m, "FHF")
    dist = np.linalg.norm(track - node, axis=1)
    info = {"node_m": node.tolist(), "closest_m": float(np.min(dist)),
            "closest_slot": int(np.argmin(dist)), "hover_slots": _longest_run(dist <= HOVER_RADIUS_M)}
    if sc.geofence is not None:
        info["fence_moved_m"] = float(np.linalg.norm(node - np.asarray(node_m, float)))
    return track, info


def flyable_paths(sc) -> tuple[np.ndarray, np.ndarray, dict]:
    """FHF tracks of Alice (towards Bob) and Jack (towards Eve, keeping d_min from Alice) under the limits
    (and inside the geofence when there is one)."""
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
        moved = i.get("fence_moved_m", 0.0)
        if moved > 0:  # the node lies outside the shrunk geofence: the UAV heads for the closest allowed point
            node = f"the geofence point closest to {node} ({moved:.2f} m from {'him' if node == 'Bob' else 'her'})"
        if i["hover_slots"] is None:
            parts.append(f"{who} cannot reach {node} under the limits (closest {i['closest_m']:.2f} m at slot "
                         f"{i['closest_slot']})")
        else:
            a, b = i["hover_slots"]
            parts.append(f"{who} hovers over {node} (within {HOVER_RADIUS_M:g} m) in slots {a}..{b}")
    return "; ".join(parts)
