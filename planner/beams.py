"""Beams: MRT, covariances, extraction from SDR solutions, sensing beams.

Shapes follow :mod:`planner.model`: beams ``(N, M)``, covariances ``(N, M, M)``.
"""

from __future__ import annotations

import numpy as np

from .errors import InfeasibleSensingError
from .model import distance_m, sensing_gain, sensing_gain_bound_w, steering_vector

__all__ = ["mrt_beam", "covariance", "extract_beam", "sensing_beams", "add_least_sensing_power"]


def mrt_beam(h, power_w: float):
    """Maximum-ratio transmission w = sqrt(P) h / ||h|| (DESIGN reading 4), per slot."""
    h = np.asarray(h)
    return np.sqrt(power_w) * h / np.linalg.norm(h, axis=-1, keepdims=True)


def covariance(w):
    """W = w w^H per slot."""
    w = np.asarray(w)
    return w[..., :, None] * np.conj(w[..., None, :])


def extract_beam(W):
    """Principal-eigenvector beam of each covariance and its rank-one residual.

    Returns ``(w, residual)`` with ``w = sqrt(lambda_1) p_1`` (phase fixed so that the
    first non-zero element is real and positive) and ``residual = lambda_2 / lambda_1``
    (0 for an exactly rank-one W, 0 for W = 0).
    """
    W = np.asarray(W)
    Wh = 0.5 * (W + np.conj(np.swapaxes(W, -1, -2)))
    lam, vec = np.linalg.eigh(Wh)  # ascending
    l1 = np.maximum(lam[..., -1], 0.0)
    p1 = vec[..., :, -1]
    ref = p1[..., 0]
    phase = np.where(np.abs(ref) > 1e-12, np.conj(ref) / np.maximum(np.abs(ref), 1e-300), 1.0)
    w = np.sqrt(l1)[..., None] * p1 * phase[..., None]
    if W.shape[-1] > 1:
        l2 = np.maximum(lam[..., -2], 0.0)
        residual = np.divide(l2, l1, out=np.zeros_like(l1), where=l1 > 0)
    else:
        residual = np.zeros_like(l1)
    return w, residual


def sensing_beams(R_r, rel_tol: float = 1e-9):
    """The M_s = rank(R_r) sensing beams of one covariance: sqrt(lambda_i) p_i (Section II).

    Returns an array of shape (M_s, M), strongest first; sum_i b_i b_i^H reproduces R_r
    up to the discarded eigenvalues below ``rel_tol * lambda_max``.
    """
    R = np.asarray(R_r)
    lam, vec = np.linalg.eigh(0.5 * (R + R.conj().T))
    top = lam.max(initial=0.0)
    keep = lam > rel_tol * top if top > 0 else np.zeros_like(lam, dtype=bool)
    order = np.argsort(lam[keep])[::-1]
    return (np.sqrt(lam[keep][order])[:, None] * vec[:, keep][:, order].T).astype(complex)


def add_least_sensing_power(sc, alice_m, w_info, targets_per_slot, jack_m=None, W_j=None, scheme="", R_r=None):
    """DESIGN reading 10: keep the information beam's direction and move the least power into
    sensing beams so that zeta (18) reaches Gamma.

    ``alice_m``: (N, 2) slot positions; ``w_info``: (N, M) information beams (the benchmarks
    pass MRT at the full P_a); ``targets_per_slot``: (N,) target index or -1; ``R_r``: a
    sensing covariance already transmitted (default none).  The sensing beam towards
    target k is ``sqrt(p_k / M) a_ak`` and its power p_k comes out of the information beam.
    The constraint covers the slot's target, or every target when
    ``sc.sensing_constraint == "all"``.  Returns ``(w_a, R_r)``; raises
    :class:`InfeasibleSensingError` naming the slot, the target and the best gain there
    (all of P_a towards the target) when Gamma is out of reach.
    """
    M, s = sc.antennas, sc.spacing_wavelengths
    w_a = np.array(w_info, dtype=complex)
    R_out = np.zeros(w_a.shape + (M,), dtype=complex) if R_r is None else np.array(R_r, dtype=complex)
    zero = np.zeros_like(R_out)
    # the parts of zeta (18) that stay fixed: Jack's AN and the sensing covariance already sent
    jack = (sensing_gain(alice_m, sc.h_a_m, sc.targets_m, zero, None, M, s, jack_m, sc.h_j_m, W_j, *sc.array_axes())
            if jack_m is not None else np.zeros((len(w_a), sc.n_targets)))
    sent = sensing_gain(alice_m, sc.h_a_m, sc.targets_m, zero, R_out, M, s, alice_axis=sc.alice_axis)
    P = sc.p_a_max_w
    for n in np.flatnonzero(np.asarray(targets_per_slot) >= 0):  # only the N_s sensing slots
        ks = np.arange(sc.n_targets) if sc.sensing_constraint == "all" else np.array([targets_per_slot[n]])
        g = sc.targets_m[ks]
        A = steering_vector(alice_m[n], sc.h_a_m, g, M, s, axis=sc.alice_axis)  # (k, M)
        d = distance_m(alice_m[n], sc.h_a_m, g)
        best = jack[n, ks] + sensing_gain_bound_w(P, M, d)  # the most Alice's whole budget can add
        if np.any(best < sc.gamma_w * (1 - 1e-12)):
            i = int(np.argmin(best - sc.gamma_w))
            raise InfeasibleSensingError(int(n) + 1, int(ks[i]), float(best[i]), sc.gamma_w, scheme)
        pw = float(np.real(np.vdot(w_a[n], w_a[n])))  # the power the information beam can give up
        d2 = d**2
        c_info = np.abs(A.conj() @ w_a[n]) ** 2 / max(pw, 1e-300)  # gain at each target per watt of it
        G = np.abs(A.conj() @ A.T) ** 2 / M  # G[k, l]: gain at target k per watt of the beam towards l
        # zeta_k(p) = (pw - sum p) c_k / d_k^2 + sum_l p_l G[k, l] / d_k^2 + fixed_k >= Gamma, linear in p
        slope = (G - c_info[:, None]) / d2[:, None]
        rhs = sc.gamma_w - pw * c_info / d2 - jack[n, ks] - sent[n, ks]
        p = _least_powers(slope, rhs, pw)
        if p is None:
            i = int(np.argmin(pw * c_info / d2 + jack[n, ks] + sent[n, ks] + np.max(slope, axis=1) * pw - sc.gamma_w))
            raise InfeasibleSensingError(int(n) + 1, int(ks[i]), float(best[i]), sc.gamma_w, scheme)
        if pw > 0:
            w_a[n] *= np.sqrt(max(pw - p.sum(), 0.0) / pw)
        B = np.sqrt(p / M)[:, None] * A
        R_out[n] = R_out[n] + B.T @ B.conj()
    return w_a, R_out


def _least_powers(slope, rhs, budget):
    """Least total p >= 0 with slope @ p >= rhs and sum p <= budget (None if infeasible).

    One target: the closed form rhs / slope; several: a small LP (scipy HiGHS).
    """
    if np.all(rhs <= 0):
        return np.zeros(len(rhs))
    if len(rhs) == 1:
        p = rhs[0] / slope[0, 0] if slope[0, 0] > 0 else np.inf
        return np.array([p]) if p <= budget * (1 + 1e-12) else None
    from scipy.optimize import linprog

    k = len(rhs)
    res = linprog(np.ones(k), A_ub=np.vstack([-slope, np.ones((1, k))]), b_ub=np.concatenate([-rhs, [budget]]),
                  bounds=[(0, None)] * k, method="highs")
    return np.clip(res.x, 0.0, None) if res.status == 0 else None
