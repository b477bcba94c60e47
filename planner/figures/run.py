"""Running figure points: one pure worker function, an on-disk cache, three executors.

* :func:`run_point` plans one scheme on one scenario dict and returns a JSON-able
  result (ASR, sum rate, feasibility with the reason, run time, optionally the plan).
  It is a top-level function so process pools and Dask workers can run it.
* :class:`PointCache` stores finished points as ``<sha256>.json``; the key covers the
  whole normalised scenario, the scheme and a fingerprint of the planner's source code,
  so a rerun (or a resumed interrupted run) recomputes nothing that is still valid.
* :func:`run_points` runs the missing points sequentially, on a process pool, or on a
  Dask distributed cluster (``scheduler`` address), caching each as it finishes.  Points run in
  groups (:func:`run_point_group`): the `proposed` points whose missions differ only in their
  sensing keys share one SC design (Algorithm 1 once per group), the costliest groups start first.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
import threading
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from ..errors import A2GError, InfeasibleSensingError, SolverError
from .spec import Point

__all__ = ["run_point", "run_point_group", "PointCache", "point_key", "code_fingerprint", "run_points", "RunStats"]

_PLANNER = Path(__file__).resolve().parents[1]
_NOT_RESULT_CODE = ("figures", "cli.py", "plots.py")  # source that cannot change a point's numbers


def code_fingerprint() -> str:
    """SHA-256 over the planner's source files that determine a point's result and the versions
    of the numerical libraries underneath (a new solver release may move the numbers)."""
    from importlib.metadata import PackageNotFoundError, version

    h = hashlib.sha256()
    for pkg in ("numpy", "scipy", "cvxpy", "clarabel"):
        try:
            h.update(f"{pkg}=={version(pkg)}".encode())
        except PackageNotFoundError:  # pragma: no cover - all are dependencies
            h.update(f"{pkg}==?".encode())
    for f in sorted(_PLANNER.rglob("*.py")):
        rel = f.relative_to(_PLANNER).as_posix()
        if rel.startswith(_NOT_RESULT_CODE):
            continue
        h.update(rel.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def point_key(point: Point, fingerprint: str) -> str:
    doc = {"scenario": point.scenario, "scheme": point.scheme, "keep_plan": point.keep_plan,
           "invalid": point.invalid, "code": fingerprint}
    if point.design != "robust":
        doc["design"] = point.design
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


# Planning is serialised within a process: it pins the process's BLAS to one thread and may fork
# its BCD runs onto the cores, and the flyable trajectory problems are cvxpy problems shared per
# shape (their Parameters are set under a lock).  Processes (pool workers, Dask worker processes)
# give the parallelism; a plan does not depend on which process made it (tests/test_determinism.py).
_PLANNING = threading.Lock()


def run_point(scenario: dict, scheme: str, keep_plan: bool = False, invalid: str | None = None,
              design: str = "robust", inner_workers: int | None = None) -> dict:
    """Plan ``scheme`` on ``scenario``; infeasibility is a result, not an exception.

    ``inner_workers``: cores the planner itself may use (1 when points already run in parallel
    processes: a scheme's own parallel work would only compete with the sibling workers).  ``design``
    "nominal": plan for the paper's single known Eve (the Eve keys removed), judge on ``scenario``."""
    from ..parallel import workers_limit
    from ..scenario import scenario_from_dict
    from ..schemes import get_scheme

    base = {"feasible": False, "reason": "", "asr_bps_hz": None, "sum_rate_bps_hz": None, "plan": None,
            "worst_case_asr_bps_hz": None}
    if invalid is not None:
        return {**base, "reason": invalid, "runtime_s": 0.0}
    with _PLANNING, workers_limit(inner_workers):
        return _plan_point(scenario, scheme, keep_plan, base, scenario_from_dict, get_scheme, design)


def run_point_group(items: list, inner_workers: int | None = None) -> list[dict]:
    """:func:`run_point` of each ``(scenario, scheme, keep_plan, invalid, design)`` in turn, in one process, with
    `proposed` SC designs shared between them (:func:`planner.schemes.proposed.shared_sc_designs`): the
    points of a sweep over Gamma, K or Delta_Ns run Algorithm 1 once.  The same results as one by one."""
    from ..schemes.proposed import shared_sc_designs

    with shared_sc_designs():
        return [run_point(*item, inner_workers=inner_workers) for item in items]


# relative planning cost per slot, for the order in which point groups start (longest first packs the
# workers best); a `proposed` point that reuses its group's SC design costs a tenth of the first
_COST_PER_SLOT = {"proposed": 20.0, "fhf_bf": 1.2, "fast": 1.0}


def _groups(args: dict) -> list[list[str]]:
    """The point keys of ``args`` in groups that run together, the costliest group first: the `proposed`
    points with the same SC design (:func:`planner.schemes.proposed.sc_design_key`) form one group,
    every other point is a group of its own."""
    from ..scenario import scenario_from_dict
    from ..schemes.proposed import sc_design_key

    groups: dict = {}
    cost: dict = {}
    for k, (scenario, scheme, _keep, invalid, design) in args.items():
        gid, n_slots = k, 1.0
        if invalid is None:
            try:
                sc = scenario_from_dict(scenario)
            except A2GError:  # run_point reports it
                sc = None
            if sc is not None:
                n_slots = float(sc.n_slots)
                if scheme == "proposed":  # a nominal design plans the mission without its Eve keys
                    planned = _nominal(sc) if design == "nominal" else sc
                    gid = ("proposed", sc_design_key(planned))
        first = gid not in groups
        groups.setdefault(gid, []).append(k)
        w = _COST_PER_SLOT.get(scheme, 0.02) * n_slots
        cost[gid] = cost.get(gid, 0.0) + (w if first or scheme != "proposed" else 0.1 * w)
    order = sorted(groups, key=lambda g: -cost[g])  # stable: equal costs keep the points' order
    return [groups[g] for g in order]


def _nominal(sc):
    """The mission for the paper's single, exactly known Eve (``ground.eve_m``): the Eve keys removed."""
    return sc.with_overrides({"ground.eve_uncertainty_m": None, "ground.eves_m": None}) if sc.robust_eve else sc


def _plan_point(scenario, scheme, keep_plan, base, scenario_from_dict, get_scheme, design="robust") -> dict:
    t0 = time.perf_counter()
    try:
        sc = scenario_from_dict(scenario)
        if design == "nominal" and sc.robust_eve:  # planned for the paper's Eve, judged where Eve may be
            from ..plan import Plan

            p = get_scheme(scheme).plan(_nominal(sc))
            plan = Plan(p.scheme, sc, p.alice_m, p.jack_m, p.W_a, p.W_j, p.R_r, p.w_a, p.w_j, p.targets, p.solver)
        else:
            plan = get_scheme(scheme).plan(sc)
    except InfeasibleSensingError as e:
        return {**base, "reason": str(e), "runtime_s": time.perf_counter() - t0}
    except SolverError as e:
        return {**base, "reason": f"solver failed: {e}", "runtime_s": time.perf_counter() - t0}
    from ..safety import unsafe_note

    rates = plan.metrics.secrecy_rate_bps_hz
    # the benchmark value is kept, but a plan the pre-flight gate would refuse is flagged
    wc = plan.worst_case
    return {"feasible": True, "reason": "", "asr_bps_hz": plan.asr_bps_hz, "sum_rate_bps_hz": float(rates.sum()),
            "worst_case_asr_bps_hz": plan.asr_bps_hz if wc is None else wc["worst_case_asr_bps_hz"],
            "runtime_s": time.perf_counter() - t0, "plan": plan.to_dict() if keep_plan else None,
            "unsafe": unsafe_note(plan) or ""}


class PointCache:
    """Finished points on disk, one JSON file per point key."""

    def __init__(self, directory: str | Path):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)

    def get(self, key: str) -> dict | None:
        p = self.dir / f"{key}.json"
        try:
            return json.loads(p.read_text())
        except (OSError, json.JSONDecodeError):
            return None

    def put(self, key: str, result: dict) -> None:
        fd, tmp = tempfile.mkstemp(dir=self.dir, prefix=".", suffix=".tmp")
        try:
            with os.fdopen(fd, "w") as f:
                json.dump(result, f)
            os.replace(tmp, self.dir / f"{key}.json")
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


@dataclass
class RunStats:
    points: int = 0
    cache_hits: int = 0
    computed: int = 0
    duplicates: int = 0  # points identical to another point of the run (computed once)
    wall_s: float = 0.0


def _progress(total: int, quiet: bool):
    """A tqdm bar on a TTY, one line per point otherwise, nothing when quiet."""
    if quiet or total == 0:
        return None, None
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=total, unit="point", file=sys.stderr, dynamic_ncols=True)
        return bar, None
    state = {"done": 0}

    def line(point: Point, res: dict) -> None:
        state["done"] += 1
        what = f"ASR {res['asr_bps_hz']:.4f}" if res["feasible"] else "infeasible"
        x = "" if point.x is None else f" x={point.x:g}"
        ser = f" [{point.series}]" if point.series else ""
        print(f"[{state['done']}/{total}] {point.figure}{ser}{x} {point.scheme}: {what} "
              f"({res['runtime_s']:.1f} s)", file=sys.stderr, flush=True)

    return None, line


def run_points(points: list[Point], cache: PointCache, jobs: int = 1, scheduler: str | None = None,
               quiet: bool = False) -> tuple[list[dict], RunStats]:
    """Results for ``points`` (same order), from the cache or computed; each cached on completion."""
    t0 = time.perf_counter()
    fp = code_fingerprint()
    keys = [point_key(p, fp) for p in points]
    results: list[dict | None] = [cache.get(k) for k in keys]
    stats = RunStats(points=len(points))
    # identical points (same key) are computed once
    todo: dict[str, list[int]] = {}
    for i, (k, r) in enumerate(zip(keys, results)):
        if r is None:
            todo.setdefault(k, []).append(i)
        else:
            stats.cache_hits += 1
    stats.duplicates = sum(len(ix) - 1 for ix in todo.values())
    bar, line = _progress(len(todo), quiet)

    def finish(key: str, res: dict) -> None:
        cache.put(key, res)
        for i in todo[key]:
            results[i] = {**res, "cached": False}
        stats.computed += 1
        if bar is not None:
            bar.update(1)
        elif line is not None:
            line(points[todo[key][0]], res)

    args = {k: (points[ix[0]].scenario, points[ix[0]].scheme, points[ix[0]].keep_plan, points[ix[0]].invalid,
                points[ix[0]].design) for k, ix in todo.items()}
    groups = _groups(args) if args else []
    try:
        if scheduler:
            _run_dask(args, groups, scheduler, finish)
        elif jobs > 1 and len(args) > 1:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                futs = {pool.submit(run_point_group, [args[k] for k in g], inner_workers=1): g for g in groups}
                for f in as_completed(futs):
                    for k, res in zip(futs[f], f.result()):
                        finish(k, res)
        else:
            for g in groups:
                for k, res in zip(g, run_point_group([args[k] for k in g])):
                    finish(k, res)
    finally:
        if bar is not None:
            bar.close()
    for i, r in enumerate(results):
        if r is not None and "cached" not in r:
            results[i] = {**r, "cached": True}
    stats.wall_s = time.perf_counter() - t0
    return results, stats


def _run_dask(args: dict, groups: list, scheduler: str, finish) -> None:
    try:
        from distributed import Client, as_completed as dask_completed
    except ImportError:  # pragma: no cover - distributed is a dependency
        raise A2GError("--scheduler: the 'distributed' package is not installed (pip install 'dask[distributed]')") from None
    try:
        client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as e:
        raise A2GError(f"--scheduler: got {scheduler!r}; allowed: the address of a reachable Dask scheduler ({e})") from None
    try:
        futs = {client.submit(run_point_group, [args[k] for k in g], inner_workers=1,
                              key=f"a2g-points-{hashlib.sha256(''.join(g).encode()).hexdigest()}", pure=True): g
                for g in groups}
        for f in dask_completed(list(futs)):
            for k, res in zip(futs[f], f.result()):
                finish(k, res)
    finally:
        client.close()
