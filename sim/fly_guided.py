"""The flight around the mission for vehicles that boot on the ground (ArduCopter; DESIGN "ArduPilot facts").

:func:`sim.fly.fly_plan` calls these for every vehicle whose profile
(:mod:`mavlink_bridge.autopilots`) boots on the ground, between the read-back and t0, and after T:

1. :func:`local_origins` -- each vehicle's local frame is its own EKF origin (GPS_GLOBAL_ORIGIN,
   where it booted), neither the mission's origin nor the other vehicle's: every LOCAL_NED setpoint
   is converted from the mission's frame (:func:`frame_map`);
2. :func:`set_limits` -- the parameters the plan needs (WPNAV_SPEED, WPNAV_ACCEL, PSC_JERK_XY,
   ANGLE_MAX), set and read back (PARAM_VALUE must echo the value), and the controller gains the
   compensation model needs, read (:mod:`planner.tracking`);
3. :func:`take_off` -- GUIDED, arm when the pre-arm checks pass, NAV_TAKEOFF to the mission altitude,
   both at once (their launch spots must be at least d_min apart);
4. :func:`approach` -- the climb-out leg from where each vehicle hovers to its start point and, after
   T, the leg to a landing spot, as one :class:`planner.transit.Timeline` per vehicle on the mission's
   clock, checked against d_min at every 20 ms before anything flies (legs at the same time, else one
   after the other, else refused);
5. :func:`land` -- LAND at the landing spots and wait until both disarmed (ArduCopter serves its
   DataFlash logs only then).

:func:`prepare` (1-3 and the pre-compensation of each reference for the airframe), :func:`fly_mission_auto`
(mission mode: the legs streamed, the mission flown in AUTO) and :func:`finish` (5) are the steps
:func:`sim.fly.fly_plan` runs on its session ``s``; the rest are their parts.

Every failure is one line naming the vehicle, the step and what the autopilot said (RunError, exit 1).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from planner.errors import A2GError

from .procs import RunError

__all__ = ["prepare", "finish", "fly_mission_auto", "Ground", "local_origins", "frame_map", "set_limits", "read_gains", "take_off", "approach", "Approach", "land",
           "launch_spots", "GAIN_PARAMS", "up_to", "leg_home"]

#: ArduCopter's horizontal position-controller parameters -> planner.tracking.Airframe fields (and scale)
GAIN_PARAMS = {"PSC_POSXY_P": ("pos_p", 1.0), "PSC_VELXY_P": ("vel_p", 1.0), "PSC_VELXY_I": ("vel_i", 1.0),
               "PSC_VELXY_D": ("vel_d", 1.0), "PSC_VELXY_IMAX": ("vel_imax_mps2", 0.01),
               "PSC_VELXY_FLTE": ("vel_filter_hz", 1.0), "PSC_VELXY_FLTD": ("d_filter_hz", 1.0)}


class ApproachRefused(A2GError):
    """The legs around the mission cannot keep d_min (or the launch spots are too close): exit 2, nothing flown."""


def local_origins(s, uavs, *, wait_s: float = 120.0) -> dict:
    """{uav: mavlink_bridge.geodesy.Origin} of each vehicle's local frame (GPS_GLOBAL_ORIGIN), asked until the
    estimator has one (ArduCopter sets it once GPS is good, ~20 s after boot)."""
    import time

    from mavlink_bridge.flight_ops import GPS_GLOBAL_ORIGIN_ID, MessageRequestOp
    from mavlink_bridge.geodesy import Origin

    got, ops = {}, {}
    end = time.monotonic() + wait_s
    while len(got) < len(uavs) and time.monotonic() < end:
        todo = [u for u in uavs if u not in got]

        def factory(u):
            def make():
                ops[u] = MessageRequestOp(GPS_GLOBAL_ORIGIN_ID, "GPS_GLOBAL_ORIGIN", s.tgt(u))
                return ops[u]
            return make
        s.gs.run({u: [factory(u)] for u in todo}, on_message=s.feed, attempts=1, deadline_s=15.0)
        s.check_alive()
        for u in todo:
            m = ops[u].message if u in ops else None
            if m is not None:
                got[u] = Origin(m.latitude / 1e7, m.longitude / 1e7, m.altitude / 1000.0)
        if len(got) < len(uavs):
            s.gs.pump(2.0, s.feed)
    missing = [s.targets[u].label for u in uavs if u not in got]
    if missing:
        raise RunError(f"{', '.join(missing)}: reading the local frame's origin: no GPS_GLOBAL_ORIGIN within "
                       f"{wait_s:g} s (the estimator has no position yet)")
    return got


def frame_map(mission_origin, vehicle_origin):
    """Mission ENU (x east, y north, z up from the mission's origin) -> the vehicle's local ENU around its own
    origin, exactly (through WGS-84 with pymap3d); identity when the origins coincide."""
    from mavlink_bridge.geodesy import enu2geodetic, geodetic2enu

    if (mission_origin.lat_deg, mission_origin.lon_deg, mission_origin.alt_m) == (
            vehicle_origin.lat_deg, vehicle_origin.lon_deg, vehicle_origin.alt_m):
        return None

    def to_local(pos):
        p = np.asarray(pos, float)
        lat, lon, h = enu2geodetic(p[..., 0], p[..., 1], p[..., 2], mission_origin)
        e, n, u = geodetic2enu(lat, lon, h, vehicle_origin)
        return np.stack([np.asarray(e, float), np.asarray(n, float), np.asarray(u, float)], axis=-1)
    return to_local


def read_gains(s, uavs, airframes: dict) -> dict:
    """{uav: Airframe} with the controller gains the vehicle reports (PARAM_REQUEST_READ of :data:`GAIN_PARAMS`);
    a parameter the vehicle does not answer keeps the airframe's value."""
    from mavlink_bridge.flight_ops import ParamReadOp

    ops = {u: {} for u in uavs}

    def factory(u, name):
        def make():
            ops[u][name] = ParamReadOp(name, s.tgt(u))
            return ops[u][name]
        return make
    # one queue per vehicle; a parameter nobody answers fails its op and stops that queue, so one op each
    for name in GAIN_PARAMS:
        s.gs.run({u: [factory(u, name)] for u in uavs}, on_message=s.feed, attempts=1, deadline_s=5.0)
    out = {}
    for u in uavs:
        gains = {}
        for name, (field, scale) in GAIN_PARAMS.items():
            op = ops[u].get(name)
            if op is not None and op.value is not None and math.isfinite(op.value):
                gains[field] = op.value * scale
        out[u] = airframes[u].with_controller(**gains)
    return out


def set_limits(s, uavs, params: dict) -> dict:
    """Set ``params[uav]`` ({name: value}) on each vehicle and read them back (PARAM_VALUE echoes the value);
    one line naming the vehicle, the parameter and what it kept if it does not take one."""
    from mavlink_bridge.command import ParamSetOp

    jobs = {u: [lambda u=u, n=n, v=v: ParamSetOp(n, v, s.tgt(u)) for n, v in params[u].items()] for u in uavs}
    if any(jobs.values()):
        s.run_jobs({u: j for u, j in jobs.items() if j}, "setting the limits the plan needs")
    return params


def launch_spots(plan, uavs) -> dict:
    """Launch spots for copters we start ourselves (`run --autopilot ardupilot`): each UAV's start point moved
    d_min / 2 + 10 m south (Alice) or north (Jack), so the two climb out at least d_min + 20 m apart.
    Returns {uav: (east, north)} in the mission frame."""
    sc = plan.scenario
    s = sc.d_min_m / 2.0 + 10.0
    out = {}
    for u in uavs:
        start = np.asarray(plan.alice_m[0] if u == "alice" else plan.jack_m[0], float)
        out[u] = (float(start[0]), float(start[1] + (-s if u == "alice" else s)))
    return out


def take_off(s, uavs, alt_rel: dict, *, ready_s: float = 180.0) -> None:
    """GUIDED, arm (when the pre-arm checks pass), NAV_TAKEOFF to ``alt_rel[uav]`` m above home; both at once."""
    from mavlink_bridge.flight_ops import GuidedTakeoffOp

    def factory(u):
        return lambda: GuidedTakeoffOp(s.tgt(u), alt_rel[u], mode_params=s.profile(u).offboard_mode[0], ready_s=ready_s,
                                       clock_rate=s.opts.clock_rate)
    s.run_jobs({u: [factory(u)] for u in uavs}, "take-off", attempts=1,
               deadline_s=(ready_s + max(alt_rel.values()) / 2.5 * 1.5 + 60.0) / s.opts.clock_rate + 30.0)


def land(s, uavs, heights: dict) -> None:
    """LAND where each vehicle is (its landing spot) and wait until it disarmed itself."""
    from mavlink_bridge.flight_ops import LandOp

    def factory(u):
        return lambda: LandOp(s.tgt(u), heights[u], mode_params=s.profile(u).land_mode[0], clock_rate=s.opts.clock_rate)
    s.run_jobs({u: [factory(u)] for u in uavs}, "landing", attempts=1,
               deadline_s=(max(heights.values()) / 1.0 + 60.0) / s.opts.clock_rate + 30.0)


@dataclass(frozen=True)
class Approach:
    """What is flown around the mission: ``timelines`` {uav: Timeline} (mission time, t0 = 0) from ``start_s``
    (< 0) to ``end_s`` (> T), the closest approach of the two over both legs, and how the legs were timed."""

    timelines: dict
    start_s: float
    end_s: float
    min_separation_m: float
    order: str
    landing: dict  # uav -> (east, north) in the mission frame

    def to_dict(self) -> dict:
        return {"start_s": self.start_s, "end_s": self.end_s, "min_separation_m": self.min_separation_m,
                "order": self.order, "landing_m": {u: list(v) for u, v in self.landing.items()}}


def up_to(timeline, t_s: float):
    """``timeline`` (a :class:`planner.transit.Timeline`) cut at ``t_s``: it hovers where it is at ``t_s`` from then on
    (mission mode: the stream ends at t0 and the autopilot's navigator flies the mission)."""
    from planner.transit import Hover, Timeline

    pieces = [p for p in timeline.pieces if p[0] < t_s]
    at = timeline.sample(np.array([t_s]))[0][0]
    last = pieces[-1]
    return Timeline(tuple(pieces[:-1]) + ((last[0], t_s, last[2]), (t_s, t_s + 1.0, Hover(at))))


def leg_home(plan, here: dict, landing: dict, heights: dict, *, limits) -> Approach:
    """The legs from where each vehicle is (``here[uav]``, mission frame) to the point ``heights[uav]`` above its
    landing spot, starting at 0 on a new clock, together or one after the other as d_min allows (after a mission
    flown by the autopilot's own navigator, which ends wherever it ends)."""
    from planner.transit import Hover, Timeline, min_separation, transit

    sc = plan.scenario
    uavs = tuple(here)
    goal = {u: (landing[u][0], landing[u][1], heights[u]) for u in uavs}
    dur = {u: transit(here[u], goal[u], 0.0, limits=limits).duration_s for u in uavs}
    orders = ["together"] if len(uavs) < 2 else ["together", ("alice", "jack"), ("jack", "alice")]
    best = None
    for order in orders:
        start = {u: 0.0 for u in uavs} if order == "together" else {order[0]: 0.0, order[1]: dur[order[0]]}
        d = max(dur.values()) if order == "together" else None
        tls = {}
        for u in uavs:
            leg = transit(here[u], goal[u], start[u], limits=limits, duration_s=d)
            tls[u] = Timeline(((-1.0, leg.t_start, Hover(here[u])), (leg.t_start, leg.t_end, leg),
                               (leg.t_end, leg.t_end + 1.0, Hover(goal[u]))))
        end = max(tl.end_s for tl in tls.values())
        sep = math.inf if len(uavs) < 2 else min_separation(tls["alice"], tls["jack"], 0.0, end)[0]
        if best is None or sep > best[0]:
            best = (sep, order)
        if sep >= sc.d_min_m:
            return Approach(tls, 0.0, end, sep, order if order == "together" else f"{order[0]} first",
                            {u: tuple(goal[u][:2]) for u in uavs})
    raise ApproachRefused(f"the legs back to the landing spots would bring the UAVs {best[0]:.1f} m apart (d_min "
                          f"{sc.d_min_m:g} m): they hold where they are (--end hold) instead")


def approach(plan, references: dict, hover: dict, landing: dict, *, limits, hold_s: float = 3.0,
             end_hold_s: float = 2.0) -> Approach:
    """The timelines of every vehicle: hover where it is (``hover[uav]``, (3,) mission frame), the leg to its
    start point ending ``hold_s`` before t0, ``references[uav]`` (the plan's, hovering at u[0] before t0 and at
    u[N] after T), after ``end_hold_s`` the leg to ``landing[uav]`` ((3,), above the landing spot).  Legs of
    both vehicles fly at the same time when that keeps d_min, else one after the other; else
    :class:`ApproachRefused` names the closest approach."""
    from planner.transit import Hover, Timeline, min_separation, transit

    sc = plan.scenario
    uavs = tuple(references)
    T = sc.t_s
    starts = {u: references[u].sample(np.array([0.0]))[0][0] for u in uavs}
    ends = {u: references[u].sample(np.array([T]))[0][0] for u in uavs}

    def legs(order):
        """(timelines, first start) with the out legs ending at -hold_s and the back legs starting at T + end_hold_s."""
        out_d = {u: transit(hover[u], starts[u], 0.0, limits=limits).duration_s for u in uavs}
        back_d = {u: transit(ends[u], landing[u], 0.0, limits=limits).duration_s for u in uavs}
        if order == "together":
            d_out, d_back = max(out_d.values()), max(back_d.values())
            t_out = {u: -hold_s - d_out for u in uavs}
            t_back = {u: T + end_hold_s for u in uavs}
            dur_out, dur_back = {u: d_out for u in uavs}, {u: d_back for u in uavs}
        else:
            first, second = order
            t_out = {second: -hold_s - out_d[second], first: -hold_s - out_d[second] - out_d[first]}
            t_back = {first: T + end_hold_s, second: T + end_hold_s + back_d[first]}
            dur_out, dur_back = out_d, back_d
        tls = {}
        for u in uavs:
            leg_out = transit(hover[u], starts[u], t_out[u], limits=limits, duration_s=dur_out[u])
            leg_back = transit(ends[u], landing[u], t_back[u], limits=limits, duration_s=dur_back[u])
            tls[u] = Timeline(((t_out[u] - 1.0, t_out[u], Hover(hover[u])), (t_out[u], leg_out.t_end, leg_out),
                               (leg_out.t_end, t_back[u], references[u]), (t_back[u], leg_back.t_end, leg_back),
                               (leg_back.t_end, leg_back.t_end + 1.0, Hover(landing[u]))))
        return tls, min(t_out.values()) - 1.0, max(tl.end_s for tl in tls.values())

    orders = ["together"] if len(uavs) < 2 else ["together", ("alice", "jack"), ("jack", "alice")]
    best = None
    for order in orders:
        tls, t_first, t_last = legs(order)
        if len(uavs) < 2:
            return Approach(tls, t_first, t_last, math.inf, "single", {u: tuple(landing[u][:2]) for u in uavs})
        a, b = tls["alice"], tls["jack"]
        d_before, at_b = min_separation(a, b, t_first, 0.0)
        d_after, at_a = min_separation(a, b, T, t_last)
        d = min(d_before, d_after)
        if best is None or d > best[0]:
            best = (d, at_b if d_before <= d_after else at_a)
        if d >= sc.d_min_m:
            name = order if order == "together" else f"{order[0]} first"
            return Approach(tls, t_first, t_last, d, name, {u: tuple(landing[u][:2]) for u in uavs})
    raise ApproachRefused(f"the legs to the start points and back to the landing spots would bring the UAVs "
                          f"{best[0]:.1f} m apart at t0 {best[1]:+.1f} s (d_min {sc.d_min_m:g} m), together or one "
                          "after the other: move the vehicles (launch spots) apart")


@dataclass(frozen=True)
class Ground:
    """What :func:`prepare` found and set on the vehicles that boot on the ground."""

    origins: dict  # uav -> Origin of its local frame
    hover: dict  # uav -> (3,) where it hovers after the take-off, mission frame
    launch: dict  # uav -> (3,) where it took off, mission frame
    params: dict  # uav -> {name: value} set from the plan
    airframes: dict  # uav -> Airframe (with the vehicle's controller gains)
    compensated: dict  # uav -> planner.tracking.Compensated (the reference streamed inside the legs)

    def to_dict(self) -> dict:
        return {"params_set": self.params, "launch_m": {u: [round(float(x), 3) for x in v] for u, v in self.launch.items()},
                "local_origin": {u: [o.lat_deg, o.lon_deg, o.alt_m] for u, o in self.origins.items()},
                "airframes": {u: a.to_dict() for u, a in self.airframes.items()}}


def prepare(s, origins) -> Ground:
    """Read the position controller's gains, pre-compensate each reference for the airframe, set and read back
    the limits it needs, check the launch spots and take off (``s``: the :class:`sim.fly._Session`)."""
    from planner.tracking import thrust_demand

    uavs = s.ground
    airframes = read_gains(s, uavs, s._airframes(uavs))
    params, comps = {}, {}
    for u in uavs:
        ref = s.plan.reference(u)
        if airframes[u].name != "ideal":
            from planner.tracking import compensate

            ref = comps[u] = compensate(ref, airframes[u])
            s.log(f"[fly] {u}: reference pre-compensated for airframe {airframes[u].name}: the model's largest "
                  f"error {ref.uncompensated_error_m:.2f} -> {ref.predicted_error_m:.2f} m")
        t = np.arange(-2.0, s.sc.t_s + 2.0, 0.005)
        _, vel, acc = ref.sample(t)
        jerk = np.gradient(acc[:, :2], t, axis=0)
        peak = lambda x: float(np.max(np.linalg.norm(x, axis=1)))  # noqa: E731
        lean = math.degrees(math.atan(float(max(thrust_demand(airframes[u], vel[:, :2], acc[:, :2]))) / 9.80665))
        try:  # the limits of what is streamed (the compensated reference asks a little more than the plan)
            params[u] = s.profile(u).limit_params(s.targets[u].label, v_max_mps=max(s.sc.v_max_mps, peak(vel[:, :2])) * 1.05,
                                                  a_max_mps2=peak(acc[:, :2]), j_max_mps3=peak(jerk) * 1.1,
                                                  lean_deg=lean, mission_j_mps3=s.sc.j_max_mps3)
        except ValueError as e:
            raise RunError(f"setting the limits the plan needs: {e}") from None
    set_limits(s, uavs, params)
    s.log("[fly] limits set and read back: " + "; ".join(
        f"{u}: " + ", ".join(f"{k} {v:g}" for k, v in params[u].items()) for u in uavs))
    launch = {u: s._position_enu(u) for u in uavs}
    alt_rel = {u: (s.sc.h_a_m if u == "alice" else s.sc.h_j_m) + s.origin.alt_m - float(origins[u].alt_m)
               for u in uavs}
    _check_launch_spots(s, launch)
    s.log(f"[fly] taking off: " + ", ".join(f"{u} to {alt_rel[u]:.1f} m" for u in uavs))
    take_off(s, uavs, alt_rel)
    hover = {u: s._position_enu(u) for u in uavs}
    s.log("[fly] hovering after take-off at " + "; ".join(
        f"{u} ({hover[u][0]:.1f}, {hover[u][1]:.1f}, {hover[u][2]:.1f}) m" for u in uavs))
    return Ground(origins, hover, launch, params, airframes, comps)


def finish(s, ground: Ground) -> None:
    """Land (``--end land``) or keep hovering at the landing spots (``--end hold``)."""
    if s.opts.end != "land":
        s.log("[fly] holding at the landing spots (--end hold); the logs are downloaded after disarm only")
        return
    heights = {u: float(ground.hover[u][2] - ground.launch[u][2]) for u in s.ground}
    s.log("[fly] landing")
    land(s, s.ground, heights)


def _check_launch_spots(s, launch) -> None:
    if len(launch) < 2:
        return
    a, j = (launch[u] for u in ("alice", "jack"))
    d = math.hypot(a[0] - j[0], a[1] - j[1])
    if d < s.sc.d_min_m:
        raise ApproachRefused(f"the vehicles stand {d:.1f} m apart, closer than d_min = {s.sc.d_min_m:g} m: they "
                              "cannot take off together; move one of them")


def landing_spot(s, u, ground):
    """Above the landing spot: the end point moved as far from it as the launch spot is from the start."""
    end = s.plan.reference(u).sample([s.sc.t_s])[0][0]
    start = s.plan.reference(u).sample([0.0])[0][0]
    return (end[0] + ground.launch[u][0] - start[0], end[1] + ground.launch[u][1] - start[1], end[2])


def fly_mission_auto(s, refs, frames, t0, t0_ref, clocks, approach, ground):
    """Mission mode on an autopilot that took off: stream the leg to the start point up to t0, switch to AUTO and
    MISSION_START at t0 (the GCS times it: ArduCopter has no scheduled start), wait until t0 + T + dt, then stream
    the leg from wherever each vehicle is to its landing spot (checked against d_min first)."""
    from mavlink_bridge.autopilots import ARDUCOPTER_MODES
    from mavlink_bridge.command import CommandClient, mission_start_op
    from mavlink_bridge.flight_ops import MAV_CMD_DO_SET_MODE
    from mavlink_bridge.timesync import ClockMap

    out_refs = {u: up_to(refs[u], 0.0) for u in s.uavs}
    streams = s.stream(out_refs, frames, t0, clocks, None, duration_s=0.0, tail_s=0.0)
    auto = (1.0, float(ARDUCOPTER_MODES["AUTO"]), 0.0)
    s.run_jobs({u: [lambda u=u: CommandClient(MAV_CMD_DO_SET_MODE, auto, s.tgt(u), name="AUTO mode"),
                    lambda u=u: mission_start_op(s.tgt(u), first=1)] for u in s.uavs}, "mission start")
    started = {u: clocks[u].vehicle_s(time.monotonic()) - t0[u] for u in s.uavs}
    s.log("[fly] AUTO and MISSION_START acknowledged at t0 + " + ", ".join(
        f"{u} {1e3 * started[u]:.0f} ms" for u in s.uavs))
    end = t0_ref + s.sc.t_s + s.sc.dt_s
    ref_u = s.uavs[0]
    s.gs.pump(max(0.0, (end - clocks[ref_u].vehicle_s(time.monotonic())) / s.opts.clock_rate) + 0.5, s.feed)
    s.check_alive()
    complete = {u: s.recs[u].complete for u in s.uavs}
    here = {u: s._position_enu(u) for u in s.uavs}
    back = leg_home(s.plan, here, approach.landing, {u: ground.hover[u][2] for u in s.uavs},
                    limits=(min(5.0, s.sc.v_max_mps), 2.0, 4.0))
    re_clocks = {u: ClockMap(clocks[u].offset_s, clocks[u].rate) for u in s.uavs}
    t1_ref = clocks[ref_u].vehicle_s(time.monotonic()) + s.opts.prestream_s + 1.5
    t1 = {u: re_clocks[u].vehicle_s(re_clocks[ref_u].gcs_s(t1_ref)) for u in s.uavs}
    more = s.stream(back.timelines, frames, t1, re_clocks, None, duration_s=back.end_s)
    s.log(f"[fly] back to the landing spots after the mission ({back.order}, closest {back.min_separation_m:.1f} m)")
    return complete, {u: {"to_start": streams[u], "back": more[u]} for u in s.uavs}
