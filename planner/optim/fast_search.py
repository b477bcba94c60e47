"""Trajectory search of the ``fast`` scheme on the beam-optimised rate R*(u_a, u_j).

R*_n is the best secrecy rate of slot n at the UAVs' positions (every beam optimised,
:mod:`planner.optim.fast_beams`).  By the envelope theorem its gradient is the partial
gradient of the rate at the optimal beams, which :func:`planner.optim.gradients.rate_and_gradients`
gives: the positions move without stale beams.

1. **Global: a dynamic programme on a lattice.**  Time is cut into at most
   ``MACRO_STEPS`` macro steps (every slot when N is small); each UAV's position at a macro
   step is a lattice cell, and a move is feasible when the cells are at most the distance
   V_max dt x (slots in the step) apart.  With the other UAV's macro path fixed, the best
   path of one UAV is exact on the lattice: backward values with a disk maximum filter,
   then a forward argmax.  Cells closer than d_min to the other UAV are excluded, and so are,
   under a geofence, the cells outside the fence shrunk by its margin
   (:func:`planner.geofence.planning_margin_m`): every macro path then stays inside, and so
   does its interpolation between macro steps (the shrunk region is convex).  Alice and Jack
   alternate (``DP_ROUNDS``).
2. **Continuous refinement** under the real constraints (speed, separation and the
   acceleration/jerk limits when set, :mod:`planner.optim.fast_socp`): the lattice path,
   interpolated to all slots, is projected onto the feasible set, then a trust-region SCA
   on R* moves both UAVs at once, accepting only steps that raise R*.

With several or uncertain Eves (``sc.robust_eve``) the refinement runs on the robust R*
(against every sample Eve); the lattice programme stays on the nominal R*, and the ``fast``
scheme starts the robust refinement from the nominal design's tracks instead.

Everything is deterministic: fixed lattices, fixed iteration counts, stable argmax.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..beams import covariance
from ..geofence import planning_margin_m
from .fast_beams import alice_side, beams_at, combine, jack_side, sc_optimum, slot_channels
from .fast_robust import robust_beams, robust_channels, robust_optimum
from .gradients import gain_and_gradient, rate_and_gradients

__all__ = ["slot_rates_star", "lattice_paths", "refine", "RefineResult", "MACRO_STEPS", "LATTICE_CELLS"]

MACRO_STEPS = 20  # macro steps of the lattice programme (at most N)
LATTICE_CELLS = 1200  # about this many lattice cells over the reachable area
# robust rate in the trajectory search: a coarser Jack grid and fewer Frank-Wolfe steps than the
# final beams (planner.schemes.fast uses robust_optimum's defaults at the kept tracks)
ROBUST_SEARCH = {"grid": 7, "zoom": 3, "steps": 6}
DP_ROUNDS = 1  # Alice with Jack's FHF path fixed, then Jack with Alice's new path fixed


def slot_rates_star(sc, alice_m, jack_m, grid: int = 33, golden_iter: int = 24):
    """R* per slot (n,) at positions (n, 2), and the optimal Jack parameter u (n,).

    With several Eves or an uncertainty disk (``sc.robust_eve``): the robust rate (against the
    strongest sample Eve) of :func:`planner.optim.fast_robust.robust_optimum`; ``u`` is then the
    design (family, u, Alice's unit beam) and the channels a :class:`RobustChannels`."""
    if sc.robust_eve:
        rc = robust_channels(sc, alice_m, jack_m)
        fam, u, w, r = robust_optimum(rc, **ROBUST_SEARCH)
        return r, (fam, u, w), rc
    ch = slot_channels(sc, alice_m, jack_m)
    u, r = sc_optimum(ch, grid, golden_iter)
    return r, u, ch


# --- 1. lattice programme ---------------------------------------------------------------------
@dataclass(frozen=True)
class _Lattice:
    origin: np.ndarray  # (2,) centre of cell (0, 0)
    h: float
    shape: tuple[int, int]

    @property
    def points(self) -> np.ndarray:
        i, j = np.meshgrid(np.arange(self.shape[0]), np.arange(self.shape[1]), indexing="ij")
        return self.origin + self.h * np.stack([i, j], axis=-1).reshape(-1, 2)


def _ellipse_box(start, end, reach):
    """Bounding box of {p : |p - start| + |p - end| <= reach} (the union of the reachable lenses)."""
    c = (start + end) / 2
    f = np.linalg.norm(end - start) / 2
    a = max(reach / 2, f)
    b = math.sqrt(max(a * a - f * f, 0.0))
    ux, uy = ((end - start) / (2 * f)) if f > 0 else (1.0, 0.0)
    half = np.array([math.hypot(a * ux, b * uy), math.hypot(a * uy, b * ux)])
    return c - half, c + half


def _lattice(sc) -> _Lattice:
    reach = sc.n_slots * sc.v_max_mps * sc.dt_s
    boxes = [_ellipse_box(np.asarray(s, float), np.asarray(e, float), reach)
             for s, e in ((sc.alice_start_m, sc.alice_end_m), (sc.jack_start_m, sc.jack_end_m))]
    lo = np.minimum(boxes[0][0], boxes[1][0])
    hi = np.maximum(boxes[0][1], boxes[1][1])
    area = float(np.prod(np.maximum(hi - lo, 1e-9)))
    h = max(math.sqrt(area / LATTICE_CELLS), 1e-3)
    shape = tuple(int(v) for v in np.floor((hi - lo) / h).astype(int) + 1)
    return _Lattice(lo, h, shape)


def _macro_slots(n_slots: int) -> np.ndarray:
    k = min(MACRO_STEPS, n_slots)
    return np.unique(np.round(np.linspace(0, n_slots, k + 1)).astype(int))


def _disk_offsets(radius_cells: float) -> np.ndarray:
    r = int(math.floor(radius_cells + 1e-9))
    i, j = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
    keep = i * i + j * j <= radius_cells * radius_cells + 1e-9
    return np.stack([i[keep], j[keep]], axis=1)


def _disk_max(V: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """max over offsets o of V[x + o] (-inf outside the grid): a maximum filter with a disk
    footprint, one shifted np.maximum per offset (tens of them), vectorised over the lattice."""
    H, W = V.shape
    out = np.full(V.shape, -np.inf)
    for di, dj in offsets:
        src = V[max(di, 0):H + min(di, 0), max(dj, 0):W + min(dj, 0)]
        dst = out[max(-di, 0):H + min(-di, 0), max(-dj, 0):W + min(-dj, 0)]
        np.maximum(dst, src, out=dst)
    return out


def _dp_one(sc, lat: _Lattice, sides: dict, macro: np.ndarray, who: str, other_macro: np.ndarray) -> np.ndarray | None:
    """The best macro path (K+1, 2) of ``who`` on the lattice with the other UAV's fixed.

    ``macro``: slot numbers of the macro steps (0 and N included); ``other_macro`` (K+1, 2);
    ``sides``: both UAVs' channel summaries on the lattice (computed once).
    Returns None when no lattice path keeps d_min (and stays inside the shrunk geofence).
    """
    pts = lat.points
    L, K = len(pts), len(macro) - 1
    d = sc.v_max_mps * sc.dt_s
    start = np.asarray(getattr(sc, f"{who}_start_m"), float)
    end = np.asarray(getattr(sc, f"{who}_end_m"), float)
    inner = other_macro[1:-1]  # (K-1, 2): the other UAV at macro steps 1..K-1
    mine = np.tile(pts, (K - 1, 1))
    theirs = np.repeat(inner, L, axis=0)
    cells, steps_i = np.tile(np.arange(L), K - 1), np.repeat(np.arange(K - 1), L)
    if who == "alice":
        ch = combine(sides["alice"], jack_side(sc, inner), cells, steps_i, channels=False)
    else:
        ch = combine(alice_side(sc, inner), sides["jack"], steps_i, cells, channels=False)
    _, r = sc_optimum(ch, grid=7, golden_iter=5)
    R = r.reshape(K - 1, L)
    weight = (macro[2:] - macro[:-2]) / 2.0  # slots each macro step stands for
    sep2 = np.sum((mine - theirs) ** 2, axis=1) + (sc.h_a_m - sc.h_j_m) ** 2
    ok = (sep2 >= sc.d_min_m**2 * (1 + 1e-9)).reshape(K - 1, L)
    if sc.geofence is not None:  # only cells inside the shrunk fence (the same mask at every macro step)
        ok &= (sc.geofence.outside_m(pts) <= -planning_margin_m(sc.geofence, sc.d_max_m))[None, :]
    val = np.where(ok, weight[:, None] * R, -np.inf)
    steps = np.diff(macro) * d  # reach of each macro step
    V = np.empty((K - 1, L))
    last = np.where(np.linalg.norm(pts - end, axis=1) <= steps[-1], val[-1], -np.inf)
    V[-1] = last
    for k in range(K - 3, -1, -1):
        nxt = _disk_max(V[k + 1].reshape(lat.shape), _disk_offsets(steps[k + 1] / lat.h)).ravel()
        V[k] = val[k] + nxt
    first = np.where(np.linalg.norm(pts - start, axis=1) <= steps[0], V[0], -np.inf)
    if not np.isfinite(first).any():
        return None
    idx = [int(np.argmax(first))]
    for k in range(1, K - 1):
        i0, j0 = np.divmod(idx[-1], lat.shape[1])
        off = _disk_offsets(steps[k] / lat.h)
        ii, jj = i0 + off[:, 0], j0 + off[:, 1]
        inside = (ii >= 0) & (ii < lat.shape[0]) & (jj >= 0) & (jj < lat.shape[1])
        cand = ii[inside] * lat.shape[1] + jj[inside]
        idx.append(int(cand[np.argmax(V[k][cand])]))
    return np.vstack([start, pts[idx], end])


def _interpolate(macro: np.ndarray, path: np.ndarray, n_slots: int) -> np.ndarray:
    n = np.arange(n_slots + 1)
    return np.stack([np.interp(n, macro, path[:, c]) for c in range(2)], axis=1)


def lattice_paths(sc, alice0: np.ndarray, jack0: np.ndarray):
    """Alternating lattice programmes from the tracks (N+1, 2); None if the lattice has no path.
    On R* against ``ground.eve_m`` (with several or uncertain Eves the ``fast`` scheme starts its
    robust search from the nominal design's tracks instead)."""
    lat = _lattice(sc)
    macro = _macro_slots(sc.n_slots)
    if len(macro) < 3:
        return None
    a_m, j_m = alice0[macro], jack0[macro]
    pts = lat.points
    sides = {"alice": alice_side(sc, pts), "jack": jack_side(sc, pts)}
    for _ in range(DP_ROUNDS):
        new = _dp_one(sc, lat, sides, macro, "alice", j_m)
        if new is None:
            return None
        a_m = new
        new = _dp_one(sc, lat, sides, macro, "jack", a_m)
        if new is None:
            return None
        j_m = new
    return _interpolate(macro, a_m, sc.n_slots), _interpolate(macro, j_m, sc.n_slots), {
        "lattice_cells": int(np.prod(lat.shape)), "lattice_step_m": lat.h, "macro_steps": int(len(macro) - 1)}


# --- 2. continuous refinement --------------------------------------------------------------------
@dataclass
class RefineResult:
    alice_m: np.ndarray
    jack_m: np.ndarray
    rate_bps_hz: float  # mean R* over the N slots
    iterations: int
    accepted: int


def _objective(sc, a, j):
    r, u, ch = slot_rates_star(sc, a[1:], j[1:])
    return float(np.mean(r)), u, ch


def refine(sc, prog, alice_m, jack_m, max_iter: int = 60, radius0: float = 0.5, tol: float = 1e-5) -> RefineResult:
    """Trust-region SCA on mean R* from feasible tracks (N+1, 2); ``prog`` a TrackProgram."""
    a, j = np.array(alice_m, float), np.array(jack_m, float)
    f, u, ch = _objective(sc, a, j)
    if prog.k == 0:
        return RefineResult(a, j, f, 0, 0)
    z = prog.pack(a, j)
    radius, it, accepted = radius0, 0, 0
    grad = None  # at the current point: kept over rejected steps (the point did not move)
    for it in range(1, max_iter + 1):
        if grad is None:
            if sc.robust_eve:
                w_a, w_j = robust_beams(sc, ch, *u[:2], u[2])
                ga, gj = robust_gradients(sc, a[1:], j[1:], covariance(w_a), covariance(w_j))
            else:
                w_a, w_j, _ = beams_at(sc, ch, u)
                _, ga, gj = rate_and_gradients(sc, a[1:], j[1:], covariance(w_a), covariance(w_j))
            D, k = prog.D, prog.k
            grad = D * np.concatenate([ga[:k, 0], ga[:k, 1], gj[:k, 0], gj[:k, 1]])
        z_new = prog.solve(z, grad, radius)
        if z_new is None:
            radius /= 2
            if radius < 1e-4:
                break
            continue
        a_new, j_new = prog.unpack(z_new)
        f_new, u_new, ch_new = _objective(sc, a_new, j_new)
        if f_new > f + 1e-9:
            gain = f_new - f
            z, a, j, f, u, ch = z_new, a_new, j_new, f_new, u_new, ch_new
            grad = None
            accepted += 1
            radius = min(radius * 1.5, 2.0)
            if gain < tol:
                break
        else:
            radius /= 2
            if radius < 1e-4:
                break
    return RefineResult(a, j, f, it, accepted)


ROBUST_SOFTMAX_BPS_HZ = 0.05  # temperature of the smooth max over sample Eves in the robust gradient


def robust_gradients(sc, alice_m, jack_m, W_a, W_j):
    """dR/du_a, dR/du_j (n, 2) of the robust rate (beams fixed): Bob's term minus a smooth max
    (softmax weights at ROBUST_SOFTMAX_BPS_HZ) of the sample Eves' leakages."""
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    k = beta / math.log(2)
    g_ab, dg_ab = gain_and_gradient(alice_m, sc.h_a_m, sc.bob_m, W_a, M, s, sc.alice_axis)
    g_jb, dg_jb = gain_and_gradient(jack_m, sc.h_j_m, sc.bob_m, W_j, M, s, sc.jack_axis)
    S_b, I_b = beta * g_ab, sc.noise_bob_w + sc.phi_jb * beta * g_jb
    grad_a = k * dg_ab / (I_b + S_b)[:, None]
    grad_j = k * sc.phi_jb * dg_jb * (1 / (I_b + S_b) - 1 / I_b)[:, None]
    leaks, ga_e, gj_e = [], [], []
    for p in sc.eve_samples_m:
        g_ae, dg_ae = gain_and_gradient(alice_m, sc.h_a_m, p, W_a, M, s, sc.alice_axis)
        g_je, dg_je = gain_and_gradient(jack_m, sc.h_j_m, p, W_j, M, s, sc.jack_axis)
        S_e, I_e = beta * g_ae, sc.noise_eve_w + sc.phi_je * beta * g_je
        leaks.append(np.log2(1 + S_e / I_e))
        ga_e.append(k * dg_ae / (I_e + S_e)[:, None])
        gj_e.append(k * sc.phi_je * dg_je * (1 / (I_e + S_e) - 1 / I_e)[:, None])
    leaks = np.stack(leaks, 1)
    wgt = np.exp((leaks - leaks.max(axis=1, keepdims=True)) / ROBUST_SOFTMAX_BPS_HZ)
    wgt /= wgt.sum(axis=1, keepdims=True)
    grad_a = grad_a - np.einsum("ns,snc->nc", wgt, np.stack(ga_e))
    grad_j = grad_j - np.einsum("ns,snc->nc", wgt, np.stack(gj_e))
    return grad_a, grad_j
