"""`a2g-isac figures`: reproduce the simulation figures of Section V."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ..errors import A2GError
from ..schemes import SCHEMES
from .spec import figure_files, load_figure

__all__ = ["register", "run_figures", "FIGURES_DIR"]

def _shipped_figures() -> Path:
    """The figure files installed with the package (``missions/figures`` of the source tree)."""
    from importlib.resources import files

    try:
        return Path(str(files("a2g_isac_missions") / "figures"))
    except ModuleNotFoundError:  # pragma: no cover - run from a source tree that was never installed
        return Path(__file__).resolve().parents[2] / "missions" / "figures"


FIGURES_DIR = _shipped_figures()
MAX_JOBS = 256


def register(sub) -> None:
    p = sub.add_parser(
        "figures", help="reproduce the paper's simulation figures (CSV + PNG per figure)",
        description="Run every point of the named figures (default: all files in missions/figures/) and write "
                    "DIR/<name>.csv and DIR/<name>.png. Finished points are cached in DIR/.cache/ (or --cache), "
                    "keyed by a hash of the scenario, the scheme and the planner's code, so reruns and "
                    "interrupted runs resume.")
    p.add_argument("names", nargs="*", metavar="NAME", help="figure names or figure YAML paths (default: all)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="parallel processes (default: all cores)")
    p.add_argument("--quick", action="store_true", help="coarse grids and short missions, for smoke tests")
    p.add_argument("--scheduler", metavar="ADDR", help="run points on a Dask distributed scheduler (tcp://host:8786)")
    p.add_argument("--scheme", action="extend", nargs="+", metavar="NAME", help="only these schemes (repeatable)")
    p.add_argument("--cache", metavar="DIR", help="point cache directory (default: OUT/.cache)")
    p.add_argument("--figures-dir", default=None, help="where figure files live (default: the shipped ones, "
                                                       "missions/figures of the source tree, installed with the package)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_figures)


def _resolve(names, figures_dir) -> list[Path]:
    files = figure_files(figures_dir)
    if not names:
        if not files:
            shown = "the shipped figure files" if Path(figures_dir) == FIGURES_DIR else repr(str(figures_dir))
            raise A2GError(f"--figures-dir: got {shown}; allowed: a directory with figure YAML files")
        return list(files.values())
    out = []
    for n in names:
        if n in files:
            out.append(files[n])
        elif Path(n).suffix in (".yaml", ".yml") and Path(n).exists():
            out.append(Path(n))
        else:
            raise A2GError(f"NAME: got {n!r}; allowed: one of {', '.join(files)} or a figure YAML path")
    return out


def run_figures(names, out, jobs=1, quick=False, scheduler=None, schemes=None, cache_dir=None,
                figures_dir=FIGURES_DIR, quiet=False, log=print):
    """Run and write the figures; returns (written paths, RunStats)."""
    if jobs < 1:
        raise A2GError(f"--jobs: got {jobs}; allowed: an integer >= 1")
    if jobs > MAX_JOBS:  # a process pool's queue is sized by it (OverflowError beyond a C int)
        raise A2GError(f"--jobs: got {jobs}; allowed: an integer in [1, {MAX_JOBS}]")
    if schemes:
        bad = [s for s in schemes if s not in SCHEMES]
        if bad:
            raise A2GError(f"--scheme: got {bad[0]!r}; allowed: {', '.join(SCHEMES)}")
    specs = [load_figure(p, known_schemes=None if schemes else SCHEMES) for p in _resolve(names, figures_dir)]
    per_fig = [(s, s.points(quick=quick, schemes=tuple(schemes) if schemes else None)) for s in specs]
    for s, pts in per_fig:
        if not pts:
            raise A2GError(f"--scheme: none of {', '.join(schemes)} is in figure {s.name} ({', '.join(s.schemes)})")
    all_points = [p for _, pts in per_fig for p in pts]
    out = Path(out)
    from .render import write_figure  # matplotlib and the point runner: only when figures are made
    from .run import PointCache, run_points

    cache = PointCache(cache_dir or out / ".cache")
    results, stats = run_points(all_points, cache, jobs=jobs, scheduler=scheduler, quiet=quiet)
    written, i = [], 0
    for spec, pts in per_fig:
        res = results[i:i + len(pts)]
        i += len(pts)
        written += list(write_figure(spec, pts, res, out))
    if log:
        log(f"{len(specs)} figures, {stats.points} points: {stats.cache_hits} cache hits, {stats.computed} computed"
            f"{f' ({stats.duplicates} shared between figures)' if stats.duplicates else ''}, "
            f"{stats.wall_s:.1f} s wall with {'dask ' + scheduler if scheduler else f'{jobs} jobs'}")
    return written, stats


def cmd_figures(args: argparse.Namespace) -> int:
    written, _ = run_figures(args.names, args.out, jobs=args.jobs, quick=args.quick, scheduler=args.scheduler,
                             schemes=args.scheme, cache_dir=args.cache,
                             figures_dir=FIGURES_DIR if args.figures_dir is None else args.figures_dir,
                             quiet=args.quiet, log=lambda s: print(s, file=sys.stdout))
    print(f"wrote {len(written)} files to {args.out}/")
    return 0
