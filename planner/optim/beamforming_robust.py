"""The per-slot problem of (P6.t_1)/(P13.t_4) against several or uncertain Eves (beyond the paper).

The robust counterpart of :func:`planner.optim.beamforming.slot_problems`, used when the
scenario sets ``ground.eves_m`` or ``ground.eve_uncertainty_m`` (``NormalisedSlots.robust``).
"""

from __future__ import annotations

import numpy as np

from .beamforming import (COORDS, SdrIterate, _basis, _bob_rows, _budget_and_sensing_rows, _outer, _principal, _proj,
                          _psd_rows_and_cones, _qf)
from .sdr import NormalisedSlots

__all__ = ["robust_slot_problems", "active_samples", "ROBUST_ACTIVE_SAMPLES"]


# robust Eve: the samples of each slot that enter one SCA step (the strongest at the iterate)
ROBUST_ACTIVE_SAMPLES = 6


def active_samples(ch: NormalisedSlots, it: SdrIterate, k: int) -> np.ndarray:
    """(n, K) indices of the K = min(k, S) sampled Eve positions leaking most at ``it``, strongest first
    (so the first is the sampled worst case, at which the surrogate below is tight)."""
    R = it.R if it.R is not None else np.zeros_like(it.W_a)
    sig = _qf_s(ch.g_ae_s, it.W_a)
    inter = 1.0 + ch.phi_je * _qf_s(ch.g_je_s, it.W_j) + ch.phi_re * _qf_s(ch.g_ae_s, R)
    leak = np.log1p(sig / inter)  # (n, S)
    order = np.argsort(-leak, axis=1, kind="stable")
    return order[:, :min(k, leak.shape[1])]


def _qf_s(g, W):
    """g_s^H W g_s per slot and sample: (n, S, M), (n, M, M) -> (n, S)."""
    return np.real(np.einsum("nsi,nij,nsj->ns", np.conj(g), W, g))


def robust_slot_problems(cls, ch: NormalisedSlots, it: SdrIterate, kappa_nats: float, k_active: int | None = None):
    """(P6.t_1)/(P13.t_4) against the worst of the sampled Eve positions (beyond the paper).

    The leakage of sample s, log(E_s) - log(I_s) with Eve's total received power E_s and her
    interference-plus-noise I_s (normalised, noise 1), is bounded above by its SCA surrogate
    log E_s^(t) + (E_s - E_s^(t)) / E_s^(t) - log I_s (the tangent of the concave log E_s; the
    concave log I_s kept exactly by an exponential cone), tight at W^(t).  The slot's problem is

        max  t_b - z - [Bob's and the penalty's linear terms, as in :func:`slot_problems`]
        s.t. z >= c_s + b_s E_s'(W) - t_s,  t_s <= log(I_s / I_s^(t))     for the active samples s
             (t_b <= log(Bob / Bob^(t)), the budgets and (54b) as in the nominal problem)

    with b_s = 1 / E_s^(t), E_s' the signal-dependent part of E_s and c_s = log E_s^(t) -
    log I_s^(t) - 1 + b_s.  The active samples are the ``k_active`` strongest at W^(t)
    (:func:`active_samples`, always the argmax, so the surrogate is a minoriser of the sampled
    worst-case rate that is tight at W^(t)); a step that raises the leakage at a sample left out
    is caught by the caller's test on the model's (all-sample) merit.  The bases are the nominal
    ones with the active samples' channels in place of g_ae / g_je (exact, as there).
    """
    sensing = cls.sensing
    kc = ch.s_a.shape[1] if sensing else 0
    R = it.R if sensing else np.zeros_like(it.W_a)
    n = ch.n
    act = active_samples(ch, it, ROBUST_ACTIVE_SAMPLES if k_active is None else k_active)  # (n, K)
    K = act.shape[1]
    rows_n = np.arange(n)[:, None]
    gae, gje = ch.g_ae_s[rows_n, act], ch.g_je_s[rows_n, act]  # (n, K, M)
    bob_in = ch.phi_jb * _qf(ch.g_jb, it.W_j) + ch.phi_rb * _qf(ch.g_ab, R) + 1.0
    c_ = (1.0 / bob_in)[:, None, None]  # (28)/(59)
    bob_t = _qf(ch.g_ab, it.W_a) + bob_in
    sb = (1.0 / bob_t)[:, None, None]
    inter_t = 1.0 + ch.phi_je * _qf_s(gje, it.W_j) + ch.phi_re * _qf_s(gae, R)  # I_s^(t), (n, K)
    total_t = _qf_s(gae, it.W_a) + inter_t  # E_s^(t)
    b_s = 1.0 / total_t
    c_s = np.log(total_t) - np.log(inter_t) - 1.0 + b_s
    pa, pj = _principal(it.W_a), _principal(it.W_j)
    sa = [ch.s_a[:, k] for k in range(kc)]
    sj = [ch.s_j[:, k] for k in range(kc)]
    ea = [gae[:, k] for k in range(K)]
    ej = [gje[:, k] for k in range(K)]
    Qa = _basis([ch.g_ab] + ea + [pa] + sa)
    Qj = _basis([ch.g_jb] + ej + [pj] + sj)
    Qr = _basis([ch.g_ab] + ea + sa) if sensing else None
    ra, rj = Qa.shape[-1], Qj.shape[-1]
    rr = Qr.shape[-1] if sensing else 0
    C = COORDS
    na, nj, nr = C.size(ra), C.size(rj), C.size(rr) if rr else 0
    ia, ij, ir = slice(0, na), slice(na, na + nj), slice(na + nj, na + nj + nr)
    itb, iz = na + nj + nr, na + nj + nr + 1
    it_s = iz + 1 + np.arange(K)
    nv = iz + 1 + K

    def rank1(Q, g, scale=1.0):
        return C.coef(scale * _outer(_proj(Q, g)))

    def pen(Q, p):
        r = Q.shape[-1]
        return C.coef(kappa_nats * (np.eye(r)[None] - _outer(_proj(Q, p))))

    def col(x):
        return x[:, None, None]

    q = np.zeros((n, nv))
    q[:, ia] = pen(Qa, pa)
    q[:, ij] = rank1(Qj, ch.g_jb, c_ * ch.phi_jb) + pen(Qj, pj)
    if sensing:
        q[:, ir] = rank1(Qr, ch.g_ab, c_ * ch.phi_rb)
    q[:, itb] = -1.0
    q[:, iz] = 1.0
    dpsd = [r * (2 * r + 1) for r in (ra, rj, rr) if r]
    n_lin = 2 + kc + K
    rows = n_lin + 3 * (1 + K) + sum(dpsd)
    A = np.zeros((n, rows, nv))
    b = np.zeros((n, rows))
    _budget_and_sensing_rows(A, b, (ia, ij, ir), (Qa, Qj, Qr), sa, sj, sensing, rank1)
    for k in range(K):  # z - b_s E_s'(W) + t_s >= c_s
        r0 = 2 + kc + k
        bk = col(b_s[:, k])
        A[:, r0, iz] = -1.0
        A[:, r0, it_s[k]] = -1.0
        A[:, r0, ia] = rank1(Qa, ea[k], bk)
        A[:, r0, ij] = rank1(Qj, ej[k], bk * ch.phi_je)
        if sensing:
            A[:, r0, ir] = rank1(Qr, ea[k], bk * ch.phi_re)
        b[:, r0] = -c_s[:, k]
    e = n_lin  # (t_b, 1, bob / bob_t) in K_exp
    _bob_rows(A, b, e, (ia, ij, ir, itb), (Qa, Qj, Qr), ch, sb, bob_t, sensing, rank1)
    for k in range(K):  # (t_s, 1, I_s / I_s^(t)) in K_exp
        e += 3
        se = col(1.0 / inter_t[:, k])
        A[:, e, it_s[k]] = -1.0
        b[:, e + 1] = 1.0
        A[:, e + 2, ij] = -rank1(Qj, ej[k], se * ch.phi_je)
        if sensing:
            A[:, e + 2, ir] = -rank1(Qr, ea[k], se * ch.phi_re)
        b[:, e + 2] = 1.0 / inter_t[:, k]
    cones = _psd_rows_and_cones(A, e + 3, (ra, rj, rr), (ia, ij, ir), n_lin, 1 + K)
    return q, A, b, cones, (Qa, Qj, Qr), (ra, rj, rr)
