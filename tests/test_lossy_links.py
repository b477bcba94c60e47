"""Retransmission timing on measured links: the RTT estimator (hand-checked numbers, bounds,
Karn's rule, backoff), the GCS machines with and without an estimate, the vehicle's answer to a
repeated item, and an upload + verify of both vehicles through a 20 % lossy, duplicating and
reordering UDP relay on 127.0.0.1 (the relay of benchmarks/lossy_links.py)."""

import importlib.util
import time
import types as pytypes
from pathlib import Path

import pytest

from mavlink_bridge import beam_table, dialect
from mavlink_bridge.command import ParamSetOp, arm_op
from mavlink_bridge.link import GroundStation
from mavlink_bridge.mission_protocol import MISSION, MissionServer, Result, RttEstimator, Timeouts, TransferClient
from mavlink_bridge.preflight import HomeRequestOp
from mavlink_bridge.transfer_results import Exchanges
from mavlink_bridge.vehicle_side import VehicleProtocols
from tests.test_bridge_protocol import ITEMS, LossyPair, _table, from_vehicle, types

M = dialect.load()
V = (1, 1)
ROOT = Path(__file__).resolve().parents[1]


def _measured(rtt_s=0.001, **kw):
    est = RttEstimator(**kw)
    est.sample(rtt_s)
    return est


def _request(seq):
    return from_vehicle(M.MAVLink_mission_request_int_message(255, 190, seq))


# --- the estimator ------------------------------------------------------------------------------
def test_estimator_follows_rfc6298_with_hand_checked_numbers():
    est = RttEstimator(min_s=0.01)
    assert est.srtt is None and not est.known and est.base_rto() is None
    est.sample(0.100)  # first: SRTT = R, RTTVAR = R / 2
    assert est.srtt == pytest.approx(0.100) and est.rttvar == pytest.approx(0.050)
    assert est.rto(1.5) == pytest.approx(0.100 + 4 * 0.050)  # 0.300
    est.sample(0.200)  # RTTVAR = 3/4 0.05 + 1/4 |0.1 - 0.2| = 0.0625, then SRTT = 7/8 0.1 + 1/8 0.2 = 0.1125
    assert est.rttvar == pytest.approx(0.0625) and est.srtt == pytest.approx(0.1125)
    assert est.rto(1.5) == pytest.approx(0.3625)
    est.sample(0.050)  # RTTVAR = 3/4 0.0625 + 1/4 0.0625 = 0.0625, SRTT = 7/8 0.1125 + 1/8 0.05 = 0.1046875
    assert est.rttvar == pytest.approx(0.0625) and est.srtt == pytest.approx(0.1046875)
    assert est.rto(1.5) == pytest.approx(0.3546875) and est.samples == 3


def test_rto_is_the_spec_value_before_any_sample_and_bounded_after():
    est = RttEstimator()  # min 50 ms
    assert est.rto(1.5) == 1.5 and est.rto(0.25) == 0.25  # an unknown link: the spec's timers
    est.sample(0.001)  # 1 ms + 4 x 0.5 ms = 3 ms: the floor
    assert est.rto(1.5) == pytest.approx(0.05) and est.rto(0.25) == pytest.approx(0.05)
    assert est.rto(0.02) == pytest.approx(0.02)  # a cap below the floor wins (the user's --item-timeout 0.02)
    assert est.rto(1.5, extra=3) == pytest.approx(0.4)  # retries past the spec's count double the wait
    assert est.rto(0.25, extra=3) == pytest.approx(0.25)  # ... never beyond the spec's value
    slow = _measured(2.0)
    assert slow.rto(1.5) == 1.5 and slow.rto(0.25) == 0.25  # a slow link: never more than the spec
    with pytest.raises(ValueError):
        RttEstimator(min_s=0)


def test_backoff_only_on_a_spurious_repeat_and_until_the_next_sample():
    est = _measured(0.001)
    est.retransmitted()  # a loss: counted, no backoff (random loss is the common case)
    assert est.rto(1.5) == pytest.approx(0.05) and est.retransmissions == 1
    est.spurious()  # both copies were answered: the RTO was too short
    assert est.rto(1.5) == pytest.approx(0.10)
    est.spurious()
    assert est.rto(1.5) == pytest.approx(0.20) and est.spurious_count == 2
    est.sample(0.001)  # a clean sample ends the backoff
    assert est.rto(1.5) == pytest.approx(0.05) and est.backoff_steps == 0


def test_karns_rule_times_only_replies_to_requests_sent_once():
    x = Exchanges()
    x.sent("count", 1.0)
    assert x.answered("count", 1.004) == pytest.approx(0.004)
    assert x.answered("count", 1.005) is None  # a second reply (a copy) is no sample
    x.sent(("item", 0), 2.0)
    x.sent(("item", 0), 2.05)  # repeated: the reply may answer either copy
    assert x.answered(("item", 0), 2.051) is None
    assert x.again(("item", 0)) is True and x.again(("item", 0)) is False  # both copies answered: spurious, once
    assert x.again("count") is False  # sent once: a further reply is a copy the link made
    assert x.answered(("item", 9), 3.0) is None  # never sent


# --- the GCS machines ------------------------------------------------------------------------------
def test_without_an_estimate_an_upload_runs_the_spec_timers_exactly():
    op = TransferClient.upload(MISSION, ITEMS, V, rtt=RttEstimator())  # bound, but the link is not measured yet
    assert types(op.start(0.0).send) == ["MISSION_COUNT"]
    resent, t = [], 0.0
    while not op.done and t < 60.0:
        t += 0.01
        resent += [(round(t, 2), m.get_type()) for m in op.tick(t).send]
    assert [round(x[0], 1) for x in resent] == [1.5, 3.0, 4.5, 6.0, 7.5] and t == pytest.approx(9.0, abs=0.07)
    assert "gave up after 5 retries, 1.5 s each" in op.outcome.message() and op.rtt.retransmissions == 5
    # while items are requested the client only waits, as the spec says
    op = TransferClient.upload(MISSION, ITEMS, V, rtt=RttEstimator())
    op.start(0.0)
    op.receive(_request(0), 0.3)  # later than the vehicle's own item wait: not timed (it may be its repeat)
    assert op.tick(1.0).send == () and op.rtt.samples == 0


def test_measured_upload_times_replies_and_repeats_the_item_last_requested():
    est = _measured(0.001)
    op = TransferClient.upload(MISSION, ITEMS, V, rtt=est)
    op.start(0.0)
    (item0,) = op.receive(_request(0), 0.002).send
    assert item0.seq == 0 and est.samples == 2 and est.srtt < 0.002  # COUNT -> first request, sent once: timed
    assert op.deadline == pytest.approx(0.002 + 0.05)  # the RTO, not the spec's 1.5 s
    assert op.tick(0.04).send == ()
    (nudge,) = op.tick(0.06).send  # no request for item 1 within the RTO: repeat item 0
    assert nudge.get_type() == "MISSION_ITEM_INT" and nudge.seq == 0 and op.retries == 1
    (item1,) = op.receive(_request(1), 0.062).send
    assert item1.seq == 1 and op.retries == 0 and est.samples == 2  # item 0 went out twice: no sample
    op.receive(_request(1), 0.063)  # the vehicle answered both copies: that repeat was spurious
    assert est.spurious_count == 1 and est.rto(1.5) == pytest.approx(0.10)


def test_measured_step_retries_at_the_rto_but_gives_up_only_after_the_spec_budget():
    est = _measured(0.001)
    op = TransferClient.download(MISSION, V, rtt=est)
    op.start(0.0)
    sent, t = [], 0.0
    while not op.done and t < 60.0:
        t += 0.001
        sent += [round(t, 3) for _ in op.tick(t).send]
    # the spec's six waits (five retries) at the RTO, then doubling up to the spec's 1.5 s
    assert sent[:6] == pytest.approx([0.05, 0.10, 0.15, 0.20, 0.25, 0.30], abs=0.003)
    gaps = [b - a for a, b in zip(sent[5:], sent[6:])]
    assert gaps[:6] == pytest.approx([0.1, 0.2, 0.4, 0.8, 1.5, 1.5], abs=0.004)
    assert t == pytest.approx(9.0, abs=0.002)  # never sooner than the spec's budget, (5 + 1) x 1.5 s
    assert op.outcome.result is Result.TIMEOUT and "in 9.0 s" in op.outcome.detail
    assert "waiting for MISSION_COUNT after MISSION_REQUEST_LIST" in op.outcome.message()


def test_measured_download_item_wait_keeps_the_item_budget():
    est = _measured(0.001)
    op = TransferClient.download(MISSION, V, rtt=est)
    op.start(0.0)
    (req0,) = op.receive(from_vehicle(M.MAVLink_mission_count_message(255, 190, 3)), 0.001).send
    assert req0.seq == 0 and op.deadline == pytest.approx(0.051)
    t = 0.001
    while not op.done and t < 10.0:
        t += 0.001
        op.tick(t)
    assert t == pytest.approx(0.001 + 6 * 0.25, abs=0.002) and op.retries >= 5  # (5 + 1) x item_s


def test_request_ops_time_their_reply_unless_the_request_was_repeated():
    est = _measured(0.010)
    op = ParamSetOp("FENCE_ALT_MAX", 150.0, V)
    op.bind_rtt(est)
    op.start(0.0)
    assert op.deadline == pytest.approx(est.rto(1.5))
    value = from_vehicle(M.MAVLink_param_value_message(b"FENCE_ALT_MAX", 150.0, 9, 1, 0))
    assert op.receive(value, 0.004).done.ok and est.samples == 2
    op = ParamSetOp("FENCE_ALT_MAX", 150.0, V)
    op.bind_rtt(est)
    op.start(1.0)
    assert op.tick(1.0 + est.rto(1.5) + 1e-6).send  # repeated
    op.receive(value, 1.2)
    assert op.done and est.samples == 2  # ambiguous: no sample
    home = HomeRequestOp(V)
    home.bind_rtt(RttEstimator())  # unknown link: the pre-flight gate waits the spec's 1.5 s
    home.start(0.0)
    assert home.deadline == 1.5
    arm = arm_op(V)
    arm.bind_rtt(est)  # a COMMAND_ACK comes after the command ran: commands keep the spec's timers
    arm.start(0.0)
    assert arm.rtt is None and arm.deadline == 1.5


def test_the_station_binds_each_links_estimator_to_the_ops_it_runs():
    est = _measured(0.001)
    link = pytypes.SimpleNamespace(rtt=est)
    assert GroundStation._bound(TransferClient.upload(MISSION, ITEMS, V), link).rtt is est
    assert GroundStation._bound(beam_table.download_op(V), link).rtt is est
    assert GroundStation._bound(arm_op(V), link).rtt is None
    assert GroundStation._bound(TransferClient.upload(MISSION, ITEMS, V), pytypes.SimpleNamespace(rtt=None)).rtt is None


def test_vehicle_answers_a_repeated_item_at_once_but_not_a_copy_within_the_guard():
    srv = MissionServer(1, 1)  # the spec's timers: item wait 0.25 s, guard 25 ms
    from tests.test_bridge_protocol import _begin_upload, _item

    _begin_upload(srv)
    (req1,) = srv.receive(_item(0), 0.100).send
    assert req1.seq == 1
    assert srv.receive(_item(0), 0.110).send == ()  # 10 ms later: crossed our request, or a link copy
    (again,) = srv.receive(_item(0), 0.150).send  # 50 ms later: the GCS did not get our request
    assert again.seq == 1 and srv.deadline == pytest.approx(0.150 + 0.25)  # re-armed, the spec's wait
    out = srv.tick(0.39)
    assert out.send == ()  # its own timer still the spec's 0.25 s
    (timer,) = srv.tick(0.41).send
    assert timer.seq == 1


@pytest.mark.parametrize("seed", range(4))
def test_in_memory_pair_at_thirty_percent_loss_recovers_faster_on_a_measured_link(seed):
    def run(rtt):
        veh = VehicleProtocols(1, 1)
        pair = LossyPair(veh, loss=0.3, dup=0.05, reorder=0.05, seed=seed)
        table = _table(12)
        ops = [TransferClient.upload(MISSION, ITEMS, V), beam_table.upload_op(table, V),
               TransferClient.download(MISSION, V), beam_table.download_op(V)]
        for op in ops:
            op.bind_rtt(rtt)
            assert pair.run(op).ok, op.outcome.message()
        assert veh.mission.items() == ITEMS and veh.table.table.entries == table.entries
        assert ops[2].outcome.items == ITEMS and ops[3].outcome.checksum == table.crc32
        return pair.t

    spec = run(None)
    est = RttEstimator()
    measured = run(est)
    assert est.known and measured < spec


# --- loopback UDP ----------------------------------------------------------------------------------
def _benchmark():
    spec = importlib.util.spec_from_file_location("lossy_links_bench", ROOT / "benchmarks" / "lossy_links.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def plan(case1):
    from planner.schemes import get_scheme

    return get_scheme("fhf").plan(case1)


def test_twenty_percent_loss_with_duplication_and_reordering_uploads_and_stores_the_plan(plan):
    """The spec's timers on both vehicles and the spec's timeouts on the GCS, which adapts to the link."""
    bench = _benchmark()
    r = bench.run_trial(plan, loss=0.2, dup=0.05, reorder=0.05, seed=7, deadline_s=120.0)
    assert r["ok"], r["errors"]
    assert r["problems"] == [] and not r["wrong"]  # what the vehicles store is exactly the plan
    assert r["dropped"] > 20 and all(s is not None and s < 50.0 for s in r["srtt_ms"])  # both links measured
    assert r["elapsed_s"] < 60.0  # generous: the median on this machine is about 5 s


def test_relay_loses_duplicates_and_reorders_as_configured():
    bench = _benchmark()
    import socket

    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.settimeout(0.5)
    relay = bench.LossyUdpRelay(sink.getsockname()[1], loss=0.2, dup=0.1, reorder=0.1, seed=3)
    try:
        src = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        port = relay.front.getsockname()[1]
        for i in range(200):  # (fewer than a default socket buffer holds: the sink reads only afterwards)
            src.sendto(i.to_bytes(2, "little"), ("127.0.0.1", port))
            time.sleep(0.0005)
        got = []
        try:
            while True:
                got.append(int.from_bytes(sink.recv(16), "little"))
        except socket.timeout:
            pass
        src.close()
    finally:
        relay.close()
        sink.close()
    st = relay.stats
    assert st["in"] == 200 and 20 < st["dropped"] < 60 and st["duplicated"] > 5 and st["reordered"] > 5
    assert len(got) == 200 - st["dropped"] + st["duplicated"]
    assert any(b < a for a, b in zip(got, got[1:]))  # some overtaken
