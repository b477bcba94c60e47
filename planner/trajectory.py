"""Reference trajectories: straight line, fly-hover-fly (FHF), reachable sets.

All functions return horizontal positions of shape (N+1, 2) for n = 0..N, row 0 being
the start u[0] and row N the end u[N] (DESIGN reading 1).
"""

from __future__ import annotations

import numpy as np

__all__ = ["straight_trajectory", "fhf_trajectory", "closest_reachable_points"]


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
