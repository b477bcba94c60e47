"""Fly a plan on emulated vehicles in-process, in lockstep (no sockets, no wall clock).

The same :class:`sim.vehicle.Vehicle` code as the UDP endpoints, driven by a made-up
clock in fixed steps: deterministic and fast.  Used by tests and by `a2g-isac run` for the
acceleration-limit comparison (a model run of the same vehicles with MPC_ACC_HOR_MAX set).
Missions and tables are stored directly (the transfer protocols are exercised over UDP
elsewhere); commands (arm, MISSION_START) go through the vehicle's command handler.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["LockstepFlight", "fly_lockstep", "aligned_rate_hz", "vehicle_config_for"]

GCS = (255, 190)


def aligned_rate_hz(dt_s: float, hz: float = 10.0) -> float:
    """The telemetry rate nearest ``hz`` whose interval divides the slot length (samples land on slot times)."""
    k = max(1, round(dt_s * hz))
    return k / dt_s


def vehicle_config_for(plan, uav: str, params: dict | None = None, autopilot: str = "generic"):
    """The VehicleConfig of one UAV of a plan: home = scenario origin, airborne at the plan's start point."""
    from .vehicle import VehicleConfig

    sc = plan.scenario
    xy, h, sysid = (plan.alice_m[0], sc.h_a_m, sc.alice_sysid) if uav == "alice" else (plan.jack_m[0], sc.h_j_m, sc.jack_sysid)
    return VehicleConfig(sysid=sysid, autopilot=autopilot, home_lat_deg=sc.origin_lat_deg, home_lon_deg=sc.origin_lon_deg,
                         home_alt_m=sc.origin_alt_m, start_enu_m=(float(xy[0]), float(xy[1]), float(h)),
                         home_at_seq0=sc.home_at_seq0, params=dict(params or {}))


@dataclass(frozen=True)
class LockstepFlight:
    tracks: dict  # uav -> FlownTrack
    t0_s: float
    complete: dict  # uav -> bool
    tables: dict  # uav -> BeamTable as stored


def _with_src(msg, src=GCS):
    from mavlink_bridge import dialect

    m = dialect.load()
    msg._header = m.MAVLink_header(msg.id, srcSystem=src[0], srcComponent=src[1])
    return msg


def fly_lockstep(plan, accel_max_mps2: float = 0.0, telemetry_hz: float = 10.0, step_s: float = 0.01,
                 t0_s: float = 1.0, speed_slack: float = 0.01) -> LockstepFlight:
    from mavlink_bridge import dialect
    from mavlink_bridge.beam_table import table_from_plan
    from mavlink_bridge.geodesy import Origin
    from mavlink_bridge.mission_encoding import encode_mission, uav_names

    from .telemetry import TrackRecorder
    from .vehicle import Vehicle

    m = dialect.load()
    sc = plan.scenario
    hz = aligned_rate_hz(sc.dt_s, telemetry_hz)
    params = {"MPC_XY_VEL_MAX": sc.v_max_mps * (1 + speed_slack), "MPC_ACC_HOR_MAX": accel_max_mps2,
              "SIM_START_T": t0_s, "SIM_TLM_HZ": hz}
    vehicles, recs, tables = {}, {}, {}
    origin = Origin.from_scenario(sc)
    for uav in uav_names(plan):
        v = Vehicle(vehicle_config_for(plan, uav, params), m)
        v.store_mission(encode_mission(plan, uav))
        tables[uav] = table_from_plan(plan, uav)
        v.store_tables(tables[uav].entries)
        vehicles[uav], recs[uav] = v, TrackRecorder(origin, v.cfg.sysid)
    for uav, v in vehicles.items():
        for cmd, p1 in ((m.MAV_CMD_COMPONENT_ARM_DISARM, 1), (m.MAV_CMD_MISSION_START, 0)):
            msg = _with_src(m.MAVLink_command_long_message(v.cfg.sysid, 1, cmd, 0, p1, 0, 0, 0, 0, 0, 0))
            acks = [x for x in v.receive(msg, 0.0, 0.0) if x.get_type() == "COMMAND_ACK"]
            if not acks or acks[0].result != m.MAV_RESULT_ACCEPTED:
                raise RuntimeError(f"{uav}: command {cmd} not accepted in lockstep")
    t_end = t0_s + sc.t_s * 3 + 60.0
    k = 0
    while True:  # bounded by t_end
        k += 1
        t = k * step_s
        for uav, v in vehicles.items():
            src = (v.cfg.sysid, 1)
            for msg in v.tick(t, t):
                recs[uav].feed(_with_src(msg, src))
        if all(r.complete for r in recs.values()) and t >= t0_s + sc.t_s + sc.dt_s:
            break
        if t > t_end:
            break
    return LockstepFlight({u: r.track() for u, r in recs.items()}, t0_s, {u: r.complete for u, r in recs.items()},
                          tables)
