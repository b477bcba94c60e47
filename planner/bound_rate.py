"""Rigorous bounds of a slot's best secrecy rate over boxes of both UAVs' positions (beyond the paper).

For Alice anywhere in a box A and Jack anywhere in a box J, :func:`pair_bounds` bounds the best SC-slot
rate over every beam: Alice's information beam in closed form (the principal generalised eigenvector,
:func:`planner.optim.fast_beams.lambda_max`), Jack's AN on his full-power Pareto family.  The family is
parametrised by the AN power Jack puts on Eve (per unit noise), ``e`` in [0, J_e]: then

    x_e = 1 + e,     x_b = 1 + J_b sin^2(asin(sqrt(e / J_e)) - phi_j)_+ ,     phi_j = acos |g(Delta_j)|,

where g is the normalised Dirichlet kernel of the difference Delta_j of Jack's cos(theta) to Eve and to
Bob (sin^2 t_zf = g^2 = c2_j).  With ``e`` fixed, neither quantity changes much with Jack's position
(Jack's optimum sits close to his null at Bob, where his angle to it changes fast but his AN at Eve
does not), which keeps the Taylor models of :mod:`planner.bound_taylor` tight.  Every design of the
slot with Jack's AN at Eve in an interval [e0, e1] is covered by that interval's model over the
box (x_e <= 1 + e1 and x_b >= the model's value where e > J_e, whose designs do not exist, only
raising the bound).  Alice's side enters through alpha = P_a M beta / (sigma_b^2 d_ab^2), beta_e
likewise and the alignment c2_a = F(Delta_a) (:func:`planner.bound_taylor.fejer`); the largest
generalised eigenvalue is written as

    lambda = K (1 + sqrt(1 - q)) / 2,   K = 1 + A (1 - c2_a) + (1 + c2_a A) / (1 + B),
    q = 4 (1 + A) / ((1 + B) K^2),      A = alpha / x_b,  B = beta_e / x_e,

which is the larger root of the quadratic of :mod:`planner.optim.fast_beams` without its cancellations.

Each e-interval is bounded twice and the smaller kept: by the Taylor model in all five variables, and
by the Taylor model in Alice's position with Jack's side at its worst (the least x_b and the largest
x_e over the box and the interval: the rate falls with x_b and rises with x_e), which stays finite
where the first is void (e near 0 or J_e).  The cells (e-intervals; in sensing slots times Alice's AN
fraction and angle) are refined where the bound is highest: a branch and bound with a fixed number of
rounds per pair, each cell halved along the parameter estimated to move the rate most (:func:`_cut`).  An optional linear tilt
``-c_a . a - c_j . j`` (the mission bound's Lagrange multipliers, :mod:`planner.bound_mission`) is
added to the model exactly.

Positions are in metres; rates in bps/Hz.  Shapes: Alice boxes (m_a, 2) centres and half-widths,
Jack boxes (m_j, 2); results (m_a, m_j).
"""

from __future__ import annotations

import numpy as np

from . import bound_taylor as T
from .model import box_distances_m, cos_theta_box

__all__ = ["leaf_bounds", "fejer_min", "delta_range"]

# e-intervals per pair (:func:`_pairs`)
E_NAT, E_TOP, E_SPLIT = 32, 2, 8  # e-intervals: E_NAT log-spaced, the E_TOP highest split in E_SPLIT
P_CELLS, PSI_CELLS = 8, 6  # sensing slots: Alice's AN fraction (log-spaced from _P_FLOOR) x her AN angle
TM_ROUNDS, TM_PER_ROUND = 6, 4  # Taylor models per leaf: up to TM_ROUNDS x TM_PER_ROUND cells
B_ROUNDS, B_ROUNDS_SCS, B_KEEP = 4, 4, 16  # branch and bound on the cells: rounds (SC, SCS leaves), cells cut per round
_P_FLOOR = 1e-4
_E_FLOOR = 1e-3  # the first interval is [0, _E_FLOOR] (Jack's AN at Eve below 1e-3 of the noise)
_CHUNK = 200_000  # (pair, interval) elements per vectorised batch


def fejer_min(lo, hi, antennas: int, spacing: float):
    """min over Delta in [lo, hi] of |sum_i exp(j 2 pi s i Delta)|^2 / M^2 (the alignment c2)."""
    M, s = antennas, spacing
    if M == 1:
        return np.ones_like(lo)

    def fejer(d):
        x = np.pi * s * d
        num, den = np.sin(M * x) ** 2, np.sin(x) ** 2
        return np.where(den > 1e-300, num / np.maximum(den, 1e-300) / M**2, 1.0)

    k_lo, k_hi = np.ceil(lo * s * M - 1e-12), np.floor(hi * s * M + 1e-12)
    has = k_lo <= k_hi
    # a zero k / (s M) with k not a multiple of M lies in the interval: two integers, or one non-multiple
    zero = has & ((k_hi - k_lo >= 1) | (np.mod(k_lo, M) != 0))
    return np.where(zero, 0.0, np.minimum(fejer(lo), fejer(hi)))


def delta_range(sc, lo, hi, h, axis, db_lo, db_hi, de_lo, de_hi, eve):
    """(lo, hi) of cos(theta_e) - cos(theta_b) over UAV boxes [lo, hi] (.., 2) at altitude h: from the
    distance intervals, cos = H / d (9); with an oriented array (``radio.array_model: ula3d``) each cos
    over the box of offsets node - u by :func:`planner.model.cos_theta_box` (rigorous, first order in
    the box size, so the branch and bound's splitting tightens it)."""
    if axis is None:
        return h / de_hi - h / db_lo, h / de_lo - h / db_hi
    bob = np.asarray(sc.bob_m, float)
    cb_lo, cb_hi = cos_theta_box(bob - hi, bob - lo, h, axis)
    ce_lo, ce_hi = cos_theta_box(eve - hi, eve - lo, h, axis)
    return ce_lo - cb_hi, ce_hi - cb_lo


def _quad(px: T.TM, py: T.TM, node, h_m: float) -> T.TM:
    dx, dy = T.shift(px, -float(node[0])), T.shift(py, -float(node[1]))
    return T.shift(T.add(T.mul(dx, dx), T.mul(dy, dy)), h_m * h_m)


def _cos_theta(px: T.TM, py: T.TM, node, h_m: float, d2: T.TM, axis) -> T.TM:
    """cos(theta) of the steering vector (9) from a UAV at (px, py) to ``node``: H / d, or with an oriented
    array ((node - u) . x_h - H x_z) / d (:func:`planner.model.cos_theta`)."""
    inv_d = T.inv_sqrt(d2)
    if axis is None:
        return T.scale(inv_d, h_m)
    ax = np.asarray(axis, float)
    num = T.shift(T.add(T.scale(px, -ax[0]), T.scale(py, -ax[1])),
                  float(node[0]) * ax[0] + float(node[1]) * ax[1] - h_m * ax[2])
    return T.mul(num, inv_d)


_K = 7  # model variables: Alice x, y; Jack x, y; Jack's AN at Eve e; Alice's AN angle psi and fraction p


def _position_vars(c, h, dims):
    """Models of x and y over boxes with centres/half-widths (..., 2), as dimensions ``dims`` of _K."""
    k = _K
    shape = np.asarray(c).shape[:-1]
    cc, hh = np.zeros(shape + (k,)), np.zeros(shape + (k,))
    cc[..., dims[0]], cc[..., dims[1]] = c[..., 0], c[..., 1]
    hh[..., dims[0]], hh[..., dims[1]] = h[..., 0], h[..., 1]
    return T.variable(cc, hh, dims[0]), T.variable(cc, hh, dims[1])


def alice_models(sc, centre, half, eve) -> dict:
    """Taylor models (dimensions 0, 1) of alpha, beta_e, c2_a and 1 - c2_a over Alice boxes."""
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    bob = np.asarray(sc.bob_m, float)
    px, py = _position_vars(centre, half, (0, 1))
    d2b, d2e = _quad(px, py, bob, sc.h_a_m), _quad(px, py, eve, sc.h_a_m)
    delta = T.sub(_cos_theta(px, py, eve, sc.h_a_m, d2e, sc.alice_axis),
                  _cos_theta(px, py, bob, sc.h_a_m, d2b, sc.alice_axis))
    c2 = T.fejer(delta, M, s)
    lo, hi = centre - half, centre + half
    dab_lo, dab_hi = box_distances_m(lo, hi, bob, sc.h_a_m)
    dae_lo, dae_hi = box_distances_m(lo, hi, eve, sc.h_a_m)
    c2_lo = np.maximum(fejer_min(*delta_range(sc, lo, hi, sc.h_a_m, sc.alice_axis, dab_lo, dab_hi, dae_lo, dae_hi, eve),
                                 M, s), np.clip(c2.lo, 0.0, 1.0))
    k_b, k_e = sc.p_a_max_w * M * beta / sc.noise_bob_w, sc.p_a_max_w * M * beta / sc.noise_eve_w
    exact = {"alpha_hi": k_b / dab_lo**2, "alpha_lo": k_b / dab_hi**2, "beta_lo": k_e / dae_hi**2,
             "beta_hi": k_e / dae_lo**2, "c2_lo": c2_lo,
             "phi_hi": np.arccos(np.sqrt(np.clip(c2_lo, 0.0, 1.0)))}
    return exact | {"phi": T.acos_abs(delta, M, s), "alpha": T.scale(T.inv(d2b), sc.p_a_max_w * M * beta / sc.noise_bob_w),
            "beta": T.scale(T.inv(d2e), sc.p_a_max_w * M * beta / sc.noise_eve_w),
            "c2": c2, "one_c2": T.shift(T.scale(c2, -1.0), 1.0), "_c": np.asarray(centre, float)}


def _jack_geometry(sc, centre, half, eve) -> dict:
    """Models (dimensions 2, 3) of J_b, 1 / J_e and phi_j over Jack boxes, and the largest J_e on each box."""
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    bob = np.asarray(sc.bob_m, float)
    px, py = _position_vars(centre, half, (2, 3))
    d2b, d2e = _quad(px, py, bob, sc.h_j_m), _quad(px, py, eve, sc.h_j_m)
    k_je = sc.phi_je * sc.p_j_max_w * M * beta / sc.noise_eve_w
    delta = T.sub(_cos_theta(px, py, eve, sc.h_j_m, d2e, sc.jack_axis),
                  _cos_theta(px, py, bob, sc.h_j_m, d2b, sc.jack_axis))
    lo, hi = centre - half, centre + half
    djb_lo, djb_hi = box_distances_m(lo, hi, bob, sc.h_j_m)
    dje_lo, dje_hi = box_distances_m(lo, hi, eve, sc.h_j_m)
    c2j_lo = fejer_min(*delta_range(sc, lo, hi, sc.h_j_m, sc.jack_axis, djb_lo, djb_hi, dje_lo, dje_hi, eve), M, s)
    phi = T.acos_abs(delta, M, s)
    k_jb = sc.phi_jb * sc.p_j_max_w * M * beta / sc.noise_bob_w
    return {"jb": T.scale(T.inv(d2b), k_jb), "inv_je": T.scale(d2e, 1.0 / k_je), "phi": phi,
            "je_max": k_je / dje_lo**2, "jb_lo": k_jb / djb_hi**2, "inv_je_lo": dje_lo**2 / k_je,
            "phi_hi": np.minimum(np.arccos(np.sqrt(np.clip(c2j_lo, 0.0, 1.0))), np.clip(phi.hi, 0.0, np.pi / 2)),
            "_c": np.asarray(centre, float)}


def _jack_models(geo: dict, e_c, e_h, h, mono: bool):
    """(x_b, x_e) for elements (Jack box, e-interval): ``geo`` gathered per element, e-intervals' centres
    and half-widths (n,), ``h`` the elements' joint half-widths (n, 5).

    ``mono``: constants, the least x_b and the largest x_e over the box and the interval."""
    jb, inv_je, phi = geo["jb"], geo["inv_je"], geo["phi"]
    if mono:
        eps = np.clip((e_c - e_h) * np.maximum(inv_je.lo, 0.0), 0.0, 1.0)
        ang = np.arcsin(np.sqrt(eps)) - phi.hi
        x_b = 1.0 + np.maximum(jb.lo, 0.0) * np.where(ang > 0, np.sin(np.clip(ang, 0.0, np.pi / 2)) ** 2, 0.0)
        return T.constant(x_b, jb), T.constant(1.0 + e_c + e_h, jb)
    g = np.zeros(jb.g.shape)
    g[:, 4] = 1.0  # Jack's AN at Eve is variable 4
    e = T.TM(np.asarray(e_c, float), g, np.zeros(len(e_c)), h)
    psi = T.asin_sqrt(T.mul(e, inv_je))
    x_b = T.shift(T.mul(jb, T.sin2_pos(T.sub(psi, phi))), 1.0)
    return x_b, T.shift(e, 1.0)


def _rate(al: dict, x_b: T.TM, x_e: T.TM, q=None) -> T.TM:
    """log2 lambda_max (module docstring) from Alice's models and the AN (x_b, x_e); ``q`` (array): the
    share of P_a left for the signal (sensing slots)."""
    alpha, beta = (al["alpha"], al["beta"]) if q is None else (T.mul(al["alpha"], q), T.mul(al["beta"], q))
    A = T.mul(alpha, T.inv(x_b, 1.0))
    B = T.mul(beta, T.inv(x_e, 1.0))
    iB1 = T.inv(T.shift(B, 1.0), 1.0)
    K = T.add(T.shift(T.mul(A, al["one_c2"]), 1.0), T.mul(T.shift(T.mul(al["c2"], A), 1.0), iB1))
    iK = T.inv(K, 1.0)
    q = T.scale(T.mul(T.mul(T.shift(A, 1.0), iB1), T.mul(iK, iK)), 4.0)
    return T.add(T.log2(K, 1.0), T.log2(T.half_one_plus_sqrt_one_minus(q), 0.5))


def _take(m: dict, idx, h=None) -> dict:
    return {k: (v.take(idx, h) if isinstance(v, T.TM) else v[idx]) for k, v in m.items()}


def _sin2_pos(x):
    return np.where(x > 0, np.sin(np.clip(x, 0.0, np.pi / 2)) ** 2, 0.0)


def _natural(sc, al: dict, geo: dict, c: dict):
    """Interval bound of the rate over each element (leaf x cell), always finite: Alice's gains at their
    best over her box (nearest point to Bob, farthest from Eve, least alignment), the AN at Bob at its
    least and at Eve at its largest over the boxes and the cell.  First order in the boxes' size: it
    ranks the cells and settles those far below the best."""
    from .optim.fast_beams import _rate as closed_rate

    eps = np.clip(c["e_lo"] * geo["inv_je_lo"], 0.0, 1.0)
    x_b = 1.0 + geo["jb_lo"] * _sin2_pos(np.arcsin(np.sqrt(eps)) - geo["phi_hi"])
    x_e = 1.0 + c["e_hi"]
    q = 1.0 - c["p_lo"]
    x_b = x_b + c["p_lo"] * sc.phi_rb * al["alpha_lo"] * _sin2_pos(c["psi_lo"] - al["phi_hi"])
    x_e = x_e + c["p_hi"] * sc.phi_re * al["beta_hi"] * np.sin(c["psi_hi"]) ** 2
    r = closed_rate(q * al["alpha_hi"] / x_b, q * al["beta_lo"] / x_e, al["c2_lo"])
    return r * (1 + T.TM_SLACK) + T.TM_SLACK


def _param(c_lo, c_hi, h, dim: int) -> T.TM:
    """A cell's parameter (e, psi or p) as model variable ``dim`` (``h`` holds its half-width there)."""
    n = len(c_lo)
    g = np.zeros((n, _K))
    g[:, dim] = 1.0
    return T.TM((c_lo + c_hi) / 2, g, np.zeros(n), h)


def _taylor(sc, al: dict, geo: dict, c: dict, h) -> np.ndarray:
    """Taylor-model bound over each element: positions, Jack's AN at Eve and (sensing slots) Alice's AN
    angle and fraction are all variables, so their correlations cancel; +inf where void."""
    e_c, e_h = (c["e_lo"] + c["e_hi"]) / 2, (c["e_hi"] - c["e_lo"]) / 2
    with np.errstate(all="ignore"):
        x_b, x_e = _jack_models(geo, e_c, e_h, h, False)
        q = None
        if np.any(c["p_hi"] > 0):
            psi, p = _param(c["psi_lo"], c["psi_hi"], h, 5), _param(c["p_lo"], c["p_hi"], h, 6)
            # Alice's AN at Eve sin^2 psi of its largest value p phi_re beta_e; at Bob at least
            # p phi_rb alpha sin^2(psi - phi_a)_+ (her AN on the same full-power family as Jack's)
            an_b = T.mul(T.mul(p, T.scale(al["alpha"], sc.phi_rb)), T.sin2_pos(T.sub(psi, al["phi"])))
            an_e = T.mul(T.mul(p, T.scale(al["beta"], sc.phi_re)), T.sin2_pos(psi))
            x_b, x_e = T.add(x_b, an_b), T.add(x_e, an_e)
            q = T.shift(T.scale(p, -1.0), 1.0)
        u = T.upper(_rate(al, x_b, x_e, q))
    return np.where(np.isfinite(u), u, np.inf)


def _e_grid(je_max, n: int):
    """(lo, hi) (m, n) of the starting e-intervals: [0, _E_FLOOR], then log-spaced up to J_e's maximum."""
    top = np.maximum(je_max, 2 * _E_FLOOR)
    f = np.linspace(0.0, 1.0, n)[None, :]
    edges = np.concatenate([np.zeros((len(top), 1)), _E_FLOOR * (top[:, None] / _E_FLOOR) ** f], axis=1)
    return edges[:, :-1], edges[:, 1:]


def _an_cells(sensing: bool, n: int):
    """Alice's AN cells, (n, A, 4) arrays of (p_lo, p_hi, psi_lo, psi_hi): none (p = 0) in SC slots; in
    sensing slots also her AN fraction p in [0, _P_FLOOR], log-spaced up to 1/2 and then 1 - p log-spaced
    down to _P_FLOOR, times PSI_CELLS angles psi in [0, pi/2] (her AN at Eve sin^2 psi of its largest
    value, at Bob at least sin^2(psi - phi_a)_+ of its largest: the same full-power family as Jack's)."""
    cells = [(0.0, 0.0, 0.0, 0.0)]
    if sensing:
        half = np.geomspace(_P_FLOOR, 0.5, P_CELLS // 2 + 1)
        pe = np.concatenate([[0.0], half, 1.0 - half[::-1][1:], [1.0]])
        ps = np.linspace(0.0, np.pi / 2, PSI_CELLS + 1)
        cells += [(pe[i], pe[i + 1], ps[k], ps[k + 1]) for i in range(len(pe) - 1) for k in range(PSI_CELLS)]
    return np.broadcast_to(np.array(cells), (n, len(cells), 4))


def leaf_bounds(sc, a_lo, a_hi, j_lo, j_hi, eve=None, sensing: bool = False) -> np.ndarray:
    """(L,) upper bounds of the best secrecy rate of a slot over every design with Alice in box
    [a_lo, a_hi] and Jack in [j_lo, j_hi] (arrays (L, 2)): SC slots (``sensing`` False) over Jack's AN
    and Alice's beam; sensing slots also over a sensing covariance R_r acting as Alice's AN, the sensing
    constraint (54b) left out.  Eve at ``eve`` (default: the scenario's)."""
    eve = np.asarray(sc.eve_m if eve is None else eve, float)
    a_lo, a_hi, j_lo, j_hi = (np.asarray(x, float) for x in (a_lo, a_hi, j_lo, j_hi))
    L = len(a_lo)
    out = np.empty(L)
    n_an = 1 + (P_CELLS + 2) * PSI_CELLS if sensing else 1
    per = max(1, _CHUNK // ((E_NAT + E_TOP * E_SPLIT) * n_an))
    for s0 in range(0, L, per):
        sl = slice(s0, min(L, s0 + per))
        a_c, a_h = (a_lo[sl] + a_hi[sl]) / 2, (a_hi[sl] - a_lo[sl]) / 2
        j_c, j_h = (j_lo[sl] + j_hi[sl]) / 2, (j_hi[sl] - j_lo[sl]) / 2
        al = alice_models(sc, a_c, a_h, eve)
        geo = _jack_geometry(sc, j_c, j_h, eve)
        an = _an_cells(sensing, len(a_c))
        out[sl] = _leaves(sc, al, geo, a_h, j_h, an)
    return np.maximum(out, 0.0)  # the secrecy rate is [.]^+


def _cut(c: dict, y_e) -> list:
    """The two children of cells ``c`` (dict of arrays), halved along the parameter that moves the rate most:
    estimated in bits, log2 of the ratio of the ends' noise at Eve (Jack's AN at Eve e; Alice's AN fraction
    p and angle psi, her AN at Eve at most p y_e sin^2 psi) or of the signal share 1 - p.  Midpoints are
    geometric away from 0 (and for p from 1)."""
    e_lo, e_hi, p_lo, p_hi, s_lo, s_hi = (c[k] for k in ("e_lo", "e_hi", "p_lo", "p_hi", "psi_lo", "psi_hi"))
    an = p_hi * y_e * np.sin(s_hi) ** 2
    w_e = np.log2((1 + e_hi + an) / (1 + e_lo + an))
    w_p = np.log2((1 + e_lo + an) / (1 + e_lo + p_lo * y_e * np.sin(s_hi) ** 2)) + \
        np.log2(np.maximum(1 - p_lo, 1e-300) / np.maximum(1 - p_hi, 1e-300))
    w_s = np.log2((1 + e_lo + an) / (1 + e_lo + p_hi * y_e * np.sin(s_lo) ** 2))
    w_p = np.where(p_hi > 0, w_p, -1.0)
    w_s = np.where(p_hi > 0, w_s, -1.0)
    dim = np.argmax(np.stack([w_e, w_p, w_s]), axis=0)
    e_mid = np.where(e_lo > 0, np.sqrt(np.maximum(e_lo, 1e-300) * e_hi), (e_lo + e_hi) / 2)
    p_mid = np.where(p_lo >= 0.5, 1 - np.sqrt(np.maximum(1 - p_lo, 0) * np.maximum(1 - p_hi, 0)),
                     np.where(p_lo > 0, np.sqrt(p_lo * p_hi), (p_lo + p_hi) / 2))
    p_mid = np.where((p_mid > p_lo) & (p_mid < p_hi), p_mid, (p_lo + p_hi) / 2)
    s_mid = np.where(s_lo > 0, np.sqrt(s_lo * np.maximum(s_hi, 1e-300)), (s_lo + s_hi) / 2)
    out = []
    for upper in (False, True):
        k = dict(c)
        for d, (lo_k, hi_k, mid) in enumerate((("e_lo", "e_hi", e_mid), ("p_lo", "p_hi", p_mid), ("psi_lo", "psi_hi", s_mid))):
            m = dim == d
            if upper:
                k[lo_k] = np.where(m, mid, c[lo_k])
            else:
                k[hi_k] = np.where(m, mid, c[hi_k])
        out.append(k)
    return out


def _leaves(sc, al, geo, a_h, j_h, an) -> np.ndarray:
    """Bounds of P leaves: natural bounds over every cell (Jack's AN at Eve: E_NAT intervals; times Alice's AN
    cells), a branch and bound on them (B_ROUNDS times the B_KEEP highest cells of each leaf cut in two along
    Jack's AN at Eve and, where Alice sends AN, in two along her AN fraction and angle), then Taylor models on
    the cells that could still hold the maximum (bound above the best Taylor-model bound found so far),
    TM_PER_ROUND per leaf, TM_ROUNDS times.  A leaf's bound is the largest over its cells of the best bound
    each has."""
    P = len(a_h)
    rows = np.arange(P)[:, None]
    nat_al = {k: v[:, None] for k, v in al.items() if not isinstance(v, T.TM) and np.ndim(v) == 1}
    nat_geo = {k: v[:, None] for k, v in geo.items() if not isinstance(v, T.TM) and np.ndim(v) == 1}
    A = an.shape[1]
    sensing = bool(np.any(an[..., 1] > 0))

    lo, hi = _e_grid(geo["je_max"], E_NAT)
    c = {"e_lo": np.repeat(lo, A, axis=1), "e_hi": np.repeat(hi, A, axis=1)}
    for k, name in enumerate(("p_lo", "p_hi", "psi_lo", "psi_hi")):
        c[name] = np.tile(an[:, :, k], (1, E_NAT))
    val = _natural(sc, nat_al, nat_geo, c)
    n_b = B_ROUNDS_SCS if sensing else B_ROUNDS
    for _ in range(n_b):
        top = np.argsort(-val, axis=1, kind="stable")[:, :B_KEEP]
        par = {k: v[rows, top] for k, v in c.items()}
        kids = _cut(par, sc.phi_re * nat_al["beta_hi"])
        kv = [_natural(sc, nat_al, nat_geo, k) for k in kids]
        for k in c:  # the first child takes its parent's place, the others are appended
            c[k][rows, top] = kids[0][k]
            c[k] = np.concatenate([c[k]] + [kd[k] for kd in kids[1:]], axis=1)
        val[rows, top] = kv[0]
        val = np.concatenate([val] + kv[1:], axis=1)
    done = np.zeros(val.shape, bool)
    for _ in range(TM_ROUNDS):
        best = np.max(np.where(done, val, -np.inf), axis=1)
        cand = np.where(~done & (val > best[:, None]), val, -np.inf)
        pick = np.argsort(-cand, axis=1, kind="stable")[:, :TM_PER_ROUND]
        pp, kk = np.nonzero(np.isfinite(cand[rows, pick]))
        if not len(pp):
            break
        col = pick[pp, kk]
        cc = {k: v[pp, col] for k, v in c.items()}
        h = np.zeros((len(pp), _K))
        h[:, 0:2], h[:, 2:4], h[:, 4] = a_h[pp], j_h[pp], (cc["e_hi"] - cc["e_lo"]) / 2
        h[:, 5], h[:, 6] = (cc["psi_hi"] - cc["psi_lo"]) / 2, (cc["p_hi"] - cc["p_lo"]) / 2
        tm = _taylor(sc, _take(al, pp, h), _take(geo, pp, h), cc, h)
        val[pp, col] = np.minimum(val[pp, col], tm)
        done[pp, col] = True
    return val.max(axis=1)
