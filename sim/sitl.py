"""ArduCopter SITL copters for `a2g-isac run --autopilot ardupilot` and the tests.

ArduPilot's own software-in-the-loop build (``arducopter``, built from ArduPilot's source with
``./waf configure --board sitl && ./waf copter``) is a real autopilot on a simulated airframe;
the product never depends on it.  :func:`find_sitl` finds the binary (``--sitl PATH``, else the
environment variable :data:`SITL_ENV`) and :func:`defaults_for` ArduPilot's
``Tools/autotest/default_params/copter.parm`` (next to the binary's folder, or
:data:`DEFAULTS_ENV`).  :func:`sitl_command` builds the command line of one copter, the way
``../shared/ardupilot-sitl/README.md`` starts it: its own working directory (``eeprom.bin``,
``logs/``), ``--wipe`` so the defaults apply every time, SERIAL0 sending to the ground station's
UDP port and SERIAL1 a TCP server for the copter's payload computer, the instance chosen by
:func:`free_instance` so that none of its ports is taken.  The processes are started and stopped
(by PID, their own process group) by :class:`sim.procs.VehicleProcesses`.
"""

from __future__ import annotations

import os
import socket
from dataclasses import dataclass
from pathlib import Path

from planner.errors import A2GError

__all__ = ["SITL_ENV", "DEFAULTS_ENV", "find_sitl", "defaults_for", "free_instance", "SitlCopter", "sitl_command",
           "payload_port"]

SITL_ENV = "A2G_ARDUPILOT_SITL"
DEFAULTS_ENV = "A2G_ARDUPILOT_DEFAULTS"
_PORTS = (5760, 5762, 5763, 5501, 5502, 5503, 9002, 9003)  # per instance, + 10 * instance (README, SITL's ports)


def find_sitl(path: str | None = None) -> Path:
    """The arducopter SITL binary: ``path`` (``--sitl``), else $A2G_ARDUPILOT_SITL; an A2GError naming both if neither."""
    given = path or os.environ.get(SITL_ENV)
    if not given:
        raise A2GError(f"--autopilot ardupilot: no ArduCopter SITL binary; give --sitl PATH or set {SITL_ENV} "
                       "(build it from ArduPilot's source: ./waf configure --board sitl && ./waf copter)")
    p = Path(given)
    what = "--sitl" if path else SITL_ENV
    if not p.is_file() or not os.access(p, os.X_OK):
        raise A2GError(f"{what}: got {given!r}; allowed: an executable ArduCopter SITL binary (arducopter)")
    return p


def defaults_for(binary: Path) -> Path:
    """ArduPilot's copter.parm: $A2G_ARDUPILOT_DEFAULTS, else ``copter.parm`` beside the binary or its folder."""
    env = os.environ.get(DEFAULTS_ENV)
    candidates = [Path(env)] if env else [binary.parent / "copter.parm", binary.parent.parent / "copter.parm"]
    for c in candidates:
        if c.is_file():
            return c
    raise A2GError(f"no ArduPilot defaults file: expected {DEFAULTS_ENV} or copter.parm next to {binary.name} "
                   "(ArduPilot's Tools/autotest/default_params/copter.parm)")


def _free(port: int, kind) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
            return True
        except OSError:
            return False


def free_instance(skip=(), first: int = 0, last: int = 60) -> int:
    """The lowest SITL instance number >= ``first`` (not in ``skip``) whose TCP and UDP ports are all free."""
    for i in range(first, last + 1):
        if i in skip:
            continue
        ports = [p + 10 * i for p in _PORTS]
        if all(_free(p, socket.SOCK_STREAM) for p in ports) and all(_free(p, socket.SOCK_DGRAM) for p in ports):
            return i
    raise A2GError(f"no free ArduCopter SITL instance between {first} and {last} (ports 5760 + 10 i ... taken)")


def payload_port(instance: int) -> int:
    """The TCP port of SERIAL1 (``tcp:2``): where the copter's payload computer connects."""
    return 5762 + 10 * int(instance)


@dataclass(frozen=True)
class SitlCopter:
    """One SITL copter: ``home`` = (lat_deg, lon_deg, alt_amsl_m, heading_deg) of its launch spot."""

    name: str
    sysid: int
    instance: int
    home: tuple
    workdir: Path
    gcs_port: int
    speedup: float = 1.0

    @property
    def payload_connection(self) -> str:
        return f"tcp:127.0.0.1:{payload_port(self.instance)}"


def sitl_command(binary: Path, defaults: Path, copter: SitlCopter, extra_params: dict | None = None) -> list[str]:
    """The command line of one copter (run it with ``cwd=copter.workdir``).  ``extra_params``: written to
    ``extra.parm`` in the working directory and applied after the defaults (README: EXTRA.parm)."""
    copter.workdir.mkdir(parents=True, exist_ok=True)
    files = [str(defaults)]
    if extra_params:
        extra = copter.workdir / "extra.parm"
        extra.write_text("".join(f"{k} {float(v)!r}\n" for k, v in extra_params.items()))
        files.append(str(extra))
    lat, lon, alt, hdg = copter.home
    return [str(binary), "--model", "+", "--speedup", repr(float(copter.speedup)), "--instance", str(copter.instance),
            "--sysid", str(copter.sysid), "--home", f"{lat!r},{lon!r},{alt!r},{hdg!r}", "--defaults", ",".join(files),
            "--wipe", "--serial0", f"udpclient:127.0.0.1:{copter.gcs_port}", "--serial1", "tcp:2"]
