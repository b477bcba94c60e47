"""Benchmark schemes of Section V: fly-hover-fly with MRT beams, and single-UAV.

* FHF: Alice flies at V_max to Bob, Jack to Eve, each hovers as long as possible and
  flies at V_max to its end point (:func:`planner.trajectory.fhf_trajectory`); MRT
  beams at full power, Alice's towards Bob and Jack's towards Eve (with several Eves or an
  uncertainty disk, Jack's towards the sampled Eve set: :func:`planner.optim.closed_form.robust_jamming_beams`).
* Single-UAV: Alice alone on the same FHF path with MRT towards Bob; Jack absent.

Both pick the sensing slots with Algorithm 2 on their own paths and, in those slots,
keep the MRT direction while moving the least power into a sensing beam that meets
Gamma (DESIGN reading 10).

Under a geofence the paths head for the fence point closest to Bob/Eve and every slot point
is projected onto the fence shrunk by its margin (:func:`planner.trajectory.fhf_in_fence`);
if that brings the UAVs closer than d_min (3) where the fence-free paths kept it, Jack's path
is replaced by the closest one that keeps d_min, V_max and the fence
(:func:`planner.flyable.separated_track`).  What happened is in ``solver["fhf_geofence"]``.
"""

from __future__ import annotations

import numpy as np

from ..beams import add_least_sensing_power, covariance, mrt_beam
from ..errors import SolverError
from ..model import channel, constraint_violations, trajectory_report
from ..plan import Plan
from ..sensing_slots import select_sensing_slots, weighted_distance
from ..trajectory import fence_node, fhf_in_fence, fhf_trajectory

__all__ = ["FlyHoverFly", "SingleUav", "fhf_paths"]


def fhf_paths(sc, info: dict | None = None):
    """FHF tracks (N+1, 2) of Alice (towards Bob) and Jack (towards Eve).

    Under dynamics limits: the flyable FHF of :mod:`planner.flyable` (accelerate, cruise,
    brake, hover, leave in time); ``info`` (if given) receives how each path went.
    """
    if sc.has_dynamics_limits:
        from ..flyable import flyable_paths

        alice, jack, how = flyable_paths(sc)
        if info is not None:
            info.update(how)
        return alice, jack
    n, d = sc.n_slots, sc.d_max_m
    alice = fhf_trajectory(sc.alice_start_m, sc.alice_end_m, sc.bob_m, n, d)
    jack = fhf_trajectory(sc.jack_start_m, sc.jack_end_m, sc.eve_m, n, d)
    if sc.geofence is None:
        return alice, jack
    return _fhf_in_fence(sc, alice, jack, info)


def _separation_ok(sc, alice, jack) -> bool:
    return trajectory_report(sc, alice, jack).min_separation_m >= sc.d_min_m * (1 - 1e-9)


def _fhf_in_fence(sc, free_a, free_j, info: dict | None):
    """The FHF paths inside the shrunk geofence (ideal kinematics); ``free_*`` the fence-free ones."""
    n, d = sc.n_slots, sc.d_max_m
    alice = fhf_in_fence(sc, sc.alice_start_m, sc.alice_end_m, sc.bob_m, n, d)
    jack = fhf_in_fence(sc, sc.jack_start_m, sc.jack_end_m, sc.eve_m, n, d)
    how = {who: {"node_m": fence_node(sc, node).tolist(),
                 "node_moved_m": float(np.linalg.norm(fence_node(sc, node) - node)),
                 "slots_moved": int(np.sum(np.any(track != free, axis=1)))}
           for who, node, track, free in (("alice", sc.bob_m, alice, free_a), ("jack", sc.eve_m, jack, free_j))}
    how["separation"] = "kept"
    if not _separation_ok(sc, alice, jack):
        if not _separation_ok(sc, free_a, free_j):
            how["separation"] = "broken with or without the geofence (the FHF benchmark does not plan (3))"
        else:  # the fence brought them together: Jack's closest path that keeps d_min, V_max and the fence
            from ..flyable import separated_track  # cvxpy: only in this case

            try:
                jack = separated_track(sc, "jack", jack, alice, side_m=free_j - free_a)
                how["separation"] = "restored: the projection broke d_min; Jack's path re-solved"
            except SolverError as e:  # Plan.violations() reports the separation; say why here
                how["separation"] = f"broken by the geofence projection and not restored ({e})"
    bad = [v for v in constraint_violations(sc, alice, np.zeros((n, 1, 1)), None, jack, np.zeros((n, 1, 1)))
           if "separation" not in v]  # separation: recorded above (as the fence-free benchmark, it may break)
    bad += sc.geofence.slot_violations(alice, "Alice") + sc.geofence.slot_violations(jack, "Jack")
    if bad:
        raise SolverError("FHF paths inside the geofence: " + "; ".join(bad))
    if info is not None:
        info["geofence"] = how
    return alice, jack


def _mrt_plan(sc, scheme: str, with_jack: bool, log=None) -> Plan:
    how: dict = {}
    alice, jack = fhf_paths(sc, how)
    M = sc.antennas
    ua, uj = alice[1:], jack[1:] if with_jack else None
    if with_jack:  # Jack's AN towards Eve, or the sampled Eve set with several or uncertain Eves
        from ..optim.closed_form import mrt_beams

        w_a, w_j = mrt_beams(sc, ua, uj)
    else:
        w_a = mrt_beam(channel(ua, sc.h_a_m, sc.bob_m, M, sc.spacing_wavelengths, sc.beta, axis=sc.alice_axis),
                       sc.p_a_max_w)
        w_j = np.zeros_like(w_a)
    W_j = covariance(w_j)
    targets = np.full(sc.n_slots, -1, dtype=int)
    if sc.n_sensing:
        targets = select_sensing_slots(weighted_distance(sc, ua, uj), sc.delta_ns)
    w_a, R_r = add_least_sensing_power(sc, ua, w_a, targets, uj, W_j if with_jack else None, scheme=scheme)
    sensing_power = np.real(np.trace(R_r, axis1=1, axis2=2))
    solver = {"method": "FHF trajectory, MRT beams" + ("" if with_jack else ", no jammer"),
              "sensing_power_w": sensing_power.tolist(), **_flyable_info(how, with_jack, scheme, log)}
    return Plan(scheme, sc, alice, jack if with_jack else None, covariance(w_a), W_j, R_r, w_a, w_j, targets, solver)


def _flyable_info(how: dict, with_jack: bool, scheme: str, log) -> dict:
    """Under dynamics limits: how the FHF paths degraded; under a geofence (ideal kinematics): how the
    fence moved them (solver statistics and one log line each)."""
    fence = how.get("geofence")
    how = {k: v for k, v in how.items() if k != "geofence"}
    out = {}
    if how:
        from ..flyable import degradation_note

        if not with_jack:
            how = {"fhf_alice": how["fhf_alice"]}
        note = degradation_note(how)
        if log:
            log(f"[{scheme}] flyable FHF: {note}")
        out = {**how, "fhf_note": note}
    if fence is not None:
        if not with_jack:
            fence = {"alice": fence["alice"]}
        out["fhf_geofence"] = fence
        if log:
            parts = [f"{who}'s node moved {f['node_moved_m']:.2f} m, {f['slots_moved']} slot points moved"
                     for who, f in fence.items() if who in ("alice", "jack")]
            if "separation" in fence:
                parts.append(f"separation {fence['separation']}")
            log(f"[{scheme}] FHF inside the geofence: " + "; ".join(parts))
    return out


class FlyHoverFly:
    """FHF benchmark (Section V): FHF paths, MRT beams, greedy sensing slots."""

    name = "fhf"

    def plan(self, scenario, log=None) -> Plan:
        return _mrt_plan(scenario, self.name, with_jack=True, log=log)


class SingleUav:
    """Single-UAV benchmark (Section V): Alice alone, FHF path, MRT towards Bob."""

    name = "single_uav"

    def plan(self, scenario, log=None) -> Plan:
        return _mrt_plan(scenario, self.name, with_jack=False, log=log)
