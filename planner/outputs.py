"""What planning writes and prints: run the schemes, the summary table, plan files and plots.

Library code (used by `a2g-isac plan`, `a2g-isac run` and the figures runner): every file
is written atomically (:func:`atomic_write`), output directories are checked before any
work starts (:func:`check_out_dir`).
"""

from __future__ import annotations

import csv
import os
import sys
import tempfile
from pathlib import Path

from .errors import A2GError
from .parallel import fork_map
from .plan import Plan
from .schemes import SCHEMES, get_scheme

__all__ = ["run_schemes", "write_outputs", "prepare_outputs", "format_summary", "stderr_logger", "atomic_write", "check_out_dir",
           "make_out_dir"]


def stderr_logger(quiet: bool):
    if quiet:
        return None

    def log(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    return log


def run_schemes(scenario, names, log=None, while_waiting=None) -> list[Plan]:
    """Plan ``scenario`` with each named scheme (names validated before any work starts).

    The schemes are independent, so they run on all cores (:func:`planner.parallel.fork_map`);
    a worker's progress lines are printed when it is done.  This process also computes the
    certificates of its own plans while the workers plan (the bounds are cached per scenario
    and per track, so FHF+BF's comes for free after FHF's).  The plans are the same as one
    after the other.  ``while_waiting()`` runs here if this process is done before the workers.
    """
    from . import certificate

    for n in names:
        if n not in SCHEMES:
            get_scheme(n)  # the one-line error
    parent = os.getpid()
    bound = object()  # the mission bound: one more task, so a free core computes it

    def one(name):
        if name is bound:
            return None, [], certificate.mission_bound_entry(scenario)
        lines: list[str] = []
        here = log if os.getpid() == parent else (lines.append if log else None)
        if here:
            here(f"[{name}] planning {scenario.name} ...")
        plan = get_scheme(name).plan(scenario, log=here)
        return plan, lines, certificate.slot_bounds_entry(plan)

    # fast first and the SDR benchmark next: the two long tasks start at once, the short ones fill in
    items = list(names[:2]) + [bound] + list(names[2:]) if len(names) > 1 else list(names) + [bound]
    plans, slots, missions = [], [], []
    for plan, lines, entry in fork_map(one, items, while_waiting=while_waiting):
        for line in lines:
            log(line)
        if plan is None:
            missions.append(entry)
        else:
            plans.append(plan)
            slots.append(entry)
    certificate.seed(slots, missions)
    return plans


def format_summary(plans) -> str:
    """The summary table printed by `plan` (and reused by `run`)."""
    head = (f"{'scheme':<12} {'ASR [bps/Hz]':>13} {'bound here':>11} {'gap':>7} {'bound any':>10} {'max speed [m/s]':>16} "
            f"{'max accel [m/s^2]':>18} {'max jerk [m/s^3]':>17} {'min 3-D sep [m]':>16} {'min sensing margin [dB]':>24}")
    rows = [head, "-" * len(head)]
    for p in plans:
        s = p.summary()
        sep = "-" if s["min_separation_m"] is None else f"{s['min_separation_m']:.2f}"
        mar = "-" if s["min_sensing_margin_db"] is None else f"{s['min_sensing_margin_db']:.2f}"
        jerk = "-" if s["max_jerk_mps3"] is None else f"{s['max_jerk_mps3']:.2f}"
        acc = f"{s['max_accel_mps2']:.2f}" + ("" if p.scenario.has_dynamics_limits else "*")
        c = p.certificate
        rows.append(f"{p.scheme:<12} {s['asr_bps_hz']:>13.4f} {c['upper_bound_bps_hz']:>11.4f} {c['gap_bps_hz']:>7.4f} "
                    f"{c['mission_upper_bound_bps_hz']:>10.4f} {s['max_speed_mps']:>16.2f} {acc:>18} {jerk:>17} "
                    f"{sep:>16} {mar:>24}")
    rows.append("bound here: no beams beat it at the plan's positions (gap: bound here - ASR); bound any: no "
                "feasible design of the mission beats it (docs/plan-format.md, certificate)")
    from .safety import unsafe_note

    for p in plans:
        note = unsafe_note(p)
        if note:
            rows.append(f"{p.scheme}: {note} (the pre-flight gate refuses to send it; docs/mavlink.md, 'Pre-flight gate')")
    if not all(p.scenario.has_dynamics_limits for p in plans):
        rows.append("* ideal kinematics (no uav.a_max_mps2): the largest velocity jump at a slot point divided by dt")
    return "\n".join(rows)


_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write(path: Path, write) -> None:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it into place:
    a reader (or an interrupted run) never sees a half-written file."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix + ".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp creates 0600; give the file the usual mode
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_out_dir(out: Path, flag: str = "-o/--out") -> None:
    """Fail early (before any work) if ``out`` cannot become a writable directory."""
    probe = out
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise A2GError(f"{flag}: got {str(out)!r}; allowed: a directory path ({str(probe)!r} is a file)")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise A2GError(f"{flag}: got {str(out)!r}; allowed: a directory you can write to ({str(probe)!r} is not writable)")


def make_out_dir(out: Path, flag: str = "-o/--out") -> None:
    check_out_dir(out, flag)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise A2GError(f"{flag}: got {str(out)!r}; allowed: a directory that can be created ({e.strerror})") from None


def prepare_outputs() -> None:
    """Import what :func:`write_outputs` needs (matplotlib: about 1 s), e.g. while workers still plan."""
    from . import plots  # noqa: F401


def write_outputs(plans, out_dir: str | Path) -> list[Path]:
    """plan-<scheme>.json, summary.csv and the two PNG plots; each file written atomically.

    Three jobs on the cores (:func:`planner.parallel.fork_map`): this process writes the JSON
    and CSV files and then draws one plot, while a forked child draws the other (each imports
    matplotlib, about 0.8 s, itself)."""
    out = Path(out_dir)
    make_out_dir(out)
    jsons = [out / f"plan-{p.scheme}.json" for p in plans]

    def summary_csv(t: Path):
        with t.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["scheme", "asr_bps_hz", "upper_bound_bps_hz", "mission_upper_bound_bps_hz", "max_speed_mps",
                        "max_accel_mps2", "max_jerk_mps3", "min_separation_m", "min_sensing_margin_db", "sensing_slots"])
            for p in plans:
                s, c = p.summary(), p.certificate
                w.writerow([s["scheme"], f"{s['asr_bps_hz']:.6f}", f"{c['upper_bound_bps_hz']:.6f}",
                            f"{c['mission_upper_bound_bps_hz']:.6f}", f"{s['max_speed_mps']:.4f}", f"{s['max_accel_mps2']:.4f}",
                            "" if s["max_jerk_mps3"] is None else f"{s['max_jerk_mps3']:.4f}",
                            "" if s["min_separation_m"] is None else f"{s['min_separation_m']:.4f}",
                            "" if s["min_sensing_margin_db"] is None else f"{s['min_sensing_margin_db']:.4f}",
                            s["sensing_slots"]])

    def files(_):
        for p, path in zip(plans, jsons):
            atomic_write(path, lambda t, p=p: t.write_text(p.to_json() + "\n", encoding="utf-8"))
        atomic_write(out / "summary.csv", summary_csv)

    def png(name):
        from . import plots

        draw = {"trajectories.png": plots.plot_trajectories, "secrecy-rates.png": plots.plot_secrecy_rates}[name]
        atomic_write(out / name, lambda t: draw(plans, t))

    fork_map(lambda job: job[0](job[1]), [(files, None), (png, "trajectories.png"), (png, "secrecy-rates.png")],
             workers=2)
    return jsons + [out / "summary.csv", out / "trajectories.png", out / "secrecy-rates.png"]
