"""Leaves of the coupled mission bound: per slot, a partition of both UAVs' position pairs (beyond the paper).

For every slot n the positions Alice and Jack can occupy form X_n (each UAV in its lens: within reach of
its start after n slots and of its end in the remaining N - n; pairs closer than d_min left out).
:class:`Leaves` keeps, per slot and per kind of slot (SC; SCS, where a sensing covariance may serve as
Alice's AN), a partition of X_n into *leaves*: an Alice box times a Jack box, each with a rigorous
bound of the slot's best rate over it (:func:`planner.bound_rate.leaf_bounds`).  Every leaf lies in
one *cell pair*: the slot's starting grid cut each UAV's lens into cells, and leaves are refinements of
(Alice cell, Jack cell) pairs, so the box graph of :mod:`planner.bound_mission` can link cells of
consecutive slots.  :meth:`Leaves.split` replaces leaves by their four children (the wider UAV box cut in four);
a child's bound is at most its parent's.  Vectorised over all leaves of all slots.
"""

from __future__ import annotations

import numpy as np

from .bound_rate import leaf_bounds

__all__ = ["Leaves", "lens_cells", "meets_disc"]

_REL = 1e-9
SPLIT_BOTH = False  # True: a split cuts both UAVs' boxes (sixteen children), else the wider one (four)


def meets_disc(lo, hi, centre, radius):
    """Boxes (.., 2) that may hold a point within ``radius`` of ``centre`` (their nearest point does)."""
    near = np.clip(np.asarray(centre, float), lo, hi)
    return np.linalg.norm(near - centre, axis=-1) <= radius * (1 + _REL) + 1e-9


def lens_cells(discs, grid: int):
    """Cells (lo, hi) (m, 2) covering the lens of ``discs`` ((centre, radius), ...): its bounding box
    cut into squares of its longer side / ``grid``, those missing a disc dropped.  A lens of radius 0
    (the end point) is one degenerate cell."""
    lo = np.max([np.asarray(c, float) - r for c, r in discs], axis=0)
    hi = np.min([np.asarray(c, float) + r for c, r in discs], axis=0)
    hi = np.maximum(hi, lo)
    w = float(np.max(hi - lo)) / grid
    if w <= 1e-9:
        mid = (lo + hi) / 2
        return mid[None].copy(), mid[None].copy()
    n = [max(1, int(np.ceil((hi - lo)[k] / w - 1e-9))) for k in (0, 1)]
    ix, iy = np.meshgrid(np.arange(n[0]), np.arange(n[1]), indexing="ij")
    blo = lo + w * np.stack([ix.ravel(), iy.ravel()], axis=1)
    bhi = np.minimum(blo + w, hi)
    keep = np.ones(len(blo), bool)
    for c, r in discs:
        keep &= meets_disc(blo, bhi, c, r)
    return blo[keep], bhi[keep]


class Leaves:
    """The leaves of S slots (module docstring).

    ``cells_a[s]``, ``cells_j[s]``: (lo, hi) of slot s's cells; ``discs_a[s]``, ``discs_j[s]``: the discs
    each UAV's position must meet; ``kinds``: 0 = SC, 1 = SCS (both bounded when the mission senses)."""

    def __init__(self, sc, cells_a, cells_j, discs_a, discs_j, kinds=(0,), eve=None):
        self.sc = sc
        self.eve = np.asarray(sc.eve_m if eve is None else eve, float)
        self.cells_a, self.cells_j = cells_a, cells_j
        self.discs_a, self.discs_j = discs_a, discs_j
        self.S = len(cells_a)
        self.modelled = 0
        cols = {k: [] for k in ("slot", "kind", "ca", "cj", "alo", "ahi", "jlo", "jhi")}
        for s in range(self.S):
            (al, ah), (jl, jh) = cells_a[s], cells_j[s]
            ia, ij = (x.ravel() for x in np.meshgrid(np.arange(len(al)), np.arange(len(jl)), indexing="ij"))
            for kind in kinds:
                for k, v in (("slot", np.full(len(ia), s)), ("kind", np.full(len(ia), kind)), ("ca", ia), ("cj", ij),
                             ("alo", al[ia]), ("ahi", ah[ia]), ("jlo", jl[ij]), ("jhi", jh[ij])):
                    cols[k].append(v)
        data = {k: np.concatenate(v) for k, v in cols.items()}
        keep = self._feasible(data)
        self.d = {k: v[keep] for k, v in data.items()}
        self.d["bound"] = self._bound(self.d)

    # --- leaves -----------------------------------------------------------------------------------
    @property
    def size(self) -> int:
        return len(self.d["slot"])

    def _feasible(self, d) -> np.ndarray:
        """Leaves that can hold a feasible pair: each box meets its UAV's discs, and the two boxes are not
        everywhere closer than d_min (3-D; relaxing (3) to this keeps every feasible design)."""
        ok = np.ones(len(d["slot"]), bool)
        for s in np.unique(d["slot"]):
            m = d["slot"] == s
            for c, r in self.discs_a[s]:
                ok[m] &= meets_disc(d["alo"][m], d["ahi"][m], c, r)
            for c, r in self.discs_j[s]:
                ok[m] &= meets_disc(d["jlo"][m], d["jhi"][m], c, r)
        sc = self.sc
        need = sc.d_min_m**2 * (1 - 1e-9) - (sc.h_a_m - sc.h_j_m) ** 2
        if need > 0:
            far = np.maximum(np.abs(d["ahi"] - d["jlo"]), np.abs(d["jhi"] - d["alo"]))
            ok &= np.einsum("lk,lk->l", far, far) >= need
        return ok

    def _bound(self, d) -> np.ndarray:
        out = np.empty(len(d["slot"]))
        for kind in (0, 1):
            m = d["kind"] == kind
            if m.any():
                out[m] = leaf_bounds(self.sc, d["alo"][m], d["ahi"][m], d["jlo"][m], d["jhi"][m], self.eve,
                                     sensing=bool(kind))
        self.modelled += len(out)
        return out

    def split(self, idx) -> None:
        """Replace the leaves ``idx`` by their children: the UAV box of the larger width cut in four
        (SPLIT_BOTH: both boxes, sixteen children; a degenerate box -- an end point -- stays one); a
        child's bound is the smaller of its own and its parent's."""
        idx = np.unique(np.asarray(idx, int))
        if not len(idx):
            return
        d = self.d
        par = {k: v[idx] for k, v in d.items()}
        wa = np.max(par["ahi"] - par["alo"], axis=1)
        wj = np.max(par["jhi"] - par["jlo"], axis=1)
        if SPLIT_BOTH:
            cut_a = cut_j = np.ones(len(idx), bool)
        else:
            cut_a = wa >= wj
            cut_j = ~cut_a
        qa = _quarters(par["alo"], par["ahi"])
        qj = _quarters(par["jlo"], par["jhi"])
        kids = {k: [] for k in d}
        for ta, (alo, ahi) in enumerate(qa):
            for tj, (jlo, jhi) in enumerate(qj):
                # a box not cut: its own bounds in every child (the duplicates go below)
                alo_, ahi_ = np.where(cut_a[:, None], alo, par["alo"]), np.where(cut_a[:, None], ahi, par["ahi"])
                jlo_, jhi_ = np.where(cut_j[:, None], jlo, par["jlo"]), np.where(cut_j[:, None], jhi, par["jhi"])
                for k in ("slot", "kind", "ca", "cj", "bound"):
                    kids[k].append(par[k])
                kids["alo"].append(alo_), kids["ahi"].append(ahi_), kids["jlo"].append(jlo_), kids["jhi"].append(jhi_)
        kids = {k: np.concatenate(v) for k, v in kids.items()}
        parent = np.tile(idx, 16)
        key = np.column_stack([parent, kids["alo"], kids["ahi"], kids["jlo"], kids["jhi"]])
        _, first = np.unique(key, axis=0, return_index=True)  # uncut or degenerate boxes give equal children
        first = np.sort(first)
        kids = {k: v[first] for k, v in kids.items()}
        kids = {k: v[self._feasible(kids)] for k, v in kids.items()}
        kids["bound"] = np.minimum(kids["bound"], self._bound(kids))
        keep = np.ones(self.size, bool)
        keep[idx] = False
        self.d = {k: np.concatenate([d[k][keep], kids[k]]) for k in d}

    # --- values per cell pair ---------------------------------------------------------------------
    def cell_values(self, s: int, kind: int) -> np.ndarray:
        """(m_a, m_j) the largest leaf bound of slot s and kind in each cell pair (-inf: no leaf)."""
        (al, _), (jl, _) = self.cells_a[s], self.cells_j[s]
        out = np.full((len(al), len(jl)), -np.inf)
        m = (self.d["slot"] == s) & (self.d["kind"] == kind)
        np.maximum.at(out, (self.d["ca"][m], self.d["cj"][m]), self.d["bound"][m])
        return out

    def slot_max(self, kind: int) -> np.ndarray:
        """(S,) the largest leaf bound of each slot (of this kind)."""
        out = np.full(self.S, -np.inf)
        m = self.d["kind"] == kind
        np.maximum.at(out, self.d["slot"][m], self.d["bound"][m])
        return out


def _quarters(lo, hi):
    mid = (lo + hi) / 2
    out = []
    for bx in (False, True):
        for by in (False, True):
            qlo = np.stack([np.where(bx, mid[:, 0], lo[:, 0]), np.where(by, mid[:, 1], lo[:, 1])], axis=1)
            qhi = np.stack([np.where(bx, hi[:, 0], mid[:, 0]), np.where(by, hi[:, 1], mid[:, 1])], axis=1)
            out.append((qlo, qhi))
    return out
