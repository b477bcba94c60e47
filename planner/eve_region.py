"""Where Eve may be (beyond the paper): several eavesdroppers, each anywhere in a disk.

The paper's secrecy rate (16)-(17) is against one Eve at a known point.  With
``ground.eves_m`` and ``ground.eve_uncertainty_m`` the secrecy rate of a slot is its
worst case: Bob's rate minus the largest leakage ``log2(1 + gamma_e(p))`` over every
point p of every Eve's disk.  Two evaluations, both from :mod:`planner.model`'s channel:

* :func:`eve_sample_points` -- the planners' set: each Eve's centre and two rings
  (6 points at r/2, 12 on the boundary).  :func:`planner.model.evaluate_slots` and the
  optimisers' rate helpers take the strongest of these (``sinr_eve``), so every scheme's
  accept/reject tests and its ASR are against the sampled worst case.
* :func:`worst_leakage` -- the verified worst case over the whole disks, per slot: branch
  and bound over square boxes of each disk.  On a box, Alice's signal at Eve is bounded
  above and the interference (Jack's AN, the sensing signal) below: the box gives an
  interval of distances d, hence of cos(theta) = H / d (9) (with oriented arrays, ``radio.array_model:
  ula3d``, the interval of :func:`planner.model.cos_theta_box`), and the quadratic form
  q(c) = a(c)^H W a(c) is a trigonometric polynomial of degree M - 1 in
  omega c (omega = 2 pi d/lambda) bounded by Taylor's theorem at the box's middle with
  Bernstein's inequality |q''| <= (omega (M - 1))^2 M lambda_max(W).  Boxes whose bound
  is below the best point found are settled; the others are split in four for a fixed
  number of rounds (32 boxes, 16 rounds).  Returned: the largest leakage found at a point (``value``, and
  where), and a rigorous upper bound on the leakage anywhere in the disks (``bound``):
  the true worst case lies between them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import box_distances_m, channel, cos_theta_box, sinr
from .optim.fast_beams import _QUARTERS, keep_and_split

__all__ = ["eve_sample_points", "WorstLeakage", "worst_leakage", "leakage_bps_hz", "draw_true_eves", "true_eve_rates"]

_RINGS = ((0.5, 6), (1.0, 12))  # (fraction of r, points) of the planners' sample rings


def eve_sample_points(centres_m, radii_m) -> np.ndarray:
    """(S, 2) the planners' Eve positions: each centre, then (for r > 0) 6 points at r/2 and 12 on
    the boundary circle (the boundary ring rotated by half a step against the inner one)."""
    out = []
    for c, r in zip(np.asarray(centres_m, float), np.asarray(radii_m, float)):
        out.append(c[None, :])
        if r > 0:
            for frac, k in _RINGS:
                a = 2 * np.pi * (np.arange(k) + (0.5 if frac == 1.0 else 0.0)) / k
                out.append(c + frac * r * np.column_stack([np.cos(a), np.sin(a)]))
    return np.vstack(out)


def leakage_bps_hz(sc, alice_m, W_a, R_r, jack_m, W_j, eve_m) -> np.ndarray:
    """log2(1 + gamma_e) of slots (n,) at Eve positions ``eve_m`` (n, ..., 2) or (2,): (14)-(15)."""
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    e = np.asarray(eve_m, float)
    extra = e.ndim - 2 if e.ndim > 1 else 0
    ua = np.asarray(alice_m, float).reshape((len(alice_m),) + (1,) * extra + (2,))
    h_ae = channel(ua, sc.h_a_m, e, M, s, beta, axis=sc.alice_axis)
    sl = (slice(None),) + (None,) * extra
    h_je = W_js = None
    if jack_m is not None and W_j is not None:
        uj = np.asarray(jack_m, float).reshape(ua.shape)
        h_je, W_js = channel(uj, sc.h_j_m, e, M, s, beta, axis=sc.jack_axis), W_j[sl]
    g_e = sinr(h_ae, W_a[sl], sc.noise_eve_w, h_je, W_js, sc.phi_je, None if R_r is None else R_r[sl], sc.phi_re)
    return np.log2(1.0 + g_e)


@dataclass(frozen=True)
class WorstLeakage:
    """Per slot (n,): the largest Eve leakage found at a point of the disks, where, and a bound."""

    value_bps_hz: np.ndarray  # log2(1 + gamma_e) at ``where_m`` (attained)
    bound_bps_hz: np.ndarray  # no point of any disk leaks more (rigorous)
    where_m: np.ndarray  # (n, 2) the worst Eve position found
    eve_index: np.ndarray  # (n,) which Eve (0: ground.eve_m)

    @property
    def error_bps_hz(self) -> np.ndarray:
        """bound - value: how far the true worst case can be from the one found."""
        return self.bound_bps_hz - self.value_bps_hz


def _q_and_slope(W, c, omega, M):
    """q(c) = Re a^H W a and dq/dc for a_i = exp(j omega i c); W (n, M, M), c (n, B)."""
    i = np.arange(M)
    a = np.exp(1j * omega * c[..., None] * i)  # (n, B, M)
    Wa = np.einsum("nij,nbj->nbi", W, a)
    q = np.real(np.einsum("nbi,nbi->nb", np.conj(a), Wa))
    dq = 2.0 * np.real(np.einsum("nbi,nbi->nb", np.conj(1j * omega * i * a), Wa))
    return q, dq


def _q_range(W, c_lo, c_hi, omega, M):
    """Bounds (lo, hi) of q over [c_lo, c_hi]: Taylor at the middle, |q''| <= (omega (M-1))^2 M lambda_max(W)."""
    cm, half = 0.5 * (c_lo + c_hi), 0.5 * (c_hi - c_lo)
    q, dq = _q_and_slope(W, cm, omega, M)
    lam = np.linalg.eigvalsh(0.5 * (W + np.conj(np.swapaxes(W, -1, -2))))[..., -1].clip(min=0.0)
    b2 = (omega * (M - 1)) ** 2 * M * lam[:, None]
    spread = np.abs(dq) * half + 0.5 * b2 * half**2
    top = M * lam[:, None]  # q <= lambda_max ||a||^2
    return np.clip(q - spread, 0.0, None), np.minimum(q + spread, top)


def _cos_range(lo, hi, u, h, d_lo, d_hi, axis):
    """(lo, hi) of cos(theta) over Eve boxes: H / d over the distance interval (the paper's (9)), or, for
    an oriented array (``radio.array_model: ula3d``), the rigorous :func:`planner.model.cos_theta_box`."""
    if axis is None:
        return h / d_hi, h / d_lo
    return cos_theta_box(lo - u, hi - u, h, axis)


def _box_bound(sc, ua, uj, W_a, R_r, W_j, lo, hi):
    """Upper bound of the leakage over boxes (n, B, 2)."""
    M, beta, omega = sc.antennas, sc.beta, 2 * np.pi * sc.spacing_wavelengths
    da_lo, da_hi = box_distances_m(lo, hi, ua, sc.h_a_m)
    ca_lo, ca_hi = _cos_range(lo, hi, ua, sc.h_a_m, da_lo, da_hi, sc.alice_axis)
    _, qa_hi = _q_range(W_a, ca_lo, ca_hi, omega, M)
    sig_hi = beta * qa_hi / da_lo**2
    inter_lo = sc.noise_eve_w + 0.0 * sig_hi
    if R_r is not None:
        qr_lo, _ = _q_range(R_r, ca_lo, ca_hi, omega, M)
        inter_lo = inter_lo + sc.phi_re * beta * qr_lo / da_hi**2
    if uj is not None and W_j is not None:
        dj_lo, dj_hi = box_distances_m(lo, hi, uj, sc.h_j_m)
        cj_lo, cj_hi = _cos_range(lo, hi, uj, sc.h_j_m, dj_lo, dj_hi, sc.jack_axis)
        qj_lo, _ = _q_range(W_j, cj_lo, cj_hi, omega, M)
        inter_lo = inter_lo + sc.phi_je * beta * qj_lo / dj_hi**2
    return np.log2(1.0 + sig_hi / inter_lo)


def _point_in_disk(lo, hi, centre, r):
    """The point of each box nearest the disk's centre, moved onto the disk if the box pokes out."""
    p = np.clip(centre, lo, hi)
    off = p - centre
    d = np.linalg.norm(off, axis=-1, keepdims=True)
    return np.where(d > r, centre + off * (r / np.maximum(d, 1e-300)), p)


# refinement passes (grid, keep) for the slots whose error is still above REFINE_TOL_BPS_HZ: the boxes are
# kept by rank, so a slot whose leakage has many near-maximal regions (M = 8, oriented arrays) needs more
REFINE = ((8, 256), (16, 1024))
REFINE_TOL_BPS_HZ = 0.01


def worst_leakage(sc, alice_m, W_a, R_r=None, jack_m=None, W_j=None, grid: int = 8, keep: int = 32,
                  rounds: int = 16) -> WorstLeakage:
    """The worst Eve leakage per slot over every Eve's disk (module docstring).

    ``alice_m``/``jack_m``: slot positions (n, 2); covariances in watts.  ``grid`` x ``grid`` boxes
    cover each disk's bounding square; ``keep`` boxes per slot and Eve are split in each of
    ``rounds`` rounds (the box side halves each round: 2r / (grid 2^rounds) at the end).  Slots
    whose bound is still more than :data:`REFINE_TOL_BPS_HZ` above the value found are searched
    again with the larger settings of :data:`REFINE` (each pass's bound is valid: the least is kept)."""
    alice_m = np.asarray(alice_m, float)
    n = len(alice_m)
    jack = None if jack_m is None or W_j is None else np.asarray(jack_m, float)
    W_j = None if jack is None else W_j
    best_v = np.full(n, -np.inf)
    best_b = np.full(n, -np.inf)
    where = np.zeros((n, 2))
    who = np.zeros(n, dtype=int)
    for k, (c, r) in enumerate(zip(sc.all_eves_m, sc.eve_radii_m)):
        if r <= 0:  # a point: its leakage exactly
            v = leakage_bps_hz(sc, alice_m, W_a, R_r, jack, W_j, c)
            up = v > best_v
            best_v, best_b = np.maximum(best_v, v), np.maximum(best_b, v)
            where[up], who[up] = c, k
            continue
        found_v, found_p, bound = _disk_bnb(sc, alice_m, W_a, R_r, jack, W_j, c, r, grid, keep, rounds)
        for g2, k2 in REFINE:
            bad = np.flatnonzero(bound - found_v > REFINE_TOL_BPS_HZ)
            if bad.size == 0:
                break

            def sub(x):
                return None if x is None else x[bad]

            v2, p2, b2 = _disk_bnb(sc, alice_m[bad], W_a[bad], sub(R_r), sub(jack), sub(W_j), c, r, g2, k2, rounds)
            up = v2 > found_v[bad]
            found_v[bad[up]], found_p[bad[up]] = v2[up], p2[up]
            bound[bad] = np.maximum(np.minimum(bound[bad], b2), found_v[bad])
        # the planners' sample Eves of this disk are points of it too: what the search finds is never
        # below them (so a plan's rates against its samples are never below its verified worst case)
        S = eve_sample_points(c[None, :], [r])
        sv = leakage_bps_hz(sc, alice_m, W_a, R_r, jack, W_j, np.broadcast_to(S, (n,) + S.shape))
        js = np.argmax(sv, axis=1)
        v_s = sv[np.arange(n), js]
        up = v_s > found_v
        found_v, found_p[up] = np.where(up, v_s, found_v), S[js[up]]
        bound = np.maximum(bound, found_v)
        up = found_v > best_v
        best_v = np.where(up, found_v, best_v)
        where[up], who[up] = found_p[up], k
        best_b = np.maximum(best_b, bound)
    return WorstLeakage(best_v, best_b, where, who)


def _disk_bnb(sc, alice_m, W_a, R_r, jack, W_j, c, r, grid, keep, rounds):
    """Branch and bound of the leakage over one disk (centre c, radius r) for slots (n,): the largest
    value found at a point, that point, and a rigorous bound (every box but the ``keep`` with the
    highest bounds is settled at its bound each round; those are split in four)."""
    n = len(alice_m)
    ua = alice_m[:, None, :]
    uj = None if jack is None else jack[:, None, :]
    e = np.arange(grid) / grid
    cells = np.stack(np.meshgrid(e, e, indexing="ij"), -1).reshape(-1, 2)
    lo = np.broadcast_to(c - r + cells * 2 * r, (n, len(cells), 2)).copy()
    width = np.full(lo.shape, 2 * r / grid)
    settled = np.full(n, -np.inf)
    found_v, found_p = np.full(n, -np.inf), np.tile(c, (n, 1))
    for rnd in range(rounds + 1):
        hi = lo + width
        inside = np.linalg.norm(np.clip(c, lo, hi) - c, axis=-1) <= r  # boxes that meet the disk
        ub = np.where(inside, _box_bound(sc, ua, uj, W_a, R_r, W_j, lo, hi), -np.inf)
        pts = _point_in_disk(lo, hi, c, r)
        val = np.where(inside, leakage_bps_hz(sc, alice_m, W_a, R_r, jack, W_j, pts), -np.inf)
        j = np.argmax(val, axis=1)
        v = val[np.arange(n), j]
        up = v > found_v
        found_v = np.where(up, v, found_v)
        found_p[up] = pts[np.arange(n), j][up]
        if rnd == rounds:
            break
        # split the keep best boxes in four (a child of a box that misses the disk misses it too)
        lo, width, settled = keep_and_split(ub, lo, width, keep, _QUARTERS, 0.5, settled, floor=-np.inf)
    bound = np.maximum(np.maximum(settled, ub.max(axis=1)), found_v)  # never below a value that is attained
    return found_v, found_p, bound


def draw_true_eves(sc, seed: int) -> np.ndarray:
    """(E, 2) one "true" position per Eve, uniform in her disk (area-uniform: radius r sqrt(U)), seeded."""
    rng = np.random.default_rng(seed)
    c, r = sc.all_eves_m, sc.eve_radii_m
    rho = r * np.sqrt(rng.uniform(size=len(c)))
    a = rng.uniform(0.0, 2 * np.pi, size=len(c))
    return c + np.column_stack([rho * np.cos(a), rho * np.sin(a)])


def true_eve_rates(sc, plan, eves_m) -> np.ndarray:
    """(N,) secrecy rate per slot of ``plan``'s beams and positions against the strongest of ``eves_m`` (E, 2)."""
    from .beams import covariance
    from .model import sinr

    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    jack = plan.jack_slots_m
    W_a, W_j = covariance(plan.w_a), None if jack is None else covariance(plan.w_j)
    h_jb = None if jack is None else channel(jack, sc.h_j_m, sc.bob_m, M, s, beta, axis=sc.jack_axis)
    g_b = sinr(channel(plan.alice_slots_m, sc.h_a_m, sc.bob_m, M, s, beta, axis=sc.alice_axis), W_a, sc.noise_bob_w,
               h_jb, W_j,
               sc.phi_jb, plan.R_r, sc.phi_rb)
    leak = np.max([leakage_bps_hz(sc, plan.alice_slots_m, W_a, plan.R_r, jack, W_j, e) for e in np.asarray(eves_m)],
                  axis=0)
    return np.maximum(np.log2(1.0 + g_b) - leak, 0.0)
