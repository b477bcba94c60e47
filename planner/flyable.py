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
from .geofence import CHECK_TOL_M, cvxpy_constraints, fence_shape, planning_margin_m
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
        fence_p, fence_cons = cvxpy_constraints(self.U, fence_edges, fence_circle)  # none without a fence
        p.update(fence_p)
        cons += fence_cons
        if objective == "project":
            obj = cp.sum_squares(self.U - p["goal"])
        else:  # "hover": distance to the node per slot (goal rows all equal the node)
            obj = cp.sum(cp.norm(self.U - p["goal"], 2, axis=1)) + _EPS_SMOOTH * cp.sum_squares(self.V)
        self.problem = cp.Problem(cp.Minimize(obj), cons)

    def solve(self, sc, uav: str, goal_m: np.ndarray, other_m: np.ndarray | None, what: str,
              sep_dirs: np.ndarray | None = None) -> np.ndarray:
        """The track (N+1, 2); separation from ``other_m`` by re-linearising (3) at the solution while it
        breaks d_min (tangent planes of |x - y|^2).  With ``sep_dirs`` (N-1, 2): from the first solve on, the
        half-planes e_n^T (u[n] - other[n]) >= sqrt(d_min^2 - dh^2), e_n the unit vector from ``other_m``
        to the goal (``sep_dirs`` where the two coincide): an inner approximation that, unlike a tangent
        plane at nearly coinciding points, asks for no more than d_min."""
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
            for key, val in fence.inner(planning_margin_m(fence, D), D).values().items():
                p[key].value = val
        if self.a is not None:
            self.a.value = lim.a_max_mps2 * sc.dt_s / vm
        if self.j is not None:
            self.j.value = lim.j_max_mps3 * sc.dt_s**2 / vm
        dh2 = (sc.h_a_m - sc.h_j_m) ** 2
        sep = other_m is not None and dh2 < sc.d_min_m**2
        p["sep_g"].value, p["sep_c"].value = np.zeros((n - 1, 2)), -np.ones(n - 1)
        half = sep and sep_dirs is not None
        if half:
            self._halfplanes(sc, goal_m / D, other_m[1:-1] / D, sep_dirs)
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
            if half:
                self._halfplanes(sc, x, y, sep_dirs)
                continue
            off = x - y
            tiny = np.linalg.norm(off, axis=1) < 1e-6  # on top of each other: push sideways of the leg
            off[tiny] = np.array([0.0, 1e-3])
            g = 2.0 * off
            p["sep_g"].value = g
            p["sep_c"].value = (sc.d_min_m**2 - dh2) / D**2 - np.sum(off**2, 1) + np.sum(g * x, 1)
        return track

    def _halfplanes(self, sc, x, y, dirs):
        """e_n^T (x_n - y_n) >= d_h (normalised), e_n = unit(x_n - y_n), or unit(dirs_n) where x_n ~ y_n."""
        d_h = np.sqrt(sc.d_min_m**2 - (sc.h_a_m - sc.h_j_m) ** 2) / sc.d_max_m * (1 + 1e-6)
        off = np.array(x - y, dtype=float)
        tiny = np.linalg.norm(off, axis=1) < 1e-6
        off[tiny] = np.asarray(dirs, dtype=float)[tiny]
        e = off / np.maximum(np.linalg.norm(off, axis=1, keepdims=True), 1e-300)
        self.p["sep_g"].value = e
        self.p["sep_c"].value = d_h + np.sum(e * y, axis=1)


@lru_cache(maxsize=32)
def _problem(n_slots: int, use_a: bool, use_j: bool, objective: str, fence_edges: int = 0,
             fence_circle: bool = False) -> _FlyableTrack:
    return _FlyableTrack(n_slots, use_a, use_j, objective, fence_edges, fence_circle)


def _get(sc, objective):
    return _problem(sc.n_slots, sc.a_max_mps2 is not None, sc.j_max_mps3 is not None, objective,
                    *fence_shape(sc.geofence))


def separated_track(sc, uav: str, goal_m: np.ndarray, other_m: np.ndarray, side_m: np.ndarray) -> np.ndarray:
    """The track (N+1, 2) of ``uav`` closest (least squares over the slots) to ``goal_m`` (N+1, 2) that
    keeps the kinematics (the limits, or (2) without them), the geofence and d_min (3) from ``other_m``,
    passing on the side of ``other_m`` given by ``side_m`` (N+1, 2; per slot a vector from the other UAV
    towards this one) where the goal and the other track coincide."""
    goal = np.asarray(goal_m, float)[1:-1]
    return _get(sc, "project").solve(sc, uav, goal, other_m, "separation", sep_dirs=np.asarray(side_m, float)[1:-1])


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
