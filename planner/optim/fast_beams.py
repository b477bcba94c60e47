"""Beam-optimised secrecy rates in closed form (beyond the paper): the ``fast`` scheme's
beams and the per-slot upper bounds of the certificate.

One slot, positions fixed.  With a, b the noise-normalised channels from Alice to Bob and
Eve at her signal power, the secrecy rate of her best beam is log2 of the largest
generalised eigenvalue of (I + a a^H, I + b b^H) (the closed form of
:mod:`planner.optim.closed_form`).  For rank-one a, b it is the larger root of

    (1 + beta) l^2 - [(1 + alpha)(1 + beta) + 1 - c2 alpha beta] l + (1 + alpha) = 0,

alpha = |a|^2, beta = |b|^2, c2 = |a^H b|^2 / (alpha beta) (:func:`lambda_max`): it grows
with alpha, falls with beta and with the alignment c2.  Jack's AN enters only through
the noise: alpha = alpha_0 / x_b, beta = beta_0 / x_e, x_q = 1 + (AN power at q) / sigma_q^2.
The rate falls with Jack's power at Bob and rises with his power at Eve, so his best beam
lies on the Pareto boundary of the (q_b, q_e) region of ||w_j||^2 <= P_j, which for two
rank-one forms is the full-power family

    q_e(t) = J_e cos^2 t,  q_b(t) = J_b sin^2(t_zf - t),  t in [0, t_zf],  sin^2 t_zf = c2_j

from "towards Eve" (t = 0) to "null at Bob" (t = t_zf); c2_j = |u_jb^H u_je|^2.  Every
beam, at any power, has q_b >= q_b(t) where q_e = J_e cos^2 t (the boundary is convex and
passes through the origin), which is what makes the bounds below rigorous.

* **SC slots** (no sensing signal): one parameter t.  :func:`sc_optimum` searches a grid
  and refines by golden section, vectorised over slots; :func:`sc_upper_bound` bounds the
  maximum over t by intervals: on [t0, t1], q_e <= q_e(t0) and q_b >= q_b(t1), so the rate
  is at most the rate at (q_b(t1), q_e(t0)).
* **SCS slots** (a sensing covariance R_r is allowed): Alice may spend a fraction p of
  P_a on R_r, which reaches Bob with phi_rb and Eve with phi_re: AN from Alice.  Its best
  direction lies on the same kind of family (parameter tau over Alice's channels), so the
  rate is a function of (t, tau, p).  :func:`scs_optimum` searches it by a zooming grid,
  :func:`scs_upper_bound` bounds it by boxes in the three parameters (dropping the
  sensing constraint (54b), which only lowers the optimum).

Rates are the model's (:mod:`planner.model`); tests/test_fast_beams.py checks the closed
forms against :func:`planner.model.evaluate_slots` and against brute-force multistart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import channel

__all__ = ["lambda_max", "SlotChannels", "slot_channels", "alice_side", "jack_side", "combine", "sc_rates", "scs_rates", "sc_optimum",
           "scs_optimum", "scs_search", "keep_and_split", "sc_upper_bound", "scs_upper_bound", "scs_dual_bound", "beams_at", "BOUND_SLACK"]

# relative slack added to every bound (floating-point rounding of the closed forms)
BOUND_SLACK = 1e-9
_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0


def lambda_max(alpha, beta, c2):
    """Largest generalised eigenvalue of (I + a a^H, I + b b^H); |a|^2 = alpha, |b|^2 = beta,
    |a^H b|^2 = c2 alpha beta (the larger root of the quadratic in the module docstring)."""
    alpha, beta = np.asarray(alpha, float), np.asarray(beta, float)
    s = (1.0 + alpha) * (1.0 + beta) + 1.0 - c2 * alpha * beta
    disc = np.maximum(s * s - 4.0 * (1.0 + alpha) * (1.0 + beta), 0.0)
    return (s + np.sqrt(disc)) / (2.0 * (1.0 + beta))


def _rate(alpha, beta, c2):
    return np.maximum(np.log2(lambda_max(alpha, beta, c2)), 0.0)


@dataclass(frozen=True)
class SlotChannels:
    """Per-slot channel summaries (n,) in noise-normalised units, plus the channels (n, M).

    ``a0 = P_a |h_ab|^2 / sigma_b^2``, ``b0 = P_a |h_ae|^2 / sigma_e^2``, ``c2a = |u_ab^H u_ae|^2``;
    ``jb = phi_jb P_j |h_jb|^2 / sigma_b^2``, ``je = phi_je P_j |h_je|^2 / sigma_e^2``,
    ``c2j = |u_jb^H u_je|^2`` (``jb = je = 0`` without Jack); ``rb = phi_rb a0``,
    ``re = phi_re b0``: Alice's full power as AN at Bob / Eve.  ``t_zf``/``tau_zf``: the
    zero-forcing angles of Jack's and Alice's AN families (sin^2 t_zf = c2_j).  The
    channels are None where only rates are needed (the lattice programme).
    """

    a0: np.ndarray
    b0: np.ndarray
    c2a: np.ndarray
    jb: np.ndarray
    je: np.ndarray
    c2j: np.ndarray
    rb: np.ndarray
    re: np.ndarray
    t_zf: np.ndarray
    tau_zf: np.ndarray
    h_ab: np.ndarray | None = None
    h_ae: np.ndarray | None = None
    h_jb: np.ndarray | None = None
    h_je: np.ndarray | None = None


def _alignment(h1, h2):
    n1 = np.sum(np.abs(h1) ** 2, axis=-1)
    n2 = np.sum(np.abs(h2) ** 2, axis=-1)
    return np.clip(np.abs(np.sum(np.conj(h1) * h2, axis=-1)) ** 2 / (n1 * n2), 0.0, 1.0), n1, n2


def _zf_angle(c2):
    return np.arcsin(np.sqrt(np.clip(c2, 0.0, 1.0)))


def alice_side(sc, alice_m, eve_m=None) -> dict:
    """Alice's half of :class:`SlotChannels` at positions (n, 2); ``eve_m``: Eve at (2,) or per slot
    (n, 2) instead of the scenario's ``eve_m``."""
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    h_ab = channel(alice_m, sc.h_a_m, sc.bob_m, M, s, beta, axis=sc.alice_axis)
    h_ae = channel(alice_m, sc.h_a_m, sc.eve_m if eve_m is None else eve_m, M, s, beta, axis=sc.alice_axis)
    c2a, nab, nae = _alignment(h_ab, h_ae)
    a0, b0 = sc.p_a_max_w * nab / sc.noise_bob_w, sc.p_a_max_w * nae / sc.noise_eve_w
    return {"a0": a0, "b0": b0, "c2a": c2a, "rb": sc.phi_rb * a0, "re": sc.phi_re * b0, "tau_zf": _zf_angle(c2a),
            "h_ab": h_ab, "h_ae": h_ae}


def jack_side(sc, jack_m, n: int | None = None, eve_m=None) -> dict:
    """Jack's half at positions (n, 2); ``jack_m`` None: no Jack (``n`` zero rows); ``eve_m`` as in
    :func:`alice_side`."""
    if jack_m is None:
        z = np.zeros(n)
        return {"jb": z, "je": z, "c2j": z, "t_zf": z, "h_jb": None, "h_je": None}
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    h_jb = channel(jack_m, sc.h_j_m, sc.bob_m, M, s, beta, axis=sc.jack_axis)
    h_je = channel(jack_m, sc.h_j_m, sc.eve_m if eve_m is None else eve_m, M, s, beta, axis=sc.jack_axis)
    c2j, njb, nje = _alignment(h_jb, h_je)
    return {"jb": sc.phi_jb * sc.p_j_max_w * njb / sc.noise_bob_w, "je": sc.phi_je * sc.p_j_max_w * nje / sc.noise_eve_w,
            "c2j": c2j, "t_zf": _zf_angle(c2j), "h_jb": h_jb, "h_je": h_je}


def combine(alice: dict, jack: dict, ia=None, ij=None, channels: bool = True) -> SlotChannels:
    """SlotChannels of the pairs (alice[ia], jack[ij]) (index arrays; None: all, in order)."""
    def pick(d, key, idx):
        v = d[key]
        return v if (v is None or idx is None) else v[idx]
    keys_a = ("a0", "b0", "c2a", "rb", "re", "tau_zf")
    keys_j = ("jb", "je", "c2j", "t_zf")
    f = {k: pick(alice, k, ia) for k in keys_a} | {k: pick(jack, k, ij) for k in keys_j}
    if channels:
        f |= {k: pick(alice, k, ia) for k in ("h_ab", "h_ae")} | {k: pick(jack, k, ij) for k in ("h_jb", "h_je")}
    return SlotChannels(**f)


def slot_channels(sc, alice_m, jack_m=None) -> SlotChannels:
    """Summaries of the slots at positions (n, 2) (``jack_m`` None: no Jack)."""
    a = alice_side(sc, alice_m)
    return combine(a, jack_side(sc, jack_m, len(a["a0"])))


def _e(x, shape):
    """Per-slot array (n,) broadcast against a parameter grid of ``shape`` (n, ...)."""
    return np.asarray(x).reshape((-1,) + (1,) * (len(shape) - 1))


# --- rates on the families ------------------------------------------------------------------
def scs_rates(ch: SlotChannels, u, w, p):
    """Rate at Jack's t = u t_zf, Alice's AN tau = w tau_zf and AN fraction p (arrays (n, ...))."""
    u, w, p = np.broadcast_arrays(np.asarray(u, float), np.asarray(w, float), np.asarray(p, float))
    sh = u.shape
    t, tau = u * _e(ch.t_zf, sh), w * _e(ch.tau_zf, sh)
    x_b = 1.0 + _e(ch.jb, sh) * np.sin(_e(ch.t_zf, sh) - t) ** 2 + p * _e(ch.rb, sh) * np.sin(_e(ch.tau_zf, sh) - tau) ** 2
    x_e = 1.0 + _e(ch.je, sh) * np.cos(t) ** 2 + p * _e(ch.re, sh) * np.cos(tau) ** 2
    q = 1.0 - p
    return _rate(q * _e(ch.a0, sh) / x_b, q * _e(ch.b0, sh) / x_e, _e(ch.c2a, sh))


def sc_rates(ch: SlotChannels, u):
    """Rate at Jack's t = u t_zf with no sensing signal, (n, ...)."""
    u = np.asarray(u, float)
    sh = u.shape
    tz = _e(ch.t_zf, sh)
    t = u * tz
    x_b = 1.0 + _e(ch.jb, sh) * np.sin(tz - t) ** 2
    x_e = 1.0 + _e(ch.je, sh) * np.cos(t) ** 2
    return _rate(_e(ch.a0, sh) / x_b, _e(ch.b0, sh) / x_e, _e(ch.c2a, sh))


def sc_optimum(ch: SlotChannels, grid: int = 33, golden_iter: int = 24):
    """Best u per slot (n,) and its rate: a grid over [0, 1] refined by golden section."""
    n = len(ch.a0)
    g = np.linspace(0.0, 1.0, grid)
    r = sc_rates(ch, np.tile(g, (n, 1)))
    i = np.argmax(r, axis=1)
    lo, hi = g[np.maximum(i - 1, 0)], g[np.minimum(i + 1, grid - 1)]
    x1, x2 = hi - _GOLDEN * (hi - lo), lo + _GOLDEN * (hi - lo)
    f1, f2 = sc_rates(ch, x1), sc_rates(ch, x2)
    for _ in range(golden_iter):  # fixed count: the same work for every slot
        left = f1 >= f2
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        x2n = np.where(left, x1, lo + _GOLDEN * (hi - lo))
        x1n = np.where(left, hi - _GOLDEN * (hi - lo), x2)
        x1, x2 = x1n, x2n
        f_new = sc_rates(ch, np.where(left, x1, x2))
        f1, f2 = np.where(left, f_new, f2), np.where(left, f1, f_new)
    cands = np.stack([g[i], x1, x2], axis=1)
    vals = np.stack([r[np.arange(n), i], f1, f2], axis=1)
    k = np.argmax(vals, axis=1)
    return cands[np.arange(n), k], vals[np.arange(n), k]


_LOG_SPAN = 48.0  # slopes mu from scale e^-24 to scale e^24 between m = 0 (mu = 0) and m = 1 (mu = inf)


def _slope_weights(ch: SlotChannels, m, shape):
    """(c, s) with mu = s / c the frontier slope of parameter m in [0, 1] (log-spaced)."""
    m = np.asarray(m, float)
    # the centre of the log scale: the geometric mean of the two families' own slope scales
    scale = np.sqrt(np.maximum(_e(ch.je, shape), 1e-300) / np.maximum(_e(ch.jb, shape), 1e-300)
                    * np.maximum(_e(ch.re, shape), 1e-300) / np.maximum(_e(ch.rb, shape), 1e-300))
    with np.errstate(over="ignore"):
        mu = scale * np.exp(_LOG_SPAN * (np.clip(m, 0.0, 1.0) - 0.5))
    mu = np.where(m <= 0.0, 0.0, mu)
    c = np.where(m >= 1.0, 0.0, 1.0 / (1.0 + mu))
    return c, np.where(m >= 1.0, 1.0, mu / (1.0 + mu))


def _support_angles(ch: SlotChannels, m, shape):
    """Angles (t, tau) of the two AN families where the frontier's slope is mu(m).

    t maximises J_e cos^2 t - mu J_b sin^2(t_zf - t):
    2 t = atan2(mu J_b sin 2 t_zf, J_e + mu J_b cos 2 t_zf); the same for Alice's AN.
    """
    c, s = _slope_weights(ch, m, shape)
    tz, az = _e(ch.t_zf, shape), _e(ch.tau_zf, shape)
    t = 0.5 * np.arctan2(s * _e(ch.jb, shape) * np.sin(2 * tz), c * _e(ch.je, shape) + s * _e(ch.jb, shape) * np.cos(2 * tz))
    tau = 0.5 * np.arctan2(s * _e(ch.rb, shape) * np.sin(2 * az), c * _e(ch.re, shape) + s * _e(ch.rb, shape) * np.cos(2 * az))
    return np.clip(t, 0.0, tz), np.clip(tau, 0.0, az)


def _frontier(ch: SlotChannels, m, shape):
    """(Bob, Eve) AN powers per unit noise on the frontier at slope parameter m: Jack's
    (q_b, q_e) and Alice's per unit AN fraction (r_b, r_e)."""
    t, tau = _support_angles(ch, m, shape)
    tz, az = _e(ch.t_zf, shape), _e(ch.tau_zf, shape)
    return (_e(ch.jb, shape) * np.sin(tz - t) ** 2, _e(ch.je, shape) * np.cos(t) ** 2,
            _e(ch.rb, shape) * np.sin(az - tau) ** 2, _e(ch.re, shape) * np.cos(tau) ** 2)


def _rate_mp(ch: SlotChannels, m, p):
    """Rate on the joint frontier: slope parameter m in [0, 1], Alice's AN fraction p."""
    m, p = np.broadcast_arrays(np.asarray(m, float), np.asarray(p, float))
    qb, qe, rb, re = _frontier(ch, m, m.shape)
    q = 1.0 - p
    return _rate(q * _e(ch.a0, m.shape) / (1.0 + qb + p * rb), q * _e(ch.b0, m.shape) / (1.0 + qe + p * re),
                 _e(ch.c2a, m.shape))


def _bound_mp(ch: SlotChannels, m_lo, m_hi, p_lo, p_hi):
    """Upper bound of the rate over boxes [m_lo, m_hi] x [p_lo, p_hi] (module docstring)."""
    sh = np.broadcast(m_lo, m_hi, p_lo, p_hi).shape
    qb1, _, rb1, _ = _frontier(ch, m_hi + 0 * p_lo, sh)  # least AN at Bob: the box's largest slope
    _, qe0, _, re0 = _frontier(ch, m_lo + 0 * p_lo, sh)  # most AN at Eve: its smallest slope
    q = 1.0 - p_lo
    return _rate(q * _e(ch.a0, sh) / (1.0 + qb1 + p_lo * rb1), q * _e(ch.b0, sh) / (1.0 + qe0 + p_hi * re0),
                 _e(ch.c2a, sh))


def scs_search(ch: SlotChannels, start: int = 32, keep: int = 1024, rounds: int = 5):
    """Best AN slope parameter m and AN fraction p of each SCS slot, its rate, and a rigorous
    upper bound of the rate over every beam and sensing covariance (sensing constraint dropped).

    Alice's AN fraction p and the slope mu = tan(pi m / 2) of the joint frontier of Jack's
    and Alice's AN (the Minkowski sum of two convex regions, each point of which is the
    sum of the two families' points of equal slope) describe every non-dominated design.
    Branch and bound over boxes in (m, p), vectorised over slots with a fixed number of
    boxes: each round the ``keep`` boxes with the highest bounds are split in four, the
    bounds of the others are settled (kept as a number), and the box centres update the
    incumbent (first: the SC optimum).  Returns arrays (n,): Jack's angle t, the AN angle
    tau, p, rate, bound.
    """
    n = len(ch.a0)
    e = np.arange(start) / start
    lo = np.tile(np.stack(np.meshgrid(e, e, indexing="ij"), -1).reshape(1, -1, 2), (n, 1, 1))
    width = np.full(lo.shape, 1.0 / start)
    u_sc, best_r = sc_optimum(ch)  # the incumbent: the SC optimum (no AN from Alice)
    best = np.stack([u_sc * ch.t_zf, np.zeros(n), np.zeros(n)], axis=1)  # (t, tau, p)
    settled = np.zeros(n)
    rows = np.arange(n)
    for r in range(rounds + 1):
        mid = lo + width / 2
        rate = _rate_mp(ch, mid[..., 0], mid[..., 1])
        j = np.argmax(rate, axis=1)
        up = rate[rows, j] > best_r
        t_j, tau_j = _support_angles(ch, mid[rows, j, 0], (n,))
        best = np.where(up[:, None], np.stack([t_j, tau_j, mid[rows, j, 1]], axis=1), best)
        best_r = np.where(up, rate[rows, j], best_r)
        hi = np.minimum(lo + width, 1.0)
        ub = _bound_mp(ch, lo[..., 0], hi[..., 0], lo[..., 1], hi[..., 1])
        if r == rounds:
            break
        lo, width, settled = keep_and_split(ub, lo, width, keep, _QUARTERS, 0.5, settled)
    bound = np.maximum(np.maximum(settled, ub.max(axis=1)), best_r)
    return best[:, 0], best[:, 1], best[:, 2], best_r, _slack(bound)


def scs_optimum(ch: SlotChannels):
    """Best design per SCS slot as family parameters (u, w, p) for :func:`beams_at`, and its rate."""
    t, tau, p, r, _ = scs_search(ch)
    u = np.divide(t, ch.t_zf, out=np.zeros_like(t), where=ch.t_zf > 0)
    w = np.divide(tau, ch.tau_zf, out=np.zeros_like(tau), where=ch.tau_zf > 0)
    return u, w, p, r


# --- rigorous upper bounds --------------------------------------------------------------------
def _box_bound(ch: SlotChannels, u_lo, u_hi, w_lo, w_hi, p_lo, p_hi):
    """Upper bound of the rate over boxes of (u, w, p) (arrays (n, ...)), by monotonicity."""
    sh = np.broadcast(u_lo, u_hi, w_lo, w_hi, p_lo, p_hi).shape
    tz, az = _e(ch.t_zf, sh), _e(ch.tau_zf, sh)
    x_b = 1.0 + _e(ch.jb, sh) * np.sin(tz - u_hi * tz) ** 2 + p_lo * _e(ch.rb, sh) * np.sin(az - w_hi * az) ** 2
    x_e = 1.0 + _e(ch.je, sh) * np.cos(u_lo * tz) ** 2 + p_hi * _e(ch.re, sh) * np.cos(w_lo * az) ** 2
    q = 1.0 - p_lo  # the signal's power is at most this (the rate grows with it wherever it is > 0)
    return _rate(q * _e(ch.a0, sh) / x_b, q * _e(ch.b0, sh) / x_e, _e(ch.c2a, sh))


def _slack(b):
    return b + BOUND_SLACK * np.maximum(b, 1.0)


def keep_and_split(bounds, lo, width, keep: int, offsets, shrink: float, settled, floor: float = 0.0):
    """One round of the fixed-size branch and bound used by every bound here and in
    :mod:`planner.certificate`: the ``keep`` boxes with the highest ``bounds`` (n, B) are split
    into the children at ``offsets`` (k, d, in units of the box width), each ``shrink`` times
    as wide; the largest bound of the other boxes is settled (kept as a number, ``floor``
    if none).  ``lo``/``width``: (n, B, d).  Returns the children's (lo, width) and ``settled``."""
    n, _, d = lo.shape
    order = np.argsort(-bounds, axis=1, kind="stable")
    settled = np.maximum(settled, np.take_along_axis(bounds, order[:, keep:], axis=1).max(axis=1, initial=floor))
    t_lo = np.take_along_axis(lo, order[:, :keep, None], axis=1)
    t_w = np.take_along_axis(width, order[:, :keep, None], axis=1)
    lo = (t_lo[:, :, None, :] + t_w[:, :, None, :] * offsets[None, None]).reshape(n, -1, d)
    return lo, np.repeat(t_w * shrink, len(offsets), axis=1), settled


_QUARTERS = np.array([[0, 0], [0, 1], [1, 0], [1, 1]], float) / 2  # the four children of a 2-D box


def sc_upper_bound(ch: SlotChannels, start: int = 256, keep: int = 128, split: int = 8, rounds: int = 5):
    """Upper bound (n,) of the best SC-slot rate over every Jack and Alice beam (any power).

    Branch and bound on intervals of u with a fixed number of intervals per slot: each
    round the ``keep`` intervals with the highest bounds are split in ``split``; the bounds
    of the others are settled (kept as a number).  The bound is the largest that remains.
    """
    n = len(ch.a0)
    lo = np.tile(np.arange(start) / start, (n, 1))[..., None]
    width = np.full((n, start, 1), 1.0 / start)
    settled = np.zeros(n)
    sub = (np.arange(split) / split)[:, None]
    for r in range(rounds + 1):
        b = _box_bound(ch, lo[..., 0], np.minimum(lo + width, 1.0)[..., 0], 0.0, 0.0, 0.0, 0.0)
        if r == rounds:
            break
        lo, width, settled = keep_and_split(b, lo, width, keep, sub, 1.0 / split, settled)
    return _slack(np.maximum(settled, b.max(axis=1)))


def _support(c_e, c_b, c2, mu):
    """max over the (Bob, Eve) AN region of one family of (mu e - b), in closed form: the largest
    eigenvalue of mu c_e u_e u_e^H - c_b u_b u_b^H (2 x 2 in span{u_e, u_b}), never below 0."""
    T = mu * c_e - c_b
    return T / 2 + np.sqrt(T * T / 4 + mu * c_e * c_b * np.maximum(1.0 - c2, 0.0))


def _bob_an_lower(ch: SlotChannels, e, p_hi, shape, grid: int = 24, zoom: int = 2):
    """A lower bound of Bob's AN b over every design whose AN at Eve is >= e and whose AN
    fraction is <= p_hi (arrays of ``shape``): the Lagrangian dual of the Minkowski sum of
    Jack's region and p_hi times Alice's, max over mu >= 0 of mu e - h_J(mu) - p_hi h_A(mu).
    Every mu gives a valid bound; a log grid and two zoom rounds pick a good one."""
    je, jb, c2j = _e(ch.je, shape)[..., None], _e(ch.jb, shape)[..., None], _e(ch.c2j, shape)[..., None]
    re, rb, c2a = _e(ch.re, shape)[..., None], _e(ch.rb, shape)[..., None], _e(ch.c2a, shape)[..., None]
    e, p = np.asarray(e, float)[..., None], np.asarray(p_hi, float)[..., None]
    scale = (jb + p * rb + 1e-300) / (je + p * re + 1e-300)  # the slope b/e of the families' MRT ends

    def dual(log_mu):
        mu = scale * np.exp(log_mu)
        return mu * e - _support(je, jb, c2j, mu) - p * _support(re, rb, c2a, mu)

    log_mu = np.broadcast_to(np.linspace(-16.0, 16.0, grid), shape + (grid,))
    step = 32.0 / (grid - 1)
    val = dual(log_mu)
    best = val.max(axis=-1)
    for _ in range(zoom):
        centre = np.take_along_axis(log_mu, np.argmax(val, axis=-1)[..., None], axis=-1)
        log_mu = centre + np.linspace(-step, step, 9)
        step /= 4
        val = dual(log_mu)
        best = np.maximum(best, val.max(axis=-1))
    return np.maximum(best, 0.0)  # mu = 0: b >= 0


def _take(ch: SlotChannels, idx) -> SlotChannels:
    return SlotChannels(*(None if x is None else x[idx] for x in
                          (ch.a0, ch.b0, ch.c2a, ch.jb, ch.je, ch.c2j, ch.rb, ch.re, ch.t_zf, ch.tau_zf,
                           ch.h_ab, ch.h_ae, ch.h_jb, ch.h_je)))


def scs_upper_bound(ch: SlotChannels, loose_bps_hz: float = 0.05):
    """Upper bound (n,) of the best SCS-slot rate, the sensing constraint dropped: the bound of
    :func:`scs_search` (tight when Jack's and Alice's AN families are well conditioned), and
    where it exceeds the best design by more than ``loose_bps_hz`` the smaller of it and
    :func:`scs_dual_bound`."""
    *_, best, bound = scs_search(ch)
    loose = np.flatnonzero(bound - best > loose_bps_hz)
    if loose.size:
        bound[loose] = np.minimum(bound[loose], scs_dual_bound(_take(ch, loose)))
    return bound


def scs_dual_bound(ch: SlotChannels, start: int = 16, keep: int = 160, rounds: int = 8):
    """Upper bound (n,) of the best SCS-slot rate, the sensing constraint dropped.

    Boxes in (e, p): e the AN power at Eve (per unit noise, as a fraction of its largest
    value J_e + r_e), p Alice's AN fraction.  On a box every design has AN at Eve <= e_hi,
    signal power <= 1 - p_lo and AN at Bob >= the dual bound of :func:`_bob_an_lower` at
    (e_lo, p_hi) (the feasible (b, e) set grows with p), so the rate is at most the rate at
    those values.  Branch and bound with ``keep`` boxes split in four per round.
    """
    n = len(ch.a0)
    emax = (ch.je + ch.re)[:, None]
    g = np.arange(start) / start
    lo = np.tile(np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(1, -1, 2), (n, 1, 1))
    width = np.full(lo.shape, 1.0 / start)
    settled = np.zeros(n)
    for r in range(rounds + 1):
        hi = np.minimum(lo + width, 1.0)
        e_lo, e_hi = lo[..., 0] * emax, hi[..., 0] * emax
        p_lo, p_hi = lo[..., 1], hi[..., 1]
        sh = e_lo.shape
        b_lo = _bob_an_lower(ch, e_lo, p_hi, sh)
        reach = e_lo <= _e(ch.je, sh) + p_hi * _e(ch.re, sh)  # AN at Eve cannot exceed both MRT beams
        q = 1.0 - p_lo
        ub = _rate(q * _e(ch.a0, sh) / (1.0 + b_lo), q * _e(ch.b0, sh) / (1.0 + np.minimum(e_hi, _e(ch.je, sh) + p_hi * _e(ch.re, sh))),
                   _e(ch.c2a, sh))
        ub = np.where(reach, ub, 0.0)
        if r == rounds:
            break
        lo, width, settled = keep_and_split(ub, lo, width, keep, _QUARTERS, 0.5, settled)
    return _slack(np.maximum(settled, ub.max(axis=1)))


# --- the beams of a point of the families -------------------------------------------------------
def family_basis(h_to, h_avoid):
    """(phase, e1, e2) of the family from ``h_to`` (n, M) to the null at ``h_avoid``: e1 = u_to, e2 the
    unit part of u_avoid orthogonal to it, phase = e1^H u_avoid / |.| (the beams are
    cos(t) phase e1 - sin(t) e2)."""
    e1 = h_to / np.linalg.norm(h_to, axis=-1, keepdims=True)
    ub = h_avoid / np.linalg.norm(h_avoid, axis=-1, keepdims=True)
    c = np.sum(np.conj(e1) * ub, axis=-1)  # e1^H u_b
    perp = ub - c[:, None] * e1
    s = np.linalg.norm(perp, axis=-1)
    # parallel channels: any direction orthogonal to e1 (the family is then a power split)
    fallback = _orthogonal(e1)
    e2 = np.where((s > 1e-12)[:, None], perp / np.maximum(s, 1e-300)[:, None], fallback)
    phase = np.where(np.abs(c) > 1e-300, c / np.maximum(np.abs(c), 1e-300), 1.0)
    return phase, e1, e2


def _family_beam(h_to, h_avoid, angle, t_zf):
    """Unit beams (n, M) with |u_to^H x|^2 = cos^2(angle), |u_avoid^H x|^2 = sin^2(t_zf - angle)."""
    phase, e1, e2 = family_basis(h_to, h_avoid)
    return np.cos(angle)[:, None] * phase[:, None] * e1 - np.sin(angle)[:, None] * e2


def _orthogonal(e1):
    m = e1.shape[-1]
    basis = np.zeros_like(e1)
    basis[:, m - 1 if m > 1 else 0] = 1.0
    v = basis - np.sum(np.conj(e1) * basis, axis=-1, keepdims=True) * e1
    alt = np.zeros_like(e1)
    alt[:, 0] = 1.0
    v = np.where(np.linalg.norm(v, axis=-1, keepdims=True) > 1e-6, v,
                 alt - np.sum(np.conj(e1) * alt, axis=-1, keepdims=True) * e1)
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-300)


def _alice_beam(sc, ch: SlotChannels, x_b, x_e, q):
    """Alice's best signal beam (n, M) at noise factors x_b, x_e and power q P_a."""
    a = ch.h_ab * np.sqrt(sc.p_a_max_w * q / (sc.noise_bob_w * x_b))[:, None]
    b = ch.h_ae * np.sqrt(sc.p_a_max_w * q / (sc.noise_eve_w * x_e))[:, None]
    # the generalised eigenvector lies in span{a, b}: solve the 2 x 2 pencil there
    e1 = a / np.linalg.norm(a, axis=-1, keepdims=True)
    perp = b - np.sum(np.conj(e1) * b, axis=-1, keepdims=True) * e1
    s = np.linalg.norm(perp, axis=-1, keepdims=True)
    e2 = np.where(s > 1e-12 * np.linalg.norm(b, axis=-1, keepdims=True), perp / np.maximum(s, 1e-300), _orthogonal(e1))
    E = np.stack([e1, e2], axis=-1)  # (n, M, 2)
    a2 = np.einsum("nmi,nm->ni", np.conj(E), a)  # coordinates E^H a
    b2 = np.einsum("nmi,nm->ni", np.conj(E), b)
    eye = np.eye(2)[None]
    A = eye + a2[:, :, None] * np.conj(a2[:, None, :])
    B = eye + b2[:, :, None] * np.conj(b2[:, None, :])
    L = np.linalg.cholesky(B)
    Li = np.linalg.inv(L)
    C = Li @ A @ np.conj(np.swapaxes(Li, -1, -2))
    _, y = np.linalg.eigh(0.5 * (C + np.conj(np.swapaxes(C, -1, -2))))
    v2 = np.einsum("nji,nj->ni", np.conj(Li), y[..., :, -1])  # L^{-H} y
    v = np.einsum("nmi,ni->nm", E, v2)
    return np.sqrt(sc.p_a_max_w * q)[:, None] * v / np.linalg.norm(v, axis=-1, keepdims=True)


def beams_at(sc, ch: SlotChannels, u, w=None, p=None):
    """Transmitted beams of the family point (u, w, p) per slot: (w_a, w_j, R_r) in watts.

    ``w``/``p`` None: an SC slot (R_r = 0).  Jack's beam is zero without Jack.
    """
    n = len(ch.a0)
    u = np.asarray(u, float)
    w = np.zeros(n) if w is None else np.asarray(w, float)
    p = np.zeros(n) if p is None else np.asarray(p, float)
    t, tau = u * ch.t_zf, w * ch.tau_zf
    x_b = 1.0 + ch.jb * np.sin(ch.t_zf - t) ** 2 + p * ch.rb * np.sin(ch.tau_zf - tau) ** 2
    x_e = 1.0 + ch.je * np.cos(t) ** 2 + p * ch.re * np.cos(tau) ** 2
    q = 1.0 - p
    w_a = _alice_beam(sc, ch, x_b, x_e, q)
    if ch.h_je is None:
        w_j = np.zeros_like(w_a)
    else:
        w_j = np.sqrt(sc.p_j_max_w) * _family_beam(ch.h_je, ch.h_jb, t, ch.t_zf)
    r = _family_beam(ch.h_ae, ch.h_ab, tau, ch.tau_zf)
    R_r = (sc.p_a_max_w * p)[:, None, None] * (r[:, :, None] * np.conj(r[:, None, :]))
    return w_a, w_j, R_r
