"""First-order Taylor models: rigorous enclosures of smooth functions over boxes (beyond the paper).

A Taylor model of f over the box ``c +- h`` (k variables, vectorised over leading axes) is
``(v, g, r)`` with

    f(x) in v + g . (x - c) + [-r, r]        for every x in the box,

so f's range over the box is ``v +- (|g| . h + r)``.  The coupled mission bound
(:mod:`planner.bound_mission`) encloses the secrecy rate over boxes of the two UAVs' positions
and of the beam parameters this way: unlike plain interval arithmetic, which bounds each
sub-expression (the distances to Bob and to Eve, the alignment of their channels) at its own
worst corner, a Taylor model keeps their correlation, so the enclosure of the rate is
``|grad f| h`` plus a second-order remainder instead of the sum of every term's worst case
(on case 1, boxes of 1 m: about 0.02 bps/Hz against 0.2).

Rules (``h`` the box's half-widths; ``R_a = |g_a| . h + r_a`` the radius of a's range):

* sums add v, g and r; a product gives ``v_a v_b + (v_a g_b + v_b g_a) . dx`` with remainder
  ``|v_a| r_b + |v_b| r_a + R_a R_b``;
* a smooth function f of one model: ``f(v) + f'(v) g . dx`` with remainder
  ``|f'(v)| r + max|f''| R^2 / 2`` (Taylor's theorem with f'' bounded over a's range; each function
  below states its bound of f'').

Every operation rounds in floating point; the caller adds a relative slack
(:data:`planner.optim.fast_beams.BOUND_SLACK` is 1e-9; the mission bound uses ``TM_SLACK``).
"""

from __future__ import annotations

import math

import numpy as np


__all__ = ["TM", "variable", "broadcast", "constant", "add", "sub", "mul", "scale", "shift", "inv", "inv_sqrt", "sqrt", "log2",
           "fejer", "dirichlet", "acos_abs", "cos2", "cos2_pos", "upper", "lower", "TM_SLACK"]

TM_SLACK = 1e-7  # relative slack on a Taylor-model bound (rounding of about a hundred operations)


class TM:
    """A Taylor model ``(v, g, r)`` over boxes of half-widths ``h`` (shared by every model of one
    computation): value at the centre (...), gradient at the centre (..., k), remainder >= 0 (...)."""

    __slots__ = ("v", "g", "r", "h", "_radius")

    def __init__(self, v, g, r, h):
        self.v, self.g, self.r, self.h = v, g, r, h
        self._radius = None

    @property
    def radius(self):
        """|g| . h + r: the largest distance of the model's values from v (computed once)."""
        if self._radius is None:
            self._radius = np.einsum("...k,...k->...", np.abs(self.g), self.h) + self.r
        return self._radius

    def take(self, idx, h=None) -> "TM":
        """The models at ``idx`` along the leading axis, over half-widths ``h`` (default: theirs)."""
        return TM(self.v[idx], self.g[idx], self.r[idx], self.h[idx] if h is None else h)

    @property
    def lo(self):
        return self.v - self.radius

    @property
    def hi(self):
        return self.v + self.radius


def variable(c, h, i: int) -> TM:
    """The coordinate x_i over boxes with centres ``c`` (..., k) and half-widths ``h`` (..., k)."""
    c = np.asarray(c, float)
    g = np.zeros(np.broadcast_shapes(c.shape, np.shape(h)))
    g[..., i] = 1.0
    return TM(c[..., i] + 0.0 * g[..., i], g, np.zeros(g.shape[:-1]), h)


def broadcast(a: TM, shape) -> TM:
    """a over a leading shape ``shape`` (copies)."""
    k = a.g.shape[-1]
    return TM(np.broadcast_to(a.v, shape).copy(), np.broadcast_to(a.g, tuple(shape) + (k,)).copy(),
              np.broadcast_to(a.r, shape).copy(), np.broadcast_to(a.h, tuple(shape) + (k,)).copy())


def constant(value, like: TM) -> TM:
    """A constant (array) with ``like``'s shape and box."""
    v = np.broadcast_to(np.asarray(value, float), like.v.shape).copy()
    return TM(v, np.zeros_like(like.g), np.zeros_like(v), like.h)


def _h(a: TM, b: TM):
    """The half-widths of a model of both: each model's own dimensions (a model of Alice's position has
    zero half-widths in Jack's, and zero gradient there), so the union is the larger of the two."""
    return a.h if a.h is b.h else np.maximum(a.h, b.h)


def add(a: TM, b: TM) -> TM:
    return TM(a.v + b.v, a.g + b.g, a.r + b.r, _h(a, b))


def sub(a: TM, b: TM) -> TM:
    return TM(a.v - b.v, a.g - b.g, a.r + b.r, _h(a, b))


def scale(a: TM, k) -> TM:
    """k a for a constant (array) k."""
    k = np.asarray(k, float)
    return TM(k * a.v, k[..., None] * a.g, np.abs(k) * a.r, a.h)


def shift(a: TM, k) -> TM:
    """a + k for a constant (array) k."""
    return TM(a.v + k, a.g, a.r, a.h)


def mul(a: TM, b: TM) -> TM:
    ra, rb = a.radius, b.radius
    return TM(a.v * b.v, a.v[..., None] * b.g + b.v[..., None] * a.g,
              np.abs(a.v) * b.r + np.abs(b.v) * a.r + ra * rb, _h(a, b))


def _compose(a: TM, f0, f1, f2max) -> TM:
    """f(a) from f(v), f'(v) and max |f''| over a's range (inf: a void model)."""
    R = a.radius
    with np.errstate(invalid="ignore"):
        r = np.abs(f1) * a.r + 0.5 * f2max * R * R
    return TM(f0, f1[..., None] * a.g, np.where(np.isnan(r), np.inf, r), a.h)


def _positive_lo(a: TM, what: str, floor=None):
    """The least value of a's range, at least ``floor`` (a bound known from the model: x_e >= 1, say).

    Where the range reaches 0 the model is void: its lower end is returned as 0, so the remainder of the
    composed model is infinite and every bound built on it is +inf (the caller keeps another bound)."""
    lo = a.lo if floor is None else np.maximum(a.lo, floor)
    return np.where(lo > 0, lo, 0.0)


def inv(a: TM, floor=None) -> TM:
    """1 / a (a > 0 on the box): f'' = 2 / y^3 <= 2 / lo^3."""
    lo = _positive_lo(a, "inv", floor)
    return _compose(a, 1.0 / a.v, -1.0 / a.v**2, 2.0 / lo**3)


def inv_sqrt(a: TM, floor=None) -> TM:
    """a^(-1/2) (a > 0): f'' = 3/4 y^(-5/2)."""
    lo = _positive_lo(a, "inv_sqrt", floor)
    s = np.sqrt(a.v)
    return _compose(a, 1.0 / s, -0.5 / (a.v * s), 0.75 * lo**-2.5)


def sqrt(a: TM, floor=None) -> TM:
    """sqrt(a) (a > 0): |f''| = 1/4 y^(-3/2)."""
    lo = _positive_lo(a, "sqrt", floor)
    s = np.sqrt(a.v)
    return _compose(a, s, 0.5 / s, 0.25 * lo**-1.5)


def log2(a: TM, floor=None) -> TM:
    """log2(a) (a > 0): |f''| = 1 / (y^2 ln 2)."""
    lo = _positive_lo(a, "log2", floor)
    k = 1.0 / math.log(2.0)
    return _compose(a, np.log2(a.v), k / a.v, k / lo**2)


def fejer(a: TM, antennas: int, spacing: float) -> TM:
    """The alignment F(Delta) = |sum_i exp(j 2 pi s i Delta)|^2 / M^2 of two ULA steering vectors whose
    cos(theta) differ by Delta: the cosine series (1/M^2)[M + 2 sum_k (M - k) cos(2 pi s k Delta)], so
    |F''| <= (2/M^2) sum_k (M - k) (2 pi s k)^2 everywhere."""
    M = antennas
    if M == 1:
        return constant(1.0, a)
    k = np.arange(1, M)
    w = 2 * np.pi * spacing * k
    x = a.v[..., None] * w
    f0 = (M + 2 * np.sum((M - k) * np.cos(x), axis=-1)) / M**2
    f1 = -2 * np.sum((M - k) * w * np.sin(x), axis=-1) / M**2
    f2 = 2 * float(np.sum((M - k) * w**2)) / M**2
    return _compose(a, np.clip(f0, 0.0, 1.0), f1, f2)


def dirichlet(delta, antennas: int, spacing: float):
    """g(Delta) = (1/M) sum_i cos((M - 1 - 2i) pi s Delta) (real; |g|^2 = F), its derivative and the bound of
    |g''| = (1/M) sum_i ((M - 1 - 2i) pi s)^2."""
    M = antennas
    m = (M - 1 - 2 * np.arange(M)) * np.pi * spacing
    x = np.asarray(delta, float)[..., None] * m
    return np.mean(np.cos(x), axis=-1), -np.mean(m * np.sin(x), axis=-1), float(np.mean(m * m))


def acos_abs(a: TM, antennas: int, spacing: float) -> TM:
    """phi = acos(|g(Delta)|) in [0, pi/2] (Jack's family: sin^2(t_zf) = g^2 = F, phi = pi/2 - t_zf).

    Where g keeps its sign and |g| < 1 over the box, phi is smooth: composed through g (a trigonometric
    polynomial, |g''| bounded) and acos (f'' = -y / (1 - y^2)^(3/2)).  Elsewhere phi is only Lipschitz:
    by the Bernstein-Szego inequality g'^2 + (M-1)^2 (pi s)^2 g^2 <= (M-1)^2 (pi s)^2 for the degree M-1
    polynomial g in pi s Delta, |d phi / d Delta| <= (M - 1) pi s, so phi lies within (M - 1) pi s times
    the radius of Delta's range of phi(centre) (a model with zero gradient)."""
    M = antennas
    if M == 1:
        return constant(0.0, a)
    g0, g1, g2 = dirichlet(a.v, M, spacing)
    R = a.radius
    gm = TM(g0, g1[..., None] * a.g, np.abs(g1) * a.r + 0.5 * g2 * R * R, a.h)  # g(Delta)
    sign = np.where(g0 >= 0, 1.0, -1.0)
    absg = TM(sign * gm.v, sign[..., None] * gm.g, gm.r, a.h)
    lo, hi = absg.lo, absg.hi
    smooth = (lo > 1e-9) & (hi < 1 - 1e-9)
    y0 = np.clip(absg.v, 0.0, 1.0)
    ymax = np.clip(np.maximum(np.abs(lo), np.abs(hi)), 0.0, 1 - 1e-9)
    f1 = -1.0 / np.sqrt(np.maximum(1 - y0 * y0, 1e-300))
    f2 = ymax / np.maximum(1 - ymax * ymax, 1e-300) ** 1.5
    sm = _compose(absg, np.arccos(y0), np.where(smooth, f1, 0.0), np.where(smooth, f2, 0.0))
    lip = (M - 1) * np.pi * spacing * R
    r = np.where(smooth, sm.r, lip)
    g = np.where(smooth[..., None], sm.g, 0.0)
    return TM(np.arccos(y0), g, r, a.h)


def cos2(a: TM) -> TM:
    """cos^2(a): f'' = -2 cos(2y), |f''| <= 2."""
    return _compose(a, np.cos(a.v) ** 2, -np.sin(2 * a.v), 2.0)


def cos2_pos(a: TM) -> TM:
    """cos^2(a) for a <= pi/2, 0 beyond (a >= 0): C^1, |f''| <= 2."""
    v = a.v
    return _compose(a, np.where(v < np.pi / 2, np.cos(v) ** 2, 0.0), np.where(v < np.pi / 2, -np.sin(2 * v), 0.0), 2.0)


def upper(a: TM):
    """The model's upper bound over its box (with the rounding slack)."""
    hi = a.hi
    return hi + TM_SLACK * np.maximum(np.abs(hi), 1.0)


def lower(a: TM):
    lo = a.lo
    return lo - TM_SLACK * np.maximum(np.abs(lo), 1.0)


def asin_sqrt(a: TM) -> TM:
    """asin(sqrt(a)) for a in (0, 1) over the box: f' = 1 / (2 sqrt(y (1 - y))), f'' = (2y - 1) / (4 (y (1 - y))^1.5)
    (void where the range reaches 0 or 1)."""
    lo, hi = a.lo, a.hi
    ok = (lo > 0) & (hi < 1)
    y = np.clip(a.v, 1e-300, 1 - 1e-16)
    yl, yh = np.clip(lo, 1e-300, 1 - 1e-16), np.clip(hi, 1e-300, 1 - 1e-16)
    m = np.minimum(yl * (1 - yl), yh * (1 - yh))  # y (1 - y) is least at an end of the range
    f2 = np.where(ok, np.maximum(np.abs(2 * yl - 1), np.abs(2 * yh - 1)) / (4 * m**1.5), np.inf)
    return _compose(a, np.arcsin(np.sqrt(y)), 0.5 / np.sqrt(y * (1 - y)), f2)


def sin2_pos(a: TM) -> TM:
    """sin^2(a) for a >= 0, 0 for a < 0 (a in [-pi/2, pi/2]): C^1, |f''| <= 2."""
    v = a.v
    return _compose(a, np.where(v > 0, np.sin(v) ** 2, 0.0), np.where(v > 0, np.sin(2 * v), 0.0), 2.0)


def half_one_plus_sqrt_one_minus(a: TM) -> TM:
    """(1 + sqrt(1 - a)) / 2 for a in [0, 1): f' = -1 / (4 sqrt(1 - y)), |f''| = 1 / (8 (1 - y)^1.5)."""
    hi = a.hi
    ok = hi < 1
    y = np.clip(a.v, 0.0, 1 - 1e-16)
    f2 = np.where(ok, 1.0 / (8 * np.clip(1 - hi, 1e-300, None) ** 1.5), np.inf)
    return _compose(a, (1 + np.sqrt(1 - y)) / 2, -0.25 / np.sqrt(1 - y), f2)
