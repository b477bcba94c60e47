"""Beamforming blocks in watts: run the SCA of P6 / P13 on a set of slots, extract the
transmitted rank-one beams and keep, slot by slot, whichever of the new and the incoming
beams gives the higher true secrecy rate (the model), so a block never lowers the ASR.

The SDR covariances are kept for diagnosis (``W_a``/``W_j`` of the Plan); the transmitted
beams are the principal-eigenvector beams (``extract_beam``) with their residual
lambda_2 / lambda_1 reported per slot.  In SCS slots the part of Alice's SDR covariance
that the rank-one beam drops, ``W_a - w_a w_a^H`` (PSD), is moved into the sensing
covariance R_r: Alice's power and her share of the sensing gain (18) stay exactly as
the SDR solved them (only the SINRs see it as sensing-signal interference).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..beams import add_least_sensing_power, covariance, extract_beam
from ..errors import InfeasibleSensingError, SolverError
from ..model import sensing_gain, steering_vector
from .beamforming import SENSING_MARGIN, ScBeamforming, ScsBeamforming, SdrIterate, sca_beamforming
from .rates import raw_secrecy_rate, secrecy_rates
from .sdr import normalised_slots
from .solve import SolveStats

__all__ = ["BeamBlock", "sc_beams", "scs_beams", "check_sensing_feasible", "meets_gamma"]


@dataclass
class BeamBlock:
    """Outcome of one beamforming block on n slots (arrays with a leading slot axis, watts)."""

    W_a: np.ndarray  # SDR solution (or the kept incoming beam's w w^H), (n, M, M)
    W_j: np.ndarray
    R_r: np.ndarray  # transmitted sensing covariance (zeros in SC slots)
    w_a: np.ndarray  # transmitted beams (n, M)
    w_j: np.ndarray
    residual_a: np.ndarray  # lambda_2 / lambda_1 of W_a per slot
    residual_j: np.ndarray
    accepted: np.ndarray  # (n,) bool: the SDR beams replaced the incoming ones
    rates_bps_hz: np.ndarray  # true secrecy rates of the transmitted beams
    sca_iterations: int
    merit_bps_hz: list
    moved_to_R_r_w: np.ndarray | None = None  # SCS: power of W_a - w_a w_a^H moved into R_r per slot


def _residual_power(W):
    """tr W - lambda_1(W): what the rank-one penalty (29)-(30) measures."""
    lam = np.linalg.eigvalsh(0.5 * (W + np.conj(np.swapaxes(W, -1, -2))))
    return np.sum(lam, axis=-1) - lam[..., -1]


def _run(sc, cls, alice_m, jack_m, ch, start: SdrIterate, stats: SolveStats, slot_numbers, penalty_scale=1.0):
    pa, pj = sc.p_a_max_w, sc.p_j_max_w
    penalty = sc.rank_penalty * penalty_scale

    def merit(it: SdrIterate):
        R = None if it.R is None else pa * it.R
        rate = raw_secrecy_rate(sc, alice_m, jack_m, pa * it.W_a, pj * it.W_j, R)
        return rate - penalty * (_residual_power(it.W_a) + _residual_power(it.W_j))

    return sca_beamforming(cls, ch, start, merit, rank_penalty=penalty, sca_tol=sc.sca_tol,
                           sca_max_iter=sc.sca_max_iter, stats=stats, slot_numbers=slot_numbers)


# P13 is re-solved with a stiffer rank-one penalty when the extracted beams cannot be repaired
_P13_PENALTY_SCALES = (1.0, 10.0, 100.0)


def sc_beams(sc, alice_m, jack_m, w_a0, w_j0, stats: SolveStats, slot_numbers=None) -> BeamBlock:
    """P6 on the slots at positions ``alice_m``/``jack_m`` (n, 2), starting from beams w_a0/w_j0.

    ``slot_numbers``: the slots' 1-based numbers n (for error messages).
    """
    n = len(alice_m)
    slot_numbers = np.arange(1, n + 1) if slot_numbers is None else np.asarray(slot_numbers)
    pa, pj = sc.p_a_max_w, sc.p_j_max_w
    ch = normalised_slots(sc, alice_m, jack_m)
    start = SdrIterate(covariance(w_a0) / pa, covariance(w_j0) / pj)
    it, info = _run(sc, ScBeamforming, alice_m, jack_m, ch, start, stats, slot_numbers)
    W_a, W_j = pa * it.W_a, pj * it.W_j
    w_a, res_a = extract_beam(W_a)
    w_j, res_j = extract_beam(W_j)
    new = secrecy_rates(sc, alice_m, jack_m, covariance(w_a), covariance(w_j))
    old = secrecy_rates(sc, alice_m, jack_m, covariance(w_a0), covariance(w_j0))
    keep = new >= old
    k3, k2 = keep[:, None, None], keep[:, None]
    return BeamBlock(np.where(k3, W_a, covariance(w_a0)), np.where(k3, W_j, covariance(w_j0)),
                     np.zeros_like(W_a), np.where(k2, w_a, w_a0), np.where(k2, w_j, w_j0),
                     np.where(keep, res_a, 0.0), np.where(keep, res_j, 0.0), keep, np.maximum(new, old),
                     info["iterations"], info["merit_bps_hz"])


def check_sensing_feasible(sc, alice_m, jack_m, targets, slot_numbers, scheme: str = "") -> None:
    """Raise InfeasibleSensingError if Gamma is out of reach in a slot for a target.

    With W_a, R_r and W_j all free, the most any beams give target k is
    P_a M / d_ak^2 + P_j M / d_jk^2 (full power of both UAVs on it).  For the "all"
    constraint the targets compete for the same power; the joint check is the P13 solve
    itself, whose infeasibility :func:`scs_beams` reports through :func:`_joint_best`.
    """
    ch = normalised_slots(sc, alice_m, jack_m, targets)
    best = (np.sum(np.abs(ch.s_a) ** 2, axis=-1) + np.sum(np.abs(ch.s_j) ** 2, axis=-1))  # zeta_max / Gamma
    bad = np.argwhere(best < 1.0)
    if bad.size:
        i, k = bad[np.argmin(best[tuple(bad.T)])]
        tgt = int(targets[i]) if sc.sensing_constraint == "assigned" else int(k)
        raise InfeasibleSensingError(int(slot_numbers[i]), tgt, float(best[i, k] * sc.gamma_w), sc.gamma_w, scheme)


def scs_beams(sc, alice_m, jack_m, targets, w_a0, w_j0, R_r0, stats: SolveStats, slot_numbers,
              baseline_feasible=None, scheme: str = "") -> BeamBlock:
    """P13 on the sensing slots (positions (n, 2), ``targets`` (n,)) from the start
    (w_a0, w_j0, R_r0).  ``baseline_feasible`` (n,) bool marks slots whose start meets
    Gamma; there the start is kept if it beats the transmitted P13 beams.
    """
    n = len(alice_m)
    slot_numbers = np.asarray(slot_numbers)
    check_sensing_feasible(sc, alice_m, jack_m, targets, slot_numbers, scheme)
    pa, pj = sc.p_a_max_w, sc.p_j_max_w
    ch = normalised_slots(sc, alice_m, jack_m, targets)
    start = SdrIterate(covariance(w_a0) / pa, covariance(w_j0) / pj, np.asarray(R_r0) / pa)
    base_ok = np.zeros(n, bool) if baseline_feasible is None else np.asarray(baseline_feasible, bool)
    for scale in _P13_PENALTY_SCALES:
        try:
            it, info = _run(sc, ScsBeamforming, alice_m, jack_m, ch, start, stats, slot_numbers, scale)
        except SolverError:
            _joint_best(sc, ch, targets, slot_numbers, scheme)  # raises InfeasibleSensingError if that is the cause
            raise
        W_a, W_j, R = pa * it.W_a, pj * it.W_j, pa * it.R
        w_a, res_a = extract_beam(W_a)
        w_j, res_j = extract_beam(W_j)
        R_r = R + (W_a - covariance(w_a))  # PSD remainder of W_a joins the sensing signal
        ok_new = meets_gamma(sc, alice_m, jack_m, targets, covariance(w_a), R_r, covariance(w_j))
        if np.all(ok_new | base_ok):
            break
        # the beam extraction dropped the lambda_2 part of W_j that the sensing gain relied on
        w_a, w_j, R_r = _repair_sensing(sc, alice_m, jack_m, targets, ~ok_new, w_a, w_j, R_r, scheme)
        ok_new = meets_gamma(sc, alice_m, jack_m, targets, covariance(w_a), R_r, covariance(w_j))
        if np.all(ok_new | base_ok):
            break
    info["penalty_scale"] = scale
    new = secrecy_rates(sc, alice_m, jack_m, covariance(w_a), covariance(w_j), R_r)
    old = secrecy_rates(sc, alice_m, jack_m, covariance(w_a0), covariance(w_j0), R_r0)
    keep = ok_new & (~base_ok | (new >= old))
    lost = ~ok_new & ~base_ok
    if np.any(lost):
        i = int(np.flatnonzero(lost)[0])
        raise SolverError(f"P13 beamforming: the rank-one beams miss Gamma in slot {int(slot_numbers[i])} "
                          f"(rank residual of W_j {res_j[i]:.2e} with the rank penalty raised {scale:g}x); "
                          "raise solver.rank_penalty")
    k3, k2 = keep[:, None, None], keep[:, None]
    return BeamBlock(np.where(k3, W_a, covariance(w_a0)), np.where(k3, W_j, covariance(w_j0)),
                     np.where(k3, R_r, R_r0), np.where(k2, w_a, w_a0), np.where(k2, w_j, w_j0),
                     np.where(keep, res_a, 0.0), np.where(keep, res_j, 0.0), keep,
                     np.where(keep, new, old), info["iterations"], info["merit_bps_hz"],
                     np.where(keep, np.real(np.trace(W_a - covariance(w_a), axis1=1, axis2=2)), 0.0))


def _repair_sensing(sc, alice_m, jack_m, targets, miss, w_a, w_j, R_r, scheme):
    """Rank-one beams that miss Gamma in the slots ``miss``: the better (by the model's secrecy
    rate) of two repairs that keep everything else: (a) the least power from Alice's
    information beam into a sensing beam (reading 10); (b) Jack's beam turned towards the
    slot's weakest target just far enough (a 1-D search between its direction and the
    target's steering vector, evaluated with the model).  Slots neither repairs stay missed.
    """
    w_a, w_j, R_r = w_a.copy(), w_j.copy(), R_r.copy()
    for i in np.flatnonzero(miss):
        ua, uj = alice_m[i:i + 1], jack_m[i:i + 1]
        t = np.array([targets[i]])
        cands = []
        try:  # (a)
            wa_i, R_i = add_least_sensing_power(sc, ua, w_a[i:i + 1], t, uj, covariance(w_j[i:i + 1]), scheme,
                                                R_r=R_r[i:i + 1])
            cands.append((wa_i[0], w_j[i], R_i[0]))
        except InfeasibleSensingError:
            pass
        wj_i = _turn_jack(sc, ua, uj, t, w_a[i:i + 1], R_r[i:i + 1], w_j[i])  # (b)
        if wj_i is not None:
            cands.append((w_a[i], wj_i, R_r[i]))
        ok = [c for c in cands if meets_gamma(sc, ua, uj, t, covariance(c[0][None]), c[2][None],
                                               covariance(c[1][None]))[0]]
        if ok:
            rates = [secrecy_rates(sc, ua, uj, covariance(c[0][None]), covariance(c[1][None]), c[2][None])[0]
                     for c in ok]
            w_a[i], w_j[i], R_r[i] = ok[int(np.argmax(rates))]
    return w_a, w_j, R_r


def _turn_jack(sc, ua, uj, t, w_a, R_r, w_j, steps: int = 101):
    """Jack's beam (1 slot) blended towards the target's steering vector; the feasible blend with
    the best secrecy rate, or None."""
    M, s = sc.antennas, sc.spacing_wavelengths
    zeta = sensing_gain(ua, sc.h_a_m, sc.targets_m, covariance(w_a), R_r, M, s, uj, sc.h_j_m,
                        covariance(w_j[None]), *sc.array_axes())[0]
    ks = np.arange(sc.n_targets) if sc.sensing_constraint == "all" else t
    k = int(ks[np.argmin(zeta[ks])])
    a = steering_vector(uj[0], sc.h_j_m, sc.targets_m[k], M, s, axis=sc.jack_axis)
    a /= np.linalg.norm(a)
    wn = np.linalg.norm(w_j)
    w_hat = w_j / wn if wn > 0 else a
    w_hat = w_hat * np.exp(-1j * np.angle(np.vdot(a, w_hat)))  # in phase with a: the blend cannot cancel
    th = np.linspace(0.0, 1.0, steps)[:, None]
    c = (1 - th) * w_hat + th * a
    c *= np.sqrt(sc.p_j_max_w) / np.linalg.norm(c, axis=1, keepdims=True)
    rep = lambda x: np.repeat(x, steps, axis=0)  # noqa: E731
    ok = meets_gamma(sc, rep(ua), rep(uj), rep(t), rep(covariance(w_a)), rep(R_r), covariance(c))
    if not np.any(ok):
        return None
    rates = secrecy_rates(sc, rep(ua), rep(uj), rep(covariance(w_a)), covariance(c), rep(R_r))
    return c[int(np.argmax(np.where(ok, rates, -np.inf)))]


def meets_gamma(sc, alice_m, jack_m, targets, W_a, R_r, W_j, factor: float = 1 - 1e-9) -> np.ndarray:
    """(n,) bool: the constrained gains (18) of each slot reach ``factor`` Gamma."""
    zeta = sensing_gain(alice_m, sc.h_a_m, sc.targets_m, W_a, R_r, sc.antennas, sc.spacing_wavelengths,
                        jack_m, sc.h_j_m, W_j, *sc.array_axes())
    if sc.sensing_constraint == "all":
        z = zeta.min(axis=1)
    else:
        z = zeta[np.arange(len(targets)), np.asarray(targets)]
    return z >= sc.gamma_w * factor


def _joint_best(sc, ch, targets, slot_numbers, scheme) -> None:
    """Error path of the "all" constraint: per slot, the largest t with zeta_k >= t Gamma for
    every target k (a small SDP); raise InfeasibleSensingError for the first slot with t < 1."""
    if sc.sensing_constraint != "all":
        return
    import cvxpy as cp

    m = ch.g_ab.shape[1]
    for i in range(ch.n):
        Wa = cp.Variable((m, m), hermitian=True)
        Wj = cp.Variable((m, m), hermitian=True)
        t = cp.Variable()
        gains = [cp.real(cp.trace(covariance(ch.s_a[i, k]) @ Wa)) + cp.real(cp.trace(covariance(ch.s_j[i, k]) @ Wj))
                 for k in range(ch.s_a.shape[1])]
        prob = cp.Problem(cp.Maximize(t), [Wa >> 0, Wj >> 0, cp.real(cp.trace(Wa)) <= 1,
                                           cp.real(cp.trace(Wj)) <= 1] + [g >= t for g in gains])
        prob.solve(solver=cp.CLARABEL)
        if prob.status == cp.OPTIMAL and t.value < 1.0 + SENSING_MARGIN:
            vals = np.array([g.value for g in gains])
            k = int(np.argmin(vals))
            raise InfeasibleSensingError(int(slot_numbers[i]), k, float(t.value * sc.gamma_w), sc.gamma_w, scheme)
