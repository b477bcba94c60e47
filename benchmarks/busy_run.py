"""Run `a2g-isac run MISSION` N times in a row on a busy machine and tabulate what each run reports.

    .venv/bin/python benchmarks/busy_run.py [--mission missions/case1-flyable.yaml] [--runs 20]
        [--burners 2] [--timeout 600] [--extra-args="--scheme fhf --no-other-mode-cost"] [--keep]

Each run is `a2g-isac run MISSION -o DIR [extra args]`, started as a subprocess with the
console script of this Python environment (``a2g-isac`` next to ``sys.executable``, else
``python -m sim.cli``), one after the other, each with its own wall-clock timeout.  Alongside,
``--burners`` pure-Python busy loops keep the CPUs loaded (multiprocessing, spawn); each exits
by itself after ``--burner-max-s`` or when this script's process goes away, and all are
stopped in a ``finally`` block.  The question it answers: does the shared-clock flight still
pass its checks when the vehicles and the ground station have to fight for the CPU?

Printed: one row per run (exit code, wall time, and from the run's ``report.json``: whether
the verification passed, planned and flown ASR, the failed checks), then ``P/N passed``
(exit code 0 and a report that says passed) and the median and max wall time.  The report
is read defensively: missing keys print ``-``.  Output dirs and per-run logs go to a temporary
directory that is removed at the end unless ``--keep``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import shlex
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_MISSION = "missions/case1-flyable.yaml"


# --- CPU burners -----------------------------------------------------------------------------------
def _burn(max_s: float, parent_pid: int) -> None:
    """Busy-loop in pure Python until ``max_s`` has passed or the parent is gone."""
    end = time.monotonic() + max_s
    x = 0
    while True:
        for i in range(200_000):
            x = (x * 1_103_515_245 + i) & 0xFFFFFFFF
        if time.monotonic() >= end or os.getppid() != parent_pid:
            return


def start_burners(n: int, max_s: float) -> list:
    ctx = multiprocessing.get_context("spawn")
    procs = []
    for k in range(n):
        p = ctx.Process(target=_burn, args=(max_s, os.getpid()), name=f"burner-{k}", daemon=True)
        p.start()
        procs.append(p)
    return procs


def stop_burners(procs: list) -> None:
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)
        if p.is_alive():
            p.kill()
            p.join(timeout=5)


# --- one run -----------------------------------------------------------------------------------------
def run_command() -> list[str]:
    script = Path(sys.executable).parent / "a2g-isac"
    if script.exists() and os.access(script, os.X_OK):
        return [str(script)]
    return [sys.executable, "-m", "sim.cli"]


def _stop_run(proc: subprocess.Popen, grace_s: float = 10.0) -> None:
    """SIGTERM the run's process group (the run stops its vehicles), then SIGKILL it."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=grace_s)
            return
        except subprocess.TimeoutExpired:
            continue


def one_run(cmd: list[str], out: Path, log: Path, timeout_s: float) -> dict:
    t0 = time.perf_counter()
    with open(log, "wb") as f:
        # own session: a terminal's Ctrl-C reaches only this script, which then stops the run
        proc = subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=f, stderr=subprocess.STDOUT,
                                start_new_session=True)
        try:
            code = proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            _stop_run(proc)
            code = None
        except BaseException:
            _stop_run(proc)
            raise
    row = {"exit": code, "wall_s": time.perf_counter() - t0}
    row.update(read_report(out / "report.json"))
    return row


def read_report(path: Path) -> dict:
    """The key figures of a run's report.json; missing or malformed parts give None."""
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return {"report": False}
    if not isinstance(doc, dict):
        return {"report": False}
    ver = doc.get("verification")
    ver = ver if isinstance(ver, dict) else {}

    def num(key):
        v = ver.get(key, doc.get(key))
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None

    passed = ver.get("passed", doc.get("passed"))
    checks = ver.get("checks") if isinstance(ver.get("checks"), list) else []
    failed = [c.get("name", "?") for c in checks
              if isinstance(c, dict) and c.get("required", True) and c.get("passed") is False]
    return {"report": True, "passed": passed if isinstance(passed, bool) else None,
            "planned_asr": num("planned_asr_bps_hz"), "flown_asr": num("flown_asr_bps_hz"), "failed": failed}


# --- table ---------------------------------------------------------------------------------------------
def _f(v, fmt):
    return "-" if v is None else format(v, fmt)


def run_ok(row: dict) -> bool:
    return row["exit"] == 0 and row.get("passed") is True


def table(rows: list[dict]) -> str:
    head = f"{'run':>4} {'exit':>7} {'wall s':>8} {'passed':>6} {'planned ASR':>11} {'flown ASR':>10}  failed checks"
    lines = [head, "-" * len(head)]
    for i, r in enumerate(rows, 1):
        exit_text = "timeout" if r["exit"] is None else str(r["exit"])
        passed = "-" if r.get("passed") is None else ("yes" if r["passed"] else "no")
        failed = ", ".join(r.get("failed") or []) or ("" if r.get("report") else "(no report.json)")
        lines.append(f"{i:>4} {exit_text:>7} {r['wall_s']:>8.1f} {passed:>6} {_f(r.get('planned_asr'), '.4f'):>11} "
                     f"{_f(r.get('flown_asr'), '.4f'):>10}  {failed}")
    walls = [r["wall_s"] for r in rows]
    lines.append(f"{sum(run_ok(r) for r in rows)}/{len(rows)} passed; wall time median {statistics.median(walls):.1f} s, "
                 f"max {max(walls):.1f} s")
    return "\n".join(lines)


def _tail(path: Path, n: int = 3) -> str:
    try:
        return "\n".join("      " + s for s in path.read_text(errors="replace").splitlines()[-n:])
    except OSError:
        return ""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mission", default=DEFAULT_MISSION, help=f"mission YAML (default {DEFAULT_MISSION})")
    ap.add_argument("--runs", type=int, default=20, help="number of runs, one after the other (default 20)")
    ap.add_argument("--burners", type=int, default=2, help="CPU-burning processes alongside (default 2)")
    ap.add_argument("--timeout", type=float, default=600.0, help="wall-clock limit per run [s] (default 600)")
    ap.add_argument("--burner-max-s", type=float, default=None,
                    help="a burner exits by itself after this long [s] (default runs * (timeout + 30))")
    ap.add_argument("--extra-args", default="", help='passed through to `run`, e.g. --extra-args="--speedup 20"')
    ap.add_argument("--keep", action="store_true", help="keep the output dirs and logs (path printed at the end)")
    a = ap.parse_args(argv)
    if a.runs < 1 or a.burners < 0 or not a.timeout > 0:
        ap.error("--runs must be >= 1, --burners >= 0, --timeout > 0")
    mission = Path(a.mission) if Path(a.mission).is_file() else ROOT / a.mission  # cwd first, then the repo
    if not mission.is_file():
        ap.error(f"--mission: {a.mission} is not a file")
    mission = mission.resolve()
    base = run_command()
    extra = shlex.split(a.extra_args)
    burner_max_s = a.burner_max_s if a.burner_max_s is not None else a.runs * (a.timeout + 30.0)

    tmp = Path(tempfile.mkdtemp(prefix="busy_run-"))
    shown = " ".join(["a2g-isac" if len(base) == 1 else "python -m sim.cli", "run", a.mission, "-o DIR"] + extra)
    print(f"{a.runs} x `{shown}` with {a.burners} burners on {os.cpu_count()} CPUs, timeout {a.timeout:g} s per run",
          flush=True)
    rows, burners = [], []
    try:
        burners = start_burners(a.burners, burner_max_s)
        for i in range(1, a.runs + 1):
            out, log = tmp / f"run-{i:02d}", tmp / f"run-{i:02d}.log"
            row = one_run(base + ["run", str(mission), "-o", str(out)] + extra, out, log, a.timeout)
            row["log"] = log
            rows.append(row)
            print(f"  run {i}/{a.runs}: exit {row['exit'] if row['exit'] is not None else 'timeout'}, "
                  f"{row['wall_s']:.1f} s", flush=True)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
    finally:
        stop_burners(burners)
        if rows:
            print()
            print(table(rows))
            for i, r in enumerate(rows, 1):
                if not run_ok(r):
                    print(f"  run {i} ended with:\n{_tail(r['log'])}")
        if a.keep:
            print(f"kept {tmp}/")
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0 if rows and len(rows) == a.runs and all(run_ok(r) for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
