"""Solving conic problems with Clarabel, checking their status, and the statistics every
optimiser block records (conic solves, iterations, wall time per stage).

Two paths: :func:`clarabel_solve` hands matrices that a block assembled itself straight to
Clarabel (the beamforming and trajectory subproblems, one fresh solver per solve); and
:func:`solve_status` solves a compiled cvxpy problem (the flyable trajectory problems and the
reference formulations the tests check the direct matrices against).

Determinism: a plan must be a function of the mission only.  Every solve builds a fresh
Clarabel solver with the fixed settings :data:`CLARABEL_SETTINGS` (single-threaded QDLDL);
cvxpy's default ``warm_start=True`` would instead keep the solver of a compiled problem and
only ``update()`` its data, and an updated Clarabel solver does not return what a fresh one
returns (the equilibration and set-up of the data it was built with are kept: a P6 slot
problem solved after another one moved by 7e-6), so a solve depended on what the process had
solved before with that compiled problem.  :func:`solver_record`
writes these settings and the library versions into the plan.

Only ``optimal`` counts as success: ``optimal_inaccurate`` and every other status are
failures that the caller retries from a perturbed start before raising
:class:`planner.errors.SolverError` naming the block and the slot (a beamforming slot's
retry may use an ``optimal_inaccurate`` solution: the model's merit test still guards it).
"""

from __future__ import annotations

import threading
import time
import warnings
from importlib.metadata import PackageNotFoundError, version
from collections import defaultdict
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import lru_cache

import clarabel
import numpy as np
import scipy.sparse as sp

__all__ = ["SolveStats", "solve_status", "assert_dpp", "STAGES", "clarabel_solve", "CLARABEL_SETTINGS",
           "solver_record", "OPTIMAL", "OPTIMAL_INACCURATE", "record_timing", "plan_timing"]

# Clarabel settings of every solve (its defaults otherwise); pinned so that no choice depends on
# the machine (``direct_solve_method="auto"`` and ``max_threads=0`` would).
CLARABEL_SETTINGS: dict = {"verbose": False, "direct_solve_method": "qdldl", "max_threads": 1}
# the same settings through cvxpy (its Clarabel interface passes them on)
CLARABEL_OPTIONS: dict = dict(CLARABEL_SETTINGS)

# cvxpy's status strings (cvxpy itself is imported only where a cvxpy problem is solved: it takes
# seconds to import and the direct path does not need it)
OPTIMAL, OPTIMAL_INACCURATE = "optimal", "optimal_inaccurate"
_STATUS = {"Solved": OPTIMAL, "AlmostSolved": OPTIMAL_INACCURATE, "PrimalInfeasible": "infeasible",
           "DualInfeasible": "unbounded", "AlmostPrimalInfeasible": "infeasible_inaccurate",
           "AlmostDualInfeasible": "unbounded_inaccurate"}


_LOCAL = threading.local()


def _settings():
    """This thread's Clarabel settings object (Clarabel copies it into each solver it builds)."""
    st = getattr(_LOCAL, "settings", None)
    if st is None:
        st = clarabel.DefaultSettings()
        for k, v in CLARABEL_SETTINGS.items():
            setattr(st, k, v)
        _LOCAL.settings = st
    return st


class _Csc:
    """The attributes Clarabel reads from a scipy CSC matrix (scipy's constructor checks cost more
    than a small solve's set-up); :func:`clarabel_solve` falls back to scipy if Clarabel refuses it."""

    has_canonical_format = True
    has_sorted_indices = True

    def __init__(self, data, indices, indptr, shape):
        self.data, self.indices, self.indptr, self.shape = data, indices, indptr, shape
        self.nnz = len(data)

    def scipy(self):
        return sp.csc_matrix((self.data, self.indices, self.indptr), shape=self.shape)


@lru_cache(maxsize=256)
def _zero_p(n: int) -> _Csc:
    return _Csc(np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(n + 1, dtype=np.int64), (n, n))


def dense_to_csc(A: np.ndarray) -> _Csc:
    """A dense 2-D array as canonical CSC arrays (nonzeros by columns)."""
    A = np.asarray(A, dtype=float)
    nz = A.T != 0  # column-major scan
    _, rows = np.nonzero(nz)
    indptr = np.zeros(A.shape[1] + 1, dtype=np.int64)
    np.cumsum(np.count_nonzero(nz, axis=1), out=indptr[1:])
    return _Csc(A.T[nz], rows.astype(np.int64), indptr, A.shape)


def dense_to_csc_batch(A: np.ndarray) -> list:
    """(n, rows, cols) dense -> n CSC matrices, as :func:`dense_to_csc` of each (one pass over all)."""
    A = np.asarray(A, dtype=float)
    n, rows, cols = A.shape
    At = np.ascontiguousarray(np.swapaxes(A, 1, 2))  # (n, cols, rows): column-major per slot
    mask = At != 0
    counts = np.count_nonzero(mask, axis=2)  # (n, cols)
    _, _, r = np.nonzero(mask)  # ordered by slot, column, row
    data = At[mask]
    r = r.astype(np.int64)
    ends = np.cumsum(counts.sum(axis=1))
    out = []
    for i in range(n):
        lo = 0 if i == 0 else int(ends[i - 1])
        indptr = np.zeros(cols + 1, dtype=np.int64)
        np.cumsum(counts[i], out=indptr[1:])
        out.append(_Csc(data[lo:ends[i]], r[lo:ends[i]], indptr, (rows, cols)))
    return out


_LIGHT = [True]  # Clarabel accepts _Csc (checked on the first solve)


def _new_solver(P, q, A, b, cones):
    if _LIGHT[0]:
        try:
            return clarabel.DefaultSolver(P, q, A, b, cones, _settings())
        except (TypeError, AttributeError):  # pragma: no cover - another Clarabel version
            _LIGHT[0] = False
    return clarabel.DefaultSolver(P.scipy(), q, A.scipy(), b, cones, _settings())


def clarabel_solve(q: np.ndarray, A, b: np.ndarray, cones: list) -> tuple[str, np.ndarray | None]:
    """min q^T x  s.t.  A x + s = b, s in ``cones``: (cvxpy-style status, x or None).

    ``A``: dense array, sparse matrix or the result of :func:`dense_to_csc`.  ``x`` is returned for ``optimal`` and
    ``optimal_inaccurate`` (Clarabel's AlmostSolved: the reduced tolerances met); callers
    decide whether they accept the latter."""
    n = len(q)
    if isinstance(A, _Csc):
        pass
    elif not isinstance(A, np.ndarray):
        A = sp.csc_matrix(A)
        A = _Csc(A.data, A.indices.astype(np.int64), A.indptr.astype(np.int64), A.shape)
    else:
        A = dense_to_csc(A)
    try:
        sol = _new_solver(_zero_p(n), np.asarray(q, float), A, np.asarray(b, float), cones).solve()
    except BaseException as e:  # a panic inside the solver (numerical breakdown) is a failed solve
        if isinstance(e, (KeyboardInterrupt, SystemExit)):
            raise
        return f"solver_error ({str(e).splitlines()[0][:80] if str(e) else type(e).__name__})", None
    status = _STATUS.get(str(sol.status), f"solver_error ({sol.status})")
    return status, (np.array(sol.x) if status in (OPTIMAL, OPTIMAL_INACCURATE) else None)


def solver_record() -> dict:
    """What the plan's numbers depend on besides the mission: Clarabel settings, library versions,
    the BLAS thread count planning pins (:func:`single_threaded_blas`).  No random numbers are
    drawn while planning (the targets' seed is part of the mission), hence no seeds."""
    versions = {}
    for pkg in ("numpy", "scipy", "cvxpy", "clarabel"):
        try:
            versions[pkg] = version(pkg)
        except PackageNotFoundError:  # pragma: no cover - all are dependencies
            versions[pkg] = None
    return {"solver": "Clarabel", "clarabel_settings": dict(CLARABEL_SETTINGS), "fresh_solver_per_solve": True,
            "blas_threads": 1, "random_seeds": None, "versions": versions}

# stage names used in the statistics and in benchmarks/plan_speed.py
STAGES = ("beamforming", "alice_trajectory", "jack_trajectory", "scs")


def assert_dpp(problem, name: str):
    """Every subproblem is compiled once and re-solved with new Parameter values (DPP)."""
    if not problem.is_dcp(dpp=True):  # pragma: no cover - a programming error, caught by the tests
        raise AssertionError(f"{name}: the problem is not DPP; it would be recompiled at every solve")
    return problem


def solve_status(problem) -> str:
    """Solve a cvxpy problem with Clarabel and return the cvxpy status (solver exceptions become a status)."""
    import cvxpy as cp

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

    def solve(self, problem, block: str) -> str:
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
        self.record(block, status)
        return status

    def record(self, block: str, status: str) -> str:
        """Count one conic solve of ``block`` (a direct :func:`clarabel_solve` call)."""
        self.solves[block] += 1
        if status != OPTIMAL:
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

    def merge(self, other: "SolveStats") -> None:
        """Add another run's counters and times (runs of one plan in threads keep their own stats)."""
        for k, v in other.solves.items():
            self.solves[k] += v
        for k, v in other.failures.items():
            self.failures[k] += v
        for k, v in other.stage_time_s.items():
            self.stage_time_s[k] = self.stage_time_s.get(k, 0.0) + v
        self.compile_time_s += other.compile_time_s

    def to_dict(self) -> dict:
        """The counters for the plan's ``solver`` section: a function of the mission only (no times)."""
        return {"conic_solves": dict(sorted(self.solves.items())), "conic_solves_total": self.n_solves,
                "solver_failures_retried": dict(sorted(self.failures.items()))}

    def timing(self) -> dict:
        """Wall times (not in the plan file, which must not depend on the machine's load): see :func:`plan_timing`."""
        return {"stage_time_s": dict(self.stage_time_s), "first_solve_incl_compile_s": self.compile_time_s}


# wall times of the plans made in this process, by plan object (Plan is frozen, and its file holds no times)
# --- BLAS threads ----------------------------------------------------------------------------------
# The optimiser's linear algebra is on matrices of at most 2M x 2M: BLAS threads only cost (spinning
# threads of two BCD runs compete for the cores) and could make sums depend on the thread count.
# Planning therefore runs with single-threaded BLAS, whatever OPENBLAS_NUM_THREADS says; threadpoolctl
# is used if it is installed, else the OpenBLAS libraries loaded in the process are asked directly.
_SET = ("openblas_set_num_threads", "scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
        "openblas_set_num_threads64_")
_GET = ("openblas_get_num_threads", "scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads",
        "openblas_get_num_threads64_")


def _openblas_libs() -> list:
    """(get, set) functions of every OpenBLAS loaded in this process (Linux: read from /proc/self/maps)."""
    import ctypes

    paths = []
    try:
        with open("/proc/self/maps") as f:
            for line in f:
                p = line.split()[-1] if line.strip() else ""
                if "openblas" in p.lower() and p.endswith(tuple([".so"] + [f".so.{i}" for i in range(10)])) \
                        and p not in paths:
                    paths.append(p)
    except OSError:  # not Linux: threadpoolctl or nothing
        return []
    out = []
    for p in paths:
        try:
            lib = ctypes.CDLL(p)
        except OSError:
            continue
        get = next((getattr(lib, n) for n in _GET if hasattr(lib, n)), None)
        set_ = next((getattr(lib, n) for n in _SET if hasattr(lib, n)), None)
        if get is not None and set_ is not None:
            out.append((get, set_))
    return out


@contextmanager
def single_threaded_blas():
    """Run the block with one BLAS thread (restored afterwards); a no-op where that cannot be set."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        threadpool_limits = None
    if threadpool_limits is not None:
        with threadpool_limits(limits=1, user_api="blas"):
            yield
        return
    libs = _openblas_libs()
    old = [get() for get, _ in libs]
    for _, set_ in libs:
        set_(1)
    try:
        yield
    finally:
        for (_, set_), n in zip(libs, old):
            set_(n)


def blas_threads() -> dict:
    """The current BLAS thread counts by library (for the plan's record)."""
    return {f"openblas_{i}": int(get()) for i, (get, _) in enumerate(_openblas_libs())}
