"""A flight's window of a long DataFlash log (sim.log_window.fetch_window): head + window read back as one log that
covers the window, from a log served with only the byte ranges asked for (as LogDownloadOp(ranges=...) gives)."""

from types import SimpleNamespace

import numpy as np
import pytest

from mavlink_bridge.log_protocol import LogDownloadOp, LogEntry, LogListOp
from sim.flightlog import FlightLogRecorder, read_flight_log
from sim.log_window import WHOLE_BELOW_BYTES, fetch_window, time_span


@pytest.fixture(scope="module")
def long_log():
    rec = FlightLogRecorder(0.02, sysid=1, home_lat_deg=-35.363261, home_lon_deg=149.165230, home_alt_m=584.0)
    while rec.next_due_s <= 800.0:  # 40,001 records, 4 MB: above WHOLE_BELOW_BYTES
        t = rec.next_due_s
        rec.record(t, (0.5 * t, 0.0, 10.0), (0.5, 0.0, 0.0), 2, 0, -1, True)
    data = rec.to_bytes()
    assert len(data) > WHOLE_BELOW_BYTES
    return data


def test_the_window_of_a_long_log_reads_back_as_one_log_that_covers_it(long_log):
    fetched = []

    def run(op):  # the vehicle: the listed log, and only the ranges asked for (the rest zero)
        if isinstance(op, LogListOp):
            return SimpleNamespace(ok=True, items=(LogEntry(1, 0, len(long_log)),), message=lambda: "")
        assert isinstance(op, LogDownloadOp)
        buf = bytearray(len(long_log))
        for ofs, n in op.ranges or ((0, len(long_log)),):
            buf[ofs:ofs + n] = long_log[ofs:ofs + n]
            fetched.append(n)
        return SimpleNamespace(ok=True, data=bytes(buf), message=lambda: "")

    blob, info = fetch_window(run, (1, 1), 400.0, 410.0)
    assert info["covers"] and not info["whole"] and info["fetched_bytes"] < len(long_log) / 2
    log = read_flight_log(blob)
    inside = (log.t_s >= 400.0) & (log.t_s <= 410.0)
    assert np.count_nonzero(inside) == 501 and np.all(np.diff(log.t_s[inside]) == pytest.approx(0.02))
    assert log.pos_m[inside][0] == pytest.approx((200.0, 0.0, 10.0))
    assert time_span(long_log, types=("POS",)) == pytest.approx((0.0, 800.0))
