"""Planning schemes: each offers ``plan(scenario, log=None) -> Plan``.

``SCHEMES`` maps the CLI name of a scheme to its class.  The benchmarks of Section V
live in :mod:`planner.schemes.benchmarks`; the paper's proposed scheme and
FHF+Beamforming in the optimiser modules.
"""

from __future__ import annotations

from typing import Callable, Protocol

from ..errors import A2GError
from ..plan import Plan
from ..scenario import Scenario
from .benchmarks import FlyHoverFly, SingleUav
from .fast import Fast
from .proposed import FhfBeamforming, Proposed

__all__ = ["Scheme", "SCHEMES", "DEFAULT_SCHEMES", "get_scheme"]


class Scheme(Protocol):
    name: str

    def plan(self, scenario: Scenario, log: Callable[[str], None] | None = None) -> Plan: ...


SCHEMES: dict[str, type] = {
    Fast.name: Fast,
    Proposed.name: Proposed,
    FhfBeamforming.name: FhfBeamforming,
    FlyHoverFly.name: FlyHoverFly,
    SingleUav.name: SingleUav,
}

# the schemes `a2g-isac plan` runs when none is named: fast (at least as good as proposed on every
# shipped mission, in a tenth of the time) and the paper's benchmarks; `--scheme proposed` adds the paper's method
DEFAULT_SCHEMES: tuple[str, ...] = (Fast.name, FhfBeamforming.name, FlyHoverFly.name, SingleUav.name)


def get_scheme(name: str) -> Scheme:
    """An instance of the scheme called ``name`` (error lists the known names)."""
    try:
        return SCHEMES[name]()
    except KeyError:
        raise A2GError(f"--scheme: got {name!r}; allowed: {', '.join(SCHEMES)}") from None
