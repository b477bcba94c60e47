"""The coupled mission bound: branch and bound over both UAVs' trajectories (beyond the paper).

No feasible design of the mission -- any tracks meeting (1)-(3) and the dynamics limits, any beams, any
N_s = K delta_ns sensing slots -- has a higher ASR than :func:`coupled_bound`.  The argument:

1. **Reachable sets.**  At slot n a UAV is within r_s(n) of its start and r_e(N - n) of its end: n D
   (D = V_max dt) for the speed limit (2); with ``uav.a_max_mps2``/``j_max_mps3`` the reach of a
   spline that starts and ends at rest is smaller (:func:`reach_radii`).  Slot N is the end point.
2. **Leaves** (:class:`planner.bound_slot.Leaves`): each slot's pairs of positions cut into an Alice
   box times a Jack box, each with a rigorous bound of the slot's best rate over every beam
   (:func:`planner.bound_rate.leaf_bounds`: Taylor models where they are tight, intervals elsewhere).
   Leaves lie in *cell pairs* of a coarse grid of each UAV's lens; a cell pair's value is its largest
   leaf bound.
3. **The box graph.**  A path takes one cell pair per slot; consecutive cells of a UAV must be within D
   of each other (their nearest points), the first within D of the start.  Every feasible trajectory
   pair runs through such a path, slot by slot inside its cell pairs, so the best path value bounds the
   sum of the slot rates (dynamic programming over sparse move lists, Alice's and Jack's moves maximised
   one after the other).
4. **Sensing slots** (Lagrange multiplier lambda >= 0 on their number): a slot is worth
   max(SC value, SCS value - lambda), plus lambda N_s once; SCS values drop the sensing constraint
   (54b) and allow a sensing covariance as Alice's AN, so they are at least the SC values and "at most
   N_s sensing slots" is the same bound as "exactly N_s".  Every lambda gives a bound; the least over a
   golden-section search is kept.
5. **Refinement** (anytime): the leaves with the highest bounds on the best paths are split in four (the
   wider of the two UAV boxes);
   the bound after every round is valid, and the least is reported.

A mission of more than :data:`MAX_DP_SLOTS` slots is bounded over groups of consecutive slots (each
over the union of its slots' reachable sets; the sensing slots go to the groups with the largest
gains), which a long mission's optimum -- hovering at the best spot -- nearly attains.

Deterministic: the default budget counts leaves, not seconds; a time budget
(``solver.certify_time_s``) stops at the end of a round and is recorded as such.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .bound_slot import Leaves, lens_cells

__all__ = ["coupled_bound", "CoupledBound", "reach_radii", "GRID", "LEAF_BUDGET", "MAX_DP_SLOTS"]

GRID = 5  # starting cells per lens side
LEAF_BUDGET = 170_000  # leaves bounded before the search stops (deterministic budget; about 110 s on case 1, 2 cores)
SPLIT_PER_SLOT = 48  # leaves split per slot and round
MAX_DP_SLOTS = 120  # longer missions: groups of slots, no box graph
GROUPS = 120
SLACK = 1e-7  # relative, on the final value (rounding of the Taylor models and the sums)
_REL = 1e-9


@dataclass
class CoupledBound:
    """Result of :func:`coupled_bound`: the bound of the ASR and how it was obtained."""

    value_bps_hz: float
    history: list = field(default_factory=list)  # [(leaves bounded, bound)] after every round
    rounds: int = 0
    leaves: int = 0
    stopped: str = ""
    time_s: float = 0.0
    grouped: bool = False


# --- reachable sets ---------------------------------------------------------------------------------
def reach_radii(sc, uav: str, n_max: int) -> np.ndarray:
    """(n_max + 1,) the farthest a UAV can be from its start after n = 0..n_max slots (time reversal: from
    its end, with the end velocity).  Speed alone: n D.  With acceleration/jerk limits, a C2 cubic
    spline through the slot points (planner.dynamics) obeys, with a_k its knot accelerations,

        u_{k+1} - 2 u_k + u_{k-1} = h^2 (a_{k-1} + 4 a_k + a_{k+1}) / 6,   |a_k| <= a_max,
        |a_{k+1} - a_k| <= j_max h,     a(0) = 0,  v(0) = v_start,

    (the reference continues at constant velocity before 0, so u_{-1} = u_0 - h v_start and a_{-1} = 0).
    The chords s_k = |u_k - u_{k-1}| then satisfy s_{k+1} <= min(D, s_k + |d_k|) with
    |d_k| <= h^2 (A_{k-1} + 4 A_k + A_{k+1}) / 6, A_k the largest |a_k| allowed by a(0) = 0 and the
    jerk limit (A_k = min(a_max, k j_max h)); the reach is the sum of the largest chords."""
    from .dynamics import limits_for

    lim = limits_for(sc, uav)
    h, V = sc.dt_s, sc.v_max_mps
    D = V * h
    n = np.arange(n_max + 1)
    if not lim.limited:
        return n * D
    a_max = math.inf if lim.a_max_mps2 is None else lim.a_max_mps2
    j_max = math.inf if lim.j_max_mps3 is None else lim.j_max_mps3
    k = np.arange(n_max + 2)
    A = np.minimum(a_max, k * j_max * h)  # |a_k| <= A_k (a_0 = 0)
    A[0] = 0.0
    out = np.zeros(n_max + 1)
    s = float(np.linalg.norm(lim.v_start_mps)) * h  # the chord before the start
    for m in range(1, n_max + 1):
        a_prev = A[m - 2] if m >= 2 else 0.0
        dk = h * h * (a_prev + 4 * A[m - 1] + A[m]) / 6
        s = min(D, s + dk)
        out[m] = out[m - 1] + s
    return np.minimum(out, n * D) * (1 + _REL) + 1e-9


def _discs(sc, uav: str, first, last):
    """Per slot group: the discs ((centre, radius), ...) a UAV at any slot of the group meets."""
    N = sc.n_slots
    start = np.asarray(getattr(sc, f"{uav}_start_m"), float)
    end = np.asarray(getattr(sc, f"{uav}_end_m"), float)
    r_start = reach_radii(sc, uav, N)
    # time reversal: the end velocity plays the start's part
    rev = _reversed(sc, uav)
    r_end = reach_radii(rev, uav, N)
    return [[(start, r_start[b]), (end, r_end[N - a])] for a, b in zip(first, last)]


class _Rev:
    """A scenario seen backwards in time (for the reach from the end): start and end swapped."""

    def __init__(self, sc, uav):
        self._sc, self._uav = sc, uav

    def __getattr__(self, name):
        if name == f"{self._uav}_start_velocity_mps":
            return -np.asarray(getattr(self._sc, f"{self._uav}_end_velocity_mps"), float)
        return getattr(self._sc, name)


def _reversed(sc, uav):
    return _Rev(sc, uav)


def _groups(n_slots: int):
    if n_slots <= MAX_DP_SLOTS:
        first = np.arange(1, n_slots + 1)
    else:
        first = 1 + (np.arange(GROUPS) * n_slots) // GROUPS
    last = np.append(first[1:] - 1, n_slots)
    return first, last


# --- the box graph ----------------------------------------------------------------------------------
def _adjacency(lo0, hi0, lo1, hi1, D: float) -> np.ndarray:
    """(m0, m1) 0 where the cells' nearest points are at most D apart, -inf elsewhere."""
    gap = np.maximum(0.0, np.maximum(lo1[None, :, :] - hi0[:, None, :], lo0[:, None, :] - hi1[None, :, :]))
    ok = np.einsum("...k,...k->...", gap, gap) <= (D * (1 + _REL)) ** 2
    return np.where(ok, 0.0, -np.inf)


def _maxplus(F, E):
    """out[b, j] = max_a F[a, j] + E[a, b]."""
    return np.max(F[:, None, :] + E[:, :, None], axis=0)


class _Edges:
    """The moves of one UAV from the cells of one slot to those of the next (nearest points at most D
    apart), as sparse lists sorted by target cell and by source cell."""

    def __init__(self, lo0, hi0, lo1, hi1, D: float):
        src, dst = [], []
        step = max(1, 4_000_000 // max(1, len(lo1)))
        for a in range(0, len(lo0), step):
            ok = _adjacency(lo0[a:a + step], hi0[a:a + step], lo1, hi1, D) == 0.0
            i, j = np.nonzero(ok)
            src.append(i + a), dst.append(j)
        src, dst = np.concatenate(src), np.concatenate(dst)
        self.m0, self.m1 = len(lo0), len(lo1)
        o = np.lexsort((src, dst))
        self.fwd = (src[o], *_segments(dst[o], self.m1))
        o = np.lexsort((dst, src))
        self.bwd = (dst[o], *_segments(src[o], self.m0))


def _segments(keys, m):
    """(segment starts, the keys that have a segment) of sorted ``keys`` in 0..m-1."""
    if not len(keys):
        return np.zeros(0, int), np.zeros(0, int)
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    return starts, keys[starts]


def _gather_max(F, move, axis: int, m_out: int):
    """out[.., b, ..] = max over moves (a -> b) of F[.., a, ..] along ``axis`` (-inf where b has none)."""
    src, starts, have = move
    shape = list(F.shape)
    shape[axis] = m_out
    out = np.full(shape, -np.inf)
    if not len(src):
        return out
    G = np.take(F, src, axis=axis)
    red = np.maximum.reduceat(G, starts, axis=axis)
    if axis == 0:
        out[have] = red
    else:
        out[:, have] = red
    return out


class _Graph:
    """The box graph over the cells of every slot (module docstring, 3): per slot and UAV the moves
    from the previous slot's cells (the start point before slot 1); rebuilt for the slots whose cells
    were cut."""

    def __init__(self, sc, cells_a, cells_j):
        self.D = sc.v_max_mps * sc.dt_s
        self.cells_a, self.cells_j = cells_a, cells_j
        self.sa = np.asarray(sc.alice_start_m, float)[None]
        self.sj = np.asarray(sc.jack_start_m, float)[None]
        self.Ea = [None] * len(cells_a)
        self.Ej = [None] * len(cells_j)
        self.update(range(len(cells_a)))

    def update(self, slots) -> None:
        """Rebuild the moves into and out of ``slots`` (their cells changed)."""
        steps = set()
        for s in slots:
            steps.add(s)
            if s + 1 < len(self.cells_a):
                steps.add(s + 1)
        for i in sorted(steps):
            pa = (self.sa, self.sa) if i == 0 else self.cells_a[i - 1]
            pj = (self.sj, self.sj) if i == 0 else self.cells_j[i - 1]
            self.Ea[i] = _Edges(*pa, *self.cells_a[i], self.D)
            self.Ej[i] = _Edges(*pj, *self.cells_j[i], self.D)

    def solve(self, nodes, through: bool = False):
        N = len(nodes)
        F = [None] * N
        F[0] = nodes[0] + _gather_max(_gather_max(np.zeros((1, 1)), self.Ej[0].fwd, 1, nodes[0].shape[1]),
                                      self.Ea[0].fwd, 0, nodes[0].shape[0])
        for i in range(1, N):
            G = _gather_max(F[i - 1], self.Ej[i].fwd, 1, nodes[i].shape[1])  # Jack's move
            F[i] = nodes[i] + _gather_max(G, self.Ea[i].fwd, 0, nodes[i].shape[0])  # then Alice's
        best = float(np.max(F[N - 1]))
        if not through:
            return best, None
        B = [None] * N
        B[N - 1] = nodes[N - 1]
        for i in range(N - 2, -1, -1):
            G = _gather_max(B[i + 1], self.Ea[i + 1].bwd, 0, nodes[i].shape[0])
            B[i] = nodes[i] + _gather_max(G, self.Ej[i + 1].bwd, 1, nodes[i].shape[1])
        return best, [F[i] + B[i] - nodes[i] for i in range(N)]


def _golden_min(f, lo: float, hi: float, iters: int = 24):
    """Least value found of a convex f on [lo, hi] (deterministic golden-section search; every value
    f(x) is a valid bound, so the least evaluated is kept)."""
    g = (math.sqrt(5) - 1) / 2
    a, b = lo, hi
    x1, x2 = b - g * (b - a), a + g * (b - a)
    f1, f2 = f(x1), f(x2)
    best = min((f(lo), lo), (f1, x1), (f2, x2))
    for _ in range(iters):
        if f1 <= f2:
            b, x2, f2 = x2, x1, f1
            x1 = b - g * (b - a)
            f1 = f(x1)
        else:
            a, x1, f1 = x1, x2, f2
            x2 = a + g * (b - a)
            f2 = f(x2)
        best = min(best, (f1, x1), (f2, x2))
    return best


# --- the bound --------------------------------------------------------------------------------------
def coupled_bound(sc, incumbent_bps_hz=None, target_gap=None, leaf_budget: int | None = None,
                  time_budget_s=None, log=None) -> CoupledBound:
    """Upper bound of the ASR of every feasible design of ``sc`` (module docstring), at the paper's Eve.

    Refinement stops when the relative gap to ``incumbent_bps_hz`` (the best plan's ASR) is at most
    ``target_gap``, when ``leaf_budget`` leaves have been bounded, or (if set) after ``time_budget_s``
    seconds at the end of a round -- whichever comes first.  ``log(line)`` gets one line per round."""
    t0 = time.perf_counter()
    leaf_budget = LEAF_BUDGET if leaf_budget is None else leaf_budget
    N = sc.n_slots
    first, last = _groups(N)
    grouped = N > MAX_DP_SLOTS
    size = (last - first + 1).astype(float)
    discs_a, discs_j = _discs(sc, "alice", first, last), _discs(sc, "jack", first, last)
    grid = 1 if grouped else GRID
    cells_a = [lens_cells(d, grid if n < N else 1) for d, n in zip(discs_a, last)]
    cells_j = [lens_cells(d, grid if n < N else 1) for d, n in zip(discs_j, last)]
    Ns = sc.n_sensing
    leaves = Leaves(sc, cells_a, cells_j, discs_a, discs_j, kinds=(0, 1) if Ns else (0,))
    caps = _decoupled_caps(sc, first, last)
    graph = None if grouped else _Graph(sc, cells_a, cells_j)
    out = CoupledBound(math.inf, grouped=grouped)
    while True:
        value, through, nodes, lam = _evaluate(leaves, graph, size, Ns, caps)
        value = value / N * (1 + SLACK)
        out.rounds += 1
        out.value_bps_hz = min(out.value_bps_hz, value)
        out.history.append((leaves.modelled, out.value_bps_hz))
        if log:
            log(f"[certify] round {out.rounds}: bound {out.value_bps_hz:.4f} bps/Hz, {leaves.modelled} leaves, "
                f"{time.perf_counter() - t0:.1f} s")
        if incumbent_bps_hz is not None and target_gap is not None and \
                out.value_bps_hz - incumbent_bps_hz <= target_gap * incumbent_bps_hz:
            out.stopped = "target"
            break
        if leaves.modelled >= leaf_budget:
            out.stopped = "budget"
            break
        if time_budget_s is not None and time.perf_counter() - t0 >= time_budget_s:
            out.stopped = "time"
            break
        pick = _to_split(leaves, through, nodes, lam)
        if not len(pick):
            out.stopped = "converged"
            break
        leaves.split(pick)
    out.leaves = leaves.size
    out.time_s = time.perf_counter() - t0
    return out


def _finite(x, f):
    x = x[np.isfinite(x)]
    return f(x) if x.size else 0.0


def _decoupled_caps(sc, first, last):
    """(SC, SCS) per slot group: the slot-decoupled bounds of :mod:`planner.certificate` (each a valid
    bound of every slot of the group on its own), which cap the leaves' values."""
    from .certificate import _mission_slot_bounds, _per_slot

    sc_b, scs_b = _mission_slot_bounds(sc, np.broadcast_to(np.asarray(sc.eve_m, float), (len(_cert_groups(sc)), 2)))
    sc_b, scs_b = _per_slot(sc_b, sc.n_slots), _per_slot(scs_b, sc.n_slots)
    # a group's cap: the largest over its slots (every slot of the group is bounded by it)
    return (np.array([sc_b[a - 1:b].max() for a, b in zip(first, last)]),
            np.array([np.maximum(scs_b, sc_b)[a - 1:b].max() for a, b in zip(first, last)]))


def _cert_groups(sc):
    from .certificate import _slot_groups

    return _slot_groups(sc.n_slots)


def _evaluate(leaves: Leaves, graph, size, Ns: int, caps):
    """(bound of the sum of the slot rates, through-values per cell pair, node values per cell pair,
    lambda); groups: (bound, None, None, 0)."""
    S = leaves.S
    cap0, cap1 = caps
    if graph is None:  # groups: each slot of a group at the group's largest leaf
        sc_v = np.minimum(leaves.slot_max(0), cap0)
        if not Ns:
            return float(np.sum(size * sc_v)), None, None, 0.0
        gain = np.maximum(np.minimum(leaves.slot_max(1), cap1) - sc_v, 0.0)
        per_slot = np.repeat(gain, size.astype(int))
        return float(np.sum(size * sc_v) + np.sum(np.sort(per_slot)[::-1][:Ns])), None, None, 0.0
    v0 = [np.minimum(leaves.cell_values(s, 0), cap0[s]) for s in range(S)]
    if not Ns:
        val, through = graph.solve(v0, through=True)
        return val, through, v0, 0.0
    v1 = [np.minimum(leaves.cell_values(s, 1), cap1[s]) for s in range(S)]

    def nodes(lam):
        return [np.maximum(a, b - lam) for a, b in zip(v0, v1)]

    lam_hi = max(max(_finite(b, np.max) for b in v1) - min(_finite(a, np.min) for a in v0), 0.0) + 1.0
    val, lam = _golden_min(lambda x: graph.solve(nodes(x))[0] + x * Ns, 0.0, lam_hi)
    nd = nodes(lam)
    _, through = graph.solve(nd, through=True)
    return val, through, nd, lam


def _to_split(leaves: Leaves, through, nodes, lam: float) -> np.ndarray:
    """Per slot, the SPLIT_PER_SLOT leaves of highest path value: through the leaf's cell pair, with the
    leaf's own bound in place of the cell pair's (groups: the leaf's bound)."""
    d = leaves.d
    wide = (np.max(d["ahi"] - d["alo"], axis=1) > 1e-3) | (np.max(d["jhi"] - d["jlo"], axis=1) > 1e-3)
    score = d["bound"] - np.where(d["kind"] == 1, lam, 0.0)
    if through is not None:
        for s in range(leaves.S):
            m = np.flatnonzero(d["slot"] == s)
            ca, cj = d["ca"][m], d["cj"][m]
            score[m] = through[s][ca, cj] - nodes[s][ca, cj] + score[m]
    score = np.where(wide & np.isfinite(score), score, -np.inf)
    order = np.lexsort((-score, d["slot"]))
    start = np.searchsorted(d["slot"][order], np.arange(leaves.S))
    rank = np.arange(leaves.size) - np.repeat(start, np.diff(np.append(start, leaves.size)))
    return order[(rank < SPLIT_PER_SLOT) & np.isfinite(score[order])]
