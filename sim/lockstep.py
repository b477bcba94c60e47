"""Fly a plan on emulated vehicles in-process, in lockstep (no sockets, no wall clock).

The same :class:`sim.vehicle.Vehicle` code as the UDP endpoints, driven by a made-up
clock (simulated time = wall time here): deterministic and fast.  Used by tests and by
`a2g-isac run` to report what the other control mode or another flight model would cost.
Missions and tables are stored directly (the transfer protocols are exercised over UDP
elsewhere); commands (arm, MISSION_START, DO_SET_MODE) and setpoints go through the
vehicle's normal message handler.

Two ways of flying (``control``):

* ``"mission"``: the plan's mission items, SIM_START_T = t0, arm, MISSION_START.
* ``"offboard"``: arm, then the bridge's :class:`mavlink_bridge.offboard.OffboardStreamer`
  -- the very code `run` uses -- streams ``plan.reference(uav)`` as
  SET_POSITION_TARGET_LOCAL_NED (position + velocity + acceleration) at ``setpoint_hz``
  of simulated time: the start state for ``prestream_s`` (PX4 wants >= 1 s of stream
  before the switch), DO_SET_MODE OFFBOARD (GUIDED for ``autopilot="ardupilot"``), the
  reference from t0 (SIM_START_T = t0 so the onboard log's beam-slot column counts slots
  from t0) until t0 + T + 1 s, then DO_SET_MODE hold.  ``setpoint_filter(uav, t_s) ->
  bool`` may drop setpoints (stream-loss tests); each dropped one never reaches the vehicle.

and two flight models (``dynamics``): ``"ideal"`` (SIM_DYNAMICS 0, the paper's point mass)
or ``"multirotor"`` (SIM_DYNAMICS 1, :mod:`sim.multirotor`).  On the multirotor the mission
navigator uses the scenario's limits where it sets them (``uav.a_max_mps2`` ->
MPC_ACC_HOR, ``uav.j_max_mps3`` -> MPC_JERK_AUTO) and PX4's defaults otherwise; the offboard
controller keeps PX4's MPC_ACC_HOR_MAX / MPC_JERK_MAX (5 m/s^2, 8 m/s^3), raised to 1.5x
the scenario's limits where those are higher, so it has room to correct errors.
MPC_XY_VEL_MAX is V_max (1 + ``speed_slack``).  ``params`` overrides any of this.

The flown tracks are the vehicles' onboard logs (true state at 50 Hz on the grid of
simulated time); telemetry (GLOBAL_POSITION_INT through :class:`sim.telemetry.TrackRecorder`)
supplies mission completion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["LockstepFlight", "fly_lockstep", "aligned_rate_hz", "vehicle_config_for", "lockstep_params", "CONTROLS",
           "DYNAMICS"]

GCS = (255, 190)
CONTROLS = ("mission", "offboard")
DYNAMICS = ("ideal", "multirotor")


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


def lockstep_params(plan, dynamics: str = "ideal", accel_max_mps2: float = 0.0, speed_slack: float = 0.01) -> dict:
    """The vehicle parameters a lockstep flight sets (module docstring)."""
    sc = plan.scenario
    p = {"MPC_XY_VEL_MAX": sc.v_max_mps * (1 + speed_slack), "SIM_DYNAMICS": 0 if dynamics == "ideal" else 1,
         "MPC_ACC_HOR_MAX": accel_max_mps2}
    if dynamics == "multirotor":
        a, j = getattr(sc, "a_max_mps2", None), getattr(sc, "j_max_mps3", None)
        if accel_max_mps2 > 0:
            p["MPC_ACC_HOR"] = accel_max_mps2
        elif a is not None:
            p["MPC_ACC_HOR"] = float(a)
        if j is not None:
            p["MPC_JERK_AUTO"] = float(j)
        p["MPC_ACC_HOR_MAX"] = max(accel_max_mps2 or 5.0, 1.5 * float(a or 0.0))
        p["MPC_JERK_MAX"] = max(8.0, 1.5 * float(j or 0.0))
    return p


@dataclass(frozen=True)
class LockstepFlight:
    """The result of :func:`fly_lockstep`.

    ``tracks``: uav -> :class:`sim.verify.FlownTrack` (from the onboard log); ``t0_s``: the
    shared start (simulated time); ``complete``: uav -> mission COMPLETE (mission control) or
    the stream ran to its end without a failsafe (offboard); ``tables``: uav -> BeamTable as
    stored; ``logs``: uav -> :class:`sim.flightlog.FlightLog`; ``failsafes``: uav -> tuple of
    (time, kind) the vehicle recorded; ``streams``: uav -> the streamer's report dict
    (offboard); ``telemetry``: uav -> the telemetry track.
    """

    tracks: dict
    t0_s: float
    complete: dict
    tables: dict
    control: str = "mission"
    dynamics: str = "ideal"
    source: str = "onboard log"
    logs: dict = field(default_factory=dict)
    failsafes: dict = field(default_factory=dict)
    streams: dict = field(default_factory=dict)
    telemetry: dict = field(default_factory=dict)


def _with_src(msg, src=GCS):
    from mavlink_bridge import dialect

    m = dialect.load()
    msg._header = m.MAVLink_header(msg.id, srcSystem=src[0], srcComponent=src[1])
    return msg


def fly_lockstep(plan, accel_max_mps2: float = 0.0, telemetry_hz: float = 10.0, step_s: float = 0.01,
                 t0_s: float | None = None, speed_slack: float = 0.01, *, control: str = "mission",
                 dynamics: str = "ideal", setpoint_hz: float = 20.0, prestream_s: float = 1.5,
                 autopilot: str = "generic", params: dict | None = None, setpoint_filter=None,
                 setpoint_lead_s: float | None = None, tail_s: float = 2.0) -> LockstepFlight:
    """Fly ``plan`` on in-process vehicles (module docstring); deterministic.

    ``accel_max_mps2``: MPC_ACC_HOR_MAX of the ideal model (0 = none), or the navigator's
    acceleration on the multirotor.  ``telemetry_hz``: position telemetry rate (aligned to
    the slot length).  ``step_s``: the lockstep tick.  ``t0_s``: the shared start
    (default 1 s for mission control, ``prestream_s + 1.5`` s for offboard).
    ``setpoint_lead_s``: how far ahead of its send time each setpoint samples the
    reference.  Default: half a period (the streamer's default, which cancels the lag of
    PX4's hold-until-the-next-setpoint) on the multirotor with the PX4 convention; 0 where
    the vehicle itself advances the target between setpoints (ArduPilot convention, and
    the ideal model, which follows the setpoint's own kinematics).
    ``tail_s``: flight time recorded after t0 + T.
    """
    from mavlink_bridge import dialect
    from mavlink_bridge.beam_table import table_from_plan
    from mavlink_bridge.geodesy import Origin
    from mavlink_bridge.mission_encoding import encode_mission, uav_names

    from .telemetry import TrackRecorder
    from .vehicle import Vehicle

    if control not in CONTROLS:
        raise ValueError(f"control: got {control!r}; allowed: {', '.join(CONTROLS)}")
    if dynamics not in DYNAMICS:
        raise ValueError(f"dynamics: got {dynamics!r}; allowed: {', '.join(DYNAMICS)}")
    m = dialect.load()
    sc = plan.scenario
    if t0_s is None:
        t0_s = 1.0 if control == "mission" else prestream_s + 1.5
    hz = aligned_rate_hz(sc.dt_s, telemetry_hz)
    vparams = {**lockstep_params(plan, dynamics, accel_max_mps2, speed_slack), "SIM_START_T": t0_s, "SIM_TLM_HZ": hz,
               **(params or {})}
    vehicles, recs, tables = {}, {}, {}
    origin = Origin.from_scenario(sc)
    for uav in uav_names(plan):
        v = Vehicle(vehicle_config_for(plan, uav, vparams, autopilot), m)
        if control == "mission":
            v.store_mission(encode_mission(plan, uav))
        tables[uav] = table_from_plan(plan, uav)
        v.store_tables(tables[uav])
        vehicles[uav], recs[uav] = v, TrackRecorder(origin, v.cfg.sysid)
    first = [(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)] + ([(m.MAV_CMD_MISSION_START, 0)] if control == "mission" else [])
    for uav, v in vehicles.items():
        for cmd, p1 in first:
            msg = _with_src(m.MAVLink_command_long_message(v.cfg.sysid, 1, cmd, 0, p1, 0, 0, 0, 0, 0, 0))
            acks = [x for x in v.receive(msg, 0.0, 0.0) if x.get_type() == "COMMAND_ACK"]
            if not acks or acks[0].result != m.MAV_RESULT_ACCEPTED:
                raise RuntimeError(f"{uav}: command {cmd} not accepted in lockstep")
    streamers = {}
    if setpoint_lead_s is None and (dynamics == "ideal" or autopilot == "ardupilot"):
        setpoint_lead_s = 0.0
    if control == "offboard":
        from mavlink_bridge.offboard import OffboardStreamer
        from mavlink_bridge.timesync import ClockMap

        for uav, v in vehicles.items():
            streamers[uav] = OffboardStreamer(plan.reference(uav), (v.cfg.sysid, v.cfg.compid), t0_s, ClockMap(0.0, 1.0),
                                              rate_hz=setpoint_hz, max_wall_hz=max(setpoint_hz, 1.0),
                                              prestream_s=prestream_s, tail_s=1.0, autopilot=autopilot,
                                              lead_s=setpoint_lead_s)

    def deliver(uav, v, msgs, t):
        """Vehicle -> GCS: telemetry to the recorder, acks and heartbeats to the streamer."""
        out = []
        for msg in msgs:
            msg = _with_src(msg, (v.cfg.sysid, v.cfg.compid))
            recs[uav].feed(msg)
            st = streamers.get(uav)
            if st is not None:
                out += list(st.receive(msg, t).send)
        return out

    def to_vehicle(uav, v, msgs, t):
        """GCS -> vehicle (setpoints through ``setpoint_filter``); the vehicle's replies go back through deliver()."""
        pending = list(msgs)
        for _ in range(1000):  # bounded: replies to replies
            if not pending:
                return
            nxt = []
            for msg in pending:
                if msg.get_type().startswith("SET_POSITION_TARGET") and setpoint_filter is not None \
                        and not setpoint_filter(uav, t):
                    continue
                nxt += deliver(uav, v, v.receive(_with_src(msg), t, t), t)
            pending = nxt

    for uav, st in streamers.items():
        to_vehicle(uav, vehicles[uav], st.start(0.0).send, 0.0)
    t_end_max = t0_s + sc.t_s * 3 + 60.0
    t_min_end = t0_s + sc.t_s + max(sc.dt_s, tail_s)
    t = 0.0
    k = 0
    for _ in range(100_000_000):  # bounded by t_end_max
        t_step = (k + 1) * step_s
        t_next = min([t_step] + [st.deadline for st in streamers.values() if st.deadline is not None and st.deadline > t])
        if t_next >= t_step - 1e-12:
            t_next, k = t_step, k + 1
        t = t_next
        for uav, v in vehicles.items():
            to_vehicle(uav, v, deliver(uav, v, v.tick(t, t), t), t)
            st = streamers.get(uav)
            if st is not None and st.deadline is not None and st.deadline <= t + 1e-12:
                to_vehicle(uav, v, st.tick(t).send, t)
        if control == "mission":
            done = all(r.complete for r in recs.values())
        else:
            done = all(st.done for st in streamers.values())
        if (done and t >= t_min_end) or t > t_end_max:
            break
    logs = {u: (v.flightlog.snapshot() if v.flightlog is not None else None) for u, v in vehicles.items()}
    failsafes = {u: tuple(v.failsafes) for u, v in vehicles.items()}
    if control == "mission":
        complete = {u: r.complete for u, r in recs.items()}
    else:
        complete = {u: st.outcome is not None and st.outcome.ok and not failsafes[u] for u, st in streamers.items()}
    tracks = {u: (logs[u].track() if logs[u] is not None else recs[u].track()) for u in vehicles}
    return LockstepFlight(tracks, t0_s, complete, tables, control, dynamics,
                          "onboard log" if all(lg is not None for lg in logs.values()) else "telemetry", logs, failsafes,
                          {u: st.report.to_dict() for u, st in streamers.items()},
                          {u: r.track() for u, r in recs.items()})
