"""The a2g-isac dialect: generation, ids, payload sizes, pack/unpack of every field, signing."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavlink_bridge import dialect
from mavlink_bridge.items import MissionItem
from mavlink_bridge.signing import (VEHICLE_ALLOW_UNSIGNED, Signing, SigningError, key_from_passphrase, load_key,
                                    resolve_key, timestamp_from_unix)

M = dialect.load()
CUSTOM = [M.mavlink_map[i] for i in dialect.MSG_IDS.values()]

_INT_RANGES = {"uint8_t": (0, 255), "uint16_t": (0, 65535), "uint32_t": (0, 2**32 - 1), "int8_t": (-128, 127),
               "int16_t": (-32768, 32767), "int32_t": (-2**31, 2**31 - 1), "uint64_t": (0, 2**64 - 1), "int64_t": (-2**63, 2**63 - 1)}


def _field_strategy(ftype, length):
    if ftype in ("float", "double"):
        s = st.floats(allow_nan=False, allow_infinity=False, width=32 if ftype == "float" else 64)
    else:
        lo, hi = _INT_RANGES[ftype]
        s = st.integers(lo, hi)
    return st.lists(s, min_size=length, max_size=length) if length else s


def _message_strategy(cls):
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    fields = [_field_strategy(t, lengths[n]) for n, t in zip(cls.fieldnames, cls.fieldtypes)]
    return st.tuples(*fields).map(lambda vals: cls(*vals))


def test_module_is_generated_into_the_ignored_cache_and_has_every_message():
    assert M.__name__.startswith("mavlink_bridge.dialect._generated")
    for name, mid in dialect.MSG_IDS.items():
        assert getattr(M, f"MAVLINK_MSG_ID_{name}") == mid
    assert M.MAVLINK_MSG_ID_MISSION_ITEM_INT == 73  # common.xml is included
    assert dialect.load() is M  # cached


def test_custom_ids_are_far_above_every_allocated_range_and_24_bit():
    for mid in dialect.MSG_IDS.values():
        assert 60099 * 100 < mid < 2**24
    assert max(dialect.MSG_IDS.values()) - min(dialect.MSG_IDS.values()) < 10


def test_wire_definitions_are_frozen():
    # CRC_EXTRA changes whenever a base field changes: that breaks every deployed peer
    assert {c.msgname: c.crc_extra for c in CUSTOM} == {
        "A2G_BEAM_TABLE_COUNT": 65, "A2G_BEAM_TABLE_REQUEST_LIST": 78, "A2G_BEAM_TABLE_REQUEST": 162,
        "A2G_BEAM_TABLE_ENTRY": 101, "A2G_BEAM_TABLE_ACK": 168, "A2G_BEAM_TABLE_CLEAR_ALL": 169,
        "A2G_BEAM_SCHEDULE": 110, "A2G_BEAM_STATUS": 3}


@pytest.mark.parametrize("cls", CUSTOM, ids=lambda c: c.msgname)
def test_payload_fits_255_bytes(cls):
    assert cls.unpacker.size <= 255
    assert len(cls.fieldnames) <= 64


@pytest.mark.parametrize("cls", CUSTOM, ids=lambda c: c.msgname)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_every_field_survives_pack_and_unpack(cls, data):
    msg = data.draw(_message_strategy(cls))
    tx, rx = dialect.codec(255, 190), dialect.codec(1, 1)
    frame = dialect.pack(tx, msg)
    assert len(frame) <= 280
    (got,) = dialect.parse(rx, frame)
    assert got.get_type() == cls.msgname
    assert (got.get_srcSystem(), got.get_srcComponent()) == (255, 190)
    for name in cls.fieldnames:
        assert getattr(got, name) == getattr(msg, name), name


@settings(max_examples=80, deadline=None)
@given(seq=st.integers(0, 65535), frame=st.integers(0, 21), command=st.integers(0, 65535), current=st.integers(0, 1),
       auto=st.integers(0, 1), params=st.lists(st.floats(width=32, allow_infinity=False), min_size=5, max_size=5),
       x=st.integers(-2**31, 2**31 - 1), y=st.integers(-2**31, 2**31 - 1), mtype=st.sampled_from([0, 1, 2]))
def test_mission_item_survives_mission_item_int(seq, frame, command, current, auto, params, x, y, mtype):
    item = MissionItem(seq, frame, command, current, auto, *params[:4], x, y, params[4], mtype)
    frame_bytes = dialect.pack(dialect.codec(255, 190), item.to_message(M, 1, 1))
    (msg,) = dialect.parse(dialect.codec(1, 1), frame_bytes)
    back = MissionItem.from_message(msg)
    assert back.same_as(item)
    for name in ("seq", "frame", "command", "current", "autocontinue", "x", "y", "mission_type"):
        assert getattr(back, name) == getattr(item, name)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=600))
def test_parse_never_raises_on_garbage(data):
    msgs = dialect.parse(dialect.codec(1, 1), data)
    assert all(hasattr(m, "get_type") for m in msgs)


def test_a_truncated_datagram_does_not_spoil_the_next_one():
    tx, rx = dialect.codec(255, 190), dialect.codec(1, 1)
    good = dialect.pack(tx, M.MAVLink_mission_request_list_message(1, 1, 0))
    assert dialect.parse(rx, good[:-3]) == []
    (msg,) = dialect.parse(rx, good)
    assert msg.get_type() == "MISSION_REQUEST_LIST"


# --- signing ---------------------------------------------------------------------------------------
KEY = bytes(range(32))


def _one(mav, frame):
    got = dialect.parse(mav, frame)
    assert len(got) == 1
    return got[0]


def test_signed_frames_are_accepted_by_the_same_key_and_rejected_without_it():
    ts = timestamp_from_unix(1.8e9)
    tx = dialect.codec(255, 190, Signing(KEY), signing_timestamp=ts)
    frame = dialect.pack(tx, M.MAVLink_mission_request_list_message(1, 1, 0))
    assert frame[2] & 0x01  # incompat flag "signed"
    good = _one(dialect.codec(1, 1, Signing(KEY), signing_timestamp=ts), frame)
    assert good.get_type() == "MISSION_REQUEST_LIST" and good._signed
    wrong = _one(dialect.codec(1, 1, Signing(bytes(32)), signing_timestamp=ts), frame)
    assert wrong.get_type() == "BAD_DATA" and "signature" in wrong.reason


def test_keyed_receiver_rejects_unsigned_except_its_allow_list():
    rx = dialect.codec(1, 1, Signing(KEY, allow_unsigned=VEHICLE_ALLOW_UNSIGNED))
    tx = dialect.codec(255, 190)
    assert _one(rx, dialect.pack(tx, M.MAVLink_mission_count_message(1, 1, 3, 0))).get_type() == "BAD_DATA"
    hb = M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
    assert _one(rx, dialect.pack(tx, hb)).get_type() == "HEARTBEAT"
    assert rx.signing.reject_count == 1


def test_replayed_signed_frame_is_rejected():
    tx = dialect.codec(255, 190, Signing(KEY), signing_timestamp=1000)
    rx = dialect.codec(1, 1, Signing(KEY), signing_timestamp=1000)
    frame = dialect.pack(tx, M.MAVLink_mission_request_list_message(1, 1, 0))
    assert _one(rx, frame).get_type() == "MISSION_REQUEST_LIST"
    assert _one(rx, frame).get_type() == "BAD_DATA"


def test_keys_from_files_and_passphrases(tmp_path):
    raw = tmp_path / "k.bin"
    raw.write_bytes(KEY)
    hexf = tmp_path / "k.hex"
    hexf.write_text(KEY.hex() + "\n")
    assert load_key(raw) == KEY == load_key(hexf)
    assert key_from_passphrase("secret") == bytes.fromhex(
        "2bb80d537b1da3e38bd30361aa855686bde0eacd7162fef6a25fe97bf527a25b")
    assert resolve_key(None, None) is None
    bad = tmp_path / "short"
    bad.write_bytes(b"x" * 31)
    with pytest.raises(SigningError, match="31 bytes"):
        load_key(bad)
    with pytest.raises(SigningError, match="cannot read"):
        load_key(tmp_path / "missing")
    with pytest.raises(SigningError, match="not both"):
        resolve_key(raw, "pw")
    assert "bytes>" in repr(Signing(KEY)) and KEY.hex() not in repr(Signing(KEY))


def test_signing_timestamp_units():
    assert timestamp_from_unix(1420070400 + 1.0) == 100_000
    assert timestamp_from_unix(0) == 0


def test_register_with_mavutil_selects_our_module():
    from pymavlink import mavutil

    before = mavutil.current_dialect
    try:
        mod = dialect.register_with_mavutil()
        assert mavutil.mavlink is mod and mavutil.current_dialect == "a2g_isac"
    finally:
        mavutil.set_dialect(before)
