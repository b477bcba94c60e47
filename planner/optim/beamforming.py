"""Beamforming subproblems: SC beamforming (P6) and SCS beamforming (P13).

Both are SDR + SCA + rank-one penalty problems over the slots of one block.  The slots are
independent (the paper states P6.t_1 per slot n), so the SCA loop (:func:`sca_beamforming`)
solves each slot's conic problem on its own, handing matrices assembled with numpy for all
slots at once (:func:`slot_problems`) straight to a fresh Clarabel solver per slot
(:func:`solve_slots`), in a reduced but exact basis.  :class:`ScBeamforming` and
:class:`ScsBeamforming` are the same problems over a whole block as cvxpy (DPP) problems: the
reference formulation the tests check the bound and the direct data against.  In iteration t
(the paper's t_1 / t_4), with the normalised units of :mod:`planner.optim.sdr` (noise 1,
budgets 1) and rates in nats:

    max  sum_n  log(g_ab^H W_a g_ab + phi_jb g_jb^H W_j g_jb [+ phi_rb g_ab^H R g_ab] + 1)
              + log(phi_je g_je^H W_j g_je [+ phi_re g_ae^H R g_ae] + 1)              (25)/(56)
              - tr(C_a W_a) - tr(C_j W_j) [- tr(C_r R)]
    s.t. W_a, W_j [, R] PSD,  tr W_a [+ tr R] <= 1,  tr W_j <= 1                 (24b-c)/(54c-d)
         [zeta_k / Gamma = s_a^H (W_a + R) s_a + s_j^H W_j s_j >= 1 + margin]          (54b)

with the linear terms of the first-order bound (25)-(28) / (56)-(59) and the penalty
(29)-(30) / (60) on ``||W||_* + (FoT of -||W||_2) = tr W - p^H W p`` (p: principal
eigenvector of W^(t)) folded into C:

    b = 1 / (Eve's total received power at W^(t))          (27)/(58)   (times log2 e in bits)
    c = 1 / (Bob's interference-plus-noise at W^(t))       (28)/(59)
    C_a = b H_ae + kappa (I - p_a p_a^H)
    C_j = b phi_je H_je + c phi_jb H_jb + kappa (I - p_j p_j^H)
    C_r = b phi_re H_ae + c phi_rb H_ab                     (no rank constraint on R_r)

The constant terms (a^(t) and the W^(t) parts) do not change the maximiser and are left
out of the conic objective.  The bound is a global minorant of the penalised rate that
is tight at W^(t), so the penalised rate is non-decreasing over the SCA iterations
(majorise-minimise); each slot stops when it improves by less than ``sca_tol`` (details in
:func:`sca_beamforming`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import clarabel
import numpy as np

from ..errors import SolverError
from .sdr import FreeEmbedding, NormalisedSlots, embed, embed_outer, hermitian_from_embedding
from .solve import OPTIMAL, OPTIMAL_INACCURATE, SolveStats, assert_dpp, clarabel_solve, dense_to_csc_batch

__all__ = ["ScBeamforming", "ScsBeamforming", "SENSING_MARGIN", "SdrIterate"]

# zeta >= Gamma (1 + SENSING_MARGIN) inside P13, so that the rank-one extraction (which drops
# Jack's lambda_2 part) cannot push the transmitted beams below Gamma (0.0004 dB).
SENSING_MARGIN = 1e-4

COORDS = FreeEmbedding  # the coordinates of every covariance in the direct formulation
# per-slot SCA stopping (see sca_beamforming): a slot goes on while it gains _SLOT_TOL * sca_tol, or
# while the block's mean gains sca_tol and the slot still gains _SLOT_FROZEN * sca_tol
_SLOT_TOL = 0.2
_SLOT_FROZEN = 0.01


@dataclass
class SdrIterate:
    """Normalised covariances of a block, (n, M, M) complex; ``R`` is None for P6."""

    W_a: np.ndarray
    W_j: np.ndarray
    R: np.ndarray | None = None

    def copy(self) -> "SdrIterate":
        return SdrIterate(self.W_a.copy(), self.W_j.copy(), None if self.R is None else self.R.copy())

    def perturbed(self, eps: float = 0.05) -> "SdrIterate":
        """A nearby interior start: mix a little of the isotropic covariance in (same traces)."""
        def mix(W):
            m = W.shape[-1]
            tr = np.real(np.trace(W, axis1=-2, axis2=-1))[:, None, None]
            return (1 - eps) * W + eps * np.maximum(tr, 1e-3) * np.eye(m) / m
        return SdrIterate(mix(self.W_a), mix(self.W_j), None if self.R is None else mix(self.R))


def _principal(W: np.ndarray) -> np.ndarray:
    """Principal eigenvectors p (n, M) of Hermitian W (n, M, M)."""
    _, vec = np.linalg.eigh(0.5 * (W + np.conj(np.swapaxes(W, -1, -2))))
    return vec[..., :, -1]


def _qf(g, W):
    """g^H W g per slot (normalised powers)."""
    return np.real(np.einsum("ni,nij,nj->n", np.conj(g), W, g))


class _SdrBeamforming:
    """Shared structure of P6 and P13 as a cvxpy problem over n slots (the reference formulation):
    one real PSD block per covariance and slot."""

    block = ""
    sensing = False

    def __init__(self, n_slots: int, antennas: int, n_constrained: int = 0):
        import cvxpy as cp  # the reference formulation only; the SCA loop builds Clarabel data directly

        n, m = n_slots, antennas
        self.n_slots, self.antennas, self.n_constrained = n, m, n_constrained
        dim = (2 * m) ** 2

        def psd_block():
            S = [cp.Variable((2 * m, 2 * m), PSD=True) for _ in range(n)]
            return S, cp.vstack([cp.vec(s, order="C") for s in S])  # (n, 4 M^2)

        def par():
            return cp.Parameter((n, dim))

        def lin(C, Z):
            return cp.sum(cp.multiply(C, Z), axis=1)

        self._S_a, Za = psd_block()
        self._S_j, Zj = psd_block()
        self.p = {"hab": par(), "kjb": par(), "kje": par(), "ca": par(), "cj": par(),
                  "one_b": cp.Parameter(n, nonneg=True), "one_e": cp.Parameter(n, nonneg=True)}
        trace_rows = np.tile(embed(np.eye(m)[None]).ravel(), (n, 1))  # tr W = sum(T * S)
        bob = lin(self.p["hab"], Za) + lin(self.p["kjb"], Zj)
        eve = lin(self.p["kje"], Zj)
        linear = lin(self.p["ca"], Za) + lin(self.p["cj"], Zj)
        power_a = lin(trace_rows, Za)
        cons = [lin(trace_rows, Zj) <= 1]
        if self.sensing:
            self._S_r, Zr = psd_block()
            self.p.update(krb=par(), kre=par(), cr=par())
            bob = bob + lin(self.p["krb"], Zr)
            eve = eve + lin(self.p["kre"], Zr)
            linear = linear + lin(self.p["cr"], Zr)
            power_a = power_a + lin(trace_rows, Zr)
            for k in range(n_constrained):
                self.p[f"sa{k}"], self.p[f"sj{k}"] = par(), par()
                cons.append(lin(self.p[f"sa{k}"], Za + Zr) + lin(self.p[f"sj{k}"], Zj) >= 1 + SENSING_MARGIN)
        cons.append(power_a <= 1)
        # the log arguments are divided by their value at W^(t) (the "one" parameters are
        # 1 / that value): the same maximiser, but exponential cones near 1 instead of 1e4
        objective = cp.Maximize(cp.sum(cp.log(bob + self.p["one_b"]) + cp.log(eve + self.p["one_e"]) - linear))
        self.problem = assert_dpp(cp.Problem(objective, cons), self.block)

    @classmethod
    def compiled(cls, n_slots: int, antennas: int, n_constrained: int = 0):
        """The problem object of this shape (built once per process and shape)."""
        return _compiled(cls, n_slots, antennas, n_constrained)

    # --- one SCA iteration -----------------------------------------------------------------
    def set_point(self, ch: NormalisedSlots, it: SdrIterate, kappa_nats: float) -> None:
        """Parameter values of iteration t at the linearisation point ``it`` (25)-(30)/(56)-(60)."""
        m = self.antennas
        eye = np.eye(m)[None]
        R = it.R if self.sensing else np.zeros_like(it.W_a)
        eve_total = _qf(ch.g_ae, it.W_a) + ch.phi_je * _qf(ch.g_je, it.W_j) + ch.phi_re * _qf(ch.g_ae, R) + 1.0
        bob_in = ch.phi_jb * _qf(ch.g_jb, it.W_j) + ch.phi_rb * _qf(ch.g_ab, R) + 1.0
        b = (1.0 / eve_total)[:, None, None]  # (27)/(58) in nats
        c = (1.0 / bob_in)[:, None, None]  # (28)/(59)
        H = {k: ch_g[..., :, None] * np.conj(ch_g[..., None, :])
             for k, ch_g in (("ab", ch.g_ab), ("ae", ch.g_ae), ("jb", ch.g_jb), ("je", ch.g_je))}
        pa, pj = _principal(it.W_a), _principal(it.W_j)
        pen_a = eye - pa[..., :, None] * np.conj(pa[..., None, :])  # tr W - p^H W p  (29)-(30)
        pen_j = eye - pj[..., :, None] * np.conj(pj[..., None, :])
        # values at W^(t) of the two concave log arguments, used to scale them to ~1
        bob_t = _qf(ch.g_ab, it.W_a) + bob_in
        eve_t = ch.phi_je * _qf(ch.g_je, it.W_j) + ch.phi_re * _qf(ch.g_ae, R) + 1.0
        sb, se = (1.0 / bob_t)[:, None, None], (1.0 / eve_t)[:, None, None]
        v = self.p
        v["one_b"].value, v["one_e"].value = 1.0 / bob_t, 1.0 / eve_t
        v["hab"].value = embed(sb * H["ab"])
        v["kjb"].value = embed(sb * ch.phi_jb * H["jb"])
        v["kje"].value = embed(se * ch.phi_je * H["je"])
        v["ca"].value = embed(b * H["ae"] + kappa_nats * pen_a)
        v["cj"].value = embed(b * ch.phi_je * H["je"] + c * ch.phi_jb * H["jb"] + kappa_nats * pen_j)
        if self.sensing:
            v["krb"].value = embed(sb * ch.phi_rb * H["ab"])
            v["kre"].value = embed(se * ch.phi_re * H["ae"])
            v["cr"].value = embed(b * ch.phi_re * H["ae"] + c * ch.phi_rb * H["ab"])
            for k in range(self.n_constrained):
                v[f"sa{k}"].value = embed_outer(ch.s_a[:, k])
                v[f"sj{k}"].value = embed_outer(ch.s_j[:, k])

    def read(self) -> SdrIterate:
        def get(S):
            return hermitian_from_embedding(np.array([s.value for s in S]))
        return SdrIterate(get(self._S_a), get(self._S_j), get(self._S_r) if self.sensing else None)

    def solve_at(self, ch: NormalisedSlots, it: SdrIterate, kappa_nats: float, stats: SolveStats) -> str:
        self.set_point(ch, it, kappa_nats)
        return stats.solve(self.problem, self.block)


@lru_cache(maxsize=64)  # one compiled problem per (block, slots, antennas, targets) shape
def _compiled(cls, n_slots, antennas, n_constrained):
    return cls(n_slots, antennas, n_constrained)


class ScBeamforming(_SdrBeamforming):
    """(P6.t_1): SC-slot beamforming of Alice (W_a) and Jack (W_j), SDR + SCA + penalty."""

    block = "P6"
    sensing = False


class ScsBeamforming(_SdrBeamforming):
    """(P13.t_4): SCS-slot beamforming W_a, W_j and sensing covariance R_r with (54b)."""

    block = "P13"
    sensing = True


def sca_beamforming(cls, ch: NormalisedSlots, start: SdrIterate, merit, *, rank_penalty: float,
                    sca_tol: float, sca_max_iter: int, stats: SolveStats, slot_numbers) -> tuple[SdrIterate, dict]:
    """The SCA loop (t_1 of Algorithm 1, or t_4) on a block of slots.

    ``merit(it) -> (n,)``: the true per-slot rate (bps/Hz, no [.]^+, from the model) minus
    the rank penalty, which the iterations cannot decrease.  The block's problem is a sum of
    independent per-slot problems (the paper's P6.t_1 is stated per slot n), so each slot runs
    its own SCA (:func:`solve_slots`, the same optimum as the joint problem).  A slot goes on
    while the block's mean merit gains ``sca_tol`` (the joint criterion, so no slot stops
    earlier than in the joint formulation) unless the slot itself gains less than
    ``_SLOT_FROZEN * sca_tol``, and beyond that while its own merit gains ``_SLOT_TOL * sca_tol``
    (slots still climbing are converged further: better beams per BCD iteration, at the cost of
    solves of those slots only); at most ``sca_max_iter`` iterations.
    A failed slot solve is retried once from a perturbed start; if that fails too,
    :class:`SolverError` names the slot.  Returns the last iterate and statistics
    (``merit_bps_hz``: the block's mean merit after each iteration).
    """
    kappa = rank_penalty * math.log(2.0)  # bps/Hz -> nats per normalised power unit
    it = start.copy()
    m_it = merit(it)
    history = [float(np.mean(m_it))]
    n_iter = 0
    # the start need not satisfy P13's sensing constraint (54b); a slot may only fall back to a
    # point that does (the solver's iterates do), else a better-rate infeasible start would win
    keepable = sensing_feasible(ch, it) if cls.sensing else np.ones(ch.n, dtype=bool)
    active = np.ones(ch.n, dtype=bool)
    for _ in range(sca_max_iter):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        sub = _solve_all(cls, _take_slots(ch, idx), _take_iterate(it, idx), kappa, stats, slot_numbers[idx])
        new = it.copy()
        new.W_a[idx], new.W_j[idx] = sub.W_a, sub.W_j
        if new.R is not None:
            new.R[idx] = sub.R
        n_iter += 1
        m_new = merit(new)
        # MM cannot lower a slot's merit; a solver inexactness that does keeps the slot's old point
        worse = (m_new < m_it - 1e-9) & keepable & active
        keepable[idx] = True
        if np.any(worse):
            new = _merge(new, it, worse)
            m_new = np.where(worse, m_it, m_new)
        gain = m_new - m_it
        it, m_it = new, m_new
        history.append(float(np.mean(m_it)))
        block_going = history[-1] - history[-2] >= sca_tol
        active &= (gain >= _SLOT_TOL * sca_tol) | (block_going & (gain >= _SLOT_FROZEN * sca_tol))
    return it, {"iterations": n_iter, "merit_bps_hz": history}


def _solve_all(cls, ch, it, kappa, stats, slot_numbers) -> SdrIterate:
    """One SCA iteration on every slot.

    A slot whose solve is not ``optimal`` is retried once from a perturbed start; on the retry
    an ``optimal_inaccurate`` solution (Clarabel's reduced tolerances, about 1e-8 away from its
    full ones) is used: the caller's test on the model's merit keeps the slot's old point if it
    is worse.  Any other status of the retry raises :class:`SolverError` naming the slot."""
    out, status = solve_slots(cls, ch, it, kappa, stats)
    bad = np.flatnonzero([st != OPTIMAL for st in status])
    if bad.size:
        retry, status2 = solve_slots(cls, _take_slots(ch, bad), _take_iterate(it, bad).perturbed(), kappa, stats,
                                     accept_inaccurate=True)
        for k, i in enumerate(bad):
            if status2[k] not in (OPTIMAL, OPTIMAL_INACCURATE):
                raise SolverError(f"{cls.block} beamforming: Clarabel status {status2[k]!r} in slot "
                                  f"{int(slot_numbers[i])} (first attempt {status[i]!r}, retried from a perturbed start)")
        out.W_a[bad], out.W_j[bad] = retry.W_a, retry.W_j
        if out.R is not None:
            out.R[bad] = retry.R
    return out


def _outer(v):
    return v[..., :, None] * np.conj(v[..., None, :])


def _basis(vectors) -> np.ndarray:
    """(n, M, r) orthonormal bases whose span contains the given (n, M) vectors (Householder QR, r <= M)."""
    V = np.stack(vectors, axis=-1)
    return np.linalg.qr(V, mode="reduced")[0]


def _proj(Q, g):
    """Q^H g per slot: (n, M, r), (n, M) -> (n, r)."""
    return np.einsum("nmr,nm->nr", np.conj(Q), g)


def slot_problems(cls, ch: NormalisedSlots, it: SdrIterate, kappa_nats: float):
    """The conic data of (P6.t_1)/(P13.t_4) at the point ``it``, one problem per slot.

    The same problem as the cvxpy formulation of :class:`ScBeamforming`/:class:`ScsBeamforming`
    (whose ``set_point`` defines the coefficients), written for Clarabel directly and in a
    smaller but exact parameterisation: every term that involves W_a is a quadratic form in
    g_ab, g_ae, p_a (and s_a), plus tr W_a; projecting W_a onto the span of those vectors keeps
    the quadratic forms and lowers the trace, so (with kappa > 0) every optimum lies in that
    span (likewise W_j: g_jb, g_je, p_j, s_j; R: g_ab, g_ae, s_a).  Each covariance is therefore
    ``Q Z Q^H`` with an orthonormal basis Q (M x r, r = min(M, number of vectors)) and Z an r x r
    Hermitian PSD variable, read (as in the cvxpy formulation) from a free real PSD 2r x 2r matrix
    (:class:`planner.optim.sdr.FreeEmbedding`).

    With a robust Eve (``ch.robust``) the problem is :func:`robust_slot_problems`.

    Returns ``(q, A, b, cones, bases, sizes)``: q (n, nv), A (n, rows, nv), b (n, rows).
    """
    if ch.robust:
        from .beamforming_robust import robust_slot_problems

        return robust_slot_problems(cls, ch, it, kappa_nats)
    m = ch.g_ab.shape[1]
    sensing = cls.sensing
    kc = ch.s_a.shape[1] if sensing else 0
    R = it.R if sensing else np.zeros_like(it.W_a)
    eve_total = _qf(ch.g_ae, it.W_a) + ch.phi_je * _qf(ch.g_je, it.W_j) + ch.phi_re * _qf(ch.g_ae, R) + 1.0
    bob_in = ch.phi_jb * _qf(ch.g_jb, it.W_j) + ch.phi_rb * _qf(ch.g_ab, R) + 1.0
    b_ = (1.0 / eve_total)[:, None, None]  # (27)/(58) in nats
    c_ = (1.0 / bob_in)[:, None, None]  # (28)/(59)
    bob_t = _qf(ch.g_ab, it.W_a) + bob_in
    eve_t = ch.phi_je * _qf(ch.g_je, it.W_j) + ch.phi_re * _qf(ch.g_ae, R) + 1.0
    sb, se = (1.0 / bob_t)[:, None, None], (1.0 / eve_t)[:, None, None]
    pa, pj = _principal(it.W_a), _principal(it.W_j)
    sa = [ch.s_a[:, k] for k in range(kc)]
    sj = [ch.s_j[:, k] for k in range(kc)]
    Qa = _basis([ch.g_ab, ch.g_ae, pa] + sa)
    Qj = _basis([ch.g_jb, ch.g_je, pj] + sj)
    Qr = _basis([ch.g_ab, ch.g_ae] + sa) if sensing else None
    ra, rj = Qa.shape[-1], Qj.shape[-1]
    rr = Qr.shape[-1] if sensing else 0
    n = ch.n
    C = COORDS
    na, nj, nr = C.size(ra), C.size(rj), C.size(rr) if rr else 0
    ia, ij, ir = slice(0, na), slice(na, na + nj), slice(na + nj, na + nj + nr)
    itb, ite = na + nj + nr, na + nj + nr + 1
    nv = ite + 1

    def rank1(Q, g, scale=1.0):
        return C.coef(scale * _outer(_proj(Q, g)))

    def pen(Q, p):
        r = Q.shape[-1]
        return C.coef(kappa_nats * (np.eye(r)[None] - _outer(_proj(Q, p))))

    q = np.zeros((n, nv))
    q[:, ia] = rank1(Qa, ch.g_ae, b_) + pen(Qa, pa)
    q[:, ij] = rank1(Qj, ch.g_je, b_ * ch.phi_je) + rank1(Qj, ch.g_jb, c_ * ch.phi_jb) + pen(Qj, pj)
    if sensing:
        q[:, ir] = rank1(Qr, ch.g_ae, b_ * ch.phi_re) + rank1(Qr, ch.g_ab, c_ * ch.phi_rb)
    q[:, itb] = q[:, ite] = -1.0
    dpsd = [r * (2 * r + 1) for r in (ra, rj, rr) if r]
    n_lin = 2 + kc
    rows = n_lin + 6 + sum(dpsd)
    A = np.zeros((n, rows, nv))
    b = np.zeros((n, rows))
    _budget_and_sensing_rows(A, b, (ia, ij, ir), (Qa, Qj, Qr), sa, sj, sensing, rank1)
    e = n_lin  # (t_b, 1, bob + one_b) in K_exp: t_b <= log(bob + one_b)
    _bob_rows(A, b, e, (ia, ij, ir, itb), (Qa, Qj, Qr), ch, sb, bob_t, sensing, rank1)
    e += 3  # (t_e, 1, eve + one_e)
    A[:, e, ite] = -1.0
    b[:, e + 1] = 1.0
    A[:, e + 2, ij] = -rank1(Qj, ch.g_je, se * ch.phi_je)
    if sensing:
        A[:, e + 2, ir] = -rank1(Qr, ch.g_ae, se * ch.phi_re)
    b[:, e + 2] = 1.0 / eve_t
    cones = _psd_rows_and_cones(A, e + 3, (ra, rj, rr), (ia, ij, ir), n_lin, 2)
    return q, A, b, cones, (Qa, Qj, Qr), (ra, rj, rr)


def _psd_rows_and_cones(A, row, ranks, cols, n_lin: int, n_exp: int) -> list:
    """The PSD rows of a slot problem's covariances from ``row`` on, and its cones: ``n_lin``
    nonnegative rows, ``n_exp`` exponential cones, one PSD triangle per covariance of rank > 0."""
    C = COORDS
    for r, c in zip(ranks, cols):
        if r:
            T = C.psd_rows(r)
            A[:, row:row + len(T), c] = -T
            row += len(T)
    cones = [clarabel.NonnegativeConeT(n_lin)] + [clarabel.ExponentialConeT() for _ in range(n_exp)]
    return cones + [clarabel.PSDTriangleConeT(2 * r) for r in ranks if r]


def _bob_rows(A, b, e, cols, bases, ch, sb, bob_t, sensing: bool, rank1) -> None:
    """Rows e .. e + 2 of a slot problem: (t_b, 1, bob / bob_t) in K_exp, t_b <= log of Bob's
    normalised SINR term (linearised at the iterate)."""
    (ia, ij, ir, itb), (Qa, Qj, Qr) = cols, bases
    A[:, e, itb] = -1.0
    b[:, e + 1] = 1.0
    A[:, e + 2, ia] = -rank1(Qa, ch.g_ab, sb)
    A[:, e + 2, ij] = -rank1(Qj, ch.g_jb, sb * ch.phi_jb)
    if sensing:
        A[:, e + 2, ir] = -rank1(Qr, ch.g_ab, sb * ch.phi_rb)
    b[:, e + 2] = 1.0 / bob_t


def _budget_and_sensing_rows(A, b, cols, bases, sa, sj, sensing: bool, rank1) -> None:
    """Rows 0 .. 1 + Kc of a slot problem: the power budgets and the sensing constraint (54b)."""
    C = COORDS
    (ia, ij, ir), (Qa, Qj, Qr) = cols, bases
    A[:, 0, ij] = C.coef(np.eye(Qj.shape[-1]))  # tr W_j <= 1  (24c)/(54d)
    b[:, 0] = 1.0
    A[:, 1, ia] = C.coef(np.eye(Qa.shape[-1]))  # tr W_a [+ tr R] <= 1  (24b)/(54c)
    if sensing:
        A[:, 1, ir] = C.coef(np.eye(Qr.shape[-1]))
    b[:, 1] = 1.0
    for k in range(len(sa)):  # zeta_k / Gamma >= 1 + margin  (54b)
        A[:, 2 + k, ia] = -rank1(Qa, sa[k])
        A[:, 2 + k, ij] = -rank1(Qj, sj[k])
        A[:, 2 + k, ir] = -rank1(Qr, sa[k])
        b[:, 2 + k] = -(1.0 + SENSING_MARGIN)


def solve_slots(cls, ch: NormalisedSlots, it: SdrIterate, kappa_nats: float, stats: SolveStats,
                accept_inaccurate: bool = False):
    """Solve the per-slot problems of :func:`slot_problems`: (new iterate, status per slot).

    A slot whose solve fails keeps its incoming point in the returned iterate."""
    q, A, b, cones, (Qa, Qj, Qr), (ra, rj, rr) = slot_problems(cls, ch, it, kappa_nats)
    out = it.copy() if cls.sensing else SdrIterate(it.W_a.copy(), it.W_j.copy(), None)
    status = []
    X = np.zeros_like(q)
    use = np.zeros(ch.n, dtype=bool)
    for i, Ai in enumerate(dense_to_csc_batch(A)):
        st, x = clarabel_solve(q[i], Ai, b[i], cones)
        stats.record(cls.block, st)
        status.append(st)
        if x is not None and (st == OPTIMAL or accept_inaccurate):
            X[i], use[i] = x, True
    if np.any(use):
        C = COORDS
        na, nj, nr = C.size(ra), C.size(rj), C.size(rr) if rr else 0

        def cov(Q, x, r):  # Q Z Q^H of the solved slots
            Qu = Q[use]
            return np.einsum("nmr,nrs,nks->nmk", Qu, C.herm(x[use], r), np.conj(Qu))

        out.W_a[use] = cov(Qa, X[:, :na], ra)
        out.W_j[use] = cov(Qj, X[:, na:na + nj], rj)
        if cls.sensing:
            out.R[use] = cov(Qr, X[:, na + nj:na + nj + nr], rr)
    return out, status


def sensing_feasible(ch: NormalisedSlots, it: SdrIterate, rtol: float = 1e-9) -> np.ndarray:
    """(n,) bool: every constrained target of the slot gets zeta >= Gamma (54b) from ``it``."""
    if ch.s_a.shape[1] == 0:
        return np.ones(ch.n, dtype=bool)
    cov_a = it.W_a if it.R is None else it.W_a + it.R
    ratio = (np.real(np.einsum("nki,nij,nkj->nk", np.conj(ch.s_a), cov_a, ch.s_a))
             + np.real(np.einsum("nki,nij,nkj->nk", np.conj(ch.s_j), it.W_j, ch.s_j)))  # zeta / Gamma
    return np.all(ratio >= 1.0 - rtol, axis=1)


def _merge(new: SdrIterate, old: SdrIterate, use_old: np.ndarray) -> SdrIterate:
    k = use_old[:, None, None]
    return SdrIterate(np.where(k, old.W_a, new.W_a), np.where(k, old.W_j, new.W_j),
                      None if new.R is None else np.where(k, old.R, new.R))


def _take_slots(ch: NormalisedSlots, idx) -> NormalisedSlots:
    if not ch.robust:
        return NormalisedSlots(ch.g_ab[idx], ch.g_ae[idx], ch.g_jb[idx], ch.g_je[idx], ch.phi_jb, ch.phi_je,
                               ch.phi_rb, ch.phi_re, ch.s_a[idx], ch.s_j[idx])
    return NormalisedSlots(ch.g_ab[idx], ch.g_ae[idx], ch.g_jb[idx], ch.g_je[idx], ch.phi_jb, ch.phi_je,
                           ch.phi_rb, ch.phi_re, ch.s_a[idx], ch.s_j[idx], ch.g_ae_s[idx], ch.g_je_s[idx])


def _take_iterate(it: SdrIterate, idx) -> SdrIterate:
    return SdrIterate(it.W_a[idx], it.W_j[idx], None if it.R is None else it.R[idx])
