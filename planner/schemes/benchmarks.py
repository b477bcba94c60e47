"""Benchmark schemes of Section V: fly-hover-fly with MRT beams, and single-UAV.

* FHF: Alice flies at V_max to Bob, Jack to Eve, each hovers as long as possible and
  flies at V_max to its end point (:func:`planner.trajectory.fhf_trajectory`); MRT
  beams at full power, Alice's towards Bob and Jack's towards Eve.
* Single-UAV: Alice alone on the same FHF path with MRT towards Bob; Jack absent.

Both pick the sensing slots with Algorithm 2 on their own paths and, in those slots,
keep the MRT direction while moving the least power into a sensing beam that meets
Gamma (DESIGN reading 10).
"""

from __future__ import annotations

import numpy as np

from ..beams import add_least_sensing_power, covariance, mrt_beam
from ..model import channel
from ..plan import Plan
from ..sensing_slots import select_sensing_slots, weighted_distance
from ..trajectory import fhf_trajectory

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
    return alice, jack


def _mrt_plan(sc, scheme: str, with_jack: bool, log=None) -> Plan:
    how: dict = {}
    alice, jack = fhf_paths(sc, how)
    M = sc.antennas
    ua, uj = alice[1:], jack[1:] if with_jack else None
    w_a = mrt_beam(channel(ua, sc.h_a_m, sc.bob_m, M, sc.spacing_wavelengths, sc.beta), sc.p_a_max_w)
    if with_jack:
        w_j = mrt_beam(channel(uj, sc.h_j_m, sc.eve_m, M, sc.spacing_wavelengths, sc.beta), sc.p_j_max_w)
    else:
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
    """Under dynamics limits: how the FHF paths degraded (solver statistics and one log line)."""
    if not how:
        return {}
    from ..flyable import degradation_note

    if not with_jack:
        how = {"fhf_alice": how["fhf_alice"]}
    note = degradation_note(how)
    if log:
        log(f"[{scheme}] flyable FHF: {note}")
    return {**how, "fhf_note": note}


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
