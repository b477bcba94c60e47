"""The ``fast`` scheme (beyond the paper): closed-form beams, a beam-aware trajectory search,
Algorithm 2 for the sensing slots.

1. **Trajectories on R\\*.**  The rate of a slot with every beam optimised, R*(u_a, u_j),
   is a closed form plus a one-dimensional search (:mod:`planner.optim.fast_beams`).  Two
   starts: the FHF paths (flyable ones under dynamics limits) and the lattice programme's
   paths projected onto the feasible set (:mod:`planner.optim.fast_search`); both are
   refined by trust-region SCA on R* under speed, separation, the acceleration/jerk
   limits and the geofence (:mod:`planner.optim.fast_socp`).  The higher mean R* is kept.
   Under ``mavlink.geofence`` the lattice only has cells inside the fence shrunk by its
   margin and the FHF start is projected into it, so both starts are inside.  With several
   or uncertain Eves the search runs on the robust R* (against every sample Eve), and the
   nominal design's tracks take the lattice start's place.
2. **Sensing slots** by Algorithm 2 on those tracks (as ``proposed``).
3. **Beams.**  SC slots: the closed form (Jack on the full-power family from "towards Eve"
   to "null at Bob", Alice the principal generalised eigenvector), which is the exact
   optimum of the slot.  SCS slots: the best of Jack's family, Alice's AN family and AN
   fraction by branch and bound with the sensing constraint left out; where that design
   meets Gamma it is optimal, where Gamma binds the slot gets the paper's P13 (SDR + SCA)
   from the least-sensing-power start (:func:`planner.optim.scs.scs_phase`).  With several or
   uncertain Eves the beams are robust (:mod:`planner.optim.fast_robust`) and the sensing
   slots where the closed form meets Gamma also get :data:`ROBUST_POLISH_STEPS` P13 steps,
   kept where they raise the sampled worst case: a sensing signal that reaches the sample
   Eves jams them, which the robust closed form (no sensing power) does not use.

No randomness and no wall-clock decisions: the same scenario gives the same plan.
"""

from __future__ import annotations

import time

import numpy as np

from ..beams import covariance
from ..dynamics import dynamics_violations, limits_for
from ..errors import SolverError
from ..model import constraint_violations
from ..optim.beam_blocks import meets_gamma
from ..optim.beamforming import SENSING_MARGIN
from ..optim.fast_beams import beams_at, sc_optimum, scs_optimum, slot_channels
from ..optim.fast_robust import robust_beams, robust_channels, robust_optimum
from ..optim.fast_search import LATTICE_CELLS, MACRO_STEPS, lattice_paths, refine
from ..optim.fast_socp import CLARABEL_SETTINGS, TrackProgram
from ..optim.solve import single_threaded_blas
from ..sensing_slots import select_sensing_slots, weighted_distance
from ..plan import Plan
from ..reference import CUBIC, Reference
from .benchmarks import _flyable_info, fhf_paths

__all__ = ["Fast", "SCREEN_STEPS"]

SCREEN_STEPS = 10  # SCA steps from every start before the best one is refined to convergence
# Several or uncertain Eves: P13 SCA steps in the sensing slots where the robust closed form already meets
# Gamma (its sensing power then also jams the sample Eves); kept per slot only where it is higher
ROBUST_POLISH_STEPS = 5


def _check_tracks(sc, alice, jack) -> None:
    """The kept tracks must satisfy (1)-(3) and the limits: fail loudly instead of a wrong plan."""
    zeros = np.zeros((sc.n_slots, sc.antennas, sc.antennas))
    bad = constraint_violations(sc, alice, zeros, None, jack, zeros)
    if sc.geofence is not None:
        bad += sc.geofence.slot_violations(alice, "Alice") + sc.geofence.slot_violations(jack, "Jack")
    if sc.has_dynamics_limits:
        for uav, track in (("alice", alice), ("jack", jack)):
            lim = limits_for(sc, uav)
            ref = Reference.build(CUBIC, track, sc.dt_s, 0.0, lim.v_start_mps, lim.v_end_mps)
            bad += dynamics_violations(ref, lim, who=uav.capitalize())
    if bad:
        raise SolverError("fast: the refined tracks break a constraint: " + "; ".join(bad))


def _robust_polish(sc, alice, jack, w_a, w_j, R_r, targets, slots, stats, scheme) -> np.ndarray:
    """A few P13 steps (:data:`ROBUST_POLISH_STEPS`) in the sensing ``slots`` whose robust closed-form
    design meets Gamma: the closed form spends no power on sensing, while P13 may, and a sensing
    signal that also reaches the sample Eves jams them.  A slot takes the P13 design only where it
    keeps Gamma (with the closed form's margin) and its sampled worst-case rate is higher; the arrays
    are updated in place.  Returns the 0-based slots that changed."""
    from ..optim.rates import secrecy_rates
    from ..optim.scs import scs_phase

    only = np.where(np.isin(np.arange(sc.n_slots), slots), targets, -1)
    zeros = np.zeros(sc.n_slots)
    capped = sc.with_overrides({"solver.sca_max_iter": min(ROBUST_POLISH_STEPS, sc.sca_max_iter)})
    scs = scs_phase(capped, alice, jack, w_a, w_j, covariance(w_a), covariance(w_j), zeros, zeros, stats,
                    scheme=scheme, targets=only)
    ua, uj = alice[1:][slots], jack[1:][slots]
    new_wa, new_wj, new_R = scs.w_a[slots], scs.w_j[slots], scs.R_r[slots]
    before = secrecy_rates(sc, ua, uj, covariance(w_a[slots]), covariance(w_j[slots]), R_r[slots])
    after = secrecy_rates(sc, ua, uj, covariance(new_wa), covariance(new_wj), new_R)
    ok = meets_gamma(sc, ua, uj, targets[slots], covariance(new_wa), new_R, covariance(new_wj),
                     factor=1 + SENSING_MARGIN / 2)
    up = ok & (after > before)
    keep = slots[up]
    w_a[keep], w_j[keep], R_r[keep] = new_wa[up], new_wj[up], new_R[up]
    return keep


class Fast:
    """Closed-form beams, lattice programme + SCA on R*, Algorithm 2, B&B / P13 in sensing slots."""

    name = "fast"

    def plan(self, scenario, log=None) -> Plan:
        with single_threaded_blas():  # sums must not depend on the machine's BLAS thread count
            if not scenario.robust_eve:
                return self._plan(scenario, log)
            return self._robust_or_nominal(scenario, log)

    def _robust_or_nominal(self, sc, log=None) -> Plan:
        """Several or uncertain Eves: the robust design, or the nominal one (planned for ``ground.eve_m``
        alone) judged on the same sampled worst case, whichever is higher.  The robust search starts from
        the FHF paths and from the nominal design's tracks.  With small disks the nominal
        design can win: its tracks and AN-carrying sensing slots come from the exact closed forms, while
        the robust search's sensing slots carry AN only through a few P13 steps."""
        t0 = time.perf_counter()
        p = self._plan(sc.with_overrides({"ground.eve_uncertainty_m": None, "ground.eves_m": None}))
        # the nominal tracks (themselves from the lattice programme and SCA on the nominal R*) are the
        # robust search's global start, beside the FHF paths
        robust = self._plan(sc, log, nominal_start=(p.alice_m, p.jack_m))
        nominal = Plan(self.name, sc, p.alice_m, p.jack_m, p.W_a, p.W_j, p.R_r, p.w_a, p.w_j, p.targets,
                       {**p.solver, "design": "nominal (planned for ground.eve_m alone; kept: it is higher on the "
                                              "sampled worst case)"}, timing=p.timing)
        keep = nominal if nominal.asr_bps_hz > robust.asr_bps_hz else robust
        if keep is robust:
            keep.solver["design"] = "robust (against every sample Eve)"
        keep.solver["sampled_worst_case_asr_bps_hz"] = {"robust": robust.asr_bps_hz, "nominal": nominal.asr_bps_hz}
        keep.timing["wall_time_s"] = time.perf_counter() - t0
        if log:
            log(f"[{self.name}] worst case over the sampled Eves: robust design {robust.asr_bps_hz:.4f}, nominal "
                f"design {nominal.asr_bps_hz:.4f} bps/Hz; keeping the {'nominal' if keep is nominal else 'robust'} one")
        return keep

    def _plan(self, scenario, log=None, nominal_start=None) -> Plan:
        sc, t0 = scenario, time.perf_counter()
        solves: dict = {}
        times: dict = {}
        how: dict = {}
        prog = TrackProgram(sc)
        a0, j0 = fhf_paths(sc, how)
        starts = [("fhf", a0, j0)]
        t = time.perf_counter()
        lattice_info: dict = {"lattice_cells_target": LATTICE_CELLS, "macro_steps_max": MACRO_STEPS}
        lat = None if nominal_start is not None else lattice_paths(sc, a0, j0)
        if nominal_start is not None:
            starts.append(("nominal", *nominal_start))  # feasible: the same constraints, Eve aside
            lattice_info["lattice"] = "the nominal design's tracks (from its lattice programme) instead"
        elif lat is None:
            lattice_info["lattice"] = ("no lattice path keeps d_min; FHF start only" if sc.geofence is None else
                                       "no lattice path keeps d_min inside the geofence; FHF start only")
        else:
            a_l, j_l, info = lat
            lattice_info.update(info)
            try:
                starts.append(("lattice", *prog.project(a_l, j_l)))
            except SolverError as e:
                lattice_info["lattice"] = str(e)
        times["lattice"] = time.perf_counter() - t
        t = time.perf_counter()
        runs = []
        for name, a, j in starts:  # a few SCA steps from each start, then the best one to convergence
            res = refine(sc, prog, a, j, max_iter=SCREEN_STEPS)
            runs.append((name, res))
        kept, best = max(runs, key=lambda r: r[1].rate_bps_hz)  # first of equals: FHF
        final = refine(sc, prog, best.alice_m, best.jack_m)
        if log:
            log(f"[{self.name}] R* after {SCREEN_STEPS} SCA steps: " + ", ".join(
                f"{n} {r.rate_bps_hz:.4f}" for n, r in runs) + f" bps/Hz; {kept} refined to {final.rate_bps_hz:.4f} "
                f"in {final.iterations} more steps")
        times["refine"] = time.perf_counter() - t
        alice, jack = final.alice_m, final.jack_m
        _check_tracks(sc, alice, jack)
        t = time.perf_counter()
        targets = np.full(sc.n_slots, -1, dtype=int)  # Algorithm 2 (as optim.scs.choose_sensing_slots)
        if sc.n_sensing:
            targets = select_sensing_slots(weighted_distance(sc, alice[1:], jack[1:]), sc.delta_ns)
        ua, uj = alice[1:], jack[1:]
        sens = np.flatnonzero(targets >= 0)
        sensing: dict = {"sensing_slots": (sens + 1).tolist(), "targets": targets.tolist()}
        polish = np.zeros(0, int)
        if sc.robust_eve:  # every slot: the robust design against all sample Eves, P13 where Gamma binds
            rc = robust_channels(sc, ua, uj)
            fam, u, w, _ = robust_optimum(rc)
            w_a, w_j = robust_beams(sc, rc, fam, u, w)
            R_r = np.zeros((sc.n_slots, sc.antennas, sc.antennas), complex)
            bind = np.zeros(0, int)
            if sens.size:
                ok = meets_gamma(sc, ua[sens], uj[sens], targets[sens], covariance(w_a[sens]), R_r[sens],
                                 covariance(w_j[sens]), factor=1 + SENSING_MARGIN / 2)
                bind, polish = sens[~ok], sens[ok]
                sensing.update({"closed_form_slots": (sens[ok] + 1).tolist(), "p13_slots": (bind + 1).tolist(),
                                "robust_eve_samples": int(len(sc.eve_samples_m))})
        else:
            ch = slot_channels(sc, ua, uj)
            u, _ = sc_optimum(ch)
            w_a, w_j, R_r = beams_at(sc, ch, u)
        if sens.size and not sc.robust_eve:
            ch_s = slot_channels(sc, ua[sens], uj[sens])
            us, ws, ps, _ = scs_optimum(ch_s)
            wa_s, wj_s, R_s = beams_at(sc, ch_s, us, ws, ps)
            # half of P13's margin on Gamma, so the kept design also passes the flight check's Gamma
            ok = meets_gamma(sc, ua[sens], uj[sens], targets[sens], covariance(wa_s), R_s, covariance(wj_s),
                             factor=1 + SENSING_MARGIN / 2)
            w_a[sens[ok]], w_j[sens[ok]], R_r[sens[ok]] = wa_s[ok], wj_s[ok], R_s[ok]
            bind = sens[~ok]
            sensing.update({"closed_form_slots": (sens[ok] + 1).tolist(), "p13_slots": (bind + 1).tolist(),
                            "an_fraction": ps.tolist()})
        if sens.size:
            from ..optim.solve import SolveStats

            stats = SolveStats()
            if bind.size:  # Gamma binds: the paper's P13 from the least-sensing-power start
                from ..optim.scs import scs_phase

                only = np.where(np.isin(np.arange(sc.n_slots), bind), targets, -1)
                zeros = np.zeros(sc.n_slots)
                t_p13 = time.perf_counter()
                scs = scs_phase(sc, alice, jack, w_a, w_j, covariance(w_a), covariance(w_j), zeros, zeros,
                                stats, scheme=self.name, targets=only)
                times["p13"] = time.perf_counter() - t_p13
                w_a[bind], w_j[bind], R_r[bind] = scs.w_a[bind], scs.w_j[bind], scs.R_r[bind]
                sensing["p13_slots_improved"] = scs.info.get("p13_slots_improved", [])
            if polish.size:
                t_pol = time.perf_counter()
                better = _robust_polish(sc, alice, jack, w_a, w_j, R_r, targets, polish, stats, self.name)
                times["p13_polish"] = time.perf_counter() - t_pol
                sensing.update({"p13_polish_steps": ROBUST_POLISH_STEPS, "p13_polish_slots_kept": (better + 1).tolist()})
            solves = dict(stats.solves)
        times["beams"] = time.perf_counter() - t
        solver = {"method": "closed-form beams (generalised eigenvector; Jack on the full-power Pareto family), "
                            "lattice programme + trust-region SCA on the beam-optimised rate, greedy sensing "
                            "slots (Algorithm 2), branch and bound over AN designs (P13 where Gamma binds)",
                  "starts": [{"start": n, "rate_star_bps_hz": r.rate_bps_hz, "sca_iterations": r.iterations,
                              "sca_accepted": r.accepted} for n, r in runs],
                  "kept_start": kept, "rate_star_bps_hz": final.rate_bps_hz, "sca_iterations_final": final.iterations, **lattice_info, **sensing,
                  "conic_solves": solves, "conic_solves_total": int(sum(solves.values())),
                  "clarabel_settings": dict(CLARABEL_SETTINGS), "random_seeds": "none (deterministic)",
                  **_flyable_info(how, True, self.name, log)}
        timing = {"stage_time_s": times, "wall_time_s": time.perf_counter() - t0}
        plan = Plan(self.name, sc, alice, jack, covariance(w_a), covariance(w_j), R_r, w_a, w_j, targets, solver,
                    timing=timing)
        if log:
            log(f"[{self.name}] ASR {plan.asr_bps_hz:.4f} bps/Hz with {sens.size} sensing slots "
                f"({time.perf_counter() - t0:.2f} s)")
        return plan
