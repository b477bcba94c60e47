"""The SCS phase (Section IV): choose the sensing slots on the SC design with the
weighted distance (52) and the greedy Algorithm 2, then solve P13 in those slots.

The P13 SCA starts, per slot, from the best feasible of the candidate starts: each
candidate is a pair of SC beams with the least sensing power moved into a beam towards
the target (DESIGN reading 10, :func:`planner.beams.add_least_sensing_power`).  That
start is also the slot's baseline: P13's transmitted beams replace it only if they
give a higher true secrecy rate, so the SCS phase never does worse than the FHF-style
sensing rule on the same SC beams.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..beams import add_least_sensing_power, covariance, sensing_beams
from ..errors import InfeasibleSensingError
from ..sensing_slots import select_sensing_slots, weighted_distance
from .beam_blocks import check_sensing_feasible, scs_beams
from .rates import secrecy_rates
from .solve import SolveStats

__all__ = ["ScsResult", "choose_sensing_slots", "scs_phase"]


@dataclass
class ScsResult:
    """Beams of all N slots after the SCS phase (SC slots unchanged)."""

    targets: np.ndarray  # (N,) target per slot, -1 in SC slots
    W_a: np.ndarray
    W_j: np.ndarray
    R_r: np.ndarray
    w_a: np.ndarray
    w_j: np.ndarray
    residual_a: np.ndarray
    residual_j: np.ndarray
    info: dict


def choose_sensing_slots(sc, alice_full, jack_full) -> np.ndarray:
    """Algorithm 2 on the tracks (N+1, 2): (N,) target index per slot, -1 for SC slots."""
    if sc.n_sensing == 0:
        return np.full(sc.n_slots, -1, dtype=int)
    return select_sensing_slots(weighted_distance(sc, alice_full[1:], jack_full[1:]), sc.delta_ns)


def _full_power(sc, w):
    """Scale each beam to ||w||^2 = P_a (the heuristic's input); zero beams stay zero."""
    nrm = np.linalg.norm(w, axis=-1, keepdims=True)
    return np.where(nrm > 0, w * np.sqrt(sc.p_a_max_w) / np.maximum(nrm, 1e-300), w)


def _heuristic(sc, ua, uj, w_a, w_j, targets, scheme):
    """Least sensing power on top of (w_a, w_j), slot by slot: (w_a, R_r, feasible (n,))."""
    n, M = w_a.shape
    wa_out, R_out, ok = np.array(w_a, dtype=complex), np.zeros((n, M, M), complex), np.zeros(n, bool)
    W_j = covariance(w_j)
    for i in range(n):  # N_s slots at most; the heuristic itself is per slot
        try:
            wa_i, R_i = add_least_sensing_power(sc, ua[i:i + 1], _full_power(sc, w_a[i:i + 1]), targets[i:i + 1],
                                                uj[i:i + 1], W_j[i:i + 1], scheme=scheme)
        except InfeasibleSensingError:
            continue
        wa_out[i], R_out[i], ok[i] = wa_i[0], R_i[0], True
    return wa_out, R_out, ok


def scs_phase(sc, alice_full, jack_full, w_a, w_j, W_a, W_j, residual_a, residual_j, stats: SolveStats,
              scheme: str = "", targets=None, extra_starts=()) -> ScsResult:
    """Greedy slot selection (unless ``targets`` is given) and P13 in the chosen slots.

    ``w_a``/``w_j`` (N, M): the SC design's beams; ``W_a``/``W_j``/``residual_*`` its SDR
    covariances and rank-one residuals (copied into the SC slots of the result).
    ``extra_starts``: further (w_a, w_j) pairs (N, M) to try as P13 starts.
    """
    targets = choose_sensing_slots(sc, alice_full, jack_full) if targets is None else np.asarray(targets)
    out_wa, out_wj = np.array(w_a, dtype=complex), np.array(w_j, dtype=complex)
    out_Wa, out_Wj = np.array(W_a, dtype=complex), np.array(W_j, dtype=complex)
    out_R = np.zeros_like(out_Wa)
    res_a, res_j = np.array(residual_a, dtype=float), np.array(residual_j, dtype=float)
    idx = np.flatnonzero(targets >= 0)
    info = {"sensing_slots": (idx + 1).tolist(), "targets": targets.tolist()}
    if idx.size == 0:
        return ScsResult(targets, out_Wa, out_Wj, out_R, out_wa, out_wj, res_a, res_j, info)
    ua, uj, tg = alice_full[1:][idx], jack_full[1:][idx], targets[idx]
    check_sensing_feasible(sc, ua, uj, tg, idx + 1, scheme)
    # per-slot best feasible start among the candidates
    best = None
    for ca, cj in ((w_a, w_j),) + tuple(extra_starts):
        wa_h, R_h, ok = _heuristic(sc, ua, uj, np.asarray(ca)[idx], np.asarray(cj)[idx], tg, scheme)
        wj_h = np.asarray(cj)[idx]
        rate = secrecy_rates(sc, ua, uj, covariance(wa_h), covariance(wj_h), R_h)
        rate = np.where(ok, rate, -np.inf)
        if best is None:
            best = [wa_h, wj_h, R_h, ok, rate]
            continue
        up = rate > best[4]
        best = [np.where(up[:, None], wa_h, best[0]), np.where(up[:, None], wj_h, best[1]),
                np.where(up[:, None, None], R_h, best[2]), best[3] | ok, np.maximum(rate, best[4])]
    wa0, wj0, R0, ok0, rate0 = best
    # slots where no candidate met Gamma start from the SC beams without sensing power
    wa0 = np.where(ok0[:, None], wa0, np.asarray(w_a)[idx])
    block = scs_beams(sc, ua, uj, tg, wa0, wj0, R0, stats, idx + 1, baseline_feasible=ok0, scheme=scheme)
    out_wa[idx], out_wj[idx], out_R[idx] = block.w_a, block.w_j, block.R_r
    out_Wa[idx], out_Wj[idx] = block.W_a, block.W_j
    res_a[idx], res_j[idx] = block.residual_a, block.residual_j
    info.update({"p13_sca_iterations": block.sca_iterations, "p13_merit_bps_hz": block.merit_bps_hz,
                 "p13_slots_improved": (idx[block.accepted] + 1).tolist(),
                 "start_rates_bps_hz": np.where(np.isfinite(rate0), rate0, np.nan).tolist(),
                 "sensing_rates_bps_hz": block.rates_bps_hz.tolist(),
                 "sensing_power_w": np.real(np.trace(block.R_r, axis1=1, axis2=2)).tolist(),
                 # M_s = rank(R_r): the eigen-beams the sensing signal is sent as (Section II)
                 "sensing_beams_per_slot": [int(sensing_beams(R).shape[0]) for R in block.R_r],
                 "w_a_remainder_in_R_r_w": block.moved_to_R_r_w.tolist()})
    return ScsResult(targets, out_Wa, out_Wj, out_R, out_wa, out_wj, res_a, res_j, info)
