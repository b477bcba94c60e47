"""Multirotor flight dynamics the way a real autopilot produces them: pure functions, no clock, no I/O.

Positions are local ENU metres relative to home (``z`` up = altitude above home), speeds
m/s, accelerations m/s^2, jerks m/s^3, times seconds of simulated time.  Three pieces:

* **Mission navigator** (:func:`mission_step`, PX4 AUTO.MISSION / ArduPilot AUTO), in
  :mod:`sim.navigator`: jerk-limited ruckig legs between waypoints, planned once per leg,
  with PX4's corner speeds over a look-ahead.
* **Offboard / guided position controller** (:func:`offboard_step`, PX4 OFFBOARD /
  ArduPilot GUIDED), in :mod:`sim.position_control`: PX4's cascaded P controller with a
  jerk limit, tracking a :class:`Setpoint`.
* **Hold** (:func:`hold_step`), in :mod:`sim.rotor_state` with the shared parameters
  (:class:`MultirotorParams`), state (:class:`RotorState`) and trajectory legs: brake to
  rest under MPC_ACC_HOR / MPC_JERK_AUTO and stay there.

This module re-exports all of them (the vehicle uses ``sim.multirotor`` as ``mr``).

The ideal point mass of :mod:`sim.kinematics` stays the model for reproducing the paper
(its offboard counterpart, :func:`ideal_offboard_step`, is in :mod:`sim.position_control`).

Parameters (:class:`MultirotorParams`, names as PX4 names them; PX4 v1.14 defaults unless
noted; ArduPilot Copter equivalents):

=================  ==========  ============================  =========================
PX4 name           default     meaning                       ArduPilot
=================  ==========  ============================  =========================
MPC_XY_VEL_MAX     12 m/s      horizontal speed limit        WPNAV_SPEED (GUIDED's limit too)
MPC_XY_CRUISE      5 m/s       mission cruise speed          WPNAV_SPEED (10 m/s)
MPC_ACC_HOR        3 m/s^2     mission (auto) acceleration   WPNAV_ACCEL (2.5 m/s^2)
MPC_ACC_HOR_MAX    5 m/s^2     offboard acceleration limit   PSC_ACCEL_XY / ANGLE_MAX
MPC_JERK_AUTO      4 m/s^3     mission jerk                  WPNAV_JERK (1 m/s^3)
MPC_JERK_MAX       8 m/s^3     offboard jerk limit           PSC_JERK_XY (5 m/s^3)
MPC_XY_TRAJ_P      0.5         share of MPC_ACC_HOR in turns (S-curve corner radius)
NAV_ACC_RAD        10 m (PX4)  acceptance radius             WPNAV_RADIUS (2 m)
MPC_XY_P           0.95 1/s    position gain                 PSC_POSXY_P (1.0)
MPC_XY_VEL_P_ACC   1.8 1/s     velocity gain                 PSC_VELXY_P (2.0)
MPC_Z_P            1.0 1/s     vertical position gain        PSC_POSZ_P (1.0)
MPC_Z_VEL_P_ACC    4.0 1/s     vertical velocity gain        PSC_VELZ_P (5.0)
MPC_Z_VEL_MAX_UP   3 m/s       climb limit (offboard)        PILOT_SPEED_UP (2.5)
MPC_Z_VEL_MAX_DN   1 m/s       descent limit (offboard)      PILOT_SPEED_DN
MPC_Z_V_AUTO_UP    3 m/s       mission climb speed           WPNAV_SPEED_UP (2.5)
MPC_Z_V_AUTO_DN    1.5 m/s     mission descent speed         WPNAV_SPEED_DN (1.5)
MPC_ACC_UP_MAX     4 m/s^2     upward acceleration           WPNAV_ACCEL_Z (1)
MPC_ACC_DOWN_MAX   3 m/s^2     downward acceleration         WPNAV_ACCEL_Z
MPC_LAND_SPEED     0.7 m/s     landing descent speed         LAND_SPEED (0.5)
=================  ==========  ============================  =========================

(Sources: PX4-Autopilot v1.14 ``mc_pos_control_params.c`` / ``multicopter_*_params.c``,
FlightTaskAutoLineSmoothVel, TrajMath.hpp; ArduPilot Copter 4.x parameter list.)  This
emulator's own defaults differ for two of them (``sim/params.py``): MPC_XY_VEL_MAX 20 m/s
and NAV_ACC_RAD 2 m, as before the multirotor existed; MPC_ACC_HOR_MAX = 0 there means
"no limit" for the ideal model and PX4's 5 m/s^2 on the multirotor.
"""

from __future__ import annotations

from .navigator import (LOOKAHEAD_WAYPOINTS, corner_speed, max_speed_over_distance, min_speed_over_distance,
                        mission_step, turn_speed)
from .position_control import SUBSTEP_S, Setpoint, ideal_offboard_step, offboard_step
from .rotor_state import PX4_ACC_HOR_MAX_DEFAULT, MultirotorParams, RotorState, hold_step

__all__ = ["MultirotorParams", "RotorState", "Setpoint", "mission_step", "hold_step", "offboard_step",
           "ideal_offboard_step", "corner_speed", "turn_speed", "max_speed_over_distance", "SUBSTEP_S",
           "PX4_ACC_HOR_MAX_DEFAULT", "min_speed_over_distance", "LOOKAHEAD_WAYPOINTS"]
