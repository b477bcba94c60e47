"""Vehicle processes for `a2g-isac run`: start them, and always stop them.

:class:`VehicleProcesses` is a context manager: every process it started is terminated
(SIGTERM, then SIGKILL after a grace period) when the block ends, whatever the reason
(error, Ctrl-C, SIGTERM of the parent).  On Linux each child also gets
``PR_SET_PDEATHSIG = SIGTERM``, so even a parent killed with SIGKILL leaves no orphan.
Children get their own process group so a terminal's Ctrl-C reaches only the parent,
which then stops them in order.

Scheduling: an emulated vehicle stands in for an autopilot, which runs on a real-time
scheduler; on a busy machine a vehicle process that waits 10-30 ms for a CPU applies
each setpoint that much late.  Children are therefore started with a raised priority
(``nice`` :data:`VEHICLE_NICE`) when the OS allows it (root, or CAP_SYS_NICE); otherwise
they run at normal priority and nothing else changes.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from planner.errors import A2GError

__all__ = ["VehicleProcesses", "vehicle_command", "payload_command", "RunError"]


class RunError(A2GError):
    """A step of `a2g-isac run` failed at run time (names the vehicle and the step); exit code 1."""

    exit_code = 1


VEHICLE_NICE = -10


def _pdeathsig():  # runs in the child between fork and exec
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - best effort (not Linux)
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, VEHICLE_NICE)
    except (OSError, AttributeError):  # not permitted: normal priority
        pass
    os.setpgrp()


def vehicle_command(sysid: int, connect: str, *, speedup: float, clock_epoch: float, home, start, home_at_seq0: bool,
                    params: dict | None = None, signing_key: str | None = None, log_level: str = "WARNING") -> list[str]:
    cmd = [sys.executable, "-m", "sim.cli", "vehicle", "--sysid", str(sysid), "--connect", connect,
           "--speedup", repr(float(speedup)), "--clock-epoch", repr(float(clock_epoch)),
           "--home=" + ",".join(repr(float(x)) for x in home), "--start=" + ",".join(repr(float(x)) for x in start),
           "--log-level", log_level]
    if home_at_seq0:
        cmd.append("--home-at-seq0")
    for k, v in (params or {}).items():
        cmd += ["--param", f"{k}={float(v)!r}"]
    if signing_key:
        cmd += ["--signing-key", str(signing_key)]
    return cmd


def payload_command(sysid: int, connect: str, autopilot: str, *, log_dir: str | None = None,
                    signing_key: str | None = None, clock_rate: float = 1.0) -> list[str]:
    """`a2g-isac payload`: the payload component of one vehicle (the beam table), between the GCS and its autopilot
    (``clock_rate``: the autopilot's seconds per wall second, a SITL's speedup)."""
    cmd = [sys.executable, "-m", "sim.cli", "payload", "--sysid", str(sysid), "--connect", connect, "--autopilot", autopilot,
           "--clock-rate", repr(float(clock_rate))]
    if log_dir:
        cmd += ["--log-dir", str(log_dir)]
    if signing_key:
        cmd += ["--signing-key", str(signing_key)]
    return cmd


class VehicleProcesses:
    """Start vehicle processes; stop them all on exit (see the module docstring)."""

    def __init__(self, grace_s: float = 3.0, log_dir=None):
        self.procs: dict[str, subprocess.Popen] = {}
        self.grace_s = grace_s
        self.log_dir = log_dir
        self._logs = []
        self._paths: dict[str, str | None] = {}

    def __enter__(self):
        self._old_term = None
        if _main_thread():
            self._old_term = signal.signal(signal.SIGTERM, _raise_interrupt)
        return self

    def start(self, name: str, cmd: list[str], *, cwd=None, log_path=None) -> subprocess.Popen:
        """Start ``cmd`` as ``name``; its stderr (and, with ``log_path``, its stdout too) goes to
        ``log_path`` or ``log_dir/vehicle-<name>.log``.  ``cwd``: its working directory."""
        err = out = subprocess.DEVNULL
        path = log_path or (os.path.join(self.log_dir, f"vehicle-{name}.log") if self.log_dir is not None else None)
        if path is not None:
            f = open(path, "wb")
            self._logs.append(f)
            err = f
            out = f if log_path is not None else subprocess.DEVNULL
        self._paths[name] = path
        env = dict(os.environ, MAVLINK20="1")
        p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=err, env=env, cwd=cwd,
                             preexec_fn=_pdeathsig if os.name == "posix" else None, close_fds=True)
        self.procs[name] = p
        return p

    def all_alive(self) -> bool:
        return all(p.poll() is None for p in self.procs.values())

    def check_alive(self) -> None:
        for name, p in self.procs.items():
            if p.poll() is not None:
                path = self._paths.get(name)
                raise RunError(f"vehicle {name} exited early with code {p.returncode}" + (f" (see {path})" if path else ""))

    def stop(self) -> dict[str, int]:
        codes = {}
        for p in self.procs.values():
            if p.poll() is None:
                try:
                    p.terminate()
                except OSError:
                    pass
        end = time.monotonic() + self.grace_s
        for name, p in self.procs.items():
            try:
                codes[name] = p.wait(timeout=max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                codes[name] = p.wait()
        for f in self._logs:
            f.close()
        self._logs.clear()
        return codes

    def __exit__(self, *exc):
        self.stop()
        if self._old_term is not None:
            signal.signal(signal.SIGTERM, self._old_term)
        return False


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")
