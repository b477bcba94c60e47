"""Planning schemes: each offers ``plan(scenario, log=None) -> Plan``.

``SCHEMES`` maps the CLI name of a scheme to its class.  The benchmarks of Section V
live in :mod:`planner.schemes.benchmarks`; the paper's proposed scheme and
FHF+Beamforming in the optimiser modules.
"""

from __future__ import annotations

from typing import Callable, Protocol

import importlib

from ..errors import A2GError
from ..plan import Plan
from ..scenario import Scenario

__all__ = ["Scheme", "SCHEMES", "DEFAULT_SCHEMES", "SINGLE_UAV_SCHEMES", "get_scheme"]


class Scheme(Protocol):
    name: str

    def plan(self, scenario: Scenario, log: Callable[[str], None] | None = None) -> Plan: ...


class _SchemeClass:
    """The class of a scheme, imported when first called (the SDR schemes import cvxpy, ~2 s)."""

    def __init__(self, name: str, module: str, cls: str):
        self.name, self._module, self._cls = name, module, cls

    def __call__(self):
        return getattr(importlib.import_module(self._module, __name__), self._cls)()


SCHEMES: dict[str, _SchemeClass] = {
    "fast": _SchemeClass("fast", ".fast", "Fast"),
    "proposed": _SchemeClass("proposed", ".proposed", "Proposed"),
    "fhf_bf": _SchemeClass("fhf_bf", ".proposed", "FhfBeamforming"),
    "fhf": _SchemeClass("fhf", ".benchmarks", "FlyHoverFly"),
    "single_uav": _SchemeClass("single_uav", ".benchmarks", "SingleUav"),
}

# the schemes whose plans have no Jack (a plan file of any other scheme must carry both UAVs)
SINGLE_UAV_SCHEMES = frozenset({"single_uav"})

# the schemes `a2g-isac plan` runs when none is named: fast (at least as good as proposed on every
# shipped mission, in a tenth of the time) and the paper's benchmarks; `--scheme proposed` adds the paper's method
DEFAULT_SCHEMES: tuple[str, ...] = ("fast", "fhf_bf", "fhf", "single_uav")


def get_scheme(name: str) -> Scheme:
    """An instance of the scheme called ``name`` (error lists the known names)."""
    try:
        return SCHEMES[name]()
    except KeyError:
        raise A2GError(f"--scheme: got {name!r}; allowed: {', '.join(SCHEMES)}") from None
