"""sim.vehicle in lockstep: the autopilot behaviour a ground station sees, over an in-memory wire.

Every message goes through real MAVLink 2 frames (the bridge's codec) in both directions,
so source/target ids and packing are as on UDP; the clock is made up.
"""

import math

import numpy as np
import pytest

from mavlink_bridge import dialect
from mavlink_bridge.mission_encoding import encode_mission
from mavlink_bridge.mission_protocol import TransferClient, MISSION
from mavlink_bridge.beam_table import table_from_plan, upload_op as table_upload_op, download_op as table_download_op
from sim.vehicle import Vehicle, VehicleConfig

m = dialect.load()


class Wire:
    """A GCS (255/190) and a vehicle connected by packed frames; time advances only in step()."""

    def __init__(self, vehicle):
        self.v = vehicle
        self.gcs = dialect.codec(255, 190)
        self.veh = dialect.codec(vehicle.cfg.sysid, 1)
        self.t = 0.0
        self.inbox = []

    def _deliver(self, msgs):
        for msg in msgs:
            for got in dialect.parse(self.gcs, dialect.pack(self.veh, msg)):
                self.inbox.append(got)

    def send(self, msg):
        frames = dialect.parse(self.veh, dialect.pack(self.gcs, msg))
        for got in frames:
            self._deliver(self.v.receive(got, self.t, self.t))

    def step(self, dt=0.01, n=1):
        for _ in range(n):
            self.t += dt
            self._deliver(self.v.tick(self.t, self.t))

    def take(self, type_, component=None):
        """Messages of ``type_`` from the autopilot (component 1; the vehicle's payload component is 191), or from
        ``component``; A2G_* messages from any component."""
        comp = component if component is not None else (None if type_.startswith("A2G_") else 1)

        def match(x):
            return x.get_type() == type_ and (comp is None or x.get_srcComponent() == comp)
        out = [x for x in self.inbox if match(x)]
        self.inbox = [x for x in self.inbox if not match(x)]
        return out

    def command(self, cmd, *params):
        p = list(params) + [0.0] * (7 - len(params))
        self.send(m.MAVLink_command_long_message(self.v.cfg.sysid, 1, cmd, 0, *p))
        acks = self.take("COMMAND_ACK")
        assert len(acks) == 1 and acks[0].command == cmd
        assert (acks[0].target_system, acks[0].target_component) == (255, 190)  # addressed to the requester
        return acks[0].result

    def run_op(self, op, limit_s=10.0):
        """Drive a bridge GCS operation against the vehicle until it is done."""
        out = op.start(self.t)
        end = self.t + limit_s
        while True:
            for s in out.send:
                self.send(s)
            if out.done is not None:
                return out.done
            replies, self.inbox = self.inbox, []
            out = op.tick(self.t)
            for r in replies:
                out = out + op.receive(r, self.t)
            if out.done is None and not out.send:
                self.step(0.01)
            assert self.t < end, "operation did not finish"


@pytest.fixture(scope="module")
def fhf_plan(case1):
    from planner.schemes import get_scheme

    return get_scheme("fhf").plan(case1)


@pytest.fixture
def wire():
    return Wire(Vehicle(VehicleConfig(sysid=1, start_enu_m=(0.0, 0.0, 50.0)), m))


def test_heartbeat_claims_a_generic_quadrotor_with_px4_mode_encoding_and_the_armed_flag(wire):
    wire.step(0.01)
    hb = wire.take("HEARTBEAT")[-1]
    assert hb.type == m.MAV_TYPE_QUADROTOR and hb.autopilot == m.MAV_AUTOPILOT_GENERIC
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.custom_mode == (4 << 16) | (3 << 24)  # AUTO.LOITER
    assert not hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED
    assert wire.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    wire.step(1.0)
    assert wire.take("HEARTBEAT")[-1].base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED
    assert wire.take("SYS_STATUS") and wire.take("HOME_POSITION")


def test_heartbeat_is_sent_once_per_wall_second(wire):
    wire.step(0.01, 300)  # 3 s
    assert 3 <= len(wire.take("HEARTBEAT")) <= 4


def test_ardupilot_convention_uses_copter_mode_numbers():
    w = Wire(Vehicle(VehicleConfig(sysid=3, autopilot="ardupilot"), m))
    w.step()
    hb = w.take("HEARTBEAT")[-1]
    assert hb.autopilot == m.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == 5  # LOITER
    assert w.command(m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3) == m.MAV_RESULT_ACCEPTED
    assert w.take("HEARTBEAT")[-1].custom_mode == 3  # AUTO


def test_unknown_commands_are_answered_unsupported_never_ignored(wire):
    assert wire.command(31010) == m.MAV_RESULT_UNSUPPORTED  # MAV_CMD_USER_1
    assert wire.command(m.MAV_CMD_NAV_TAKEOFF) == m.MAV_RESULT_UNSUPPORTED


def test_mission_start_needs_a_mission_and_arming(wire):
    assert wire.command(m.MAV_CMD_MISSION_START) == m.MAV_RESULT_DENIED


def test_request_message_get_home_and_message_interval(wire):
    assert wire.command(m.MAV_CMD_REQUEST_MESSAGE, 148) == m.MAV_RESULT_ACCEPTED
    assert wire.take("AUTOPILOT_VERSION")[0].capabilities & m.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert wire.command(m.MAV_CMD_REQUEST_MESSAGE, 99999) == m.MAV_RESULT_UNSUPPORTED
    assert wire.command(m.MAV_CMD_GET_HOME_POSITION) == m.MAV_RESULT_ACCEPTED
    home = wire.take("HOME_POSITION")[0]
    assert home.latitude == round(-35.363261e7) and home.altitude == 584000
    wire.take("GLOBAL_POSITION_INT")
    assert wire.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 50_000) == m.MAV_RESULT_ACCEPTED  # 20 Hz
    wire.step(0.01, 100)
    assert 19 <= len(wire.take("GLOBAL_POSITION_INT")) <= 21
    assert wire.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, 33, -1) == m.MAV_RESULT_ACCEPTED
    wire.step(0.01, 50)
    assert wire.take("GLOBAL_POSITION_INT") == []


def test_parameter_list_read_and_set(wire):
    wire.send(m.MAVLink_param_request_list_message(1, 1))
    vals = wire.take("PARAM_VALUE")
    names = [v.param_id for v in vals]
    assert "MPC_XY_VEL_MAX" in names and "NAV_ACC_RAD" in names
    assert {v.param_count for v in vals} == {len(vals)} and sorted(v.param_index for v in vals) == list(range(len(vals)))
    wire.send(m.MAVLink_param_set_message(1, 1, b"MPC_XY_VEL_MAX", 12.5, m.MAV_PARAM_TYPE_REAL32))
    assert wire.take("PARAM_VALUE")[0].param_value == 12.5
    assert wire.v.limits.speed_max_mps == 12.5
    wire.send(m.MAVLink_param_set_message(1, 1, b"MPC_XY_VEL_MAX", -3.0, m.MAV_PARAM_TYPE_REAL32))
    assert wire.take("PARAM_VALUE")[0].param_value == 12.5  # refused: the current value comes back
    wire.send(m.MAVLink_param_request_read_message(1, 1, b"NAV_ACC_RAD", -1))
    assert wire.take("PARAM_VALUE")[0].param_value == 2.0
    wire.send(m.MAVLink_param_request_read_message(1, 1, b"", 0))
    assert wire.take("PARAM_VALUE")[0].param_index == 0


def test_messages_for_another_system_are_ignored(wire):
    wire.send(m.MAVLink_command_long_message(7, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    assert wire.take("COMMAND_ACK") == [] and not wire.v.armed


def test_uploaded_mission_and_table_fly_on_time_with_telemetry_and_item_reached(fhf_plan):
    from sim.lockstep import vehicle_config_for

    plan = fhf_plan
    v = Vehicle(vehicle_config_for(plan, "alice", {"SIM_TLM_HZ": 10.0}), m)
    w = Wire(v)
    items = encode_mission(plan, "alice")
    assert w.run_op(TransferClient.upload(MISSION, items, (1, 1))).ok
    down = w.run_op(TransferClient.download(MISSION, (1, 1)))
    assert down.ok and len(down.items) == len(items)
    table = table_from_plan(plan, "alice")
    assert w.run_op(table_upload_op(table, (1, 191))).ok
    tdown = w.run_op(table_download_op((1, 191)))
    assert tdown.ok and tuple(tdown.items) == table.entries
    assert w.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    w.send(m.MAVLink_param_set_message(1, 1, b"SIM_START_T", 20.0, m.MAV_PARAM_TYPE_REAL32))
    assert w.command(m.MAV_CMD_MISSION_START) == m.MAV_RESULT_ACCEPTED
    w.inbox.clear()
    w.step(0.05, int((20 + plan.scenario.t_s + 1 - w.t) / 0.05) + 1)
    reached = [x.seq for x in w.take("MISSION_ITEM_REACHED")]
    assert reached == [it.seq for it in items if it.command == 16]
    assert w.take("MISSION_CURRENT")[-1].mission_state == m.MISSION_STATE_COMPLETE
    # telemetry at slot times: position of slot n at 20 + n * dt
    pos = {p.time_boot_ms: p for p in w.take("LOCAL_POSITION_NED")}
    sc = plan.scenario
    for n in range(sc.n_slots + 1):
        p = pos[int(round((20 + n * sc.dt_s) * 1000))]
        assert math.hypot(p.y - plan.alice_m[n, 0], p.x - plan.alice_m[n, 1]) < 0.05
        assert p.z == pytest.approx(-sc.h_a_m, abs=0.01)
    assert v.reached[0][1] == pytest.approx(20.0)


def test_garbage_and_unknown_messages_never_raise(wire):
    rng = np.random.default_rng(0)
    for _ in range(300):
        data = bytes(rng.integers(0, 256, rng.integers(1, 300), dtype=np.uint8))
        if rng.random() < 0.5:
            data = b"\xfd" + data
        for got in dialect.parse(wire.veh, data):
            wire.v.receive(got, wire.t, wire.t)
    wire.step()
    assert wire.take("HEARTBEAT")


def test_docs_sim_md_lists_every_parameter():
    from pathlib import Path

    from sim.params import render_markdown

    doc = (Path(__file__).resolve().parents[1] / "docs" / "sim.md").read_text(encoding="utf-8")
    assert render_markdown() in doc, "docs/sim.md's parameter table is stale: paste sim.params.render_markdown()"
