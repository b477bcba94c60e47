"""Choosing the SCS slots: weighted distance (52) and the greedy Algorithm 2 (P11)."""

from __future__ import annotations

import numpy as np

from .model import distance_m

__all__ = ["weighted_distance", "select_sensing_slots"]


def weighted_distance(sc, alice_m, jack_m=None) -> np.ndarray:
    """d_k^scs[n] = tau (d_ak + d_jk) + (1 - tau) d_ab  (52), shape (N, K).

    ``alice_m``/``jack_m``: slot positions (N, 2).  Without Jack (single-UAV) the d_jk
    term is dropped (DESIGN reading 8).
    """
    g = sc.targets_m
    d_ak = distance_m(np.asarray(alice_m)[:, None, :], sc.h_a_m, g)
    d_jk = 0.0 if jack_m is None else distance_m(np.asarray(jack_m)[:, None, :], sc.h_j_m, g)
    d_ab = distance_m(alice_m, sc.h_a_m, sc.bob_m)[:, None]
    return sc.tau * (d_ak + d_jk) + (1.0 - sc.tau) * d_ab


def select_sensing_slots(weighted: np.ndarray, delta_ns: int) -> np.ndarray:
    """Algorithm 2: for k = 1..K in order, take the delta_ns remaining slots with the
    smallest d_k^scs and remove them from the later targets' candidates.

    ``weighted``: (N, K) from :func:`weighted_distance`.  Ties go to the lower slot
    index (a stable sort).  Returns the (N,) assignment: target index (0-based) per
    slot, -1 for SC slots.
    """
    n_slots, k_targets = weighted.shape
    if k_targets * delta_ns > n_slots:
        raise ValueError(f"K * delta_ns = {k_targets * delta_ns} sensing slots do not fit in N = {n_slots}")
    assigned = np.full(n_slots, -1, dtype=int)
    for k in range(k_targets):
        cost = np.where(assigned >= 0, np.inf, weighted[:, k])
        chosen = np.argsort(cost, kind="stable")[:delta_ns]
        assigned[chosen] = k
    return assigned
