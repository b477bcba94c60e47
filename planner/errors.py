"""Typed failures of the planner.

Every user mistake is a :class:`ScenarioError` (or another :class:`A2GError`) whose
message names the field, the bad value and what is allowed; the CLI prints that one
line and exits with code 2.  Solver trouble that survives the fallbacks is a
:class:`SolverError`; a sensing requirement that no beam can meet is an
:class:`InfeasibleSensingError` carrying the slot, the target and the best gain.
"""

from __future__ import annotations

import re

__all__ = ["A2GError", "ScenarioError", "InfeasibleSensingError", "SolverError", "PlanFormatError", "one_line",
           "short_repr", "error_lines", "MAX_MESSAGE_CHARS", "MAX_VALUE_CHARS", "MAX_DETAIL_LINES"]

# "a2g-isac <command>: error: <message>" stays within 300 characters (the longest prefix is 25)
MAX_MESSAGE_CHARS = 275
MAX_VALUE_CHARS = 80  # the offending value as shown in a message
MAX_DETAIL_LINES = 40  # lines of a report below the error line (the safety gate's problems)
_LINE_CHARS = 300  # any line printed for an error
_SOURCE_CHARS = 80  # a file name in a message (cut in the middle)
_PATH_CHARS = 80  # a key path in a message
# control characters, line/paragraph separators, bidirectional overrides and lone surrogates
_UNPRINTABLE = re.compile("[\x00-\x1f\x7f-\x9f\u2028\u2029\u200e\u200f\u202a-\u202e\u2066-\u2069"
                          "\ud800-\udfff]")
_NAMED = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def _escape(m: re.Match) -> str:
    c = m.group()
    o = ord(c)
    return _NAMED.get(c) or (f"\\x{o:02x}" if o < 0x100 else f"\\u{o:04x}")


def one_line(text: str, limit: int | None = MAX_MESSAGE_CHARS) -> str:
    """``text`` as one printable line: control characters, newlines, bidirectional overrides and lone
    surrogates escaped (``\\n``, ``\\x1b``, ``\\ud800``); longer than ``limit`` it is cut, ending in
    ``... (N chars)`` with its full length."""
    s = _UNPRINTABLE.sub(_escape, str(text))
    if limit is not None and len(s) > limit:
        tail = f"... ({len(s)} chars)"
        s = s[: max(limit - len(tail), 0)] + tail
    return s


def _elide(text: str, limit: int) -> str:
    """One line, cut in the middle if longer than ``limit`` (keeps a file name's end)."""
    s = one_line(text, None)
    if len(s) <= limit:
        return s
    half = (limit - 3) // 2
    return s[:half] + "..." + s[-half:]


def _small(value, budget: int = 200) -> bool:
    """True if ``value`` has at most ``budget`` parts and no long string or huge integer (repr is cheap)."""
    stack = [value]
    while stack:
        x = stack.pop()
        budget -= 1
        if budget < 0:
            return False
        if isinstance(x, str) and len(x) > 10 * MAX_VALUE_CHARS:
            return False
        if isinstance(x, int) and x.bit_length() > 1000:
            return False
        if isinstance(x, dict):
            stack.extend(x.keys())
            stack.extend(x.values())
        elif isinstance(x, (list, tuple, set, frozenset)):
            stack.extend(x)
    return True


def short_repr(value, limit: int = MAX_VALUE_CHARS) -> str:
    """``repr(value)`` for a message, at most about ``limit`` characters: a longer one is cut with ``...`` and
    its length (``'xxxx...' (1048576 chars)``, ``[1, 2, ... (5000 items)``, ``1000...0 (400 digits)``)."""
    if isinstance(value, str) and len(value) > limit:
        r = repr(value[:limit])
        return f"{r[:-1]}...{r[-1]} ({len(value)} chars)"
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 3 * limit:
        if value.bit_length() > 14000:  # beyond int's str() limit of 4300 digits
            return f"<an integer of about {int(value.bit_length() * 0.30103) + 1} digits>"
        s = str(value)
        return f"{s[:limit // 2]}... ({len(s.lstrip('-'))} digits)"
    if _small(value):
        r = repr(value)
    else:
        import reprlib

        bounded = reprlib.Repr()
        bounded.maxlevel, bounded.maxstring, bounded.maxother, bounded.maxlong = 3, limit, limit, limit
        bounded.repr_int = lambda x, level: short_repr(x, limit)
        r = bounded.repr(value)
        if isinstance(value, (list, tuple, dict, set, frozenset)):
            r += f" ({len(value)} items)"
    r = one_line(r, None)
    if len(r) > limit:
        n = f"{len(value)} items" if isinstance(value, (list, tuple, dict, set, frozenset)) else f"{len(r)} chars"
        r = f"{r[:limit]}... ({n})"
    return r


class A2GError(Exception):
    """Base class of every error this project reports to a user.

    Its text is always one line of at most :data:`MAX_MESSAGE_CHARS` characters (:func:`one_line`), so
    the CLI's ``a2g-isac <command>: error: <message>`` fits 300 characters whatever a file contained.
    ``details``: further lines of a report that one line cannot hold (the pre-flight gate lists every
    problem), printed below it by :func:`error_lines`."""

    details: tuple = ()

    def __str__(self) -> str:
        return one_line(super().__str__())


def error_lines(command: str, e: Exception) -> list[str]:
    """What the CLI prints on stderr for ``e``: ``a2g-isac <command>: error: <message>``, then each of
    ``e.details`` indented (at most :data:`MAX_DETAIL_LINES`, then how many more); every line is one
    printable line of at most 300 characters."""
    lines = [one_line(f"a2g-isac {command}: error: {e}", _LINE_CHARS)]
    details = list(getattr(e, "details", ()) or ())
    shown = details[:MAX_DETAIL_LINES]
    lines += [one_line(f"  {d}", _LINE_CHARS) for d in shown]
    if len(details) > len(shown):
        lines.append(f"  ... and {len(details) - len(shown)} more")
    return lines


class ScenarioError(A2GError, ValueError):
    """A mission file (or scenario dict) is invalid.

    ``path`` is the dotted key path (``radio.p_a_max_dbm``), ``value`` the offending
    value and ``allowed`` a short description of what would be accepted.
    """

    def __init__(self, path: str, value, allowed: str, source: str | None = None):
        self.path, self.value, self.allowed, self.source = path, value, allowed, source
        # the value, the file name and the key path are cut first (the culprits), the whole line last
        where = f"{_elide(source, _SOURCE_CHARS)}: " if source else ""
        super().__init__(f"{where}{one_line(path, _PATH_CHARS)}: got {short_repr(value)}; allowed: {one_line(allowed, None)}")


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
