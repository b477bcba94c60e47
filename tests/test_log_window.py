"""A flight's window of a long DataFlash log (sim.log_window.fetch_window): head + window read back as one log that
covers the window, from a log served with only the byte ranges asked for (as LogDownloadOp(ranges=...) gives)."""

from types import SimpleNamespace

import numpy as np
import pytest

from mavlink_bridge.log_protocol import LogDownloadOp, LogEntry, LogListOp
from sim.flightlog import FlightLogRecorder, read_flight_log
from sim.log_window import WHOLE_BELOW_BYTES, fetch_window, fetch_windows, time_span


@pytest.fixture(scope="module")
def long_log():
    rec = FlightLogRecorder(0.02, sysid=1, home_lat_deg=-35.363261, home_lon_deg=149.165230, home_alt_m=584.0)
    while rec.next_due_s <= 800.0:  # 40,001 records, 4 MB: above WHOLE_BELOW_BYTES
        t = rec.next_due_s
        rec.record(t, (0.5 * t, 0.0, 10.0), (0.5, 0.0, 0.0), 2, 0, -1, True)
    data = rec.to_bytes()
    assert len(data) > WHOLE_BELOW_BYTES
    return data


def _served(long_log, fetched):
    def run(op):  # the vehicle: the listed log, and only the ranges asked for (the rest zero)
        if isinstance(op, LogListOp):
            return SimpleNamespace(ok=True, items=(LogEntry(1, 0, len(long_log)),), message=lambda: "")
        assert isinstance(op, LogDownloadOp)
        buf = bytearray(len(long_log))
        for ofs, n in op.ranges or ((0, len(long_log)),):
            buf[ofs:ofs + n] = long_log[ofs:ofs + n]
            fetched.append(n)
        return SimpleNamespace(ok=True, data=bytes(buf), message=lambda: "")
    return run


def test_the_window_of_a_long_log_reads_back_as_one_log_that_covers_it(long_log):
    fetched = []
    run = _served(long_log, fetched)
    blob, info = fetch_window(run, (1, 1), 400.0, 410.0)
    assert info["covers"] and not info["whole"] and info["fetched_bytes"] < len(long_log) / 2
    log = read_flight_log(blob)
    inside = (log.t_s >= 400.0) & (log.t_s <= 410.0)
    assert np.count_nonzero(inside) == 501 and np.all(np.diff(log.t_s[inside]) == pytest.approx(0.02))
    assert log.pos_m[inside][0] == pytest.approx((200.0, 0.0, 10.0))
    assert time_span(long_log, types=("POS",)) == pytest.approx((0.0, 800.0))


def test_windows_of_two_vehicles_are_fetched_in_lockstep_and_equal_one_at_a_time(long_log):
    """fetch_windows runs one operation per vehicle per round (both links at once); each vehicle's result is the
    one fetch_window gives alone; a vehicle whose log cannot be listed gets its ValueError, the other its window."""
    runs = {"alice": _served(long_log, []), "jack": _served(long_log, [])}
    rounds = []

    def run_all(ops):
        rounds.append(sorted(ops))
        return {k: runs[k](op) for k, op in ops.items()}

    got = fetch_windows(run_all, {"alice": ((1, 1), 400.0, 410.0), "jack": ((2, 1), 100.0, 120.0)})
    assert got["alice"] == fetch_window(_served(long_log, []), (1, 1), 400.0, 410.0)
    assert got["jack"] == fetch_window(_served(long_log, []), (2, 1), 100.0, 120.0)
    assert rounds[0] == ["alice", "jack"] and len(rounds) <= 8

    def none_listed(op):
        return SimpleNamespace(ok=True, items=(), message=lambda: "")
    runs["jack"] = none_listed
    got = fetch_windows(run_all, {"alice": ((1, 1), 400.0, 410.0), "jack": ((2, 1), 100.0, 120.0)})
    assert isinstance(got["jack"], ValueError) and "lists no logs" in str(got["jack"])
    assert got["alice"][1]["covers"]
