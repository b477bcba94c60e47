"""The payload's beam log (DataFlash BEAM/PCLK), hand-built with the writer, read back, and checked by the same
beam-slot check that reads our emulator's flight-log column."""

import numpy as np
import pytest

from mavlink_bridge.dataflash import DataFlashWriter
from mavlink_bridge.log_formats import PAYLOAD_FORMATS
from sim.beamlog import BeamLog, read_beam_log
from sim.flightlog import FlightLogError, FlightLogRecorder
from sim.verify import beam_slot_check

T0, DT, N = 12.0, 0.5, 20


def beam_log(slots=None, delay_s=0.003, plan=77):
    """A payload's log: slot n switched in at t0 + (n - 1) dt + delay, -1 after the last; PCLK once a second."""
    w = DataFlashWriter(PAYLOAD_FORMATS, time_us=1_000_000)
    w.write("MSG", 1_000_000, "a2g-isac payload: sysid 1")
    slots = list(range(1, N + 1)) if slots is None else slots
    times = [T0 + (n - 1) * DT + delay_s for n in range(1, N + 1)] + [T0 + N * DT + delay_s]
    for k, (t, slot) in enumerate(zip(times, slots + [-1])):
        if k % 2 == 0:
            w.write("PCLK", int(t * 1e6) - 1000, -2500 + k, 800 + k)
        w.write("BEAM", int(round(t * 1e6)), slot, plan, int(T0 * 1e6))
    return w.to_bytes()


def test_a_beam_log_reads_back_switch_by_switch():
    log = read_beam_log(beam_log())
    assert isinstance(log, BeamLog) and len(log) == N + 1 and log.label == "a2g-isac payload: sysid 1"
    assert log.switch_s[0] == pytest.approx(T0 + 0.003) and log.slot.tolist() == list(range(1, N + 1)) + [-1]
    assert set(log.plan_id.tolist()) == {77} and np.all(log.t0_s == T0)
    assert len(log.clock_s) == 11 and log.clock_offset_s[0] == pytest.approx(-2.5e-3)
    assert log.clock_rtt_s[0] == pytest.approx(0.8e-3) and log.switch_s.flags.writeable is False
    assert log.slot_at([0.0, T0 + 0.001, T0 + 0.25, T0 + N * DT - 0.1, 1e6]).tolist() == [-1, -1, 1, N, -1]
    assert "21 switches" in repr(log)


def test_the_beam_slot_check_reads_a_beam_log_like_the_flight_log_column():
    assert beam_slot_check(read_beam_log(beam_log()), "alice", T0, DT, N).passed
    bad = beam_slot_check(read_beam_log(beam_log(slots=[1, 2, 4] + list(range(4, N + 1)))), "alice", T0, DT, N)
    assert not bad.passed and bad.value == 1.0 and "first mismatch slot 3: applied 4" in bad.detail
    assert "payload beam log" in bad.detail
    late = beam_slot_check(read_beam_log(beam_log(delay_s=0.3)), "alice", T0, DT, N)  # switched after mid-slot
    assert late.value == N
    # the emulator's flight log: slot n in ((n - 1) dt, n dt] after t0, the same check
    rec = FlightLogRecorder(0.02)
    while rec.next_due_s <= T0 + N * DT + 1.0:
        t = rec.next_due_s
        n = int(np.ceil((t - T0) / DT - 1e-9))
        rec.record(t, (0, 0, 10), (0, 0, 0), 2, 0, n if 1 <= n <= N else -1, True)
    flight = rec.snapshot()
    assert beam_slot_check(flight, "alice", T0, DT, N).passed
    assert "onboard log" in beam_slot_check(flight, "alice", T0, DT, N).detail


def test_a_shifted_beam_log_moves_onto_another_clock():
    log = read_beam_log(beam_log()).shifted(-2.0)
    assert log.switch_s[0] == pytest.approx(T0 - 2.0 + 0.003) and np.all(log.t0_s == T0 - 2.0)
    assert beam_slot_check(log, "jack", T0 - 2.0, DT, N).passed


def test_a_log_that_is_not_a_beam_log_is_refused_by_name():
    rec = FlightLogRecorder(0.02)
    rec.record(0.0, (0, 0, 0), (0, 0, 0), 0, 0, -1, False)
    with pytest.raises(FlightLogError, match="beam log: no BEAM format declared"):
        read_beam_log(rec.to_bytes())
    with pytest.raises(FlightLogError, match="beam log: not a DataFlash log"):
        read_beam_log(b"\x00" * 40)
    empty = DataFlashWriter(PAYLOAD_FORMATS).to_bytes()  # declared, nothing switched yet
    assert len(read_beam_log(empty)) == 0 and read_beam_log(empty).slot_at([1.0]).tolist() == [-1]


def test_verify_flight_checks_the_payload_s_beam_log_where_the_flight_log_carries_one(case1):
    import dataclasses

    from planner.schemes import get_scheme
    from sim.lockstep import fly_lockstep
    from sim.verify import Flight, verify_flight

    plan = get_scheme("fhf").plan(case1)
    f = fly_lockstep(plan, control="offboard")
    flight = Flight("offboard", "ideal", f.t0_s, f.tracks, f.source, f.tables, complete=f.complete, logs=f.logs)
    assert f.source == "onboard log" and verify_flight(plan, flight).check("beam_slot_schedule_alice").passed
    sc = plan.scenario

    def payload(skip=()):  # what a payload that switched when the emulator did would log (slot n at t0 + (n-1) dt)
        w = DataFlashWriter(PAYLOAD_FORMATS)
        for n in range(1, sc.n_slots + 1):
            if n not in skip:
                w.write("BEAM", int(round((f.t0_s + (n - 1) * sc.dt_s + 1e-3) * 1e6)), n, 1, int(f.t0_s * 1e6))
        return read_beam_log(w.to_bytes())

    def with_beams(beams):  # as fly attaches a payload's beam log to the vehicle's flight log
        return dataclasses.replace(flight, logs={**f.logs, "alice": dataclasses.replace(f.logs["alice"], beams=beams)})

    good = with_beams(payload())
    c = verify_flight(plan, good).check("beam_slot_schedule_alice")
    assert c.passed and "payload beam log" in c.detail
    moved = good.logs["alice"].shifted(3.0)  # onto another clock: the beam log moves with the flight log
    assert moved.beams.switch_s[0] == pytest.approx(good.logs["alice"].beams.switch_s[0] + 3.0)
    assert np.allclose(moved.t_s, good.logs["alice"].t_s + 3.0)
    bad = verify_flight(plan, with_beams(payload(skip=(4,))))
    c = bad.check("beam_slot_schedule_alice")
    assert not bad.passed and c.value == 1.0 and "first mismatch slot 4: applied 3" in c.detail
    assert bad.check("beam_slot_schedule_jack").passed  # no beam log for jack: its flight log's column
