"""Plan -> per-UAV MISSION_ITEM_INT lists (timed waypoints), and the exact inverse.

Encoding of one UAV's track u[0..N] (local ENU, altitude H above home):

* optional home at seq 0 (ArduPilot style): NAV_WAYPOINT, frame 0 (GLOBAL, altitude
  ``origin.alt_m``), at the origin;
* the start waypoint u[0] (NAV_WAYPOINT, hold 0) -- t0 is the moment the vehicle leaves it;
* per slot n = 1..N: a DO_CHANGE_SPEED (frame 2, param1 = 1 ground speed, param2 = leg / dt,
  param3 = -1) when the leg's speed differs from the one in force, then NAV_WAYPOINT at
  u[n] (frame 3, alt H, param1 hold = 0, param2 acceptance radius = min(r, leg / 4) but at
  least 1 cm, param3 = 0 fly-through, param4 = NaN keep yaw).
  A hover slot (u[n] = u[n-1]) is a NAV_WAYPOINT at the same place with hold = dt and no
  speed change.
* seq 0 carries ``current = 1``; every item has ``autocontinue = 1``.

Timing semantics (what a vehicle must do, and what :func:`decode_mission` computes):
the vehicle flies each leg at the commanded ground speed, then holds ``param1`` seconds;
slot n's time is when it *leaves* waypoint n.  Leg lengths are measured between the
positions the items carry (degE7 lat/lon, float32 relative altitude) converted back to
ENU with :mod:`mavlink_bridge.geodesy`, so encoder, decoder and vehicle agree exactly.
"A speed differs" means: keeping it would move the accumulated arrival-time error beyond
``timing_tolerance_s`` (0.5 ms); degE7 rounding (<= 0.6 cm per axis) makes equal planned
legs differ by up to ~1.4 cm, hence the tolerance rather than exact equality.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.errors import A2GError

from .geodesy import Origin, enu_to_global, global_to_enu
from .items import (MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT,
                    MAV_FRAME_MISSION, MissionItem, f32)

__all__ = ["MissionFormatError", "TimedTrack", "encode_track", "encode_mission", "decode_mission", "uav_names",
           "HOVER_EPS_M", "MIN_ACCEPTANCE_M"]

HOVER_EPS_M = 1e-6
MIN_ACCEPTANCE_M = 0.01
SPEED_SLACK = 1.0 + 1e-6  # on the planned legs: the tolerance of planner.model.constraint_violations


class MissionFormatError(A2GError, ValueError):
    """A plan cannot be encoded, or items do not form a timed mission."""


@dataclass(frozen=True)
class TimedTrack:
    """A decoded mission: slot n at ``enu_m[n]`` (E, N, U metres), left at ``t_s[n]`` after t0.

    ``speed_mps[n-1]``: ground speed commanded on leg n (0 for a hover slot);
    ``seq[n]``: the mission seq of slot n's waypoint (``seq[0]`` the start waypoint).
    """

    t_s: np.ndarray
    enu_m: np.ndarray
    speed_mps: np.ndarray
    seq: np.ndarray

    @property
    def xy_m(self) -> np.ndarray:
        return self.enu_m[:, :2]

    @property
    def n_slots(self) -> int:
        return len(self.t_s) - 1


def uav_names(plan) -> tuple[str, ...]:
    """The UAVs a plan has: ("alice", "jack") or ("alice",) for a single-UAV plan."""
    return ("alice",) if plan.jack_m is None else ("alice", "jack")


def encode_mission(plan, uav: str, *, home_at_seq0: bool | None = None, acceptance_radius_m: float | None = None,
                   timing_tolerance_s: float = 5e-4) -> tuple[MissionItem, ...]:
    """The mission of ``uav`` ("alice"/"jack") for a :class:`planner.plan.Plan`."""
    sc = plan.scenario
    if uav == "alice":
        xy, alt = plan.alice_m, sc.h_a_m
    elif uav == "jack":
        if plan.jack_m is None:
            raise MissionFormatError(f"uav: 'jack', but plan {plan.scheme!r} is single-UAV")
        xy, alt = plan.jack_m, sc.h_j_m
    else:
        raise MissionFormatError(f"uav: {uav!r}; allowed: 'alice', 'jack'")
    return encode_track(xy, alt, Origin.from_scenario(sc), sc.dt_s, v_max_mps=sc.v_max_mps,
                        acceptance_radius_m=sc.acceptance_radius_m if acceptance_radius_m is None else acceptance_radius_m,
                        home_at_seq0=sc.home_at_seq0 if home_at_seq0 is None else home_at_seq0,
                        timing_tolerance_s=timing_tolerance_s, label=uav)


def encode_track(xy_m, alt_m: float, origin: Origin, dt_s: float, *, v_max_mps: float | None = None,
                 acceptance_radius_m: float = 0.5, home_at_seq0: bool = False, timing_tolerance_s: float = 5e-4,
                 label: str = "track") -> tuple[MissionItem, ...]:
    """Items for a horizontal track ``xy_m`` (N+1, 2) flown at ``alt_m`` above home, slots ``dt_s`` apart."""
    xy = np.asarray(xy_m, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 1:
        raise MissionFormatError(f"{label}: track shape {xy.shape}, expected (N+1, 2)")
    if not np.all(np.isfinite(xy)):
        raise MissionFormatError(f"{label}: track has non-finite positions")
    lat_e7, lon_e7, alt_rel = enu_to_global(xy[:, 0], xy[:, 1], np.full(len(xy), float(alt_m)), origin)
    alt_rel = np.array([f32(a) for a in alt_rel])
    q = np.stack(global_to_enu(lat_e7, lon_e7, alt_rel, origin), axis=-1)  # what the items say, in ENU

    items: list[MissionItem] = []

    def add(**kw):
        items.append(MissionItem(seq=len(items), current=1 if not items else 0, **kw))

    if home_at_seq0:
        add(frame=MAV_FRAME_GLOBAL, command=MAV_CMD_NAV_WAYPOINT, x=origin.lat_e7, y=origin.lon_e7, z=origin.alt_m)

    def waypoint(n, hold, radius):
        add(frame=MAV_FRAME_GLOBAL_RELATIVE_ALT, command=MAV_CMD_NAV_WAYPOINT, param1=hold, param2=radius,
            param3=0.0, param4=math.nan, x=int(lat_e7[n]), y=int(lon_e7[n]), z=float(alt_rel[n]))

    waypoint(0, 0.0, max(MIN_ACCEPTANCE_M, acceptance_radius_m))
    v_cmd = None
    err = 0.0  # accumulated arrival-time error (decoded minus planned), s
    for n in range(1, len(xy)):
        leg = float(np.linalg.norm(q[n] - q[n - 1]))
        if leg < HOVER_EPS_M:
            waypoint(n, dt_s, max(MIN_ACCEPTANCE_M, acceptance_radius_m))
            continue
        v = leg / dt_s
        planned = float(np.linalg.norm(xy[n] - xy[n - 1]))
        # the limit applies to the plan; degE7 rounding of the two ends may add up to ~1.6 cm to a leg
        # (0.2 % of a 10 m leg, 0.8 % of a 2 m one), which the vehicle's speed margin absorbs
        if v_max_mps is not None and planned > v_max_mps * dt_s * SPEED_SLACK:
            raise MissionFormatError(f"{label}: slot {n} needs {planned / dt_s:.3f} m/s ({planned:.3f} m in {dt_s:g} s), "
                                     f"above v_max {v_max_mps:g} m/s")
        if v_cmd is None or abs(err + leg / v_cmd - dt_s) > timing_tolerance_s:
            v_cmd = f32(v)
            add(frame=MAV_FRAME_MISSION, command=MAV_CMD_DO_CHANGE_SPEED, param1=1.0, param2=v_cmd, param3=-1.0,
                param4=0.0)
        err += leg / v_cmd - dt_s
        waypoint(n, 0.0, max(MIN_ACCEPTANCE_M, min(acceptance_radius_m, 0.25 * leg)))
    return tuple(items)


def decode_mission(items, origin: Origin, *, home_at_seq0: bool = False) -> TimedTrack:
    """The timed track a mission encodes (the exact inverse of :func:`encode_track`).

    Accepts frames 3 and 6 (altitude above home) and 0 and 5 (AMSL; home = ``origin.alt_m``)
    for waypoints.  Raises :class:`MissionFormatError` naming the seq for anything else.
    """
    items = list(items)
    if home_at_seq0:
        items = items[1:]
    pos, times, speeds, seqs = [], [], [], []
    speed = None
    t = 0.0
    for it in items:
        if it.command == MAV_CMD_DO_CHANGE_SPEED:
            if it.param1 not in (0.0, 1.0) or not it.param2 > 0:
                raise MissionFormatError(f"seq {it.seq}: DO_CHANGE_SPEED type {it.param1:g} speed {it.param2:g}; "
                                         "a timed mission needs an air/ground speed > 0")
            speed = it.param2
            continue
        if it.command != MAV_CMD_NAV_WAYPOINT:
            raise MissionFormatError(f"seq {it.seq}: command {it.command}; a timed mission has only NAV_WAYPOINT (16) "
                                     "and DO_CHANGE_SPEED (178)")
        if it.frame in (3, 6):
            alt_rel = it.z
        elif it.frame in (0, 5):
            alt_rel = it.z - origin.alt_m
        else:
            raise MissionFormatError(f"seq {it.seq}: frame {it.frame}; allowed: 3 or 6 (relative), 0 or 5 (AMSL)")
        p = np.array(global_to_enu(it.x, it.y, alt_rel, origin), dtype=float)
        if pos:
            leg = float(np.linalg.norm(p - pos[-1]))
            if leg >= HOVER_EPS_M:
                if speed is None:
                    raise MissionFormatError(f"seq {it.seq}: a leg of {leg:.3f} m with no DO_CHANGE_SPEED before it")
                t += leg / speed
                speeds.append(speed)
            else:
                speeds.append(0.0)
            t += max(0.0, it.param1)
        pos.append(p)
        times.append(t)
        seqs.append(it.seq)
    if not pos:
        raise MissionFormatError("the mission has no waypoints")
    return TimedTrack(np.array(times), np.array(pos), np.array(speeds, dtype=float), np.array(seqs, dtype=int))
