"""The MAVLink log protocol (onboard logs), sans-IO, both sides.

Messages (common.xml): LOG_REQUEST_LIST(start, end) -> LOG_ENTRY(id, num_logs,
last_log_num, time_utc, size) per log; LOG_REQUEST_DATA(id, ofs, count) -> LOG_DATA(id,
ofs, count, data[90]) pieces; LOG_REQUEST_END ends the session; LOG_ERASE erases all.
Rules followed (PX4 / ArduPilot behaviour): no logs -> one LOG_ENTRY with id 0,
num_logs 0, last_log_num 0; log ids start at 1; a request streams ceil(count / 90)
LOG_DATA of at most 90 bytes (``count`` = bytes in that piece, the last one may be short),
``count`` 0xFFFFFFFF means "to the end", a request at or past the end is answered with one
LOG_DATA of count 0; a new LOG_REQUEST_DATA replaces the one being streamed.  Replies
carry no target fields: they are simply sent (to whoever the link answers).

The protocol lives in three modules, re-exported here (import from either):

- :mod:`mavlink_bridge.log_types` -- what both sides share: the constants, :class:`LogEntry`,
  :class:`LogOutcome`, :class:`LogResult` / :class:`LogError` and the chunk arithmetic
  (:func:`n_chunks`, :func:`missing_runs`);
- :mod:`mavlink_bridge.log_server` -- the vehicle side, :class:`LogServer`;
- :mod:`mavlink_bridge.log_client` -- the GCS side, :class:`LogListOp`, :class:`LogDownloadOp`
  and :class:`LogFetchOp`.

Usage of each side is in its module's docstring.
"""

from __future__ import annotations

from .log_client import LogDownloadOp, LogFetchOp, LogListOp
from .log_server import LogServer
from .log_types import (LAST_LOG, LOG_DATA_BYTES, TO_END, LogEntry, LogError, LogOutcome, LogResult, convert_result,
                        missing_runs, n_chunks)

__all__ = ["LOG_DATA_BYTES", "TO_END", "LogEntry", "LogOutcome", "LogResult", "LogError", "convert_result",
           "LogServer", "LogListOp", "LogDownloadOp", "LogFetchOp", "missing_runs",
           "n_chunks", "LAST_LOG"]
