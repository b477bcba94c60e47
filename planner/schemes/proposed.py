"""The paper's proposed SCS scheme and the FHF+Beamforming benchmark (Section V).

* ``proposed``: Algorithm 1 (BCD of P6, P8, P10) from each initial trajectory of
  ``solver.initial_trajectories``; the design with the higher SC-phase ASR is kept (all
  are reported); Algorithm 2 chooses the sensing slots on it (N_c = N); P13 designs the
  beams of those slots.
* ``fhf_bf``: the FHF paths; Algorithm 2 on them; P6 in the SC slots and P13 in the
  sensing slots.

Under ``mavlink.geofence`` both initial trajectories start inside the fence shrunk by its
margin (the straight line by convexity, FHF projected: :func:`planner.schemes.benchmarks.fhf_paths`)
and P8/P10 keep every slot point there.

Statistics go to ``Plan.solver``: the ASR after every BCD block, the result of every
initial trajectory, per-slot rank-one residuals, wall time per stage, conic solves
per subproblem and iteration counts.
"""

from __future__ import annotations

import copy
import json
import threading
import time
from collections import OrderedDict
from contextlib import contextmanager

import numpy as np

from ..beams import covariance
from ..errors import SolverError
from ..parallel import fork_map
from ..plan import Plan
from ..trajectory import straight_trajectory
from ..optim.beam_blocks import sc_beams
from ..optim.bcd import mrt_beams, run_bcd, warm_beams
from ..optim.beamforming import _SLOT_FROZEN, _SLOT_TOL
from ..optim.trajectory import _GROW_RATIO
from ..optim.scs import choose_sensing_slots, scs_phase
from ..optim.rates import secrecy_rates
from ..optim.solve import SolveStats, single_threaded_blas, solver_record
from .benchmarks import _flyable_info, fhf_paths

__all__ = ["Proposed", "FhfBeamforming", "initial_tracks", "sc_design_key", "shared_sc_designs"]


def initial_tracks(sc, name: str):
    """The BCD starting tracks (N+1, 2) of Alice and Jack: ``straight`` or ``fhf``."""
    if name == "straight" and sc.has_dynamics_limits:
        from ..flyable import flyable_straight

        alice = flyable_straight(sc, "alice")
        return alice, flyable_straight(sc, "jack", other_m=alice)
    if name == "straight":
        return (straight_trajectory(sc.alice_start_m, sc.alice_end_m, sc.n_slots),
                straight_trajectory(sc.jack_start_m, sc.jack_end_m, sc.n_slots))
    if name == "fhf":
        return fhf_paths(sc)
    raise ValueError(f"unknown initial trajectory {name!r}")  # the schema admits only the two


def _finish(scheme, sc, alice, jack, scs, stats, t0, extra, sc_design_reused: bool = False) -> Plan:
    """The Plan; its ``solver`` section is a function of the mission only (the wall times are kept
    ``Plan.timing``)."""
    solver = {**extra, **stats.to_dict(), **scs.info,
              "rank_one_residual_w_a": scs.residual_a.tolist(), "rank_one_residual_w_j": scs.residual_j.tolist(),
              "beam_warm_start": sc.beam_warm_start,
              "numerics": {**solver_record(), "sca_slot_rule": {"own_gain_factor": _SLOT_TOL, "frozen_factor": _SLOT_FROZEN},
                           "trust_growth_ratio": _GROW_RATIO}}
    timing = {**stats.timing(), "wall_time_s": time.perf_counter() - t0}
    if sc_design_reused:
        timing["sc_design_reused"] = True
    args = (scheme, sc, alice, jack, scs.W_a, scs.W_j, scs.R_r, scs.w_a, scs.w_j, scs.targets, solver)
    return Plan(*args, timing=timing)  # wall times travel with the plan, never into its file


# Scenario keys that Algorithm 1 (the SC design with N_c = N) never reads: those of the sensing phase.
# Its SC slots carry no sensing signal (R_r = 0, so phi_rb and phi_re multiply zeros) and no sensing
# constraint.  Missions that differ only in them share one SC design: a figure that sweeps Gamma, K or
# Delta_Ns runs BCD once per series (tests/test_sc_design_reuse.py checks the bytes are the same).
# Only inside :func:`shared_sc_designs` (the figure runner's groups): a plain plan() always runs BCD.
_SENSING_ONLY = {"sensing": None, "ground": ("targets_m", "target_seed"),
                 "radio": ("phi_rb", "phi_rb_db", "phi_re", "phi_re_db")}
_SC_DESIGNS: OrderedDict = OrderedDict()  # sc_design_key -> [(BcdResult, SolveStats)], this process only
_SC_DESIGNS_MAX = 16
_SC_LOCK = threading.Lock()
_SHARING = [0]  # depth of shared_sc_designs() blocks


@contextmanager
def shared_sc_designs():
    """Within the block, `proposed` plans of missions with the same :func:`sc_design_key` share one SC
    design (computed by the first, copied for the others; their plans are the same bytes as if each
    had run it).  The designs are forgotten when the outermost block ends."""
    with _SC_LOCK:
        _SHARING[0] += 1
    try:
        yield
    finally:
        with _SC_LOCK:
            _SHARING[0] -= 1
            if _SHARING[0] == 0:
                _SC_DESIGNS.clear()


def sc_design_key(sc) -> str:
    """What the SC design (Algorithm 1) of ``sc`` depends on: the mission without its name, description
    and the keys of :data:`_SENSING_ONLY`.  Two missions with the same key get the same BCD result."""
    doc = copy.deepcopy(sc.raw)
    doc.pop("name", None)
    doc.pop("description", None)
    for section, keys in _SENSING_ONLY.items():
        if keys is None:
            doc.pop(section, None)
        elif isinstance(doc.get(section), dict):
            for k in keys:
                doc[section].pop(k, None)
    return json.dumps(doc, sort_keys=True, default=str)


def _bcd_runs(sc, name, log):
    """Algorithm 1 from every initial trajectory, or (inside :func:`shared_sc_designs`) the copy of an
    earlier result for a mission with the same :func:`sc_design_key` (the same numbers: BCD is a pure
    function of it).  Returns (runs, reused)."""
    if not _SHARING[0]:
        return _run_bcd_all(sc, name, log), False
    key = sc_design_key(sc)
    with _SC_LOCK:
        done = _SC_DESIGNS.get(key)
        if done is not None:
            _SC_DESIGNS.move_to_end(key)
    if done is not None:
        if log:
            log(f"[{name}] SC design (Algorithm 1) reused: this process planned it for a mission that differs "
                "only in its sensing keys")
        out = []
        for run, st in copy.deepcopy(done):
            st.stage_time_s = {k: 0.0 for k in st.stage_time_s}  # no time was spent on it here
            st.compile_time_s = 0.0
            out.append((run, st))
        return out, True
    runs = _run_bcd_all(sc, name, log)
    with _SC_LOCK:
        _SC_DESIGNS[key] = copy.deepcopy(runs)
        while len(_SC_DESIGNS) > _SC_DESIGNS_MAX:
            _SC_DESIGNS.popitem(last=False)
    return runs, False


def _run_bcd_all(sc, name, log):
    """Algorithm 1 from every initial trajectory: [(BcdResult, SolveStats)] in the scenario's order.

    The runs are independent (each its own tracks, beams and statistics, and no solver state is
    kept between solves), so on a multi-core machine they run in parallel
    (:func:`planner.parallel.fork_map`: forked children where that is safe, else threads); the
    first run logs as it goes, the others' lines are replayed afterwards in the scenario's order.
    The result is the same as running them one after the other."""
    inits = list(sc.initial_trajectories)
    first = inits[0] if inits else None

    def one(init):
        lines: list[str] = []
        log_ = log if init == first else (lines.append if log else None)
        st = SolveStats()
        a0, j0 = initial_tracks(sc, init)
        return run_bcd(sc, init, a0, j0, st, log=log_, tag=f"[{name}/{init}] "), st, lines

    out = []
    for run, st, lines in fork_map(one, inits, threads=True):
        for ln in lines:
            log(ln)
        out.append((run, st))
    return out


class Proposed:
    """Proposed SCS scheme: BCD (Algorithm 1) + greedy slots (Algorithm 2) + P13."""

    name = "proposed"

    def plan(self, scenario, log=None) -> Plan:
        with single_threaded_blas():
            return self._plan(scenario, log)

    def _plan(self, scenario, log=None) -> Plan:
        sc, t0, stats = scenario, time.perf_counter(), SolveStats()
        runs = []
        bcd, reused = _bcd_runs(sc, self.name, log)
        for run, st in bcd:
            stats.merge(st)
            if log and run.skipped:
                log(f"[{self.name}/{run.initial}] skipped: {run.skipped}")
            runs.append(run)
        done = [r for r in runs if r.skipped is None]
        if not done:
            raise SolverError(f"{self.name}: no feasible initial trajectory ({'; '.join(r.skipped for r in runs)})")
        best = max(done, key=lambda r: r.asr_bps_hz)
        if sc.geofence is not None:  # P8/P10 keep the fence; a track outside it is a bug, never a plan
            bad = sc.geofence.slot_violations(best.alice_m, "Alice") + sc.geofence.slot_violations(best.jack_m, "Jack")
            if bad:
                raise SolverError(f"{self.name} ({best.initial} start): " + "; ".join(bad))
        if log:
            log(f"[{self.name}] SC design: " + ", ".join(f"{r.initial} {r.asr_bps_hz:.4f}" for r in done)
                + f" bps/Hz; keeping {best.initial}")
        with stats.stage("scs"):
            scs = scs_phase(sc, best.alice_m, best.jack_m, best.w_a, best.w_j, best.W_a, best.W_j,
                            best.residual_a, best.residual_j, stats, scheme=self.name)
        extra = {"method": "BCD (Algorithm 1: P6 SDR+SCA+rank-one penalty, P8/P10 trust-region SCA), "
                           "greedy sensing slots (Algorithm 2), P13 in the sensing slots",
                 "initial_trajectories": [r.summary() for r in runs], "kept_initial_trajectory": best.initial,
                 "sc_asr_bps_hz": best.asr_bps_hz, "asr_after_block": best.asr_after_block,
                 "bcd_iterations": best.iterations,
                 "bcd_iterations_total": int(sum(r.iterations for r in runs))}
        plan = _finish(self.name, sc, best.alice_m, best.jack_m, scs, stats, t0, extra, sc_design_reused=reused)
        if log:
            log(f"[{self.name}] ASR {plan.asr_bps_hz:.4f} bps/Hz with {int(np.sum(scs.targets >= 0))} sensing slots "
                f"({stats.n_solves} conic solves, {time.perf_counter() - t0:.1f} s)")
        return plan


class FhfBeamforming:
    """FHF+Beamforming benchmark: FHF paths, greedy slots, P6 in SC slots, P13 in sensing slots."""

    name = "fhf_bf"

    def plan(self, scenario, log=None) -> Plan:
        with single_threaded_blas():
            return self._plan(scenario, log)

    def _plan(self, scenario, log=None) -> Plan:
        sc, t0, stats = scenario, time.perf_counter(), SolveStats()
        how: dict = {}
        alice, jack = fhf_paths(sc, how)
        ua, uj = alice[1:], jack[1:]
        targets = choose_sensing_slots(sc, alice, jack)
        w_mrt_a, w_mrt_j = mrt_beams(sc, ua, uj)
        sc_idx = np.flatnonzero(targets < 0)
        w_a, w_j = w_mrt_a.copy(), w_mrt_j.copy()
        W_a, W_j = covariance(w_a), covariance(w_j)
        res_a, res_j = np.zeros(sc.n_slots), np.zeros(sc.n_slots)
        # warm start of every slot (the sensing slots' P13 starts from these SC beams too)
        wa_warm, wj_warm = warm_beams(sc, ua, uj, w_mrt_a, w_mrt_j, fixed_paths=True)
        info = {}
        if sc_idx.size:
            with stats.stage("beamforming"):
                blk = sc_beams(sc, ua[sc_idx], uj[sc_idx], wa_warm[sc_idx], wj_warm[sc_idx], stats, sc_idx + 1)
            old = _rates(sc, ua[sc_idx], uj[sc_idx], w_mrt_a[sc_idx], w_mrt_j[sc_idx])
            up = blk.rates_bps_hz >= old  # never below the MRT beams of the FHF benchmark
            w_a[sc_idx] = np.where(up[:, None], blk.w_a, w_mrt_a[sc_idx])
            w_j[sc_idx] = np.where(up[:, None], blk.w_j, w_mrt_j[sc_idx])
            W_a[sc_idx] = np.where(up[:, None, None], blk.W_a, W_a[sc_idx])
            W_j[sc_idx] = np.where(up[:, None, None], blk.W_j, W_j[sc_idx])
            res_a[sc_idx], res_j[sc_idx] = np.where(up, blk.residual_a, 0), np.where(up, blk.residual_j, 0)
            info = {"p6_sca_iterations": blk.sca_iterations, "p6_merit_bps_hz": blk.merit_bps_hz}
        sens = targets >= 0
        w_a[sens], w_j[sens] = wa_warm[sens], wj_warm[sens]
        W_a[sens], W_j[sens] = covariance(wa_warm[sens]), covariance(wj_warm[sens])
        with stats.stage("scs"):
            scs = scs_phase(sc, alice, jack, w_a, w_j, W_a, W_j, res_a, res_j, stats, scheme=self.name,
                            targets=targets, extra_starts=((w_mrt_a, w_mrt_j),))
        extra = {"method": "FHF paths, greedy sensing slots (Algorithm 2), P6 in SC slots, P13 in sensing slots",
                 **info, **_flyable_info(how, True, self.name, log)}
        plan = _finish(self.name, sc, alice, jack, scs, stats, t0, extra)
        if log:
            log(f"[{self.name}] ASR {plan.asr_bps_hz:.4f} bps/Hz ({stats.n_solves} conic solves, "
                f"{time.perf_counter() - t0:.1f} s)")
        return plan


def _rates(sc, ua, uj, w_a, w_j):
    return secrecy_rates(sc, ua, uj, covariance(w_a), covariance(w_j))
