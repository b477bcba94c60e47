"""Solving a compiled cvxpy problem with Clarabel, checking its status, and the statistics
every optimiser block records (conic solves, iterations, wall time per stage).

Only ``optimal`` counts as success: ``optimal_inaccurate`` and every other status are
failures that the caller retries from a perturbed start before raising
:class:`planner.errors.SolverError` naming the block and the slot.
"""

from __future__ import annotations

import time
import warnings
from collections import defaultdict
from contextlib import contextmanager
from dataclasses import dataclass, field

import cvxpy as cp

__all__ = ["SolveStats", "solve_status", "assert_dpp", "STAGES"]

# Clarabel settings of every solve (its defaults otherwise)
CLARABEL_OPTIONS: dict = {}

# stage names used in the statistics and in benchmarks/plan_speed.py
STAGES = ("beamforming", "alice_trajectory", "jack_trajectory", "scs")


def assert_dpp(problem: cp.Problem, name: str) -> cp.Problem:
    """Every subproblem is compiled once and re-solved with new Parameter values (DPP)."""
    if not problem.is_dcp(dpp=True):  # pragma: no cover - a programming error, caught by the tests
        raise AssertionError(f"{name}: the problem is not DPP; it would be recompiled at every solve")
    return problem


def solve_status(problem: cp.Problem) -> str:
    """Solve with Clarabel and return the cvxpy status (solver exceptions become a status)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "solution may be inaccurate": we read the status instead
        try:
            problem.solve(solver=cp.CLARABEL, warm_start=False, **CLARABEL_OPTIONS)
        except cp.error.SolverError as e:  # Clarabel gave up (numerical error, max iterations)
            return f"solver_error ({str(e).splitlines()[0][:80]})"
    return str(problem.status)


@dataclass
class SolveStats:
    """Counters of one scheme run: conic solves per block, wall time per stage."""

    solves: dict = field(default_factory=lambda: defaultdict(int))
    failures: dict = field(default_factory=lambda: defaultdict(int))
    stage_time_s: dict = field(default_factory=lambda: {s: 0.0 for s in STAGES})
    compile_time_s: float = 0.0

    def solve(self, problem: cp.Problem, block: str) -> str:
        """One conic solve of ``block`` (P6, P8, P10, P13); returns the status.

        The first solve of a problem object includes cvxpy's one-off DPP compilation;
        its wall time is added to ``compile_time_s`` (and to the running stage).
        """
        first = getattr(problem, "_a2g_solved", False) is False
        t0 = time.perf_counter()
        status = solve_status(problem)
        if first:
            problem._a2g_solved = True
            self.compile_time_s += time.perf_counter() - t0
        self.solves[block] += 1
        if status != cp.OPTIMAL:
            self.failures[block] += 1
        return status

    @contextmanager
    def stage(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.stage_time_s[name] = self.stage_time_s.get(name, 0.0) + time.perf_counter() - t0

    @property
    def n_solves(self) -> int:
        return int(sum(self.solves.values()))

    def to_dict(self) -> dict:
        return {"conic_solves": dict(self.solves), "conic_solves_total": self.n_solves,
                "solver_failures_retried": dict(self.failures),
                "stage_time_s": dict(self.stage_time_s), "first_solve_incl_compile_s": self.compile_time_s}
