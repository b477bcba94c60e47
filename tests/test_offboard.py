"""Offboard streaming and TIMESYNC, GCS side: builders (NED conversion, type_mask), then the sans-IO
streamer and timesync ops against a fake vehicle on a made-up clock, through real codecs."""

import math

import numpy as np
import pytest

from mavlink_bridge import dialect, offboard
from mavlink_bridge.geodesy import Origin
from mavlink_bridge.mission_protocol import Result, Timeouts
from mavlink_bridge.offboard import OffboardStreamer, decode_setpoint, setpoint_global_int, setpoint_local_ned
from mavlink_bridge.timesync import ClockMap, TimesyncOp

M = dialect.load()
CMAC = Origin(-35.363261, 149.165230, 584.0)
V = (1, 1)


# --- builders --------------------------------------------------------------------------------------
def test_local_ned_swaps_east_north_and_flips_up():
    msg = setpoint_local_ned(M, V, 1234, [1.0, 2.0, 30.0], [3.0, 4.0, 0.5], [0.1, -0.2, 0.3])
    assert msg.coordinate_frame == M.MAV_FRAME_LOCAL_NED
    assert (msg.x, msg.y, msg.z) == (2.0, 1.0, -30.0)
    assert (msg.vx, msg.vy, msg.vz) == (4.0, 3.0, -0.5)
    assert msg.afx == pytest.approx(-0.2) and msg.afy == pytest.approx(0.1) and msg.afz == pytest.approx(-0.3)
    assert (msg.target_system, msg.target_component, msg.time_boot_ms) == (1, 1, 1234)


def test_type_mask_selects_position_velocity_acceleration_and_ignores_yaw_unless_given():
    msg = setpoint_local_ned(M, V, 0, [0, 0, 10], [0, 0, 0], [0, 0, 0])
    assert msg.type_mask == offboard.TYPE_MASK_PVA == 3072
    for bits in (offboard.POSITION_IGNORE, offboard.VELOCITY_IGNORE, offboard.ACCELERATION_IGNORE, offboard.FORCE_SET):
        assert msg.type_mask & bits == 0
    assert msg.type_mask & offboard.YAW_IGNORE and msg.type_mask & offboard.YAW_RATE_IGNORE
    with_yaw = setpoint_local_ned(M, V, 0, [0, 0, 10], [0, 0, 0], [0, 0, 0], yaw=0.5)
    assert with_yaw.type_mask == offboard.TYPE_MASK_PVA_YAW and with_yaw.yaw == pytest.approx(0.5)


def test_global_int_round_trips_through_the_wire_within_degE7():
    g = setpoint_global_int(M, V, 7, [120.0, -45.0, 20.0], [1.0, 2.0, 0.0], [0.5, 0.0, 0.0], CMAC)
    assert g.coordinate_frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert (g.vx, g.vy) == (2.0, 1.0)  # NED velocity
    back = dialect.parse(dialect.codec(1, 1), dialect.pack(dialect.codec(255, 190), g))[0]
    sp = decode_setpoint(back, CMAC)
    assert np.allclose(sp.pos, [120.0, -45.0, 20.0], atol=0.02)
    assert np.allclose(sp.vel, [1, 2, 0]) and np.allclose(sp.acc, [0.5, 0, 0])
    assert sp.yaw is None


def test_bad_states_are_rejected_before_anything_is_built():
    with pytest.raises(ValueError, match="pos_enu"):
        setpoint_local_ned(M, V, 0, [0, 0], [0, 0, 0], [0, 0, 0])
    with pytest.raises(ValueError, match="vel_enu"):
        setpoint_local_ned(M, V, 0, [0, 0, 0], [0, math.nan, 0], [0, 0, 0])


def test_mode_numbers_follow_px4_and_arducopter():
    assert offboard.offboard_mode("px4") == ((1.0, 6.0, 0.0), 6 << 16)
    assert offboard.offboard_mode("ardupilot") == ((1.0, 4.0, 0.0), 4)
    assert offboard.hold_mode("generic") == ((1.0, 4.0, 3.0), (4 << 16) | (3 << 24))
    assert offboard.hold_mode("ardupilot")[1] == 4  # GUIDED holds the last setpoint (LOITER follows the sticks)


# --- a fake vehicle on a made-up clock --------------------------------------------------------------
class Ramp:
    """A reference: hover at (0, 0, 30) before t = 0, then 2 m/s east for ``T`` s, hover after."""

    duration_s = 4.0

    def sample(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        x = 2.0 * np.clip(t, 0.0, self.duration_s)
        v = np.where((t >= 0) & (t <= self.duration_s), 2.0, 0.0)
        z = np.zeros_like(t)
        return (np.stack([x, z, z + 30.0], -1), np.stack([v, z, z], -1), np.zeros((len(t), 3)))


class FakeVehicle:
    """PX4's offboard rules in a few lines: the switch needs > 2 Hz of setpoints over the last 1 s;
    heartbeats carry the mode; TIMESYNC answers with the vehicle clock (gcs time x rate + offset)."""

    def __init__(self, clock: ClockMap, deny=False, ack_loss=0):
        self.clock = clock
        self.mode = "hold"
        self.deny = deny
        self.ack_loss = ack_loss  # number of DO_SET_MODE acks to swallow
        self.setpoints = []  # (vehicle time received, Setpoint)
        self.switched_at = None
        self.codec = dialect.codec(1, 1)
        self.next_hb = 0.0

    def handle(self, msg, now):
        tv = self.clock.vehicle_s(now)
        t = msg.get_type()
        if t == "SET_POSITION_TARGET_LOCAL_NED":
            self.setpoints.append((tv, decode_setpoint(msg)))
        elif t == "COMMAND_LONG" and msg.command == M.MAV_CMD_DO_SET_MODE:
            recent = [s for s in self.setpoints if s[0] > tv - 1.0]
            if int(msg.param2) == 6:
                ok = not self.deny and len(recent) > 2
                if ok:
                    self.mode, self.switched_at = "offboard", tv
            else:
                ok = True
                self.mode = "hold"
            if self.ack_loss:
                self.ack_loss -= 1
                return []
            return [M.MAVLink_command_ack_message(msg.command, 0 if ok else 2, 0, 0, 255, 190)]
        elif t == "TIMESYNC" and msg.tc1 == 0:
            return [M.MAVLink_timesync_message(int(round(tv * 1e9)), msg.ts1)]
        return []

    def tick(self, now):
        out = []
        if now >= self.next_hb:
            self.next_hb = now + 1.0
            cm = (6 << 16) if self.mode == "offboard" else ((4 << 16) | (3 << 24))
            out.append(M.MAVLink_heartbeat_message(2, 12, 1, cm, 4, 3))
        return out


def drive(op, vehicle, t_start=100.0, step=0.002, until=60.0, up_loss=None):
    """Run ``op`` against ``vehicle``: GCS time from t_start in steps; messages through real codecs."""
    gcs = dialect.codec(255, 190)
    now = t_start
    inbox = []
    out = op.start(now)
    end = t_start + until
    while op.outcome is None and now < end:
        for msg in out.send:
            got = dialect.parse(vehicle.codec, dialect.pack(gcs, msg))
            for m in got:
                if up_loss is not None and up_loss(m):
                    continue
                inbox += vehicle.handle(m, now)
        inbox += vehicle.tick(now)
        replies = [m for x in inbox for m in dialect.parse(gcs, dialect.pack(vehicle.codec, x))]
        inbox = []
        now += step
        out_sends = []
        for m in replies:
            r = op.receive(m, now)
            out_sends += r.send
            if r.done is not None:
                break
        if op.outcome is not None:
            break
        r = op.tick(now)
        out = type(r)(send=tuple(out_sends) + r.send, done=r.done)
    return now


CLOCK = ClockMap(offset_s=-90.0, rate=1.0)  # vehicle time = GCS time - 90 s


def _streamer(**kw):
    t_start_vehicle = CLOCK.vehicle_s(100.0)
    kw.setdefault("prestream_s", 1.5)
    return OffboardStreamer(Ramp(), V, t0_s=t_start_vehicle + 3.0, clock=CLOCK, **kw)


def test_streamer_prestreams_then_switches_then_streams_the_reference_then_holds():
    veh = FakeVehicle(CLOCK)
    op = _streamer(tail_s=0.5)
    drive(op, veh)
    assert op.outcome.ok, op.outcome.message()
    t0 = op.t0_s
    rep = op.report
    # the switch came after >= 1.5 s of streaming, before t0, and only then the vehicle was in offboard
    first = veh.setpoints[0][0]
    assert veh.switched_at - first >= 1.5 - 1e-6 and veh.switched_at < t0
    assert rep.offboard_acked_s < t0 and rep.hold_acked_s >= t0 + 4.0 + 0.5
    assert veh.mode == "hold" and not rep.failsafe
    # every setpoint is the reference at the vehicle time it was sent (received, here: zero latency)
    for tv, sp in veh.setpoints:
        p, v, a = Ramp().sample(sp.time_boot_ms / 1000.0 - t0 + op.lead_s)
        assert sp.time_boot_ms == pytest.approx(tv * 1000.0, abs=1.0)
        assert np.allclose(sp.pos, p[0], atol=1e-4) and np.allclose(sp.vel, v[0]) and np.allclose(sp.acc, a[0])
    # 20 Hz in vehicle time
    times = np.array([tv for tv, _ in veh.setpoints])
    assert np.median(np.diff(times)) == pytest.approx(0.05, abs=0.003)
    assert rep.max_gap_s <= 0.05 + 0.003 and rep.rate_hz == 20.0
    # sends on the grid t0 + k / 20 Hz of the vehicle clock, aimed half a period ahead
    assert op.lead_s == pytest.approx(0.025)
    k = (times[5:] - t0) / 0.05
    assert np.allclose(k, np.round(k), atol=0.05)


def test_rate_is_in_vehicle_time_and_capped_in_wall_time():
    fast = ClockMap(0.0, rate=50.0)
    op = OffboardStreamer(Ramp(), V, 1e9, fast)
    assert op.wall_hz == 250.0 and op.report.rate_hz == pytest.approx(5.0)
    op = OffboardStreamer(Ramp(), V, 1e9, ClockMap(0.0, rate=5.0))
    assert op.wall_hz == 100.0 and op.report.rate_hz == 20.0


def test_a_late_wakeup_sends_one_current_setpoint_not_a_burst_of_stale_ones():
    veh = FakeVehicle(CLOCK)
    op = _streamer()
    now = 100.0
    op.start(now)
    op.tick(now + 0.05)
    out = op.tick(now + 0.5)  # 450 ms late
    sps = [m for m in out.send if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert len(sps) == 1 and sps[0].time_boot_ms == round(CLOCK.vehicle_s(now + 0.5) * 1000)
    assert op.deadline == pytest.approx(now + 0.55, abs=0.05 + 1e-9) and op.deadline > now + 0.5


def test_denied_switch_ends_the_stream_with_denied():
    op = _streamer()
    drive(op, FakeVehicle(CLOCK, deny=True))
    assert op.outcome.result is Result.DENIED and "OFFBOARD" in op.outcome.step


def test_a_lost_mode_ack_is_repeated():
    op = _streamer(timeouts=Timeouts(0.2, 0.1, 3))
    drive(op, FakeVehicle(CLOCK, ack_loss=1))
    assert op.outcome.ok and op.report.offboard_acked_s < op.t0_s


def test_t0_in_the_past_is_refused_before_sending():
    op = OffboardStreamer(Ramp(), V, t0_s=CLOCK.vehicle_s(100.0) - 1.0, clock=CLOCK)
    out = op.start(100.0)
    assert out.done.result is Result.INVALID_INPUT and not out.send


def test_drop_fraction_drops_that_share_of_setpoints_seeded():
    veh = FakeVehicle(CLOCK)
    op = _streamer(drop_fraction=0.2, seed=7)
    drive(op, veh)
    rep = op.report
    assert op.outcome.ok and rep.sent == len(veh.setpoints)
    assert rep.dropped / (rep.sent + rep.dropped) == pytest.approx(0.2, abs=0.06)
    veh2 = FakeVehicle(CLOCK)
    op2 = _streamer(drop_fraction=0.2, seed=7)
    drive(op2, veh2)
    assert op2.report.dropped == rep.dropped  # same seed, same drops


def test_cut_stops_setpoints_for_the_window_and_a_heartbeat_in_another_mode_is_reported():
    class Failsafe(FakeVehicle):  # PX4: no setpoint for COM_OF_LOSS_T = 0.5 s -> hold
        def tick(self, now):
            tv = self.clock.vehicle_s(now)
            if self.mode == "offboard" and self.setpoints and tv - self.setpoints[-1][0] > 0.5:
                self.mode = "hold"
                self.next_hb = now
            return super().tick(now)

    veh = Failsafe(CLOCK)
    op = _streamer(cut_at_s=1.0, cut_for_s=1.5)
    drive(op, veh)
    t0 = op.t0_s
    rep = op.report
    inside = [tv for tv, _ in veh.setpoints if t0 + 1.0 + 0.01 < tv < t0 + 2.5 - 0.01]
    assert not inside and rep.cut == pytest.approx(30, abs=1)
    assert rep.max_gap_s == pytest.approx(1.5, abs=0.06)
    assert rep.failsafe and t0 + 1.4 <= rep.left_offboard[0][0] <= t0 + 2.6
    assert "LEFT OFFBOARD" in op.outcome.detail


def test_streamer_global_int_frame():
    class GlobalVehicle(FakeVehicle):
        def handle(self, msg, now):
            if msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
                self.setpoints.append((self.clock.vehicle_s(now), decode_setpoint(msg, CMAC)))
                return []
            return super().handle(msg, now)

    veh = GlobalVehicle(CLOCK)
    op = _streamer(frame="global_int", origin=CMAC)
    drive(op, veh)
    assert op.outcome.ok
    tv, sp = veh.setpoints[-1]
    assert np.allclose(sp.pos, [8.0, 0.0, 30.0], atol=0.02)


# --- TIMESYNC --------------------------------------------------------------------------------------
def test_timesync_measures_the_offset_with_the_smallest_round_trip():
    clock = ClockMap(offset_s=-12.345, rate=1.0)
    veh = FakeVehicle(clock)
    op = TimesyncOp(V, samples=8, interval_s=0.01)
    drive(op, veh, step=0.001)
    assert op.outcome.ok
    res = op.result
    assert len(res.samples) == 8
    assert res.offset_s == pytest.approx(-12.345, abs=res.rtt_s / 2 + 1e-9)
    assert res.rtt_s == pytest.approx(0.001, abs=1e-6)
    assert res.clock.vehicle_s(50.0) == pytest.approx(clock.vehicle_s(50.0), abs=1e-3)


def test_timesync_on_a_fast_clock_scales_with_the_rate():
    clock = ClockMap(offset_s=3.0, rate=50.0)
    op = TimesyncOp(V, samples=4, interval_s=0.01, rate=50.0)
    drive(op, FakeVehicle(clock), step=0.0005)
    assert op.outcome.ok and op.result.offset_s == pytest.approx(3.0, abs=op.result.uncertainty_s + 1e-6)


def test_timesync_without_replies_times_out_and_lost_replies_are_tolerated():
    op = TimesyncOp(V, samples=3, interval_s=0.01, reply_timeout_s=0.2)
    drive(op, FakeVehicle(CLOCK), up_loss=lambda m: m.get_type() == "TIMESYNC")
    assert op.outcome.result is Result.TIMEOUT and not op.outcome.heard
    n = {"k": 0}

    def every_other(m):
        n["k"] += 1
        return m.get_type() == "TIMESYNC" and n["k"] % 2 == 0

    op = TimesyncOp(V, samples=6, interval_s=0.01, reply_timeout_s=0.2)
    drive(op, FakeVehicle(CLOCK), up_loss=every_other)
    assert op.outcome.ok and len(op.result.samples) == 3


def test_timesync_answers_the_vehicles_own_request():
    op = TimesyncOp(V)
    op.start(1.0)
    req = dialect.parse(dialect.codec(255, 190), dialect.pack(dialect.codec(1, 1), M.MAVLink_timesync_message(0, 77)))[0]
    out = op.receive(req, 2.5)
    assert out.send[0].tc1 == 2_500_000_000 and out.send[0].ts1 == 77
