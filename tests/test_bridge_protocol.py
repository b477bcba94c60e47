"""The sans-IO mission and beamformer-table machines: each side alone on a fake clock, then
a GCS <-> vehicle pair in memory through real codecs over lossy, duplicating, reordering links."""

import dataclasses
import math
import random

import numpy as np
import pytest

from mavlink_bridge import beam_table, command, dialect, mission
from mavlink_bridge.beam_table import BeamEntry, BeamTable, table_from_plan
from mavlink_bridge.geodesy import Origin
from mavlink_bridge.items import MissionItem
from mavlink_bridge.mission_encoding import encode_track
from mavlink_bridge.mission_protocol import (FENCE, MISSION, MAV_MISSION_RESULT_NAMES, Aborted, Cleared, CurrentSet,
                                             MissionServer, Result, Stored, Timeouts, TransferClient)
from mavlink_bridge.vehicle_side import VehicleProtocols

M = dialect.load()
T = Timeouts()
V = (1, 1)
CMAC = Origin(-35.363261, 149.165230, 584.0)
ITEMS = encode_track(np.array([[0, 0], [10, 0], [18, 5], [18, 5], [28, 5]], dtype=float), 120.0, CMAC, 0.5,
                     v_max_mps=20)


def _table(n_slots=6, m=4):
    rng = np.random.default_rng(3)
    entries = [BeamEntry.from_weights(i, i + 1, 0, 0, 255, rng.normal(size=m) + 1j * rng.normal(size=m))
               for i in range(n_slots)]
    return BeamTable(tuple(entries), n_slots, 0.5)


class Wire:
    """Messages through real codecs (so source ids, signing and the wire format are exercised)."""

    def __init__(self, gcs=(255, 190), vehicle=V):
        self.gcs = dialect.codec(*gcs)
        self.veh = dialect.codec(*vehicle)

    def up(self, msgs):  # GCS -> vehicle
        return [m for x in msgs for m in dialect.parse(self.veh, dialect.pack(self.gcs, x))]

    def down(self, msgs):
        return [m for x in msgs for m in dialect.parse(self.gcs, dialect.pack(self.veh, x))]


W = Wire()


def from_vehicle(msg, sysid=1, compid=1):
    return Wire(vehicle=(sysid, compid)).down([msg])[0]


def from_gcs(msg, sysid=255, compid=190):
    return Wire(gcs=(sysid, compid)).up([msg])[0]


def types(msgs):
    return [m.get_type() for m in msgs]


# --- GCS side alone -------------------------------------------------------------------------------
def test_upload_resends_the_count_and_gives_up_after_five_retries_naming_the_step():
    op = TransferClient.upload(MISSION, ITEMS, V)
    assert types(op.start(0.0).send) == ["MISSION_COUNT"]
    resent = []
    t = 0.0
    while not op.done and t < 60.0:  # bounded: a stuck machine fails the test, not CI
        t += 0.01
        out = op.tick(t)
        resent += out.send
    assert types(resent) == ["MISSION_COUNT"] * 5
    assert t == pytest.approx(6 * 1.5, abs=0.07)  # the spec's budget: (retries + 1) x 1.5 s
    o = op.outcome
    assert o.result is Result.TIMEOUT and not o.heard
    assert "waiting for the first MISSION_REQUEST_INT after MISSION_COUNT" in o.message()
    assert "5 retries" in o.message()


def test_upload_answers_repeated_requests_and_only_waits_while_items_are_requested():
    op = TransferClient.upload(MISSION, ITEMS, V)
    op.start(0.0)
    out = op.receive(from_vehicle(M.MAVLink_mission_request_int_message(255, 190, 0)), 0.1)
    assert types(out.send) == ["MISSION_ITEM_INT"] and out.progress[0].done == 1
    out = op.receive(from_vehicle(M.MAVLink_mission_request_int_message(255, 190, 0)), 0.2)  # our item was lost
    assert types(out.send) == ["MISSION_ITEM_INT"] and out.send[0].seq == 0 and op.retries == 1
    assert op.tick(1.8).send == ()  # no push of unrequested items
    legacy = op.receive(from_vehicle(M.MAVLink_mission_request_message(255, 190, 1)), 1.9)
    assert types(legacy.send) == ["MISSION_ITEM_INT"] and op.retries == 0


def test_upload_fails_when_one_item_is_requested_too_often():
    op = TransferClient.upload(MISSION, ITEMS, V)
    op.start(0.0)
    for k in range(7):
        out = op.receive(from_vehicle(M.MAVLink_mission_request_int_message(255, 190, 0)), 0.1 * k)
    assert out.done.result is Result.TIMEOUT and "requested 6 times" in out.done.detail


def test_upload_rejects_a_request_beyond_the_count_and_an_early_ack():
    op = TransferClient.upload(MISSION, ITEMS, V)
    op.start(0.0)
    out = op.receive(from_vehicle(M.MAVLink_mission_request_int_message(255, 190, len(ITEMS))), 0.1)
    assert out.done.result is Result.PROTOCOL_ERROR and types(out.send) == ["MISSION_ACK"]
    assert out.send[0].type == 15  # cancel
    op = TransferClient.upload(MISSION, ITEMS, V)
    op.start(0.0)
    op.receive(from_vehicle(M.MAVLink_mission_request_int_message(255, 190, 0)), 0.1)
    out = op.receive(from_vehicle(M.MAVLink_mission_ack_message(255, 190, 0)), 0.2)
    assert out.done.result is Result.PROTOCOL_ERROR and "after 1 of" in out.done.detail


@pytest.mark.parametrize("code", range(1, 16))
def test_every_mav_mission_result_maps_to_a_clear_error(code):
    op = TransferClient.upload(MISSION, ITEMS, V)
    op.start(0.0)
    out = op.receive(from_vehicle(M.MAVLink_mission_ack_message(255, 190, code)), 0.1)
    r = out.done.result
    assert r is not Result.SUCCESS and r.name in MAV_MISSION_RESULT_NAMES[code].replace("OPERATION_", "")
    assert MAV_MISSION_RESULT_NAMES[code] in out.done.message()
    assert mission.convert_result(r) is not mission.MissionResult.SUCCESS
    err = mission.MissionError("Alice (sysid 1)", out.done)
    assert str(err).startswith("Alice (sysid 1): mission upload failed at step")


def test_unknown_ack_code_and_total_result_conversions():
    op = TransferClient.upload(MISSION, ITEMS, V)
    op.start(0.0)
    assert op.receive(from_vehicle(M.MAVLink_mission_ack_message(255, 190, 99)), 0.1).done.result is Result.UNKNOWN_ACK
    for r in Result:  # both service maps are explicit and total
        mission.convert_result(r)
        beam_table.convert_result(r)


def test_interim_invalid_sequence_nack_is_tolerated_while_items_are_requested():
    op = TransferClient.upload(MISSION, ITEMS, V)
    op.start(0.0)
    op.receive(from_vehicle(M.MAVLink_mission_request_int_message(255, 190, 0)), 0.1)
    assert op.receive(from_vehicle(M.MAVLink_mission_ack_message(255, 190, 13)), 0.2).done is None
    strict = TransferClient.upload(MISSION, ITEMS, V, tolerate_interim_nack=False)
    strict.start(0.0)
    strict.receive(from_vehicle(M.MAVLink_mission_request_int_message(255, 190, 0)), 0.1)
    assert strict.receive(from_vehicle(M.MAVLink_mission_ack_message(255, 190, 13)), 0.2).done.result \
        is Result.INVALID_SEQUENCE


@pytest.mark.parametrize("items, problem", [
    (ITEMS[1:], "seq 1"),
    (tuple(dataclasses.replace(it, current=1) for it in ITEMS), "marked current"),
    (tuple(dataclasses.replace(it, mission_type=1) for it in ITEMS), "mission_type"),
])
def test_inputs_are_validated_before_anything_is_sent(items, problem):
    op = TransferClient.upload(MISSION, items, V)
    out = op.start(0.0)
    assert out.send == () and out.done.result is Result.INVALID_INPUT and problem in out.done.detail


def test_client_ignores_other_vehicles_other_targets_and_fence_traffic():
    op = TransferClient.upload(MISSION, ITEMS, V)
    op.start(0.0)
    req = M.MAVLink_mission_request_int_message(255, 190, 0)
    assert not op.receive(from_vehicle(req, sysid=2), 0.1).send
    assert not op.receive(from_vehicle(M.MAVLink_mission_request_int_message(254, 190, 0)), 0.1).send
    assert not op.receive(from_vehicle(M.MAVLink_mission_request_int_message(255, 190, 0, 1)), 0.1).send
    assert op.receive(from_vehicle(req), 0.1).send


def test_download_re_requests_a_lost_item_and_gives_up_after_five():
    op = TransferClient.download(MISSION, V)
    assert types(op.start(0.0).send) == ["MISSION_REQUEST_LIST"]
    out = op.receive(from_vehicle(M.MAVLink_mission_count_message(255, 190, 2)), 0.1)
    assert types(out.send) == ["MISSION_REQUEST_INT"]
    sends = []
    t = 0.1
    while not op.done and t < 60.0:  # bounded: a stuck machine fails the test, not CI
        t += 0.01
        sends += op.tick(t).send
    assert [m.seq for m in sends] == [0] * 5
    assert t == pytest.approx(0.1 + 6 * 0.25, abs=0.02)
    assert "requesting item 0/2" in op.outcome.message() and op.outcome.heard


def test_download_of_an_empty_mission_acks_at_once():
    op = TransferClient.download(MISSION, V)
    op.start(0.0)
    out = op.receive(from_vehicle(M.MAVLink_mission_count_message(255, 190, 0)), 0.1)
    assert out.done.ok and out.done.items == () and types(out.send) == ["MISSION_ACK"]


# --- vehicle side alone ----------------------------------------------------------------------------
def _begin_upload(srv, items=ITEMS, now=0.0, gcs=(255, 190)):
    out = srv.receive(from_gcs(M.MAVLink_mission_count_message(1, 1, len(items)), *gcs), now)
    assert types(out.send) == ["MISSION_REQUEST_INT"] and out.send[0].seq == 0
    assert (out.send[0].target_system, out.send[0].target_component) == gcs  # replies go to the requester
    return out


def _item(i, items=ITEMS, gcs=(255, 190)):
    return from_gcs(items[i].to_message(M, 1, 1), *gcs)


def test_server_drops_out_of_order_items_answers_repeats_and_stores_atomically():
    srv = MissionServer(1, 1)
    srv.replace_items(ITEMS[:2])
    _begin_upload(srv)
    out = srv.receive(_item(2), 0.1)  # out of order
    assert out.send[0].seq == 0
    out = srv.receive(_item(0), 0.2)
    assert out.send[0].seq == 1
    # a copy within the repeat guard (25 ms) crossed our request: ignored; a later repeat of the item we have
    # means the GCS did not get our request: asked again at once
    assert srv.receive(_item(0), 0.2 + 0.5 * T.repeat_guard_s).send == ()
    (again,) = srv.receive(_item(0), 0.3).send
    assert again.get_type() == "MISSION_REQUEST_INT" and again.seq == 1
    srv.receive(_item(1), 0.4)
    assert srv.receive(_item(0), 0.6).send == ()  # an older duplicate: ignored
    assert srv.items() == ITEMS[:2]  # old plan until the last item arrives
    for i in range(2, len(ITEMS)):
        out = srv.receive(_item(i), 0.6 + i * 0.01)
    assert types(out.send) == ["MISSION_ACK"] and out.send[0].type == 0
    (ev,) = out.events
    assert isinstance(ev, Stored) and ev.items == ITEMS and ev.partner == (255, 190)
    assert srv.items() == ITEMS and not srv.busy


def test_server_re_requests_then_cancels_and_keeps_the_old_plan():
    srv = MissionServer(1, 1)
    srv.replace_items(ITEMS[:2])
    _begin_upload(srv)
    srv.receive(_item(0), 0.0)
    sent, t = [], 0.0
    while srv.busy and t < 60.0:  # bounded: a stuck machine fails the test, not CI
        t += 0.01
        sent += srv.tick(t).send
    assert [(m.get_type(), getattr(m, "seq", None)) for m in sent] == [("MISSION_REQUEST_INT", 1)] * 5 + \
        [("MISSION_ACK", None)]
    assert sent[-1].type == 15 and t == pytest.approx(6 * 0.25, abs=0.02)
    assert srv.items() == ITEMS[:2]


def test_server_denies_a_second_partner_during_a_transfer():
    srv = MissionServer(1, 1)
    _begin_upload(srv)
    out = srv.receive(from_gcs(M.MAVLink_mission_count_message(1, 1, 3), 254, 190), 0.1)
    assert types(out.send) == ["MISSION_ACK"] and out.send[0].type == 14
    assert out.send[0].target_system == 254 and isinstance(out.events[0], Aborted)
    assert srv.busy


@pytest.mark.parametrize("change, code", [
    (dict(frame=1), 2), (dict(frame=10), 2), (dict(command=999), 3), (dict(x=910_000_000), 10),
    (dict(y=-1_810_000_000), 11), (dict(z=math.inf), 12), (dict(param1=-1.0), 6), (dict(param2=math.nan), 7),
])
def test_server_rejects_bad_items_with_the_matching_code(change, code):
    srv = MissionServer(1, 1)
    bad = (dataclasses.replace(ITEMS[0], **change),) + ITEMS[1:]
    _begin_upload(srv, bad)
    out = srv.receive(_item(0, bad), 0.1)
    assert types(out.send) == ["MISSION_ACK"] and out.send[0].type == code
    assert isinstance(out.events[0], Aborted) and srv.items() == ()


def test_server_checks_speed_changes_and_mission_size():
    srv = MissionServer(1, 1, max_speed_mps=10.0, max_items=3)
    out = srv.receive(from_gcs(M.MAVLink_mission_count_message(1, 1, 4)), 0.0)
    assert out.send[0].type == 4  # NO_SPACE
    speed = MissionItem(0, 2, 178, param1=1, param2=15.0, param3=-1)
    _begin_upload(srv, (speed,))
    assert srv.receive(_item(0, (speed,)), 0.1).send[0].type == 7


def test_lost_final_ack_is_recovered_by_repeating_the_last_item():
    srv = MissionServer(1, 1)
    op = TransferClient.upload(MISSION, ITEMS, V)
    pending = W.up(op.start(0.0).send)
    t = 0.0
    dropped = False
    while not op.done and t < 60.0:  # bounded: a stuck machine fails the test, not CI
        t += 0.01
        replies = []
        for m in pending:
            replies += srv.receive(m, t).send
        if not dropped and any(r.get_type() == "MISSION_ACK" for r in replies):
            dropped = True
            replies = [r for r in replies if r.get_type() != "MISSION_ACK"]
        pending = []
        for m in W.down(replies):
            pending += W.up(op.receive(m, t).send)
        pending += W.up(op.tick(t).send)
    assert dropped and op.outcome.ok and srv.items() == ITEMS


def test_legacy_request_is_answered_in_kind_and_home_is_reported_at_seq0():
    srv = MissionServer(1, 1, home_at_seq0=True)
    srv.set_home(-353632610, 1491652300, 584.0)
    stored = (dataclasses.replace(ITEMS[0], x=0, y=0),) + ITEMS[1:]
    srv.replace_items(stored)
    assert srv.current == 1
    srv.receive(from_gcs(M.MAVLink_mission_request_list_message(1, 1)), 0.0)
    (item0,) = srv.receive(from_gcs(M.MAVLink_mission_request_message(1, 1, 0)), 0.1).send
    assert item0.get_type() == "MISSION_ITEM" and item0.x == pytest.approx(-35.363261) and item0.frame == 0
    (item1,) = srv.receive(from_gcs(M.MAVLink_mission_request_int_message(1, 1, 1)), 0.2).send
    assert item1.get_type() == "MISSION_ITEM_INT" and item1.x == ITEMS[1].x


def test_set_current_by_command_legacy_message_and_client():
    srv = MissionServer(1, 1)
    srv.replace_items(ITEMS)
    out = srv.receive(from_gcs(M.MAVLink_command_long_message(1, 1, 224, 0, 3, 0, 0, 0, 0, 0, 0)), 0.0)
    assert types(out.send) == ["COMMAND_ACK", "MISSION_CURRENT"] and out.send[0].result == 0
    assert out.send[0].target_system == 255 and srv.current == 3 and isinstance(out.events[0], CurrentSet)
    out = srv.receive(from_gcs(M.MAVLink_command_long_message(1, 1, 224, 0, 99, 0, 0, 0, 0, 0, 0)), 0.0)
    assert out.send[0].result == 2 and srv.current == 3  # DENIED
    out = srv.receive(from_gcs(M.MAVLink_mission_set_current_message(1, 1, 2)), 0.0)
    assert types(out.send) == ["MISSION_CURRENT"] and srv.current == 2
    assert types(srv.set_current(50).send) == ["STATUSTEXT"]
    assert not srv.receive(from_gcs(M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)), 0.0).handled
    # client: falls back to the legacy message when the command is unsupported
    op = TransferClient.set_current(4, V)
    assert types(op.start(0.0).send) == ["COMMAND_LONG"]
    out = op.receive(from_vehicle(M.MAVLink_command_ack_message(224, 3, 0, 0, 255, 190)), 0.1)
    assert types(out.send) == ["MISSION_SET_CURRENT"]
    assert op.receive(from_vehicle(M.MAVLink_mission_current_message(4, 5)), 0.2).done.ok


def test_clear_is_acked_and_can_be_refused():
    srv = MissionServer(1, 1, clear_allowed=lambda t: t != 0)
    srv.replace_items(ITEMS)
    out = srv.receive(from_gcs(M.MAVLink_mission_clear_all_message(1, 1, 0)), 0.0)
    assert out.send[0].type == 14 and srv.items() == ITEMS
    srv.clear_allowed = lambda t: True
    out = srv.receive(from_gcs(M.MAVLink_mission_clear_all_message(1, 1, 255)), 0.0)
    assert out.send[0].type == 0 and srv.items() == () and {type(e) for e in out.events} == {Cleared}


def test_fence_rally_and_partial_lists():
    srv = MissionServer(1, 1)
    fence = (MissionItem(0, 3, 5003, param1=50, x=-353632610, y=1491652300, mission_type=1),)
    op = TransferClient.upload(FENCE, fence, V)
    LossyPair(srv).run(op)
    assert op.outcome.ok and srv.items(1) == fence and srv.items(0) == ()
    out = srv.receive(from_gcs(M.MAVLink_mission_write_partial_list_message(1, 1, 0, 1)), 0.0)
    assert out.send[0].type == 3


# --- GCS <-> vehicle in memory ---------------------------------------------------------------------
class LossyPair:
    """Runs one GCS operation against a vehicle through codecs and a seeded lossy link."""

    def __init__(self, vehicle, loss=0.0, dup=0.0, reorder=0.0, seed=0, latency_s=0.002):
        self.vehicle = vehicle
        self.rng = random.Random(seed)
        self.loss, self.dup, self.reorder, self.latency = loss, dup, reorder, latency_s
        self.wire = Wire(vehicle=(vehicle.sysid, vehicle.compid))
        self.t = 0.0
        self.stats = {"sent": 0, "dropped": 0, "duplicated": 0}

    def _queue(self, q, frames):
        for f in frames:
            self.stats["sent"] += 1
            if self.rng.random() < self.loss:
                self.stats["dropped"] += 1
                continue
            delay = self.latency * (1 + (5 * self.rng.random() if self.rng.random() < self.reorder else 0))
            q.append((self.t + delay, f))
            if self.rng.random() < self.dup:
                self.stats["duplicated"] += 1
                q.append((self.t + delay * 2, f))

    def run(self, op, limit_s=120.0):
        up, down = [], []
        pack_up = lambda msgs: [dialect.pack(self.wire.gcs, m) for m in msgs]  # noqa: E731
        pack_down = lambda msgs: [dialect.pack(self.wire.veh, m) for m in msgs]  # noqa: E731
        self._queue(up, pack_up(op.start(self.t).send))
        while not op.done and self.t < limit_s:
            self.t += 0.001
            for q, codec, handler, back, pack in ((up, self.wire.veh, self.vehicle.receive, down, pack_down),
                                                  (down, self.wire.gcs, op.receive, up, pack_up)):
                due = sorted((x for x in q if x[0] <= self.t), key=lambda x: x[0])
                for x in due:
                    q.remove(x)
                    for m in dialect.parse(codec, x[1]):
                        self._queue(back, pack(handler(m, self.t).send))
            self._queue(down, pack_down(self.vehicle.tick(self.t).send))
            self._queue(up, pack_up(op.tick(self.t).send))
        return op.outcome


def test_in_memory_pair_uploads_downloads_and_verifies_mission_and_table():
    veh = VehicleProtocols(1, 1)
    pair = LossyPair(veh)
    table = _table()
    assert pair.run(TransferClient.upload(MISSION, ITEMS, V)).ok
    assert pair.run(beam_table.upload_op(table, V)).ok
    down = pair.run(TransferClient.download(MISSION, V))
    tdown = pair.run(beam_table.download_op(V))
    assert down.ok and tdown.ok and down.items == ITEMS
    assert tdown.items == table.entries and tdown.checksum == table.crc32 == veh.table.crc32
    assert veh.table.table.n_slots == 6 and veh.table.table.slot_s == 0.5
    assert pair.run(TransferClient.set_current(2, V)).ok and veh.mission.current == 2
    assert pair.run(beam_table.clear_op(V)).ok and veh.table.table is None
    assert pair.run(TransferClient.clear(MISSION, V)).ok and veh.mission.items() == ()


@pytest.mark.parametrize("seed", range(8))
def test_lossy_duplicating_reordering_link_still_transfers_exactly(seed):
    veh = VehicleProtocols(1, 1)
    pair = LossyPair(veh, loss=0.1, dup=0.1, reorder=0.2, seed=seed)
    table = _table(10)
    for op in (TransferClient.upload(MISSION, ITEMS, V), beam_table.upload_op(table, V)):
        assert pair.run(op).ok, op.outcome.message()
    down, tdown = TransferClient.download(MISSION, V), beam_table.download_op(V)
    assert pair.run(down).ok and pair.run(tdown).ok
    assert down.outcome.items == ITEMS and tdown.outcome.checksum == table.crc32
    assert pair.stats["dropped"] > 0 and pair.stats["duplicated"] > 0


def test_table_crc_is_checked_by_both_sides():
    veh = VehicleProtocols(1, 1)
    table = _table()
    # the vehicle refuses a table whose CRC differs from the one announced in COUNT
    out = veh.receive(from_gcs(M.MAVLink_a2g_beam_table_count_message(1, 1, 1, 12345, 1, 500000)), 0.0)
    assert types(out.send) == ["A2G_BEAM_TABLE_REQUEST"]
    out = veh.receive(from_gcs(table.entries[0].to_message(M, 1, 1)), 0.1)
    assert types(out.send) == ["A2G_BEAM_TABLE_ACK"] and out.send[0].result == 1 and veh.table.table is None
    # the GCS refuses an ACK whose CRC is not the table's
    op = beam_table.upload_op(BeamTable(table.entries[:1], 1, 0.5), V)
    op.start(0.0)
    op.receive(from_vehicle(M.MAVLink_a2g_beam_table_request_message(255, 190, 0)), 0.1)
    out = op.receive(from_vehicle(M.MAVLink_a2g_beam_table_ack_message(255, 190, 0, 1, 999)), 0.2)
    assert out.done.result is Result.CRC_MISMATCH
    err = beam_table.BeamTableError("Jack (sysid 2)", out.done)
    assert err.result is beam_table.BeamTableResult.CRC_MISMATCH and "Jack (sysid 2): beam table upload" in str(err)
    # a download whose entries do not match the announced CRC
    op = beam_table.download_op(V)
    op.start(0.0)
    op.receive(from_vehicle(M.MAVLink_a2g_beam_table_count_message(255, 190, 1, 42, 1, 0)), 0.1)
    out = op.receive(from_vehicle(table.entries[0].to_message(M, 255, 190)), 0.2)
    assert out.done.result is Result.CRC_MISMATCH and types(out.send) == ["A2G_BEAM_TABLE_ACK"]


def test_vehicle_rejects_invalid_entries():
    veh = VehicleProtocols(1, 1)
    bad = dataclasses.replace(_table().entries[0], n_antennas=0)
    veh.receive(from_gcs(M.MAVLink_a2g_beam_table_count_message(1, 1, 1, 0, 1, 0)), 0.0)
    out = veh.receive(from_gcs(bad.to_message(M, 1, 1)), 0.1)
    assert out.send[0].result == 5 and isinstance(out.events[0], Aborted)


def test_plan_tables_survive_the_pair(case1):
    from planner.schemes import get_scheme

    plan = get_scheme("fhf").plan(case1)
    veh = VehicleProtocols(2, 1)
    table = table_from_plan(plan, "jack")
    pair = LossyPair(veh)
    assert pair.run(beam_table.upload_op(table, (2, 1))).ok
    np.testing.assert_allclose(veh.table.table.beams(5, beam_table.ROLE_JAMMING)[0], plan.w_j[4], rtol=1e-6)


# --- commands ---------------------------------------------------------------------------------------
def test_command_client_retries_waits_in_progress_and_maps_results():
    op = command.arm_op(V)
    assert types(op.start(0.0).send) == ["COMMAND_LONG"] and op.start(0.0).send == ()
    (again,) = op.tick(1.6).send
    assert again.confirmation == 1
    assert op.receive(from_vehicle(M.MAVLink_command_ack_message(400, 5, 0, 0, 255, 190)), 1.7).done is None
    assert op.receive(from_vehicle(M.MAVLink_command_ack_message(300, 0, 0, 0, 255, 190)), 1.8).done is None
    out = op.receive(from_vehicle(M.MAVLink_command_ack_message(400, 2, 0, 0, 255, 190)), 1.9)
    assert out.done.result is Result.DENIED and command.convert_result(out.done.result) is command.CommandResult.DENIED
    assert "MAV_RESULT_DENIED" in str(command.CommandError("Alice", out.done))
    quiet = command.mission_start_op(V, timeouts=Timeouts(0.1, 0.05, 2))
    quiet.start(0.0)
    t = 0.0
    while not quiet.done and t < 60.0:  # bounded: a stuck machine fails the test, not CI
        t += 0.01
        quiet.tick(t)
    assert quiet.outcome.result is Result.TIMEOUT and t == pytest.approx(0.3, abs=0.02)
