"""What planning writes and prints: run the schemes, the summary table, plan files and plots.

Library code (used by `a2g-isac plan`, `a2g-isac run`, `a2g-isac export` and the figures
runner).  Output directories are checked before any work starts (:func:`check_out_dir`).
A set of files is written all or none (:class:`FileSet`): into a temporary directory on the
target's filesystem first, then moved into place; a failure removes what this call wrote
(an overwritten file gets its old content back) and a directory this call created.  Single
files are written atomically (:func:`atomic_write`).  :func:`safe_basename` turns text from
a mission file (its ``name``) into a file name that cannot leave the output directory.
"""

from __future__ import annotations

import csv
import errno
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import A2GError
from .parallel import fork_map

if TYPE_CHECKING:  # pragma: no cover
    from .plan import Plan

__all__ = ["run_schemes", "write_outputs", "prepare_outputs", "format_summary", "stderr_logger", "atomic_write", "check_out_dir",
           "make_out_dir", "FileSet", "OutputError", "safe_basename", "MAX_NAME_CHARS"]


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
    from .schemes import SCHEMES, get_scheme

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
    if scenario.certify and plans:  # the coupled mission bound, against the best plan of the run
        import time as _time

        best = max(p.asr_bps_hz for p in plans)
        t0 = _time.perf_counter()
        cb = certificate.coupled_mission_bound(scenario, best, log=log)
        if log:
            log(f"[certify] mission bound {cb.value_bps_hz:.4f} bps/Hz, certified gap "
                f"{100 * (min(cb.value_bps_hz, certificate.mission_upper_bound(scenario)) - best) / best:.2f} % "
                f"against {best:.4f} ({cb.rounds} rounds, {cb.leaves} leaves, stopped: {cb.stopped}; "
                f"{_time.perf_counter() - t0:.1f} s)")
    return plans


def format_summary(plans) -> str:
    """The summary table printed by `plan` (and reused by `run`)."""
    head = (f"{'scheme':<12} {'ASR [bps/Hz]':>13} {'bound here':>11} {'gap':>7} {'bound any':>10} {'gap any':>8} "
            f"{'max speed [m/s]':>16} "
            f"{'max accel [m/s^2]':>18} {'max jerk [m/s^3]':>17} {'min 3-D sep [m]':>16} {'min sensing margin [dB]':>24}")
    rows = [head, "-" * len(head)]
    for p in plans:
        s = p.summary()
        sep = "-" if s["min_separation_m"] is None else f"{s['min_separation_m']:.2f}"
        mar = "-" if s["min_sensing_margin_db"] is None else f"{s['min_sensing_margin_db']:.2f}"
        jerk = "-" if s["max_jerk_mps3"] is None else f"{s['max_jerk_mps3']:.2f}"
        acc = f"{s['max_accel_mps2']:.2f}" + ("" if p.scenario.has_dynamics_limits else "*")
        c = p.certificate
        cg = "-" if c["certified_gap"] is None else f"{100 * c['certified_gap']:.2f}%"
        rows.append(f"{p.scheme:<12} {s['asr_bps_hz']:>13.4f} {c['upper_bound_bps_hz']:>11.4f} {c['gap_bps_hz']:>7.4f} "
                    f"{c['mission_upper_bound_bps_hz']:>10.4f} {cg:>8} {s['max_speed_mps']:>16.2f} {acc:>18} {jerk:>17} "
                    f"{sep:>16} {mar:>24}")
    rows.append("bound here: no beams beat it at the plan's positions (gap: bound here - ASR); bound any: no "
                "feasible design of the mission beats it, gap any: (bound any - ASR) / ASR, the certified gap "
                "(docs/plan-format.md, certificate; solver.certify_gap for the coupled bound)")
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


class OutputError(A2GError):
    """An output file could not be written; the message names the file.

    ``exit_code`` 2: the user's mistake (a directory that is not writable, a name in the way,
    a symlink out of the output directory); 1: a failure at run time (disk full, I/O error, a
    plot that fails)."""

    def __init__(self, message: str, exit_code: int = 2):
        super().__init__(message)
        self.exit_code = exit_code


# errors a user fixes by choosing another directory or removing what is in the way
_USER_ERRNOS = frozenset({errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOTDIR, errno.EISDIR, errno.EEXIST,
                          errno.ENAMETOOLONG, errno.ELOOP})


def _os_error(path, what: str, e: OSError) -> OutputError:
    return OutputError(f"{path}: cannot {what} ({e.strerror or e})", 2 if e.errno in _USER_ERRNOS else 1)


MAX_NAME_CHARS = 64
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")
_DOTS = re.compile(r"\.{2,}")


def safe_basename(text, fallback: str = "mission") -> str:
    """``text`` (e.g. a mission's ``name``) as one safe part of a file name.

    The rule: every run of characters outside ``[A-Za-z0-9._-]`` becomes one ``_``; every run
    of two or more dots becomes ``_`` (no ``..``); leading ``.``, ``-`` and ``_`` are dropped
    (no hidden files, nothing that reads as a command-line option); at most
    :data:`MAX_NAME_CHARS` characters; an empty result is ``fallback``.  A safe name is kept
    as it is (``case1``, ``single_uav``, ``case2-flyable``); ``../../x`` becomes ``x``.
    """
    s = _DOTS.sub("_", _UNSAFE.sub("_", str(text)))
    s = s.lstrip("._-")[:MAX_NAME_CHARS]
    return s or fallback


def _plain_name(name: str) -> bool:
    return bool(name) and name == os.path.basename(name) and not name.startswith(".") and "\0" not in name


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
    out = Path(out)
    if out.is_symlink() and not out.exists():
        raise A2GError(f"{flag}: got {str(out)!r}; allowed: a directory path ({str(out)!r} is a dangling symlink)")
    probe = out
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise A2GError(f"{flag}: got {str(out)!r}; allowed: a directory path ({str(probe)!r} is a file)")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise A2GError(f"{flag}: got {str(out)!r}; allowed: a directory you can write to ({str(probe)!r} is not writable)")


def make_out_dir(out: Path, flag: str = "-o/--out") -> list[Path]:
    """Create ``out`` and its missing parents; returns the directories created, outermost first
    (what to remove, innermost first, to leave nothing behind)."""
    out = Path(out)
    check_out_dir(out, flag)
    missing = []
    d = out
    while not d.exists() and d.parent != d:
        missing.append(d)
        d = d.parent
    created: list[Path] = []
    try:
        for d in reversed(missing):
            try:
                d.mkdir()
            except FileExistsError:
                if d.is_dir():  # created meanwhile (or reached through "..")
                    continue
                raise
            created.append(d)
    except OSError as e:
        _remove_dirs(created)
        raise A2GError(f"{flag}: got {str(out)!r}; allowed: a directory that can be created ({e.strerror})") from None
    return created


def _remove_dirs(created) -> None:
    for d in reversed(created):
        try:
            d.rmdir()
        except OSError:
            pass


class FileSet:
    """Files written into one directory all or none.

    ::

        with FileSet(out, ["plan.json", "summary.csv"]) as fs:
            fs.write("plan.json", lambda tmp: tmp.write_text(text))   # writes a temporary file
            ...
        # here every file is in place -- or, after an error, none is

    Every file is written into a temporary directory on the target's filesystem: beside
    ``out`` (``.<out>.tmp-*``) when ``out`` does not exist yet, inside it (``.a2g-tmp-*``)
    when it does.  On leaving the block without an error the set is moved in: a new ``out``
    by one rename of the whole directory, an existing one file by file (a file replaced
    there is kept aside until the last rename has worked).  If anything fails -- a writer, a
    rename, an interrupt -- the temporaries go, files already moved in this call are removed
    again (a replaced file gets its old content back), and directories this call created are
    removed; the existing directory's other files are never touched.

    ``names`` are plain file names (no directory part, no leading dot).  Each final path must
    resolve inside ``out`` (checked on resolved paths, so a symlink already in ``out`` that
    points elsewhere is refused).  Errors are :class:`OutputError` naming the file, with
    ``exit_code`` 2 for a user's mistake and 1 for a run-time failure.
    """

    def __init__(self, out, names, flag: str = "-o/--out"):
        self.out = Path(out)
        self.names = list(names)
        self.flag = flag
        for n in self.names:
            if not _plain_name(n):
                raise OutputError(f"{self.out / n}: not a plain file name inside {self.out}")
        if len(set(self.names)) != len(self.names):
            raise OutputError(f"{self.out}: the same file name twice in one set ({self.names})")
        self._stage: Path | None = None
        self._created: list[Path] = []
        self._existed = False

    # --- lifecycle ------------------------------------------------------------------------------
    def __enter__(self) -> "FileSet":
        check_out_dir(self.out, self.flag)
        self._existed = self.out.is_dir()
        try:
            if self._existed:
                self._check_targets()
                self._stage = Path(tempfile.mkdtemp(dir=self.out, prefix=".a2g-tmp-"))
            else:
                self._created = make_out_dir(self.out.parent, self.flag)
                self._stage = Path(tempfile.mkdtemp(dir=self.out.parent, prefix=f".{self.out.name}.tmp-"))
        except OSError as e:
            self._discard()
            raise _os_error(self.out, "write there", e) from None
        except BaseException:
            self._discard()
            raise
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None:
            self._discard()
            return False
        try:
            self._commit()
        except BaseException:
            self._discard()
            raise
        return False

    # --- writing --------------------------------------------------------------------------------
    def path(self, name: str) -> Path:
        """The temporary path of ``name`` (write it there; it is moved in on success)."""
        if name not in self.names:
            raise OutputError(f"{self.out / name}: not one of this set's files ({', '.join(self.names)})")
        return self._stage / name

    def final(self, name: str) -> Path:
        """Where ``name`` ends up."""
        return self.out / name

    def write(self, name: str, write) -> Path:
        """``write(tmp_path)``; any failure becomes an :class:`OutputError` naming the final file."""
        tmp = self.path(name)
        try:
            write(tmp)
        except A2GError:
            raise
        except OSError as e:
            raise _os_error(self.final(name), "write", e) from None
        except Exception as e:  # noqa: BLE001 - a run-time failure; one line, not a traceback
            raise OutputError(f"{self.final(name)}: cannot write ({type(e).__name__}: {e})", 1) from e
        return self.final(name)

    # --- internals ------------------------------------------------------------------------------
    def _check_targets(self) -> None:
        real = os.path.realpath(self.out)
        for n in self.names:
            p = self.out / n
            if os.path.islink(p) or p.exists():
                target = os.path.realpath(p)
                if os.path.dirname(target) != real:
                    raise OutputError(f"{p}: a symlink to {target}, outside {self.out} ({self.flag}); remove it or "
                                      "choose another directory")
                if os.path.isdir(target):
                    raise OutputError(f"{p}: a directory is in the way; allowed: a file name that is free or a file")

    def _commit(self) -> None:
        for n in self.names:
            if not (self._stage / n).is_file():
                raise OutputError(f"{self.final(n)}: was not written", 1)
        if not self._existed:
            try:
                os.chmod(self._stage, 0o777 & ~_UMASK)  # mkdtemp creates 0700; give the directory the usual mode
                os.rename(self._stage, self.out)
            except OSError as e:
                raise _os_error(self.out, "create the directory", e) from None
            self._stage = None
            return
        done: list[tuple[Path, Path | None]] = []
        try:
            for n in self.names:
                final, backup = self.out / n, None
                if os.path.lexists(final):
                    backup = self._stage / f".old.{n}"
                    os.rename(final, backup)
                try:
                    os.rename(self._stage / n, final)
                except BaseException:
                    if backup is not None:
                        os.rename(backup, final)
                    raise
                done.append((final, backup))
            shutil.rmtree(self._stage, ignore_errors=True)  # the replaced files' old copies
            self._stage = None
        except BaseException as e:
            for final, backup in reversed(done):
                try:
                    os.unlink(final)
                    if backup is not None:
                        os.rename(backup, final)
                except OSError:
                    pass
            if isinstance(e, OSError):
                raise _os_error(self.out / n, "move into place", e) from None
            raise

    def _discard(self) -> None:
        if self._stage is not None:
            shutil.rmtree(self._stage, ignore_errors=True)
            self._stage = None
        _remove_dirs(self._created)
        self._created = []


def prepare_outputs() -> None:
    """Import what :func:`write_outputs` needs (matplotlib: about 1 s), e.g. while workers still plan."""
    from . import plots  # noqa: F401


def write_outputs(plans, out_dir: str | Path) -> list[Path]:
    """plan-<scheme>.json, summary.csv and the two PNG plots, as one set (:class:`FileSet`): all
    of them appear in ``out_dir``, or none does (and a directory that did not exist is not left
    behind).

    Three jobs on the cores (:func:`planner.parallel.fork_map`): this process writes the JSON
    and CSV files and then draws one plot, while a forked child draws the other (each imports
    matplotlib, about 0.8 s, itself).  All write into the set's temporary directory."""
    out = Path(out_dir)
    jsons = [f"plan-{p.scheme}.json" for p in plans]
    names = jsons + ["summary.csv", "trajectories.png", "secrecy-rates.png"]

    from .safety import unsafe_note

    def summary_csv(t: Path):
        with t.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["scheme", "asr_bps_hz", "upper_bound_bps_hz", "mission_upper_bound_bps_hz", "max_speed_mps",
                        "max_accel_mps2", "max_jerk_mps3", "min_separation_m", "min_sensing_margin_db", "sensing_slots",
                        "safety", "certified_gap"])
            for p in plans:
                s, c = p.summary(), p.certificate
                w.writerow([s["scheme"], f"{s['asr_bps_hz']:.6f}", f"{c['upper_bound_bps_hz']:.6f}",
                            f"{c['mission_upper_bound_bps_hz']:.6f}", f"{s['max_speed_mps']:.4f}", f"{s['max_accel_mps2']:.4f}",
                            "" if s["max_jerk_mps3"] is None else f"{s['max_jerk_mps3']:.4f}",
                            "" if s["min_separation_m"] is None else f"{s['min_separation_m']:.4f}",
                            "" if s["min_sensing_margin_db"] is None else f"{s['min_sensing_margin_db']:.4f}",
                            s["sensing_slots"], unsafe_note(p) or "ok",
                            "" if c["certified_gap"] is None else f"{c['certified_gap']:.6f}"])

    with FileSet(out, names) as fs:
        def files(_):
            for p, name in zip(plans, jsons):
                fs.write(name, lambda t, p=p: t.write_text(p.to_json() + "\n", encoding="utf-8"))
            fs.write("summary.csv", summary_csv)

        def png(name):
            from . import plots

            draw = {"trajectories.png": plots.plot_trajectories, "secrecy-rates.png": plots.plot_secrecy_rates}[name]
            fs.write(name, lambda t: draw(plans, t))

        fork_map(lambda job: job[0](job[1]), [(files, None), (png, "trajectories.png"), (png, "secrecy-rates.png")],
                 workers=2)
    return [out / n for n in names]
