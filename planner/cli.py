"""`a2g-isac plan`: plan a mission with one or more schemes and write the results.

Registered into the top-level CLI (:mod:`sim.cli`) with :func:`register`; what it writes
and prints lives in :mod:`planner.outputs` (library code, shared with `run` and the figures).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .outputs import (atomic_write, check_out_dir, format_summary, make_out_dir, prepare_outputs,  # noqa: F401
                      run_schemes, stderr_logger, write_outputs)  # noqa: F401 (re-exported for callers of the old names)
from .scenario import load_scenario
from .schemes import DEFAULT_SCHEMES, SCHEMES

__all__ = ["register", "cmd_plan"]


def register(sub) -> None:
    p = sub.add_parser(
        "plan", help="plan a mission: plan-<scheme>.json, summary, PNG plots",
        description="Plan MISSION.yaml with the named schemes and write plan-<scheme>.json, "
                    "summary.csv, trajectories.png and secrecy-rates.png to OUT/, as one set: all of them "
                    "or none (nothing is written if the mission is invalid, a scheme fails or writing fails; "
                    "a directory the run would have created is not left behind; other files in OUT/ are "
                    "never touched). Exit 2 on a user error, 1 when writing fails at run time.")
    p.add_argument("mission", help="mission YAML file (see docs/scenario.md)")
    p.add_argument("-o", "--out", required=True, help="output directory (created if missing)")
    p.add_argument("--scheme", action="extend", nargs="+", metavar="NAME",
                   help=f"schemes to plan, e.g. --scheme fast proposed; repeatable (default: {', '.join(DEFAULT_SCHEMES)}; "
                        f"also: {', '.join(s for s in SCHEMES if s not in DEFAULT_SCHEMES)})")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=cmd_plan)


def cmd_plan(args: argparse.Namespace) -> int:
    sc = load_scenario(args.mission)
    out = Path(args.out)
    check_out_dir(out)
    names = args.scheme or list(DEFAULT_SCHEMES)
    plans = run_schemes(sc, names, stderr_logger(args.quiet), while_waiting=prepare_outputs)
    files = write_outputs(plans, out)
    print(format_summary(plans))
    print(f"wrote {len(files)} files to {out}/")
    return 0
