"""What both sides of the log protocol share: constants, log entries, outcomes, results and chunk arithmetic.

:mod:`mavlink_bridge.log_server` (vehicle side) and :mod:`mavlink_bridge.log_client` (GCS
side) build on these; :mod:`mavlink_bridge.log_protocol` describes the protocol and
re-exports everything.  A log is sent as ``LOG_DATA_BYTES``-byte chunks
(:func:`n_chunks`); the client re-requests the runs of chunks still missing
(:func:`missing_runs`).  A GCS operation ends with a :class:`LogOutcome`; :class:`LogError`
maps it to a :class:`LogResult` with a readable message.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from planner.errors import A2GError

from .mission_protocol import Outcome, Result

__all__ = ["LOG_DATA_BYTES", "TO_END", "LAST_LOG", "LogEntry", "LogOutcome", "LogResult", "LogError", "convert_result",
           "n_chunks", "missing_runs"]

LOG_DATA_BYTES = 90  # payload of one LOG_DATA
TO_END = 0xFFFFFFFF  # LOG_REQUEST_DATA.count: everything from ofs on
LAST_LOG = 0xFFFF  # LOG_REQUEST_LIST.end: up to the last log


# --- values and results --------------------------------------------------------------------------
@dataclass(frozen=True)
class LogEntry:
    """One log on the vehicle: ``log_id`` (>= 1), ``time_utc_s`` (UNIX s, 0 unknown), ``size_bytes``."""

    log_id: int
    time_utc_s: int
    size_bytes: int


@dataclass(frozen=True)
class LogOutcome(Outcome):
    """:class:`Outcome` of a log operation: ``items`` the entries listed, ``entry`` the log
    downloaded, ``data`` its bytes (empty unless downloaded), ``checksum`` their CRC32."""

    entry: LogEntry | None = None
    data: bytes = field(default=b"", repr=False)


class LogResult(enum.Enum):
    SUCCESS = "success"
    TIMEOUT = "no answer from the vehicle"
    NOT_FOUND = "the vehicle has no such log"
    CHANGED = "the log on the vehicle is not the one it listed"
    INVALID_INPUT = "invalid request, nothing was sent"
    FAILED = "failed"


_CONVERT = {Result.SUCCESS: LogResult.SUCCESS, Result.TIMEOUT: LogResult.TIMEOUT, Result.ERROR: LogResult.NOT_FOUND,
            Result.PROTOCOL_ERROR: LogResult.CHANGED, Result.INVALID_INPUT: LogResult.INVALID_INPUT}


def convert_result(result: Result) -> LogResult:
    """Transfer-level :class:`Result` -> :class:`LogResult` (ERROR: no such log; PROTOCOL_ERROR: log changed)."""
    return _CONVERT.get(result, LogResult.FAILED)


class LogError(A2GError):
    """A log operation failed; names the vehicle, the operation, the step and what was seen."""

    def __init__(self, vehicle: str, outcome: Outcome):
        self.vehicle = vehicle
        self.outcome = outcome
        self.result = convert_result(outcome.result)
        text = f"{vehicle}: {outcome.operation} failed at step '{outcome.step}': {self.result.value}"
        super().__init__(text + (f" ({outcome.detail})" if outcome.detail else ""))


# --- pure helpers --------------------------------------------------------------------------------
def n_chunks(size_bytes: int) -> int:
    """Number of 90-byte LOG_DATA pieces of a log of ``size_bytes``."""
    return -(-int(size_bytes) // LOG_DATA_BYTES)


def missing_runs(have: np.ndarray, merge_gap: int = 0) -> np.ndarray:
    """Runs ``[lo, hi)`` of False in ``have`` (chunk flags), as an (R, 2) int array, lowest first.

    Runs separated by at most ``merge_gap`` True chunks are merged: re-fetching a few
    chunks that already arrived costs less than another request round trip.
    """
    miss = ~np.asarray(have, dtype=bool)
    edges = np.diff(np.concatenate(([0], miss.view(np.int8), [0])))
    lo, hi = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    if len(lo) > 1 and merge_gap > 0:
        keep = np.concatenate(([True], lo[1:] - hi[:-1] > merge_gap))  # a run starts a new group
        hi = hi[np.concatenate((keep[1:], [True]))]
        lo = lo[keep]
    return np.stack((lo, hi), axis=-1)
