"""Closed-form beams against several or uncertain Eves (beyond the paper; ``Scenario.robust_eve``).

The robust counterpart of :mod:`planner.optim.fast_beams`, used by the `fast` scheme and its
trajectory search when ``ground.eves_m`` or ``ground.eve_uncertainty_m`` is set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import channel
from .beamforming import _principal
from .fast_beams import _alignment, _zf_angle, family_basis

__all__ = ["RobustChannels", "robust_channels", "robust_alice_side", "robust_jack_side", "robust_alice_beam",
           "robust_optimum", "robust_beams", "ROBUST_GRID", "ROBUST_ZOOM", "ROBUST_FW"]


# --- robust beams: every sample Eve (Scenario.robust_eve) -------------------------------------------
# With several Eves or an uncertainty disk the secrecy rate of a slot is against the strongest of
# the planners' sample Eves (:attr:`Scenario.eve_samples_m`).  Jack's AN: full-power beams on
# families from "towards the Eve set" (the principal eigenvector of sum_s h_je,s h_je,s^H, and, with
# several Eves, of each Eve's own samples) to "null at Bob".  Alice: for each Jack beam, the
# maximiser of (1 + w^H A w) / (1 + max_s w^H B_s w) by Frank-Wolfe on the dual weights lambda of
# the samples (min over lambda of the generalised eigenvalue of (I + A, I + sum lambda_s B_s) is
# convex; each step moves lambda towards the sample that leaks most), keeping the best primal beam.
# Every rate here is evaluated with the max over the samples, so it is attained by a real design.
ROBUST_GRID = 9  # Jack's family parameter u: grid points, then ...
ROBUST_ZOOM = 5  # ... points around the best one
ROBUST_FW = 8  # Frank-Wolfe steps of Alice's robust beam


@dataclass(frozen=True)
class RobustChannels:
    """Channels of n slots against S sample Eves, in noise-normalised amplitude units:
    ``a`` (n, M) Alice->Bob sqrt(P_a)/sigma_b, ``b`` (n, S, M) Alice->samples sqrt(P_a)/sigma_e,
    ``jb`` (n, M) Jack->Bob sqrt(phi_jb P_j)/sigma_b, ``je`` (n, S, M) Jack->samples
    sqrt(phi_je P_j)/sigma_e (None without Jack), ``groups``: sample index arrays of each Eve."""

    a: np.ndarray
    b: np.ndarray
    jb: np.ndarray | None
    je: np.ndarray | None
    groups: tuple


def _sample_groups(sc):
    pts, centres = sc.eve_samples_m, sc.all_eves_m
    per = len(pts) // len(centres) if np.all(sc.eve_radii_m > 0) or np.all(sc.eve_radii_m <= 0) else None
    if per is None:  # mixed radii: by nearest centre
        k = np.argmin(np.linalg.norm(pts[:, None, :] - centres[None], axis=-1), axis=1)
        return tuple(np.flatnonzero(k == e) for e in range(len(centres)))
    return tuple(np.arange(e * per, (e + 1) * per) for e in range(len(centres)))


def robust_alice_side(sc, alice_m) -> dict:
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    u = np.asarray(alice_m, float)
    a = channel(u, sc.h_a_m, sc.bob_m, M, s, beta, axis=sc.alice_axis) * np.sqrt(sc.p_a_max_w / sc.noise_bob_w)
    b = (channel(u[:, None, :], sc.h_a_m, sc.eve_samples_m, M, s, beta, axis=sc.alice_axis)
         * np.sqrt(sc.p_a_max_w / sc.noise_eve_w))
    return {"a": a, "b": b}


def robust_jack_side(sc, jack_m) -> dict:
    if jack_m is None:
        return {"jb": None, "je": None}
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    u = np.asarray(jack_m, float)
    jb = (channel(u, sc.h_j_m, sc.bob_m, M, s, beta, axis=sc.jack_axis)
          * np.sqrt(sc.phi_jb * sc.p_j_max_w / sc.noise_bob_w))
    je = (channel(u[:, None, :], sc.h_j_m, sc.eve_samples_m, M, s, beta, axis=sc.jack_axis)
          * np.sqrt(sc.phi_je * sc.p_j_max_w / sc.noise_eve_w))
    return {"jb": jb, "je": je}


def robust_channels(sc, alice_m, jack_m=None) -> RobustChannels:
    return RobustChannels(**robust_alice_side(sc, alice_m), **robust_jack_side(sc, jack_m), groups=_sample_groups(sc))


def robust_jack_families(rc: RobustChannels):
    """Jack's AN families: list of (e1, e2, t_zf) per family, beams cos t e1 - sin t e2 (n, M),
    t in [0, t_zf] from towards the Eve set (t = 0) to the null at Bob (t = t_zf)."""
    if rc.je is None:
        return []
    out = []
    sets = [np.arange(rc.je.shape[1])] + (list(rc.groups) if len(rc.groups) > 1 else [])
    for idx in sets:
        h = rc.je[:, idx]
        v = _principal(np.einsum("nsi,nsj->nij", h, np.conj(h)))  # sum_s h h^H
        c2, _, _ = _alignment(rc.jb, v)
        tz = _zf_angle(c2)
        phase, e1, e2 = family_basis(v, rc.jb)
        out.append((phase[:, None] * e1, e2, tz))
    return out


def _jack_an(rc: RobustChannels, fam, u):
    """Jack's AN (per unit noise) at Bob (n, G) and at the samples (n, G, S) for the family's u (n, G)."""
    e1, e2, tz = fam
    t = u * tz[:, None]
    c, s = np.cos(t), np.sin(t)
    pb1, pb2 = np.einsum("nm,nm->n", np.conj(rc.jb), e1), np.einsum("nm,nm->n", np.conj(rc.jb), e2)
    pe1, pe2 = np.einsum("nsm,nm->ns", np.conj(rc.je), e1), np.einsum("nsm,nm->ns", np.conj(rc.je), e2)
    qb = np.abs(c * pb1[:, None] - s * pb2[:, None]) ** 2
    qe = np.abs(c[..., None] * pe1[:, None, :] - s[..., None] * pe2[:, None, :]) ** 2
    return qb, qe


def robust_alice_beam(a, b, x_b, x_e, steps: int = ROBUST_FW):
    """Alice's robust unit beams (..., M) and their rate: a (..., M), b (..., S, M) noise-normalised
    channels at full power, x_b (...), x_e (..., S) the noise factors (1 + AN).  Frank-Wolfe on the
    weights of the samples; the rate of each iterate is with the max over the samples."""
    A = a / np.sqrt(x_b)[..., None]
    B = b / np.sqrt(x_e)[..., None]
    S = B.shape[-2]
    M = A.shape[-1]
    eye = np.eye(M)
    AA = eye + A[..., :, None] * np.conj(A[..., None, :])
    Bt, Bc = np.swapaxes(B, -1, -2), np.conj(B)
    lam = np.full(B.shape[:-1], 1.0 / S)
    best_r = np.full(A.shape[:-1], -np.inf)
    best_w = np.zeros(A.shape, complex)
    for k in range(steps + 1):
        BB = eye + (Bt * lam[..., None, :]) @ Bc  # I + sum_s lam_s b_s b_s^H
        L = np.linalg.cholesky(BB)
        Li = np.linalg.inv(L)
        C = Li @ AA @ np.conj(np.swapaxes(Li, -1, -2))
        _, y = np.linalg.eigh(0.5 * (C + np.conj(np.swapaxes(C, -1, -2))))
        w = np.einsum("...ji,...j->...i", np.conj(Li), y[..., :, -1])
        w = w / np.linalg.norm(w, axis=-1, keepdims=True)
        leak = np.abs((Bc @ w[..., None])[..., 0]) ** 2
        r = np.log2(1.0 + np.abs(np.sum(np.conj(A) * w, axis=-1)) ** 2) - np.log2(1.0 + leak.max(axis=-1))
        up = r > best_r
        best_r = np.where(up, r, best_r)
        best_w = np.where(up[..., None], w, best_w)
        if k == steps:
            break
        g = 2.0 / (k + 3.0)
        lam = (1.0 - g) * lam
        np.put_along_axis(lam, np.argmax(leak, axis=-1)[..., None],
                          np.take_along_axis(lam, np.argmax(leak, axis=-1)[..., None], axis=-1) + g, axis=-1)
    return best_w, np.maximum(best_r, 0.0)


def robust_optimum(rc: RobustChannels, grid: int = ROBUST_GRID, zoom: int = ROBUST_ZOOM, steps: int = ROBUST_FW):
    """Best robust SC design per slot: (family index, u, Alice's unit beam, rate) over Jack's
    families (grid in u, then a zoom around the best), Alice's beam by :func:`robust_alice_beam`."""
    n = rc.a.shape[0]
    fams = robust_jack_families(rc)
    if not fams:
        w, r = robust_alice_beam(rc.a, rc.b, np.ones(n), np.ones(rc.b.shape[:2]), steps)
        return np.full(n, -1), np.zeros(n), w, r
    rows = np.arange(n)
    best = (np.zeros(n, int), np.zeros(n), np.zeros(rc.a.shape, complex), np.full(n, -np.inf))

    def try_u(f, u):
        nonlocal best
        if f is None:  # each slot in its own best family
            qs = [_jack_an(rc, fam, u) for fam in fams]
            qb, qe = qs[0]
            for k in range(1, len(fams)):
                qb = np.where((best[0] == k)[:, None], qs[k][0], qb)
                qe = np.where((best[0] == k)[:, None, None], qs[k][1], qe)
            f = best[0]
        else:
            qb, qe = _jack_an(rc, fams[f], u)
        G = u.shape[1]
        w, r = robust_alice_beam(np.repeat(rc.a[:, None], G, 1), np.repeat(rc.b[:, None], G, 1), 1.0 + qb, 1.0 + qe, steps)
        j = np.argmax(r, axis=1)
        rj = r[rows, j]
        up = rj > best[3]
        best = (np.where(up, f, best[0]), np.where(up, u[rows, j], best[1]), np.where(up[:, None], w[rows, j], best[2]),
                np.where(up, rj, best[3]))

    g = np.tile(np.linspace(0.0, 1.0, grid), (n, 1))
    for f in range(len(fams)):
        try_u(f, g)
    if zoom:  # around the best u so far, in each slot's best family (replaced only when it improves)
        h = 1.0 / (grid - 1)
        z = np.clip(best[1][:, None] + np.linspace(-h, h, zoom + 2)[1:-1], 0.0, 1.0)
        try_u(None if len(fams) > 1 else 0, z)
    return best


def robust_beams(sc, rc: RobustChannels, fam, u, w_unit):
    """Transmitted beams (w_a, w_j) in watts of the design (fam, u, Alice's unit beam)."""
    n = rc.a.shape[0]
    w_a = np.sqrt(sc.p_a_max_w) * w_unit
    if rc.je is None:
        return w_a, np.zeros_like(w_a)
    fams = robust_jack_families(rc)
    w_j = np.zeros_like(w_a)
    for f, (e1, e2, tz) in enumerate(fams):
        t = u * tz
        bf = np.cos(t)[:, None] * e1 - np.sin(t)[:, None] * e2
        w_j = np.where((fam == f)[:, None], bf, w_j)
    return w_a, np.sqrt(sc.p_j_max_w) * w_j / np.linalg.norm(w_j, axis=-1, keepdims=True)
