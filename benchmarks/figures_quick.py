"""Time `a2g-isac figures --quick` over all twelve figures with an empty cache, then a rerun.

    .venv/bin/python benchmarks/figures_quick.py [--jobs N] [--out DIR]

Prints the point counts, the wall time of the cold run and of the cached rerun; the
latest figures go to docs/performance.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import tempfile
import time

from planner.figures.cli import run_figures


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", default=None, help="output directory (default: a temporary one, removed after)")
    args = ap.parse_args()
    out = args.out or tempfile.mkdtemp(prefix="a2g-figures-quick-")
    shutil.rmtree(os.path.join(out, ".cache"), ignore_errors=True)
    try:
        t0 = time.perf_counter()
        written, cold = run_figures([], out, jobs=args.jobs, quick=True, quiet=False, log=None)
        t_cold = time.perf_counter() - t0
        t0 = time.perf_counter()
        _, warm = run_figures([], out, jobs=args.jobs, quick=True, quiet=True, log=None)
        t_warm = time.perf_counter() - t0
    finally:
        if args.out is None:
            shutil.rmtree(out, ignore_errors=True)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, jobs = {args.jobs}")
    print(f"quick run, cold cache: {len(written) // 2} figures, {cold.points} points "
          f"({cold.computed} computed, {cold.duplicates} shared), {t_cold:.1f} s wall")
    print(f"rerun, warm cache:     {warm.cache_hits} cache hits, {warm.computed} computed, {t_warm:.1f} s wall")


if __name__ == "__main__":
    main()
