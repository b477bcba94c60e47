"""The payload component, sans-IO: slot rule, schedule, clock, table, log, and its GCS operations.

Everything runs on a virtual clock: :class:`Bench` carries frames (packed and parsed, so source ids
and field types are the wire's) between a GCS operation, :class:`~mavlink_bridge.payload.PayloadCore`
and a fake autopilot, with per-direction latencies and drop filters.  Every loop is bounded.
"""

import heapq
import itertools
import math

import numpy as np
import pytest

from mavlink_bridge import dialect
from mavlink_bridge.beam_table import BeamEntry, BeamTable, download_op, upload_op
from mavlink_bridge.log_client import LogFetchOp
from mavlink_bridge.payload import (A2G_MSG_IDS, FLAG_CLOCK_SYNCED, FLAG_SCHEDULE_ACTIVE, FLAG_TABLE_PRESENT,
                                    PayloadCore, PayloadOutput, Schedule, slot_at)
from mavlink_bridge.payload_client import (PayloadError, PayloadResult, ScheduleOp, StatusWatchOp, read_payload_log)
from mavlink_bridge.timesync import ClockTracker
from mavlink_bridge.transfer_results import Result, Timeouts

M = dialect.load()
SYS = 3
PAYLOAD = (SYS, 191)
PLAN_ID = 0x1A2B3C4D
MISSION_CRC = 0x0055AA77
DT_US = 500_000
N = 4
FAST = Timeouts(default_s=0.2, item_s=0.05, retries=3)


def make_table(plan_id=PLAN_ID, n=N, dt_us=DT_US) -> BeamTable:
    entries = tuple(BeamEntry.from_weights(i, i + 1, 1, 0, 255, [0.1 * (i + 1), 0.2j]) for i in range(n))
    return BeamTable(entries, n, dt_us / 1e6).paired(MISSION_CRC, plan_id)


class FakeAutopilot:
    """Sans-IO autopilot: boot clock = ``offset_s + t`` (t: the bench's clock); answers TIMESYNC, SET_MESSAGE_INTERVAL."""

    def __init__(self, offset_s=1234.567891, position_s=0.1):
        self.offset_s, self.position_s = offset_s, position_s
        self.streams = set()
        self.next_position = 0.0
        self.received = []

    def clock_s(self, t):
        return self.offset_s + t

    def receive(self, msg, t):
        self.received.append(msg)
        if msg.get_type() == "TIMESYNC" and msg.tc1 == 0:
            return [M.MAVLink_timesync_message(int(round(self.clock_s(t) * 1e9)), msg.ts1)]
        if msg.get_type() == "COMMAND_LONG" and msg.command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            self.streams.add(int(msg.param1))
            return [M.MAVLink_command_ack_message(msg.command, 0, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())]
        return []

    @property
    def deadline(self):
        return self.next_position if 33 in self.streams else None

    def tick(self, t):
        if 33 not in self.streams or t < self.next_position:
            return []
        self.next_position = t + self.position_s
        boot_ms = int(self.clock_s(t) * 1000)
        return [M.MAVLink_system_time_message(1_800_000_000_000_000 + boot_ms * 1000, boot_ms)] * (2 in self.streams) + [
            M.MAVLink_global_position_int_message(boot_ms, -353632610, 1491652300, 584000 + boot_ms % 1000, 10000,
                                                      100, 0, 0, 0)]


class Bench:
    """GCS <-> payload <-> autopilot on a virtual clock (see the module docstring)."""

    def __init__(self, core, autopilot=None, *, latency=None, drop=None, delay=None):
        self.core, self.ap = core, autopilot
        self.delay = delay or (lambda link, msg: None)  # a latency of its own for some messages
        self.t = 0.0
        self.latency = {"gcs>payload": 0.001, "payload>gcs": 0.001, "payload>ap": 0.002, "ap>payload": 0.001}
        self.latency.update(latency or {})
        self.drop = drop or (lambda link, msg: False)
        self.codecs = {"gcs": dialect.codec(255, 190), "payload": dialect.codec(SYS, 191), "ap": dialect.codec(SYS, 1)}
        self.rx = dialect.codec(0, 0)
        self._q = []
        self._seq = itertools.count()
        self.to_gcs, self.to_ap = [], []

    def _post(self, frm, to, msgs):
        for msg in msgs:
            (wire,) = dialect.parse(self.rx, dialect.pack(self.codecs[frm], msg))
            (self.to_gcs if to == "gcs" else self.to_ap if to == "ap" else []).append(wire)
            if not self.drop(f"{frm}>{to}", wire):
                d = self.delay(f"{frm}>{to}", wire)
                d = self.latency[f"{frm}>{to}"] if d is None else d
                heapq.heappush(self._q, (self.t + d, next(self._seq), to, frm, wire))

    def _route(self, out):
        self._post("payload", "gcs", out.send)
        self._post("payload", "ap", out.to_autopilot)

    def run(self, until_s, op=None):
        """Advance to ``until_s`` (absolute) or until ``op`` ends; returns the op's outcome (or None)."""
        if op is not None:
            self._post("gcs", "payload", op.start(self.t).send)
        for _ in range(200_000):
            while self._q and self._q[0][0] <= self.t:
                _, _, to, frm, msg = heapq.heappop(self._q)
                if to == "payload":
                    self._route(self.core.receive(msg, self.t, "gcs" if frm == "gcs" else "autopilot"))
                elif to == "ap" and self.ap is not None:
                    self._post("ap", "payload", self.ap.receive(msg, self.t))
                elif to == "gcs" and op is not None and not op.done:
                    self._post("gcs", "payload", op.receive(msg, self.t).send)
            self._route(self.core.tick(self.t))
            if self.ap is not None:
                self._post("ap", "payload", self.ap.tick(self.t))
            if op is not None and not op.done:
                self._post("gcs", "payload", op.tick(self.t).send)
            if op is not None and op.done:
                return op.outcome
            times = [until_s, self.core.deadline, self.ap.deadline if self.ap else None,
                     op.deadline if op is not None else None, self._q[0][0] if self._q else None]
            future = [x for x in times if x is not None and x > self.t]
            if op is None and self.t >= until_s or not future:
                return None
            self.t = min(future)
        raise AssertionError("bench did not reach its end")  # pragma: no cover

    def gcs_types(self):
        return [m.get_type() for m in self.to_gcs]


def in_process(offset_s=100.0, **kw):
    """A payload whose autopilot clock is given in-process: autopilot s = offset_s + now."""
    return PayloadCore(SYS, autopilot_clock=lambda now: offset_s + now, **kw)


def with_table(core, table=None, t=0.0):
    table = table or make_table()
    core.tables.replace_items(table.entries, 0, table.meta)
    return core


def beam_rows(core, tmp_path):
    path = tmp_path / "payload.BIN"
    path.write_bytes(core.log_bytes())
    return read_payload_log(path)


# --- the slot rule -------------------------------------------------------------------------------
@pytest.mark.parametrize("t_us, slot", [
    (9_000_000, -1), (10_000_000, -1), (10_000_001, 1), (10_500_000, 1), (10_500_001, 2), (11_000_000, 2),
    (11_999_999, 4), (12_000_000, 4), (12_000_001, -1), (99_000_000, -1)])
def test_slot_n_applies_while_the_time_since_t0_is_in_n_minus_1_dt_to_n_dt(t_us, slot):
    assert slot_at(t_us, 10_000_000, DT_US, N) == slot
    assert Schedule(PLAN_ID, 10_000_000, DT_US, N).slot_at(t_us) == slot


def test_slot_rule_works_on_arrays_as_on_scalars():
    t = np.array([10_000_000, 10_000_001, 10_500_001, 12_000_000, 12_000_001])
    assert slot_at(t, 10_000_000, DT_US, N).tolist() == [-1, 1, 2, 4, -1]


def test_next_switch_is_one_microsecond_after_each_boundary_and_none_after_the_end():
    s = Schedule(PLAN_ID, 10_000_000, DT_US, N)
    assert s.next_switch_us(0) == 10_000_001
    assert s.next_switch_us(10_000_000) == 10_000_001
    assert s.next_switch_us(10_000_001) == 10_500_001
    assert s.next_switch_us(11_999_999) == 12_000_001
    assert s.next_switch_us(12_000_001) is None


# --- schedule on an in-process clock ---------------------------------------------------------------
def test_switches_happen_just_after_t0_plus_n_minus_1_dt_and_are_logged(tmp_path):
    core = with_table(in_process(offset_s=100.0))
    bench = Bench(core)
    t0_s = 101.0  # the autopilot's clock: payload time 1.0
    assert bench.run(10.0, ScheduleOp(PAYLOAD, PLAN_ID, t0_s, DT_US / 1e6, N, timeouts=FAST)).ok
    bench.run(4.0)
    log = beam_rows(core, tmp_path)
    t0_us = 101_000_000
    # the accepted schedule first (slot -1: before t0), then each switch 1 us after its boundary, then none
    assert log.beam[:, 1].tolist() == [-1, 1, 2, 3, 4, -1]
    assert (log.beam[:, 2] == PLAN_ID).all() and (log.beam[:, 3] == t0_us).all()
    bounds = t0_us + np.arange(N + 1) * DT_US
    assert np.abs(log.beam[1:, 0] - (bounds + 1)).max() <= 1  # the float clock may land a microsecond off
    assert core.slot == -1 and not core.schedule_active(bench.t) and core.stats["switches"] == N + 1


def test_a_schedule_whose_t0_has_passed_applies_the_current_slot_at_once(tmp_path):
    core = with_table(in_process(offset_s=100.0))
    bench = Bench(core)
    bench.run(0.5)
    op = ScheduleOp(PAYLOAD, PLAN_ID, 99.6, DT_US / 1e6, N, timeouts=FAST)  # autopilot now 100.5: 0.9 s after t0
    assert bench.run(0.6, op).ok
    assert core.slot == 2 and op.status.slot == 2 and op.status.schedule_active
    bench.run(3.0)
    assert beam_rows(core, tmp_path).beam[:, 1].tolist() == [2, 3, 4, -1]


def test_status_reports_flags_estimate_and_the_schedule():
    core = with_table(in_process(offset_s=100.0))
    bench = Bench(core)
    op = ScheduleOp(PAYLOAD, PLAN_ID, 101.0, DT_US / 1e6, N, timeouts=FAST)
    out = bench.run(1.0, op)
    st = op.status
    assert out.meta["status"] is st
    assert (st.plan_id, st.t0_us, st.result, st.clock_rtt_us) == (PLAN_ID, 101_000_000, 0, 0)
    assert st.flags == FLAG_CLOCK_SYNCED | FLAG_TABLE_PRESENT | FLAG_SCHEDULE_ACTIVE
    assert st.autopilot_time_us == pytest.approx(100_000_000 + 1_000, abs=2)  # sent 1 ms after t = 0
    periodic = [m for m in bench.to_gcs if m.get_type() == "A2G_BEAM_STATUS"]
    assert len(periodic) >= 2  # one at start, one in reply


def test_cancel_ends_the_schedule_and_is_logged(tmp_path):
    core = with_table(in_process(offset_s=100.0))
    bench = Bench(core)
    assert bench.run(0.1, ScheduleOp(PAYLOAD, PLAN_ID, 100.2, DT_US / 1e6, N, timeouts=FAST)).ok
    bench.run(0.9)
    assert core.slot == 2
    cancel = ScheduleOp(PAYLOAD, 0, timeouts=FAST)
    assert bench.run(1.0, cancel).ok and cancel.label == "beam schedule cancel"
    assert core.schedule is None and core.slot == -1 and cancel.status.t0_us == 0
    rows = beam_rows(core, tmp_path).beam
    assert rows[-1, 1] == -1 and rows[-1, 3] == 0
    bench.run(3.0)
    assert len(beam_rows(core, tmp_path).beam) == len(rows)  # no switch after the cancel


def test_a_repeated_schedule_is_answered_again_but_logged_once(tmp_path):
    core = with_table(in_process())
    bench = Bench(core)
    for _ in range(3):
        assert bench.run(bench.t + 0.01, ScheduleOp(PAYLOAD, PLAN_ID, 200.0, DT_US / 1e6, N, timeouts=FAST)).ok
    log = beam_rows(core, tmp_path)
    assert len(log.beam) == 1 and len(log.schedules) == 3


# --- refusals ------------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, reason", [
    ({"plan_id": 0x99}, "schedule denied: plan 00000099, table has 1a2b3c4d"),
    ({"slot_s": 0.25}, "schedule denied: slot_us 250000, table 500000"),
    ({"n_slots": 5}, "schedule denied: n_slots 5, table 4"),
])
def test_a_schedule_that_does_not_match_the_table_is_denied_with_the_reason(kwargs, reason, tmp_path):
    core = with_table(in_process())
    bench = Bench(core)
    args = {"plan_id": PLAN_ID, "t0_s": 101.0, "slot_s": DT_US / 1e6, "n_slots": N, **kwargs}
    op = ScheduleOp(PAYLOAD, args.pop("plan_id"), **args, timeouts=FAST)
    out = bench.run(1.0, op)
    assert out.result is Result.DENIED and out.detail == reason
    assert PayloadError("Alice", out).result is PayloadResult.DENIED
    assert core.schedule is None and core.result == M.MAV_RESULT_DENIED
    assert len(beam_rows(core, tmp_path).beam) == 0
    assert beam_rows(core, tmp_path).schedules[-1, 5] == M.MAV_RESULT_DENIED


def test_a_schedule_without_a_table_is_denied():
    out = Bench(in_process()).run(1.0, ScheduleOp(PAYLOAD, PLAN_ID, 101.0, 0.5, N, timeouts=FAST))
    assert out.result is Result.DENIED and out.detail == "schedule denied: no beam table"


def test_without_the_reason_a_denial_is_confirmed_once_before_the_op_gives_up():
    core = with_table(in_process())
    bench = Bench(core, drop=lambda link, m: m.get_type() == "STATUSTEXT")
    op = ScheduleOp(PAYLOAD, PLAN_ID, 101.0, 0.25, N, timeouts=FAST)
    out = bench.run(1.0, op)
    assert out.result is Result.DENIED and "slot length or the slot count" in out.detail
    assert core.stats["schedules"] == 2  # asked once more
    other = ScheduleOp(PAYLOAD, 0x77, 101.0, 0.5, N, timeouts=FAST)
    out = bench.run(2.0, other)
    assert out.result is Result.DENIED and out.detail == "the payload holds plan 1a2b3c4d, not plan 00000077"


def test_an_older_denial_in_a_periodic_status_does_not_fail_a_good_schedule():
    core = with_table(in_process())
    bench = Bench(core)
    assert bench.run(0.5, ScheduleOp(PAYLOAD, PLAN_ID, 101.0, 0.25, N, timeouts=FAST)).result is Result.DENIED
    op = ScheduleOp(PAYLOAD, PLAN_ID, 101.0, 0.5, N, timeouts=FAST)
    bench._post("gcs", "payload", op.start(bench.t).send)
    stale = M.MAVLink_a2g_beam_status_message(PLAN_ID, 0, 0, -1, M.MAV_RESULT_DENIED, 0, 3)
    (wire,) = dialect.parse(bench.rx, dialect.pack(bench.codecs["payload"], stale))
    resent = op.receive(wire, bench.t).send  # a periodic STATUS sent before our request arrived
    assert [m.get_type() for m in resent] == ["A2G_BEAM_SCHEDULE"] and not op.done
    bench._post("gcs", "payload", resent)
    assert bench.run(1.0, op).ok


def test_without_clock_sync_a_schedule_is_temporarily_rejected_then_busy():
    core = with_table(PayloadCore(SYS))  # TIMESYNC to an autopilot that never answers
    bench = Bench(core, autopilot=None)
    op = ScheduleOp(PAYLOAD, PLAN_ID, 101.0, 0.5, N, timeouts=FAST)
    out = bench.run(5.0, op)
    assert core.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert out.result is Result.BUSY and out.detail.startswith("schedule rejected: no clock sync with autopilot")
    assert PayloadError("Alice", out).result is PayloadResult.NO_CLOCK_SYNC
    assert not op.status.clock_synced and op.status.flags == FLAG_TABLE_PRESENT


def test_a_schedule_rejected_for_the_clock_succeeds_once_the_clock_is_synced():
    core = with_table(PayloadCore(SYS))
    ap = FakeAutopilot()
    bench = Bench(core, ap, latency={"ap>payload": 0.001}, drop=lambda link, m: link == "ap>payload" and bench.t < 0.3)
    op = ScheduleOp(PAYLOAD, PLAN_ID, ap.clock_s(2.0), 0.5, N, timeouts=Timeouts(0.2, 0.05, 5))
    assert bench.run(3.0, op).ok
    assert core.stats["schedules"] >= 2 and op.status.clock_synced


@pytest.mark.parametrize("args, field", [((PLAN_ID, -1.0, 0.5, N), "t0_s"), ((PLAN_ID, 1.0, 0.0, N), "slot_s"),
                                         ((PLAN_ID, 1.0, 0.5, 0), "n_slots"), ((2 ** 32, 1.0, 0.5, N), "plan_id"),
                                         ((PLAN_ID, math.nan, 0.5, N), "t0_s")])
def test_invalid_schedule_arguments_end_the_op_before_anything_is_sent(args, field):
    op = ScheduleOp(PAYLOAD, *args)
    out = op.start(0.0)
    assert out.send == () and op.outcome.result is Result.INVALID_INPUT and op.outcome.detail.startswith(field)


# --- clock ---------------------------------------------------------------------------------------
def test_the_payload_takes_the_autopilots_clock_from_timesync_to_within_half_the_asymmetry(tmp_path):
    core = with_table(PayloadCore(SYS))
    ap = FakeAutopilot(offset_s=1234.567891)
    jitter = itertools.cycle([0.004, 0.0015, 0.003, 0.001, 0.006])  # TIMESYNC replies: the 1.0 ms one is the best
    bench = Bench(core, ap, latency={"payload>ap": 0.001},
                  delay=lambda link, m: next(jitter) if link == "ap>payload" and m.get_type() == "TIMESYNC" else None)
    bench.run(3.0)
    assert core.synced and core.clock_rtt_us == 2000  # 1 ms up + the best 1 ms down
    assert core.autopilot_us(bench.t) == pytest.approx(ap.clock_s(bench.t) * 1e6, abs=1)  # symmetric best sample
    log = beam_rows(core, tmp_path)
    assert len(log.clock) == core.tracker.stats["replies"] >= 10
    assert log.clock[-1, 1] == pytest.approx(1234.567891e6, abs=1) and log.clock[-1, 2] == 2000
    assert any(text.startswith("clock synced") for _, text in log.messages)


def test_an_asymmetric_link_biases_the_clock_by_half_the_asymmetry_at_most():
    core = PayloadCore(SYS)
    ap = FakeAutopilot()
    bench = Bench(core, ap, latency={"payload>ap": 0.004, "ap>payload": 0.001})
    bench.run(2.0)
    err_us = core.autopilot_us(bench.t) - ap.clock_s(bench.t) * 1e6
    assert err_us == pytest.approx(1500, abs=1)  # (4 - 1) / 2 ms ahead
    assert abs(err_us) <= core.clock_rtt_us / 2


def test_the_tracker_starts_again_when_the_autopilot_reboots():
    tr = ClockTracker((SYS, 1), window=4)
    codec, rx = dialect.codec(SYS, 1), dialect.codec(0, 0)

    def reply(req, t, clock_s):
        msg = M.MAVLink_timesync_message(int(round(clock_s * 1e9)), req.ts1)
        (wire,) = dialect.parse(rx, dialect.pack(codec, msg))
        return tr.receive(wire, t)

    for k in range(6):
        t = tr.next_request_s if k else 0.0
        assert reply(tr.request(t), t + 0.002, 500.0 + t + 0.001) is not None
    assert tr.clock.offset_s == pytest.approx(500.0, abs=1e-9) and tr.stats["resets"] == 0
    t = tr.next_request_s
    reply(tr.request(t), t + 0.002, 3.0 + t + 0.001)  # booted again: its clock restarted
    assert tr.clock.offset_s == pytest.approx(3.0, abs=1e-9) and tr.stats["resets"] == 1 and len(tr.samples) == 1


def test_a_peer_that_falls_behind_is_re_anchored_not_reset():
    """A SITL starved of CPU loses a second but keeps counting: the window starts again from the new offset (a
    stall), and only a clock that went back (a reboot) counts as a reset."""
    tr = ClockTracker((SYS, 1), window=4, rate=4.0, drift=0.04, slack_s=0.5)
    codec, rx = dialect.codec(SYS, 1), dialect.codec(0, 0)

    def reply(t, clock_s):
        msg = M.MAVLink_timesync_message(int(round(clock_s * 1e9)), tr.request(t).ts1)
        (wire,) = dialect.parse(rx, dialect.pack(codec, msg))
        return tr.receive(wire, t + 0.002)

    for k in range(6):
        t = tr.next_request_s if k else 0.0
        reply(t, 500.0 + 4.0 * (t + 0.001))
    t = tr.next_request_s
    reply(t, 499.0 + 4.0 * (t + 0.001))  # one second of its clock lost, still ahead of its last reply
    assert tr.stats["stalls"] == 1 and tr.stats["resets"] == 0 and len(tr.samples) == 1
    assert tr.clock.offset_s == pytest.approx(499.0, abs=1e-6)
    t = tr.next_request_s
    reply(t, 3.0)  # booted again
    assert tr.stats["resets"] == 1 and tr.stats["stalls"] == 1


def test_requests_go_fast_until_the_window_is_full_then_every_second():
    tr = ClockTracker((SYS, 1), window=3)
    times = []
    t = 0.0
    for _ in range(6):
        assert tr.request(t) is not None
        assert tr.request(t) is None
        times.append(t)
        t = tr.next_request_s
    assert np.diff(times).round(6).tolist() == [0.1, 0.1, 1.0, 1.0, 1.0]


def test_the_autopilots_own_timesync_requests_are_answered_with_the_payload_clock():
    core = PayloadCore(SYS)
    ap_codec, rx = dialect.codec(SYS, 1), dialect.codec(0, 0)
    (req,) = dialect.parse(rx, dialect.pack(ap_codec, M.MAVLink_timesync_message(0, 777)))
    out = core.receive(req, 12.5, "autopilot")
    (ans,) = out.to_autopilot
    assert (ans.tc1, ans.ts1) == (12_500_000_000, 777) and out.send == ()


def test_a_gcs_timesync_request_is_answered_with_the_autopilot_clock():
    core = in_process(offset_s=100.0)
    gcs, rx = dialect.codec(255, 190), dialect.codec(0, 0)
    (req,) = dialect.parse(rx, dialect.pack(gcs, M.MAVLink_timesync_message(0, 42)))
    (ans,) = core.receive(req, 2.0, "gcs").send
    assert (ans.tc1, ans.ts1) == (102_000_000_000, 42)
    assert PayloadCore(SYS).receive(req, 2.0, "gcs").send == ()  # no clock yet: no answer


def test_messages_from_other_components_on_the_autopilot_link_are_ignored():
    core = PayloadCore(SYS)
    gcs, rx = dialect.codec(255, 190), dialect.codec(0, 0)
    (reply,) = dialect.parse(rx, dialect.pack(gcs, M.MAVLink_timesync_message(5, 1)))  # a GCS routed by the autopilot
    assert core.receive(reply, 1.0, "autopilot") == PayloadOutput()
    with pytest.raises(ValueError, match="side"):
        core.receive(reply, 1.0, "router")


# --- the autopilot side --------------------------------------------------------------------------
def test_the_autopilot_gets_only_common_dialect_messages_and_streams_are_asked_for_until_heard():
    core = with_table(PayloadCore(SYS))
    ap = FakeAutopilot()
    bench = Bench(core, ap)
    assert bench.run(2.0, ScheduleOp(PAYLOAD, PLAN_ID, ap.clock_s(1.0), 0.5, N, timeouts=FAST)).ok
    bench.run(8.0)
    assert bench.to_ap and not [m for m in bench.to_ap if m.get_msgId() in A2G_MSG_IDS]
    assert {m.get_type() for m in bench.to_ap} == {"HEARTBEAT", "TIMESYNC", "COMMAND_LONG"}
    asks = [m for m in bench.to_ap if m.get_type() == "COMMAND_LONG"]
    assert sorted((int(m.param1), int(m.param2)) for m in asks) == [(2, 1_000_000), (33, 100_000)]  # once each
    assert core.position is not None and core.position.lat_deg == pytest.approx(-35.363261)
    with pytest.raises(ValueError, match="common-dialect"):
        PayloadOutput(to_autopilot=(core.status_message(0.0),))


def test_a_silent_stream_is_asked_for_again_every_three_seconds():
    core = PayloadCore(SYS)
    bench = Bench(core, None)
    bench.run(7.0)
    asks = [m for m in bench.to_ap if m.get_type() == "COMMAND_LONG" and int(m.param1) == 33]
    assert len(asks) == 3  # at 0, 3 and 6 s


def test_positions_are_kept_and_logged_on_the_autopilots_clock(tmp_path):
    core = PayloadCore(SYS)
    ap = FakeAutopilot(offset_s=50.0)
    Bench(core, ap).run(1.0)
    log = beam_rows(core, tmp_path)
    assert len(log.position) >= 8
    assert log.position[0, 0] == pytest.approx(50.0e6 + 2e3, abs=1e3)  # time_boot_ms of the first, in us
    assert log.position[:, 1] == pytest.approx(-35.363261) and log.position[:, 2] == pytest.approx(149.16523)


# --- table and log through the existing protocols ---------------------------------------------------
def test_the_table_round_trip_keeps_its_plan_id_and_mission_checksum():
    core = PayloadCore(SYS, autopilot_clock=lambda now: now, timeouts=FAST)
    bench = Bench(core)
    table = make_table()
    assert bench.run(5.0, upload_op(table, PAYLOAD, timeouts=FAST)).ok
    assert core.table == table and core.plan_id == PLAN_ID  # current at once: the payload holds no mission
    down = bench.run(10.0, download_op(PAYLOAD, timeouts=FAST))
    assert down.ok and down.items == table.entries
    assert (down.meta["plan_id"], down.meta["mission_crc32"], down.meta["n_slots"], down.meta["slot_us"]) == (
        PLAN_ID, MISSION_CRC, N, DT_US)


def test_a_table_that_no_longer_fits_the_schedule_cancels_it(tmp_path):
    core = PayloadCore(SYS, autopilot_clock=lambda now: 100.0 + now, timeouts=FAST)
    bench = Bench(core)
    assert bench.run(2.0, upload_op(make_table(), PAYLOAD, timeouts=FAST)).ok
    assert bench.run(2.0, ScheduleOp(PAYLOAD, PLAN_ID, 102.5, 0.5, N, timeouts=FAST)).ok
    assert bench.run(4.0, upload_op(make_table(plan_id=0x4242), PAYLOAD, timeouts=FAST)).ok
    assert core.schedule is None and core.plan_id == 0x4242
    log = beam_rows(core, tmp_path)
    assert log.beam[-1, 1] == -1 and log.beam[-1, 3] == 0
    assert any("table was replaced" in text for _, text in log.messages)


def test_the_log_downloads_over_log_protocol_and_dfreader_reads_the_switches(tmp_path):
    core = with_table(PayloadCore(SYS, timeouts=FAST))
    ap = FakeAutopilot(offset_s=7.25)
    bench = Bench(core, ap)
    t0_s = ap.clock_s(1.0)
    assert bench.run(1.0, ScheduleOp(PAYLOAD, PLAN_ID, t0_s, 0.5, N, timeouts=FAST)).ok
    bench.run(4.0)
    out = bench.run(30.0, LogFetchOp(PAYLOAD, timeouts=FAST))
    assert out.ok and core.log_bytes().startswith(out.data)  # the snapshot taken at LOG_REQUEST_LIST; the log grows on
    path = tmp_path / "download.BIN"
    path.write_bytes(out.data)
    log = read_payload_log(path)
    sw = log.switches(PLAN_ID, int(round(t0_s * 1e6)))
    assert sw[:, 1].tolist() == [-1, 1, 2, 3, 4, -1]
    bounds = round(t0_s * 1e6) + np.arange(N + 1) * DT_US
    assert np.abs(sw[1:, 0] - (bounds + 1)).max() <= 1  # logged: the payload's estimate of the autopilot clock ...
    assert core.autopilot_us(bench.t) - ap.clock_s(bench.t) * 1e6 == pytest.approx(500, abs=1)  # ... 2 ms up, 1 down
    assert len(log.position) > 20 and len(log.clock) > 5


def test_request_message_asks_for_a_status_and_other_commands_are_unsupported():
    core = with_table(in_process())
    bench = Bench(core)
    watch = StatusWatchOp(PAYLOAD, lambda s: s.table_present, timeout_s=1.0)
    assert bench.run(1.0, watch).ok and watch.status.plan_id == PLAN_ID
    gcs, rx = dialect.codec(255, 190), dialect.codec(0, 0)
    (cmd,) = dialect.parse(rx, dialect.pack(gcs, M.MAVLink_command_long_message(SYS, 191, 400, 0, 1, 0, 0, 0, 0, 0, 0)))
    (ack,) = core.receive(cmd, 2.0, "gcs").send
    assert (ack.command, ack.result) == (400, M.MAV_RESULT_UNSUPPORTED)


def test_a_status_watch_times_out_with_the_last_status():
    core = in_process()
    watch = StatusWatchOp(PAYLOAD, lambda s: s.table_present, timeout_s=1.0, request_s=0.25)
    out = Bench(core).run(5.0, watch)
    assert out.result is Result.TIMEOUT and "last status: plan 00000000" in out.detail and watch.retries == 3


def test_an_old_best_sample_gives_way_to_a_fresher_one_once_its_drift_bound_is_wider():
    def feed(tr):
        codec, rx = dialect.codec(SYS, 1), dialect.codec(0, 0)
        for t, rtt in ((0.0, 0.001), (1.0, 0.0015)):
            tr.next_request_s = t
            req = tr.request(t)
            (wire,) = dialect.parse(rx, dialect.pack(codec, M.MAVLink_timesync_message(
                int(round((10.0 + t + rtt / 2) * 1e9)), req.ts1)))
            tr.receive(wire, t + rtt)
        return tr.best.rtt_s

    assert feed(ClockTracker((SYS, 1), drift=1e-4)) == pytest.approx(0.001)  # 0.5 + 0.1 ms < 0.75 ms
    assert feed(ClockTracker((SYS, 1), drift=1e-3)) == pytest.approx(0.0015)  # 0.5 + 1.0 ms > 0.75 ms


def test_a_reboot_of_the_autopilot_cancels_the_schedule(tmp_path):
    core = with_table(PayloadCore(SYS))
    ap = FakeAutopilot(offset_s=500.0)
    bench = Bench(core, ap)
    assert bench.run(1.0, ScheduleOp(PAYLOAD, PLAN_ID, ap.clock_s(3.0), 0.5, N, timeouts=FAST)).ok
    bench.run(3.6)
    assert core.slot == 2
    ap.offset_s = 2.0 - bench.t  # booted again just now: its clock reads 2 s
    bench.run(6.0)
    assert core.schedule is None and core.slot == -1 and core.tracker.stats["resets"] == 1
    log = beam_rows(core, tmp_path)
    assert log.beam[-1, 1] == -1 and any("clock jumped" in text for _, text in log.messages)
    assert core.autopilot_us(bench.t) == pytest.approx(ap.clock_s(bench.t) * 1e6, abs=1000)


def test_a_cancel_succeeds_even_after_an_older_denial():
    core = with_table(in_process())
    bench = Bench(core)
    assert bench.run(0.5, ScheduleOp(PAYLOAD, 0x99, 101.0, 0.5, N, timeouts=FAST)).result is Result.DENIED
    op = ScheduleOp(PAYLOAD, 0, timeouts=FAST)
    bench._post("gcs", "payload", op.start(bench.t).send)
    stale = M.MAVLink_a2g_beam_status_message(PLAN_ID, 0, 0, -1, M.MAV_RESULT_DENIED, 0, 3)
    (wire,) = dialect.parse(bench.rx, dialect.pack(bench.codecs["payload"], stale))
    assert op.receive(wire, bench.t).done is not None and op.outcome.ok  # no schedule: what a cancel wants


def test_a_clock_update_that_moves_the_estimate_back_never_reapplies_an_earlier_slot(tmp_path):
    offset = [100.0]
    core = with_table(PayloadCore(SYS, autopilot_clock=lambda now: offset[0] + now))
    bench = Bench(core)
    assert bench.run(0.5, ScheduleOp(PAYLOAD, PLAN_ID, 101.0, 0.5, N, timeouts=FAST)).ok
    bench.run(1.6)
    assert core.slot == 2
    offset[0] -= 0.2  # the estimate now reads 101.4 s: inside slot 1
    bench.run(1.7)
    assert core.slot == 2
    bench.run(2.3)  # 102.1 s
    assert core.slot == 3
    assert beam_rows(core, tmp_path).beam[:, 1].tolist() == [-1, 1, 2, 3]
