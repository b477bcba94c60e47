"""Reference trajectories: straight line, fly-hover-fly (FHF), reachable sets.

All functions return horizontal positions of shape (N+1, 2) for n = 0..N, row 0 being
the start u[0] and row N the end u[N] (DESIGN reading 1).

Under a geofence (:func:`fhf_in_fence`) the FHF node is the point of the fence shrunk by
its margin closest to the node, and every slot point is projected onto that shrunk fence
(a convex set: the straight legs between inside points stay inside, and a projection never
lengthens a leg, so (2) keeps holding).
"""

from __future__ import annotations

import numpy as np

from .geofence import planning_margin_m

__all__ = ["straight_trajectory", "fhf_trajectory", "closest_reachable_points", "fence_node", "fhf_in_fence",
           "path_margin_m"]


def straight_trajectory(start_m, end_m, n_slots: int) -> np.ndarray:
    """Constant-speed straight line from ``start_m`` to ``end_m`` in ``n_slots`` slots."""
    s = np.asarray(start_m, dtype=float)
    e = np.asarray(end_m, dtype=float)
    frac = np.arange(n_slots + 1)[:, None] / n_slots
    return s + frac * (e - s)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def closest_reachable_points(start_m, end_m, node_m, n_slots: int, d_max_m: float) -> np.ndarray:
    """Per slot n, the point closest to ``node_m`` that a UAV can occupy at slot n.

    The reachable set at slot n is the lens {p : |p - start| <= n D, |p - end| <= (N - n) D}
    (constraints (1)-(2)); the result is the Euclidean projection of the node onto it.
    When the node can be reached in time this is exactly fly-hover-fly: full speed
    towards the node, hover on it, full speed to the end point, arriving at slot N.
    (When it cannot, consecutive points may be further apart than D: the result bounds
    what is reachable per slot, it is not a flyable path; see :func:`fhf_trajectory`.)
    """
    s = np.asarray(start_m, dtype=float)
    e = np.asarray(end_m, dtype=float)
    p = np.asarray(node_m, dtype=float)
    n = np.arange(n_slots + 1, dtype=float)
    r1 = (n * d_max_m)[:, None]
    r2 = ((n_slots - n) * d_max_m)[:, None]
    tol = 1e-9 * max(1.0, d_max_m)

    def inside(q, c, r):
        return np.linalg.norm(q - c, axis=-1, keepdims=True) <= r + tol

    def project(c, r):
        off = p - c
        dist = np.linalg.norm(off, axis=-1, keepdims=True)
        return np.where(dist <= r, p, c + r * _unit(np.broadcast_to(off, r.shape[:-1] + (2,))))

    q1, q2 = project(s, r1), project(e, r2)
    # intersection points of the two circles (used when neither disc projection lies in the other disc)
    d = np.linalg.norm(e - s)
    if d > 0:
        ux = (e - s) / d
        a = (r1**2 - r2**2 + d * d) / (2 * d)
        h = np.sqrt(np.maximum(r1**2 - a**2, 0.0))
        perp = np.array([-ux[1], ux[0]])
        base = s + a * ux
        c_plus, c_minus = base + h * perp, base - h * perp
        corner = np.where(
            np.linalg.norm(c_plus - p, axis=-1, keepdims=True) <= np.linalg.norm(c_minus - p, axis=-1, keepdims=True),
            c_plus, c_minus)
    else:
        corner = np.broadcast_to(s, q1.shape)
    in_both = inside(np.broadcast_to(p, q1.shape), s, r1) & inside(np.broadcast_to(p, q1.shape), e, r2)
    out = np.where(in_both, p, np.where(inside(q1, e, r2), q1, np.where(inside(q2, s, r1), q2, corner)))
    out[0], out[-1] = s, e
    return out


def fhf_trajectory(start_m, end_m, node_m, n_slots: int, d_max_m: float) -> np.ndarray:
    """Fly-hover-fly benchmark path (Section V): to the node at V_max, hover, to the end at V_max.

    If the node cannot be reached and left again in time, the UAV flies (at V_max) to the
    reachable point closest to the node and straight on to its end point.
    """
    lens = closest_reachable_points(start_m, end_m, node_m, n_slots, d_max_m)
    # per-slot projections are speed-feasible only while the node itself is reachable; otherwise
    # fly through the best of them (reachable by construction, so the second call is plain FHF)
    apex = lens[np.argmin(np.linalg.norm(lens - np.asarray(node_m, dtype=float), axis=1))]
    return closest_reachable_points(start_m, end_m, apex, n_slots, d_max_m)



def path_margin_m(sc) -> float:
    """How far inside the geofence the fixed paths are put: the optimisers' margin
    (:func:`planner.geofence.planning_margin_m`, so a fixed path is a feasible start for their
    SOCPs), but not further in than the start and end points lie (validated to be at least
    ``margin_m`` inside), so that those project onto themselves and no leg gets longer."""
    fence = sc.geofence
    ends = np.array([sc.alice_start_m, sc.alice_end_m, sc.jack_start_m, sc.jack_end_m], dtype=float)
    return min(planning_margin_m(fence, sc.d_max_m), float(-np.max(fence.outside_m(ends))))


def fence_node(sc, node_m) -> np.ndarray:
    """The FHF node a UAV may hover over: ``node_m`` itself, or under a geofence the closest point of
    the fence shrunk by :func:`path_margin_m` (:meth:`planner.geofence.Geofence.project`)."""
    node = np.asarray(node_m, dtype=float)
    return node if sc.geofence is None else sc.geofence.project(node, path_margin_m(sc))


def fhf_in_fence(sc, start_m, end_m, node_m, n_slots: int, d_max_m: float) -> np.ndarray:
    """:func:`fhf_trajectory` towards :func:`fence_node`, every slot point then projected onto the
    fence shrunk by :func:`path_margin_m`: a no-op on the straight legs (inside by convexity); it
    moves the lens points of a node that cannot be reached in time.  Without a fence:
    :func:`fhf_trajectory`."""
    track = fhf_trajectory(start_m, end_m, fence_node(sc, node_m), n_slots, d_max_m)
    if sc.geofence is None:
        return track
    out = sc.geofence.project(track, path_margin_m(sc))
    out[0], out[-1] = np.asarray(start_m, dtype=float), np.asarray(end_m, dtype=float)  # they project onto themselves
    return out
