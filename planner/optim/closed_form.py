"""Closed-form beams (beyond the paper): best responses of one UAV's beam to the other's.

* Alice, with W_j fixed and no sensing signal: the secrecy rate
  log2((1 + w^H A w) / (1 + w^H B w)) with A = h_b h_b^H / n_b, B = h_e h_e^H / n_e
  (n_q = sigma_q^2 + phi_jq h_jq^H W_j h_jq, the AN folded into the noise) is maximised
  at full power by the principal generalised eigenvector of (I + P A, I + P B), and
  its value log2(lambda_max) bounds every covariance with tr W_a <= P (so it also bounds
  the SDR of P6; the acceptance test of issue 3 checks SDR >= 99 % of it).
* Jack, with W_a fixed: the rate increases with the jamming power q_e = h_je^H W_j h_je
  at Eve and decreases with q_b at Bob, so the optimum lies on the lower-right boundary
  of the (q_b, q_e) region of tr W_j <= P_j: a principal eigenvector of
  H_je - mu H_jb at full power (mu >= 0), or a zero-forcing beam (q_b = 0) at partial
  power.  :func:`jack_best_response` searches that one-parameter family on a grid.

:func:`alternating_warm_start` alternates the two (each step accepted per slot only if
the model's rate improves) and is the starting point of the P6 SCA in fhf_bf
(``solver.beam_warm_start``, see :mod:`planner.optim.bcd`); the SCA then polishes the
joint solution.
Every rate here is the model's (:mod:`planner.optim.rates`).
"""

from __future__ import annotations

import numpy as np

from ..beams import covariance, mrt_beam
from ..model import channel, quad_form
from .rates import secrecy_rates

__all__ = ["alice_closed_form", "jack_best_response", "alternating_warm_start", "robust_jamming_beams", "mrt_beams"]


def _worst_eve_for_alice(sc, alice_m, jack_m, W_j) -> np.ndarray:
    """(n, 2) per slot the sampled Eve position with the largest |h_ae|^2 / (sigma_e^2 + phi_je h_je^H W_j h_je):
    the one Alice's closed form is computed against when the Eve is robust."""
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    pts = sc.eve_samples_m
    h_ae = channel(np.asarray(alice_m, float)[:, None, :], sc.h_a_m, pts, M, s, beta, axis=sc.alice_axis)
    if jack_m is None or W_j is None:  # no Jack: the sample Alice reaches best
        return pts[np.argmax(np.sum(np.abs(h_ae) ** 2, axis=-1), axis=1)]
    h_je = channel(np.asarray(jack_m, float)[:, None, :], sc.h_j_m, pts, M, s, beta, axis=sc.jack_axis)
    score = np.sum(np.abs(h_ae) ** 2, axis=-1) / (sc.noise_eve_w + sc.phi_je * quad_form(h_je, W_j[:, None]))
    return pts[np.argmax(score, axis=1)]


def robust_jamming_beams(sc, alice_m, jack_m, w_a, R_r=None) -> np.ndarray:
    """Jack's full-power AN beams (n, M) aimed at the whole sampled Eve set (robust Eve, beyond the
    paper): per slot the candidate with the best sampled worst-case secrecy rate (the model's) for
    Alice's beams ``w_a``, among the principal eigenvector of sum_s h_je,s h_je,s^H (the most total
    jamming over the samples) and MRT towards each sample point."""
    M, s, beta, P = sc.antennas, sc.spacing_wavelengths, sc.beta, sc.p_j_max_w
    n = len(jack_m)
    h = channel(np.asarray(jack_m, float)[:, None, :], sc.h_j_m, sc.eve_samples_m, M, s, beta,
                axis=sc.jack_axis)  # (n, S, M)
    _, vec = np.linalg.eigh(np.sum(covariance(h), axis=1))
    cand = np.concatenate([vec[:, None, :, -1], h / np.linalg.norm(h, axis=-1, keepdims=True)], axis=1)
    cand = np.sqrt(P) * cand  # (n, 1 + S, M)
    G = cand.shape[1]
    rep = lambda x: None if x is None else np.repeat(x, G, axis=0)  # noqa: E731
    r = secrecy_rates(sc, rep(alice_m), rep(jack_m), rep(covariance(w_a)), covariance(cand.reshape(n * G, M)),
                      rep(R_r)).reshape(n, G)
    return cand[np.arange(n), np.argmax(r, axis=1)]  # ties: the principal eigenvector (first)


def _rates(sc, alice_m, jack_m, w_a, w_j):
    return secrecy_rates(sc, alice_m, jack_m, covariance(w_a), covariance(w_j))


def alice_closed_form(sc, alice_m, jack_m, W_j):
    """Alice's optimal beam (n, M) for fixed Jack covariances W_j (n, M, M), and log2(lambda_max).

    Principal generalised eigenvector of (I + P h_b h_b^H / n_b, I + P h_e h_e^H / n_e),
    scaled to ||w||^2 = P_a^max; the rate bound is max(log2 lambda_max, 0).  With a robust Eve each
    slot's Eve is the sample point with the largest |h_ae|^2 over its interference-plus-noise
    (:func:`_worst_eve_for_alice`; a heuristic warm start whose steps the caller accepts only if the
    model's worst-case rate improves; the bound, against one sample, still bounds that rate above).
    """
    M, s, beta, P = sc.antennas, sc.spacing_wavelengths, sc.beta, sc.p_a_max_w
    h_b = channel(alice_m, sc.h_a_m, sc.bob_m, M, s, beta, axis=sc.alice_axis)
    eve = _worst_eve_for_alice(sc, alice_m, jack_m, W_j) if sc.robust_eve else sc.eve_m
    h_e = channel(alice_m, sc.h_a_m, eve, M, s, beta, axis=sc.alice_axis)
    n_b = sc.noise_bob_w + sc.phi_jb * quad_form(channel(jack_m, sc.h_j_m, sc.bob_m, M, s, beta, axis=sc.jack_axis),
                                                 W_j)
    n_e = sc.noise_eve_w + sc.phi_je * quad_form(channel(jack_m, sc.h_j_m, eve, M, s, beta, axis=sc.jack_axis), W_j)
    eye = np.eye(M)
    A = eye + P * covariance(h_b) / n_b[:, None, None]
    B = eye + P * covariance(h_e) / n_e[:, None, None]
    L = np.linalg.cholesky(B)  # B = L L^H
    Li = np.linalg.inv(L)
    C = Li @ A @ np.conj(np.swapaxes(Li, -1, -2))
    lam, y = np.linalg.eigh(0.5 * (C + np.conj(np.swapaxes(C, -1, -2))))
    v = np.einsum("nji,nj->ni", np.conj(Li), y[..., :, -1])  # L^{-H} y
    w = np.sqrt(P) * v / np.linalg.norm(v, axis=-1, keepdims=True)
    return w, np.maximum(np.log2(lam[..., -1]), 0.0)


def jack_best_response(sc, alice_m, jack_m, w_a, n_grid: int = 33, refine: int = 2):
    """Jack's best beam (n, M) on the family described in the module docstring, for fixed w_a.

    A log-spaced grid of mu (relative to |h_je|^2 / |h_jb|^2), refined ``refine`` times
    around each slot's best value, plus the zero-forcing beam at 8 power levels.
    """
    M, s, beta, P = sc.antennas, sc.spacing_wavelengths, sc.beta, sc.p_j_max_w
    n = len(alice_m)
    h_b = channel(jack_m, sc.h_j_m, sc.bob_m, M, s, beta, axis=sc.jack_axis)
    if sc.robust_eve:  # the whole sampled Eve set: He = mean of h_je,s h_je,s^H, h_e its principal direction
        He = np.mean(covariance(channel(np.asarray(jack_m, float)[:, None, :], sc.h_j_m, sc.eve_samples_m,
                                        M, s, beta, axis=sc.jack_axis)), axis=1)
        lam, vec = np.linalg.eigh(He)
        h_e = vec[..., :, -1] * np.sqrt(np.maximum(lam[..., -1], 0.0))[:, None]
    else:
        h_e = channel(jack_m, sc.h_j_m, sc.eve_m, M, s, beta, axis=sc.jack_axis)
        He = covariance(h_e)
    ratio = (np.linalg.norm(h_e, axis=1) / np.linalg.norm(h_b, axis=1)) ** 2
    Hb = covariance(h_b)

    def family(mu):  # mu (n, G) -> full-power beams (n, G, M)
        _, vec = np.linalg.eigh(He[:, None] - (mu * ratio[:, None])[..., None, None] * Hb[:, None])
        return np.sqrt(P) * vec[..., :, -1]

    def score(cand):  # (n, G, M) -> rates (n, G)
        G = cand.shape[1]
        rep = lambda x: np.repeat(x, G, axis=0)  # noqa: E731
        return _rates(sc, rep(alice_m), rep(jack_m), rep(w_a), cand.reshape(n * G, M)).reshape(n, G)

    log_mu = np.tile(np.linspace(-3.0, 3.0, n_grid), (n, 1))
    step = log_mu[0, 1] - log_mu[0, 0]
    cand = family(10.0 ** log_mu)
    r = score(cand)
    best_w, best_r = cand[np.arange(n), np.argmax(r, 1)], np.max(r, 1)
    for _ in range(refine):
        centre = log_mu[np.arange(n), np.argmax(r, 1)]
        log_mu = centre[:, None] + np.linspace(-step, step, 9)[None, :]
        step = 2 * step / 8
        cand = family(10.0 ** log_mu)
        r = score(cand)
        up = np.max(r, 1) > best_r
        best_w[up], best_r = cand[np.arange(n), np.argmax(r, 1)][up], np.maximum(best_r, np.max(r, 1))
    # mu = 0 (MRT at Eve) and zero forcing (q_b = 0) at partial powers
    hb_u = h_b / np.linalg.norm(h_b, axis=1, keepdims=True)
    zf = h_e - np.sum(np.conj(hb_u) * h_e, axis=1, keepdims=True) * hb_u
    zf = zf / np.maximum(np.linalg.norm(zf, axis=1, keepdims=True), 1e-300)
    t = np.linspace(0.0, 1.0, 9)[1:]
    extra = np.concatenate([family(np.zeros((n, 1))), np.sqrt(P * t)[None, :, None] * zf[:, None, :]], axis=1)
    r = score(extra)
    up = np.max(r, 1) > best_r
    best_w[up] = extra[np.arange(n), np.argmax(r, 1)][up]
    return best_w


def alternating_warm_start(sc, alice_m, jack_m, w_a, w_j, rounds: int = 4):
    """Alternate Jack's best response and Alice's closed form; keep per-slot improvements."""
    w_a, w_j = np.array(w_a, dtype=complex), np.array(w_j, dtype=complex)
    rate = _rates(sc, alice_m, jack_m, w_a, w_j)
    for _ in range(rounds):
        wa_new, _ = alice_closed_form(sc, alice_m, jack_m, covariance(w_j))
        r = _rates(sc, alice_m, jack_m, wa_new, w_j)
        up = r > rate
        w_a[up], rate = wa_new[up], np.where(up, r, rate)
        wj_new = jack_best_response(sc, alice_m, jack_m, w_a)
        r = _rates(sc, alice_m, jack_m, w_a, wj_new)
        up = r > rate
        w_j[up], rate = wj_new[up], np.where(up, r, rate)
    return w_a, w_j, rate


def mrt_beams(sc, alice_m, jack_m):
    """Full-power MRT beams (n, M): Alice towards Bob, Jack towards Eve (the FHF benchmark's); with a
    robust Eve Jack's towards the whole sampled Eve set."""
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    w_a = mrt_beam(channel(alice_m, sc.h_a_m, sc.bob_m, M, s, beta, axis=sc.alice_axis), sc.p_a_max_w)
    if sc.robust_eve:  # Jack's AN aimed at the whole sampled Eve set (:func:`robust_jamming_beams`)
        return w_a, robust_jamming_beams(sc, alice_m, jack_m, w_a)
    w_j = mrt_beam(channel(jack_m, sc.h_j_m, sc.eve_m, M, s, beta, axis=sc.jack_axis), sc.p_j_max_w)
    return w_a, w_j
