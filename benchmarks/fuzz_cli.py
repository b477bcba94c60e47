"""Fuzz the real CLI: mutated mission files through `a2g-isac plan`, mutated plan files through `export`.

    .venv/bin/python benchmarks/fuzz_cli.py [--missions 500] [--plans 100] [--jobs 2] [--timeout 20]
        [--seed 1] [--keep]

Each mutation (the generators of ``tests/test_fuzz_inputs.py``: byte flips, truncation, huge
integers, deep nesting, alias bombs, duplicate keys, non-UTF-8, surrogates, newlines and control
characters in keys, YAML 1.1 forms, explicit tags, huge strings, tiny slots, many targets) is
written to a file and run as its own subprocess, ``python -m sim.cli plan F -o D --scheme fhf``
(or ``export F -o D --format qgc-plan``), with a wall-clock timeout, ``--jobs`` at a time.

Printed: one table per command -- how many runs, exit codes, tracebacks on stderr, runs over the
timeout, stderr lines over 300 characters, errors that are not exactly one line, output
directories left behind after a failed run -- then the same counts per mutation kind, and
the first example of each problem.  Exit status 1 if any problem was seen.  Files go to a
temporary directory, removed at the end unless ``--keep``.
"""

from __future__ import annotations

import argparse
import collections
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

MAX_LINE = 300
PROBLEMS = ("traceback", "timeout", "long line", "not one line", "left behind")


def run_one(job: tuple) -> dict:
    """One mutation through one CLI command in a subprocess; returns its outcome."""
    i, command, kind, data, work, timeout = job
    f = work / (f"m{i}.yaml" if command == "plan" else f"p{i}.json")
    out = work / f"out{i}"
    f.write_bytes(data)
    extra = ["--scheme", "fhf", "--quiet"] if command == "plan" else ["--format", "qgc-plan"]
    argv = [sys.executable, "-m", "sim.cli", command, str(f), "-o", str(out), *extra]
    t = time.monotonic()
    try:
        p = subprocess.run(argv, cwd=ROOT, capture_output=True, timeout=timeout)
        rc, err = p.returncode, p.stderr.decode("utf-8", "replace")
    except subprocess.TimeoutExpired as e:
        rc, err = None, (e.stderr or b"").decode("utf-8", "replace")
    wall = time.monotonic() - t
    lines = err.splitlines()
    problems = set()
    if "Traceback (most recent call last)" in err:
        problems.add("traceback")
    if rc is None:
        problems.add("timeout")
    if any(len(ln) > MAX_LINE for ln in lines):
        problems.add("long line")
    if rc not in (0, None) and not (len(lines) == 1 and ": error: " in lines[0]):
        problems.add("not one line")
    if rc not in (0, None) and out.exists():
        problems.add("left behind")
    example = (lines[-1] if lines else "")[:200]
    if rc is None and command == "plan":  # a valid mission that plans long, or a hang?
        example = _what_it_is(f) + (f"; last line: {example}" if example else "")
    f.unlink()
    shutil.rmtree(out, ignore_errors=True)
    return {"i": i, "command": command, "kind": kind, "rc": rc, "wall_s": wall, "problems": problems,
            "example": example, "size": len(data)}


def _what_it_is(f: Path) -> str:
    from planner.errors import A2GError
    from planner.scenario import load_scenario

    try:
        sc = load_scenario(f)
    except A2GError as e:
        return f"an invalid mission ({e})"
    return f"a valid mission with N = {sc.n_slots} slots, K = {sc.n_targets} targets, M = {sc.antennas}"


def table(results: list[dict], title: str) -> str:
    rows = [f"### {title}", "", "| runs | exit 0 | exit 1 | exit 2 | other exit | " + " | ".join(PROBLEMS)
            + " | max wall [s] |", "|" + "---|" * (6 + len(PROBLEMS))]
    codes = collections.Counter(r["rc"] for r in results)
    counts = collections.Counter(p for r in results for p in r["problems"])
    other = sum(n for c, n in codes.items() if c not in (0, 1, 2))
    rows.append(f"| {len(results)} | {codes[0]} | {codes[1]} | {codes[2]} | {other} | "
                + " | ".join(str(counts[p]) for p in PROBLEMS)
                + f" | {max((r['wall_s'] for r in results), default=0):.1f} |")
    rows += ["", "| kind | runs | exit 0 | exit 1 | exit 2 | problems | max wall [s] |", "|---|---|---|---|---|---|---|"]
    by_kind = collections.defaultdict(list)
    for r in results:
        by_kind[r["kind"]].append(r)
    for kind, rs in by_kind.items():
        c = collections.Counter(r["rc"] for r in rs)
        n = sum(1 for r in rs if r["problems"])
        rows.append(f"| {kind} | {len(rs)} | {c[0]} | {c[1]} | {c[2]} | {n} | {max(r['wall_s'] for r in rs):.1f} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--missions", type=int, default=500, help="mission mutations through `plan` (default 500)")
    ap.add_argument("--plans", type=int, default=100, help="plan-file mutations through `export` (default 100)")
    ap.add_argument("--jobs", type=int, default=2, help="subprocesses at a time (default 2)")
    ap.add_argument("--timeout", type=float, default=20.0, help="wall-clock limit per run in seconds (default 20)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--keep", action="store_true", help="keep the temporary directory")
    args = ap.parse_args(argv)

    from tests.test_fuzz_inputs import mission_mutations, plan_mutations, small_plan_json

    work = Path(tempfile.mkdtemp(prefix="a2g-fuzz-"))
    jobs = [(i, "plan", k, d, work, args.timeout) for i, (k, d) in enumerate(mission_mutations(args.missions, args.seed))]
    if args.plans:
        base = small_plan_json().encode()
        jobs += [(len(jobs) + i, "export", k, d, work, args.timeout)
                 for i, (k, d) in enumerate(plan_mutations(base, args.plans, args.seed + 1))]
    t0 = time.monotonic()
    results = []
    try:
        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            for n, r in enumerate(pool.map(run_one, jobs), 1):
                results.append(r)
                if n % 50 == 0:
                    print(f"... {n}/{len(jobs)} runs, {time.monotonic() - t0:.0f} s", file=sys.stderr, flush=True)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    print(f"{len(results)} runs in {time.monotonic() - t0:.0f} s wall, {args.jobs} at a time, timeout {args.timeout:g} s, "
          f"seed {args.seed}\n")
    for command, title in (("plan", f"`plan F -o D --scheme fhf`: {args.missions} mutations of missions/case1.yaml"),
                           ("export", f"`export F -o D --format qgc-plan`: {args.plans} mutations of a plan file")):
        rs = [r for r in results if r["command"] == command]
        if rs:
            print(table(rs, title) + "\n")
    bad = [r for r in results if r["problems"]]
    shown = set()
    for r in bad:
        for p in sorted(r["problems"]):
            if p not in shown:
                shown.add(p)
                print(f"first {p}: run {r['i']} ({r['command']}, {r['kind']}, {r['size']} bytes, exit {r['rc']}, "
                      f"{r['wall_s']:.1f} s): {r['example']}")
    print("no problems" if not bad else f"{len(bad)} runs with problems")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
