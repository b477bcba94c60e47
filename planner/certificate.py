"""Certificates: upper bounds on the secrecy rate that no design can beat (beyond the paper).

Two bounds come with every plan (docs/plan-format.md, "certificate"):

* **At the plan's positions** (``upper_bound_bps_hz``): per slot, the largest secrecy rate
  of any beams at the plan's UAV positions, every power split allowed:
  SC slots over Jack's AN beam and Alice's beam; SCS slots also over a sensing
  covariance R_r acting as Alice's AN, with the sensing constraint (54b) dropped
  (which can only raise the optimum).  Both are rigorous interval / branch-and-bound
  arguments on the closed forms of :mod:`planner.optim.fast_beams`.  The mission value
  is their mean over the N slots; the plan's ASR can only fall short of it by the gap.
* **Over every feasible trajectory** (``mission_upper_bound_bps_hz``): slot by slot, the
  largest rate over all positions each UAV can occupy at slot n (the lens of
  points within n V_max dt of its start and (N - n) V_max dt of its end; acceleration
  limits and separation only shrink it), relaxed further: Jack's AN bounded over boxes
  of his lens and intervals of his beam angle (at Eve at most its largest value there,
  at Bob at least what the least aligned channels of the box force), reduced to a few
  dominating (Bob, Eve) noise pairs; Alice's channel gains and the alignment of her Bob
  and Eve channels bounded over boxes of her lens (branch and bound).  In the N_s = K delta_ns sensing slots Alice may spend part p of P_a as AN
  (bounded over intervals of p); the bound adds the N_s largest sensing-slot gains.

With ``solver.certify_gap`` or ``solver.certify_time_s`` set, the mission bound is also computed by
branch and bound over both UAVs' trajectories (:mod:`planner.bound_mission`: Taylor-model bounds of the
rate over boxes of both positions, linked across slots by V_max, the dynamics limits' reach and the
count of sensing slots), and the smaller of the two is reported.  ``certified_gap`` is
(mission bound - ASR) / ASR; ``mission_bound`` records how the bound was obtained.

With several or uncertain Eves (``Scenario.robust_eve``) both bound the worst case over the
region: the rate against a region is at most the rate against any of its points, so each slot
(group) is bounded at the paper's Eve and at the sample Eves a coarse bound ranks lowest, and
the least of them is kept.

Both bounds hold for every scheme and every plan of the scenario; tests/test_certificate.py
and tests/test_certificate_region.py check them against all schemes and against brute-force
multistart.
"""

from __future__ import annotations

import numpy as np

from .bound_rate import delta_range as _delta_range
from .bound_rate import fejer_min as _fejer_min
from .model import box_distances_m
from .optim.fast_beams import (_QUARTERS, BOUND_SLACK, _rate, alice_side, combine, jack_side, keep_and_split,
                               sc_upper_bound, scs_upper_bound)

__all__ = ["slot_upper_bounds", "mission_upper_bound", "coupled_mission_bound", "certificate", "METHOD"]

METHOD = ("per slot at the plan's positions: interval bound over Jack's full-power Pareto family (SC slots), "
          "branch and bound over the joint AN frontier and Alice's AN fraction (SCS slots, sensing constraint "
          "dropped); mission: slot-decoupled branch and bound over boxes of each UAV's reachable lens and "
          "intervals of Jack's beam angle")
REGION_METHOD = ("; several or uncertain Eves: each slot (group) bounded at the paper's Eve and at the 2 sample Eves "
                 "a coarse bound ranks lowest, the least kept")


_SLOT_CACHE: dict[tuple, np.ndarray] = {}  # (scenario, positions, targets) -> bounds: FHF and FHF+BF share tracks


def slot_upper_bounds(sc, alice_m, jack_m, targets) -> np.ndarray:
    """(N,) upper bound of the secrecy rate of each slot at the given positions (N, 2) (with several or
    uncertain Eves: of the worst case over them).

    ``jack_m`` None: no Jack (single-UAV); ``targets`` (N,): -1 in SC slots.
    """
    alice_m = np.asarray(alice_m, float)
    targets = np.asarray(targets)
    key = (_scenario_key(sc), alice_m.tobytes(), None if jack_m is None else np.asarray(jack_m, float).tobytes(),
           targets.astype(int).tobytes())
    if key not in _SLOT_CACHE:
        if len(_SLOT_CACHE) >= 64:
            _SLOT_CACHE.pop(next(iter(_SLOT_CACHE)))
        _SLOT_CACHE[key] = _region_slot_bounds(sc, alice_m, jack_m, targets)
    return _SLOT_CACHE[key].copy()


def _region_slot_bounds(sc, alice_m, jack_m, targets) -> np.ndarray:
    """Per slot the least bound over a few Eve positions of the region (:func:`_slot_eves`): the worst
    case over the region is at most the rate at any one of its points."""
    eves = _slot_eves(sc, alice_m, jack_m)  # (C, N, 2)
    c, n = eves.shape[:2]
    tile = (lambda x: None if x is None else np.tile(np.asarray(x, float), (c, 1)))
    ub = _slot_upper_bounds(sc, tile(alice_m), tile(jack_m), np.tile(targets, c), eves.reshape(-1, 2))
    return ub.reshape(c, n).min(axis=0)


# With several or uncertain Eves, each slot (and each slot group of the mission bound) is bounded at the
# paper's Eve and at the REGION_CANDIDATES sample Eves (Scenario.eve_samples_m) a coarse bound ranks lowest.
REGION_CANDIDATES = 2


def _slot_eves(sc, alice_m, jack_m) -> np.ndarray:
    """(C, N, 2) the Eve positions each slot is bounded at: the paper's Eve; with several or uncertain
    Eves also the samples of the region where a coarse SC bound (few intervals, one round) is lowest."""
    n = len(alice_m)
    nominal = np.broadcast_to(np.asarray(sc.eve_m, float), (1, n, 2))
    if not sc.robust_eve:
        return nominal.copy()
    S = sc.eve_samples_m
    if len(S) <= REGION_CANDIDATES + 1:
        return np.repeat(S[:, None, :], n, axis=1)  # the paper's Eve is S[0]
    eve = np.repeat(S, n, axis=0)
    jack = None if jack_m is None else np.tile(np.asarray(jack_m, float), (len(S), 1))
    ch = combine(alice_side(sc, np.tile(alice_m, (len(S), 1)), eve), jack_side(sc, jack, len(eve), eve),
                 channels=False)
    coarse = sc_upper_bound(ch, start=32, keep=8, rounds=1).reshape(len(S), n)
    pick = np.argsort(coarse, axis=0, kind="stable")[:REGION_CANDIDATES]  # (C, N)
    return np.concatenate([nominal, S[pick]])


def slot_bounds_entry(plan) -> tuple:
    """(cache key, bounds) of a plan's slot bounds, computed here if needed: a worker process hands them to
    the process that prints the certificate (:func:`seed`), instead of that process computing them again."""
    slot_upper_bounds(plan.scenario, plan.alice_slots_m, plan.jack_slots_m, np.asarray(plan.targets))
    key = (_scenario_key(plan.scenario), np.asarray(plan.alice_slots_m, float).tobytes(),
           None if plan.jack_slots_m is None else np.asarray(plan.jack_slots_m, float).tobytes(),
           np.asarray(plan.targets).astype(int).tobytes())
    return key, _SLOT_CACHE[key].copy()


def mission_bound_entry(sc) -> tuple:
    """(cache key, value) of the scenario's mission bound (see :func:`slot_bounds_entry`)."""
    return _scenario_key(sc), mission_upper_bound(sc)


def seed(slot_entries=(), mission_entries=()) -> None:
    """Install bounds computed by another process (pure functions of their keys, so the same values)."""
    for key, value in slot_entries:
        _SLOT_CACHE.setdefault(key, np.asarray(value, float))
    for key, value in mission_entries:
        _MISSION_CACHE.setdefault(key, float(value))


def _scenario_key(sc) -> str:
    import json

    return json.dumps(sc.raw, sort_keys=True, default=str)


def _slot_upper_bounds(sc, alice_m, jack_m, targets, eve) -> np.ndarray:
    """Each distinct (Alice, Jack, target, Eve) slot once (a hovering plan repeats its slots; the bound of
    a slot depends on its own row only, so the copies get the very same value)."""
    jack = None if jack_m is None else np.asarray(jack_m, float)
    rows = np.ascontiguousarray(np.column_stack([alice_m, np.zeros_like(alice_m) if jack is None else jack,
                                                 targets.astype(float), eve]))
    keys = rows.view(np.dtype((np.void, rows.dtype.itemsize * rows.shape[1]))).ravel()  # bytes: -0.0 is not 0.0
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    if len(first) == len(rows):
        return _distinct_slot_bounds(sc, alice_m, jack, targets, eve)
    ub = _distinct_slot_bounds(sc, alice_m[first], None if jack is None else jack[first], targets[first], eve[first])
    return ub[inverse.ravel()]


def _distinct_slot_bounds(sc, alice_m, jack_m, targets, eve) -> np.ndarray:
    ch = combine(alice_side(sc, alice_m, eve), jack_side(sc, jack_m, len(alice_m), eve))
    out = sc_upper_bound(ch)
    sens = np.flatnonzero(targets >= 0)
    if sens.size:
        ch_s = combine(alice_side(sc, alice_m[sens], eve[sens]),
                       jack_side(sc, None if jack_m is None else np.asarray(jack_m)[sens], sens.size, eve[sens]))
        out[sens] = scs_upper_bound(ch_s)
    return out


# --- the mission bound --------------------------------------------------------------------------
def _alice_box_bound(sc, lo, hi, pairs, eve, p_grid: int = 0):
    """Bound of the rate over Alice boxes (n, B, 2) and Jack's (x_b, x_e) pairs (n, P, 2) (every
    Jack design is dominated by a pair: more noise at Bob, less at Eve), Eve at ``eve`` (n, 1, 2);
    ``p_grid`` > 0: also over Alice's AN fraction p in that many intervals (AN at Bob >= 0, at
    Eve <= p_hi P_a)."""
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    dab_lo, dab_hi = box_distances_m(lo, hi, np.asarray(sc.bob_m, float), sc.h_a_m)
    dae_lo, dae_hi = box_distances_m(lo, hi, eve, sc.h_a_m)
    a0_hi = (sc.p_a_max_w * M * beta / (sc.noise_bob_w * dab_lo**2))[..., None]
    b0_lo = (sc.p_a_max_w * M * beta / (sc.noise_eve_w * dae_hi**2))[..., None]
    re_hi = (sc.phi_re * sc.p_a_max_w * M * beta / (sc.noise_eve_w * dae_lo**2))[..., None]
    delta_lo, delta_hi = _delta_range(sc, lo, hi, sc.h_a_m, sc.alice_axis, dab_lo, dab_hi, dae_lo, dae_hi, eve)
    c2 = _fejer_min(delta_lo, delta_hi, M, s)[..., None]
    x_b, x_e = pairs[:, None, :, 0], pairs[:, None, :, 1]  # (n, 1, P)
    if p_grid == 0:
        return _rate(a0_hi / x_b, b0_lo / x_e, c2).max(axis=-1)
    e = np.linspace(0.0, 1.0, p_grid + 1)
    p_lo, p_hi = e[:-1], e[1:]
    q = (1.0 - p_lo)  # signal power
    xe = x_e[..., None] + p_hi * re_hi[..., None]
    return _rate(q * a0_hi[..., None] / x_b[..., None], q * b0_lo[..., None] / xe, c2[..., None]).max(axis=(-1, -2))


def _jack_pairs(sc, n_pairs: int, eve, grid: int = 20, t_steps: int = 48) -> np.ndarray:
    """(N, P, 2) pairs (x_b_lo, x_e_hi) dominating every Jack design of slot n: any reachable
    position (boxes of his lens) and any beam.  On a box, J_e <= its largest value, J_b >= its
    smallest and the alignment c2_j >= its minimum (so t_zf >= t_lo); a beam with
    |u_e^H x|^2 = cos^2 t has q_e <= J_e cos^2 t and q_b >= J_b sin^2(t_zf - t) (0 past t_zf).
    The pairs are binned by x_e (log scale): a bin's pair has its largest x_e and the smallest
    x_b of every candidate with at least its smallest x_e.  Eve at ``eve`` (N, 1, 2)."""
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    start, end = np.asarray(sc.jack_start_m, float), np.asarray(sc.jack_end_m, float)
    lo, hi, r1, r2 = _lens_boxes(start, end, _group_radii(sc), grid)
    out = _outside(lo, hi, start, r1) | _outside(lo, hi, end, r2)
    n_rows = len(r1)
    djb_lo, djb_hi = box_distances_m(lo, hi, np.asarray(sc.bob_m, float), sc.h_j_m)
    dje_lo, dje_hi = box_distances_m(lo, hi, eve, sc.h_j_m)
    je_hi = sc.phi_je * sc.p_j_max_w * M * beta / (sc.noise_eve_w * dje_lo**2)
    jb_lo = sc.phi_jb * sc.p_j_max_w * M * beta / (sc.noise_bob_w * djb_hi**2)
    c2_lo = _fejer_min(*_delta_range(sc, lo, hi, sc.h_j_m, sc.jack_axis, djb_lo, djb_hi, dje_lo, dje_hi, eve), M, s)
    tz_lo = np.arcsin(np.sqrt(np.clip(c2_lo, 0.0, 1.0)))
    t = np.linspace(0.0, np.pi / 2, t_steps + 1)
    x_e = 1.0 + je_hi[..., None] * np.cos(t[:-1]) ** 2  # (N, B, T)
    x_b = 1.0 + jb_lo[..., None] * np.sin(np.clip(tz_lo[..., None] - t[1:], 0.0, None)) ** 2
    x_e = np.where(out[..., None], 1.0, x_e).reshape(n_rows, -1)  # outside the lens: dominated
    x_b = np.where(out[..., None], np.inf, x_b).reshape(n_rows, -1)
    pairs = np.empty((n_rows, n_pairs, 2))
    for i in range(n_rows):  # per slot (group): sort, running minimum, bins (rows of a few thousand)
        order = np.argsort(-x_e[i], kind="stable")
        xe, xb = x_e[i][order], np.minimum.accumulate(x_b[i][order])  # xb[k]: least x_b with x_e >= xe[k]
        edges = np.geomspace(xe[-1], xe[0], n_pairs + 1)
        # bin g = [edges[g], edges[g+1]]: x_e <= edges[g+1]; x_b >= min over candidates with x_e >= edges[g]
        k = np.searchsorted(-xe, -edges[:-1], side="right") - 1  # last index with xe >= edges[g]
        pairs[i, :, 0] = xb[np.clip(k, 0, len(xb) - 1)]
        pairs[i, :, 1] = edges[1:]
    pairs[:, -1, 1] = x_e.max(axis=1)  # the top edge exactly (geomspace rounding)
    return pairs


def _merge_pairs(pairs: np.ndarray, k: int) -> np.ndarray:
    """Groups of ``k`` consecutive bins as one pair that dominates them: the group's largest
    x_e and its smallest x_b (the first bin's; x_b grows with the bins' x_e)."""
    n, p, _ = pairs.shape
    g = pairs[:, : p - p % k].reshape(n, -1, k, 2)
    return np.stack([g[..., 0].min(axis=2), g[..., 1].max(axis=2)], axis=-1)


# Slots bounded one by one up to this many; a longer mission is bounded over groups of consecutive
# slots (each group's value bounds each of its slots), so its cost stops growing with N.
MAX_BOUND_ROWS = 120


def _slot_groups(n_slots: int) -> np.ndarray:
    """(G,) the first slot (1-based) of each group of consecutive slots: every slot alone up to
    :data:`MAX_BOUND_ROWS`, else G = MAX_BOUND_ROWS groups of (nearly) equal size."""
    if n_slots <= MAX_BOUND_ROWS:
        return np.arange(1, n_slots + 1)
    return 1 + (np.arange(MAX_BOUND_ROWS) * n_slots) // MAX_BOUND_ROWS


def _group_radii(sc) -> tuple:
    """(r1, r2) per group: a UAV at any slot n of the group is within r1 = n_last V dt of its start
    and r2 = (N - n_first) V dt of its end (one slot each: the slot's own lens)."""
    first = _slot_groups(sc.n_slots)
    last = np.append(first[1:] - 1, sc.n_slots)
    d = sc.v_max_mps * sc.dt_s
    return last * d, (sc.n_slots - first) * d


def _per_slot(values: np.ndarray, n_slots: int) -> np.ndarray:
    """A group's value for each of its slots."""
    first = _slot_groups(n_slots)
    return np.repeat(values, np.diff(np.append(first, n_slots + 1)))


def _lens_boxes(start, end, radii, grid):
    """Per slot (group) the bounding box of its lens (the points within r1 of the start and r2 of
    the end), cut into grid x grid boxes: (lo, hi) (G, grid^2, 2), r1, r2."""
    r1, r2 = (np.asarray(r, float) for r in radii)
    lo = np.maximum(start - r1[:, None], end - r2[:, None])
    hi = np.minimum(start + r1[:, None], end + r2[:, None])
    e = np.arange(grid) / grid
    cells = np.stack(np.meshgrid(e, e, indexing="ij"), -1).reshape(-1, 2)
    w = (hi - lo)[:, None, :] / grid
    blo = lo[:, None, :] + cells[None] * (hi - lo)[:, None, :]
    return blo, blo + w, r1, r2


def _outside(lo, hi, centre, radius):
    """Boxes that surely miss the disc (their nearest point is farther than the radius)."""
    near = np.clip(centre, lo, hi)
    return np.linalg.norm(near - centre, axis=-1) > radius[:, None] * (1 + 1e-12) + 1e-9


def _lens_bound(sc, pairs, eve, p_grid: int, grid: int = 16, keep: int = 48, rounds: int = 8) -> np.ndarray:
    """(N,) bound of Alice's rate over her lens per slot (branch and bound on boxes), Eve at ``eve``
    (G, 1, 2) per slot group."""
    start, end = np.asarray(sc.alice_start_m, float), np.asarray(sc.alice_end_m, float)
    lo, hi, r1, r2 = _lens_boxes(start, end, _group_radii(sc), grid)
    settled = np.full(len(r1), -np.inf)
    for r in range(rounds + 1):
        b = _alice_box_bound(sc, lo, hi, pairs, eve, p_grid)
        b = np.where(_outside(lo, hi, start, r1) | _outside(lo, hi, end, r2), -np.inf, b)
        if r == rounds:
            break
        lo, width, settled = keep_and_split(b, lo, hi - lo, keep, _QUARTERS, 0.5, settled, floor=-np.inf)
        hi = lo + width
    return _per_slot(np.maximum(settled, b.max(axis=1)), sc.n_slots)


_MISSION_CACHE: dict[str, float] = {}  # scenario text -> bound (a pure function of the scenario)


def _mission_slot_bounds(sc, eve) -> tuple:
    """(N,) bounds of every SC and every SCS slot rate over the lenses, Eve at ``eve`` (G, 2) per slot group."""
    e = np.asarray(eve, float)[:, None, :]
    pairs = _jack_pairs(sc, 32, e)
    sc_b = _lens_bound(sc, pairs, e, 0)
    # sensing slots: a coarser (still dominating) set of pairs, times Alice's AN fraction in 12 intervals
    scs_b = _lens_bound(sc, _merge_pairs(pairs, 4), e, 12) if sc.n_sensing else sc_b
    return sc_b, scs_b


def _mission_eves(sc, groups: int) -> list:
    """Eve positions per slot group (G, 2) the mission bound is evaluated at: the paper's Eve; with
    several or uncertain Eves also the samples of the region where a coarse lens bound is lowest."""
    nominal = np.broadcast_to(np.asarray(sc.eve_m, float), (groups, 2))
    if not sc.robust_eve:
        return [nominal]
    S = sc.eve_samples_m
    if len(S) <= REGION_CANDIDATES + 1:
        return [np.broadcast_to(e, (groups, 2)) for e in S]  # the paper's Eve is S[0]
    coarse = []
    for e in S:
        e3 = np.broadcast_to(e, (groups, 1, 2))
        coarse.append(_lens_bound(sc, _jack_pairs(sc, 8, e3, grid=10, t_steps=16), e3, 0, grid=8, keep=16, rounds=2))
    first = _slot_groups(sc.n_slots) - 1
    pick = np.argsort(np.asarray(coarse)[:, first], axis=0, kind="stable")[:REGION_CANDIDATES]  # (C, G)
    return [nominal] + list(S[pick])


def _mission_bound(sc) -> float:
    groups = len(_slot_groups(sc.n_slots))
    bounds = [_mission_slot_bounds(sc, eve) for eve in _mission_eves(sc, groups)]
    sc_b = np.min([b[0] for b in bounds], axis=0)  # each Eve position of the region bounds the worst case
    scs_b = np.maximum(np.min([b[1] for b in bounds], axis=0), sc_b)
    gain = np.sort(scs_b - sc_b)[::-1][:sc.n_sensing]
    total = (float(np.sum(sc_b)) + float(np.sum(gain))) / sc.n_slots
    return total * (1 + BOUND_SLACK)


def mission_upper_bound(sc) -> float:
    """Upper bound of the ASR of every feasible design of the scenario (module docstring)."""
    key = _scenario_key(sc)
    if key not in _MISSION_CACHE:
        if len(_MISSION_CACHE) >= 64:
            _MISSION_CACHE.pop(next(iter(_MISSION_CACHE)))
        _MISSION_CACHE[key] = _mission_bound(sc)
    return _MISSION_CACHE[key]


_COUPLED_CACHE: dict[str, object] = {}  # scenario text -> planner.bound_mission.CoupledBound


def coupled_mission_bound(sc, incumbent_bps_hz=None, log=None):
    """The coupled mission bound of a scenario that asks for it (``Scenario.certify``), computed once:
    refinement stops at ``solver.certify_gap`` against ``incumbent_bps_hz`` (the best plan's ASR; the
    first caller's), the leaf budget or ``solver.certify_time_s``."""
    key = _scenario_key(sc)
    if key not in _COUPLED_CACHE:
        from .bound_mission import coupled_bound
        from .optim.solve import single_threaded_blas

        if len(_COUPLED_CACHE) >= 16:
            _COUPLED_CACHE.pop(next(iter(_COUPLED_CACHE)))
        with single_threaded_blas():
            _COUPLED_CACHE[key] = coupled_bound(sc, incumbent_bps_hz, sc.certify_gap, time_budget_s=sc.certify_time_s,
                                                log=log)
    return _COUPLED_CACHE[key]


def _mission_record(sc, asr: float, decoupled: float) -> tuple[float, dict]:
    """(mission bound, the certificate's ``mission_bound`` record)."""
    rec = {"decoupled_bps_hz": decoupled, "coupled_bps_hz": None, "method": "slot-decoupled"}
    if not sc.certify:
        return decoupled, rec
    from . import bound_mission

    cb = coupled_mission_bound(sc, asr)
    rec.update({"coupled_bps_hz": cb.value_bps_hz,
                "method": "coupled: box graph over both UAVs' slot boxes (V_max, dynamics reach, sensing-slot "
                          "count as a Lagrange multiplier), Taylor-model bounds of the rate over leaves",
                "rounds": cb.rounds, "leaves_bounded": int(cb.history[-1][0]), "stopped": cb.stopped,
                "target_gap": sc.certify_gap, "leaf_budget": bound_mission.LEAF_BUDGET, "grouped": cb.grouped,
                "history": [[int(n), float(v)] for n, v in cb.history]})
    if sc.certify_time_s is not None:
        rec.update({"time_budget_s": sc.certify_time_s, "time_s": cb.time_s,
                    "reproducible": False})  # a wall-clock budget: the bound depends on the machine
    return min(decoupled, cb.value_bps_hz), rec


def certificate(plan) -> dict:
    """The certificate section of a plan file: both bounds and the plan's gaps to them."""
    from .optim.solve import single_threaded_blas

    with single_threaded_blas():
        return _certificate(plan)


def _certificate(plan) -> dict:
    targets = np.asarray(plan.targets)
    ub = slot_upper_bounds(plan.scenario, plan.alice_slots_m, plan.jack_slots_m, targets)
    asr = plan.asr_bps_hz
    mission, record = _mission_record(plan.scenario, asr, mission_upper_bound(plan.scenario))
    mean_ub = float(np.mean(ub))
    return {"upper_bound_bps_hz": mean_ub, "gap_bps_hz": mean_ub - asr,
            "mission_upper_bound_bps_hz": mission, "mission_gap_bps_hz": mission - asr,
            "slot_upper_bound_bps_hz": ub.tolist(),
            "method": METHOD + (REGION_METHOD if plan.scenario.robust_eve else ""),
            "relative_slack": BOUND_SLACK,
            "certified_gap": (mission - asr) / asr if asr > 0 else None,
            "mission_bound": record}
