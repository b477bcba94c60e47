"""Algorithm 1: block coordinate descent over beams (P6), Alice's trajectory (P8) and
Jack's trajectory (P10) for the SC design with N_c = N.

Each block is monotone in the true ASR (the model on the transmitted rank-one beams):
the beam block keeps, per slot, the better of the new and the incoming beams; the
trajectory blocks accept only steps that raise the ASR.  The ASR after every block is
recorded (``asr_after_block``); Algorithm 1 stops when an iteration improves it by less
than ``solver.bcd_tol_bps_hz`` (phi_0) or after ``solver.bcd_max_iter`` iterations.

Initial beams: MRT at full power (Alice towards Bob, Jack towards Eve); every beam
block's P6 SCA starts from the incoming beams, unless ``solver.beam_warm_start`` is
``always``: then the closed-form best responses of :mod:`planner.optim.closed_form` run
first (beyond the paper).  Not the default: the closed form places exact nulls (Jack's
AN at Bob), which makes the rate so sensitive to position that the fixed-beam
trajectory blocks barely move; on case 1 BCD ended lower with it (9.54 / 9.73 bps/Hz
from the straight / FHF start after 20 iterations, against 9.73 / 9.82 without, measured
with the earlier block-wise SDR solver), though in a third of the time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..beams import covariance
from ..model import trajectory_report
from .beam_blocks import sc_beams
from .closed_form import alternating_warm_start, mrt_beams
from .rates import asr as _model_asr
from .rates import secrecy_rates
from .solve import SolveStats
from .trajectory import AliceTrajectory, JackTrajectory

__all__ = ["BcdResult", "run_bcd", "mrt_beams", "warm_beams"]


def warm_beams(sc, alice_m, jack_m, w_a, w_j, fixed_paths: bool = False):
    """The P6 starting beams: the given ones, improved by the closed-form best responses when
    ``solver.beam_warm_start`` asks for it (``fixed_paths``: only for paths that are not optimised)."""
    mode = sc.beam_warm_start
    if mode == "always" or (mode == "fixed_paths" and fixed_paths):
        w_a, w_j, _ = alternating_warm_start(sc, alice_m, jack_m, w_a, w_j)
    return w_a, w_j


@dataclass
class BcdResult:
    """Outcome of Algorithm 1 from one initial trajectory."""

    initial: str
    alice_m: np.ndarray  # (N+1, 2)
    jack_m: np.ndarray
    w_a: np.ndarray  # transmitted beams of the final design (N, M)
    w_j: np.ndarray
    W_a: np.ndarray  # the SDR covariance each beam came from (w w^H where it is not an SDR beam)
    W_j: np.ndarray
    residual_a: np.ndarray  # lambda_2 / lambda_1 of W_a per slot
    residual_j: np.ndarray
    asr_bps_hz: float
    asr_after_block: list = field(default_factory=list)  # [{"iteration", "block", "asr_bps_hz"}]
    iterations: int = 0
    sca_iterations: dict = field(default_factory=dict)
    skipped: str | None = None  # why this initial trajectory was not optimised

    def summary(self) -> dict:
        return {"initial": self.initial, "asr_bps_hz": self.asr_bps_hz, "bcd_iterations": self.iterations,
                "asr_after_block": self.asr_after_block, "sca_iterations": self.sca_iterations,
                "skipped": self.skipped}


def _asr(sc, alice, jack, w_a, w_j) -> float:
    return _model_asr(sc, alice[1:], jack[1:], covariance(w_a), covariance(w_j))


def _restart(sc, last_radius_m: float) -> float:
    """Trust radius a trajectory block starts with: one growth step above where the previous
    block of the same UAV ended (psi <- psi / r), at most ``solver.trust_radius_m``."""
    return min(sc.trust_radius_m, max(last_radius_m, 1e-2) / sc.trust_shrink)


def run_bcd(sc, initial: str, alice0, jack0, stats: SolveStats, log=None, tag: str = "") -> BcdResult:
    """Algorithm 1 from the tracks ``alice0``/``jack0`` (N+1, 2)."""
    alice, jack = np.array(alice0, dtype=float), np.array(jack0, dtype=float)
    rep = trajectory_report(sc, alice, jack)
    w_a, w_j = mrt_beams(sc, alice[1:], jack[1:])
    asr = _asr(sc, alice, jack, w_a, w_j)
    history = [{"iteration": 0, "block": "initial", "asr_bps_hz": asr}]
    sca = {"P6": [], "P8": [], "P10": []}
    if rep.min_separation_m < sc.d_min_m * (1 - 1e-9):
        why = f"initial trajectory violates (3): min separation {rep.min_separation_m:.3f} m < d_min = {sc.d_min_m:g} m"
        return BcdResult(initial, alice, jack, w_a, w_j, covariance(w_a), covariance(w_j), np.zeros(len(w_a)),
                         np.zeros(len(w_a)), asr, history, 0, sca, skipped=why)
    alice_p, jack_p = AliceTrajectory.for_scenario(sc), JackTrajectory.for_scenario(sc)
    W_a, W_j = covariance(w_a), covariance(w_j)
    res_a, res_j = np.zeros(len(w_a)), np.zeros(len(w_a))
    radius = {"alice": sc.trust_radius_m, "jack": sc.trust_radius_m}  # carried across iterations
    it = 0
    for it in range(1, sc.bcd_max_iter + 1):
        asr_start = asr
        t0 = time.perf_counter()
        with stats.stage("beamforming"):  # (P6.t_1) until converged
            wa0, wj0 = warm_beams(sc, alice[1:], jack[1:], w_a, w_j)
            beams = sc_beams(sc, alice[1:], jack[1:], wa0, wj0, stats)
            # keep the incoming beams where neither warm start nor SDR beat them (monotone block)
            old = secrecy_rates(sc, alice[1:], jack[1:], covariance(w_a), covariance(w_j))
            up = beams.rates_bps_hz >= old
            w_a, w_j = np.where(up[:, None], beams.w_a, w_a), np.where(up[:, None], beams.w_j, w_j)
            W_a = np.where(up[:, None, None], beams.W_a, W_a)
            W_j = np.where(up[:, None, None], beams.W_j, W_j)
            res_a, res_j = np.where(up, beams.residual_a, res_a), np.where(up, beams.residual_j, res_j)
        asr = _asr(sc, alice, jack, w_a, w_j)
        history.append({"iteration": it, "block": "beamforming", "asr_bps_hz": asr})
        sca["P6"].append(beams.sca_iterations)
        t1 = time.perf_counter()
        Wa, Wj = covariance(w_a), covariance(w_j)
        with stats.stage("alice_trajectory"):  # (P8.t_2)
            step = alice_p.optimise(sc, alice, jack, Wa, Wj, stats, radius_m=_restart(sc, radius["alice"]))
        alice, asr, radius["alice"] = step.track_m, step.asr_bps_hz, step.final_radius_m or radius["alice"]
        history.append({"iteration": it, "block": "alice_trajectory", "asr_bps_hz": asr})
        sca["P8"].append(step.iterations)
        t2 = time.perf_counter()
        with stats.stage("jack_trajectory"):  # (P10.t_3)
            step = jack_p.optimise(sc, jack, alice, Wa, Wj, stats, radius_m=_restart(sc, radius["jack"]))
        jack, asr, radius["jack"] = step.track_m, step.asr_bps_hz, step.final_radius_m or radius["jack"]
        history.append({"iteration": it, "block": "jack_trajectory", "asr_bps_hz": asr})
        sca["P10"].append(step.iterations)
        t3 = time.perf_counter()
        if log:
            log(f"{tag}BCD {it:2d}: ASR {asr:.4f} bps/Hz (beams {t1 - t0:.2f} s, Alice {t2 - t1:.2f} s, "
                f"Jack {t3 - t2:.2f} s)")
        if asr - asr_start < sc.bcd_tol:
            break
    return BcdResult(initial, alice, jack, w_a, w_j, W_a, W_j, res_a, res_j, asr, history, it, sca)
