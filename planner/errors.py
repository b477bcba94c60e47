"""Typed failures of the planner.

Every user mistake is a :class:`ScenarioError` (or another :class:`A2GError`) whose
message names the field, the bad value and what is allowed; the CLI prints that one
line and exits with code 2.  Solver trouble that survives the fallbacks is a
:class:`SolverError`; a sensing requirement that no beam can meet is an
:class:`InfeasibleSensingError` carrying the slot, the target and the best gain.
"""

from __future__ import annotations

__all__ = ["A2GError", "ScenarioError", "InfeasibleSensingError", "SolverError", "PlanFormatError"]


class A2GError(Exception):
    """Base class of every error this project reports to a user."""


class ScenarioError(A2GError, ValueError):
    """A mission file (or scenario dict) is invalid.

    ``path`` is the dotted key path (``radio.p_a_max_dbm``), ``value`` the offending
    value and ``allowed`` a short description of what would be accepted.
    """

    def __init__(self, path: str, value, allowed: str, source: str | None = None):
        self.path, self.value, self.allowed, self.source = path, value, allowed, source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{path}: got {value!r}; allowed: {allowed}")


class InfeasibleSensingError(A2GError):
    """No beamformer meets the sensing threshold Gamma in a sensing slot."""

    def __init__(self, slot: int, target: int, best_gain_w: float, gamma_w: float, scheme: str = ""):
        import math

        self.slot, self.target, self.best_gain_w, self.gamma_w = slot, target, best_gain_w, gamma_w
        best_dbm = 10 * math.log10(best_gain_w) + 30 if best_gain_w > 0 else float("-inf")
        gam_dbm = 10 * math.log10(gamma_w) + 30
        pre = f"{scheme}: " if scheme else ""
        super().__init__(
            f"{pre}sensing infeasible in slot {slot} for target {target}: the largest achievable "
            f"gain there is {best_dbm:.2f} dBm, below sensing.gamma_dbm = {gam_dbm:.2f} dBm"
        )


class SolverError(A2GError, RuntimeError):
    """A conic solver failed (after retries) on a subproblem; names the block and slot."""


class PlanFormatError(A2GError, ValueError):
    """A plan.json file does not follow docs/plan-format.md."""
