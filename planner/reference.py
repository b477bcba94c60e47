"""The continuous reference between slot points: what a vehicle or an offboard streamer tracks.

A plan decides the slot points u[0..N] at t_n = n dt (u[0] the start, u[N] the end,
DESIGN reading 1).  Between them the UAV follows one of two interpolants:

* ``linear`` (the paper's ideal kinematics, no acceleration limit set): straight legs at
  constant velocity (u[n] - u[n-1]) / dt; the velocity jumps at each slot point.  The
  knot velocity stored for slot n is the velocity of the leg *arriving* at n (for n = 0,
  the leg leaving it), the knot acceleration is 0.
* ``cubic`` (a flyable plan, ``uav.a_max_mps2`` or ``uav.j_max_mps3`` set): the C2 cubic
  spline through the slot points clamped to the boundary velocities (start/end in hover
  by default).  On slot interval [t_n, t_n+1] of length h, with s = t - t_n,

      p(s) = p0 + v0 s + c2 s^2 + c3 s^3,
      c2 = (3 (p1 - p0) / h - 2 v0 - v1) / h,   c3 = (2 (p0 - p1) / h + v0 + v1) / h^2,

  i.e. the cubic Hermite segment of (p, v) at both ends; acceleration is continuous at
  the knots and linear in s between them, jerk is constant per interval.  Hence (exactly,
  not by sampling): the peak acceleration of an interval is at one of its knots, the
  jerk of an interval is :func:`interval_jerk`, and the velocity, a quadratic Bezier
  curve with control points (v0, :func:`bezier_mid_velocity`, v1), never leaves their
  convex hull.  These formulas are linear in positions and velocities, so the planner's
  SOCPs use the very same functions on cvxpy expressions (:mod:`planner.dynamics`).

Outside [0, T] the reference continues at the boundary velocity (a hover when it is 0).
Positions are horizontal (x east, y north, metres from the scenario origin); the
altitude is the UAV's fixed H, so vertical velocity and acceleration are 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Reference", "LINEAR", "CUBIC", "spline_velocities", "knot_accelerations", "interval_jerk",
           "bezier_mid_velocity", "linear_knot_velocities"]

LINEAR, CUBIC = "linear", "cubic"


# --- formulas shared with the optimiser (numpy arrays or cvxpy expressions) -------------------
def knot_accelerations(p0, p1, v0, v1, h: float):
    """Accelerations at the start and the end of a cubic Hermite interval (a0, a1)."""
    d = (p1 - p0) * (6.0 / h)
    return (d - 4.0 * v0 - 2.0 * v1) / h, (-d + 2.0 * v0 + 4.0 * v1) / h


def interval_jerk(p0, p1, v0, v1, h: float):
    """The constant jerk of a cubic Hermite interval, 6 c3."""
    return (12.0 / h**3) * (p0 - p1) + (6.0 / h**2) * (v0 + v1)


def bezier_mid_velocity(p0, p1, v0, v1, h: float):
    """Middle Bezier control point of the interval's (quadratic) velocity curve."""
    return (3.0 / h) * (p1 - p0) - v0 - v1


# --- numpy -------------------------------------------------------------------------------------
def spline_velocities(pos_m: np.ndarray, h: float, v_start, v_end) -> np.ndarray:
    """Knot velocities (N+1, 2) of the C2 cubic spline through ``pos_m`` (N+1, 2), clamped.

    Continuity of acceleration at interior knot i gives v[i-1] + 4 v[i] + v[i+1] =
    3 (p[i+1] - p[i-1]) / h, a tridiagonal system in the interior velocities.
    """
    p = np.asarray(pos_m, dtype=float)
    n = len(p) - 1
    v = np.empty_like(p)
    v[0], v[-1] = v_start, v_end
    if n >= 2:
        from scipy.linalg import solve_banded  # lazy: 0.8 s of import that linear plans never need

        rhs = 3.0 * (p[2:] - p[:-2]) / h
        rhs[0] -= v[0]
        rhs[-1] -= v[-1]
        k = n - 1
        ab = np.zeros((3, k))
        ab[0, 1:] = 1.0
        ab[1, :] = 4.0
        ab[2, :-1] = 1.0
        v[1:-1] = solve_banded((1, 1), ab, rhs)
    return v


def linear_knot_velocities(pos_m: np.ndarray, h: float) -> np.ndarray:
    """Leg velocities at the knots of the linear interpolant (see the module docstring)."""
    p = np.asarray(pos_m, dtype=float)
    legs = np.diff(p, axis=0) / h
    if len(legs) == 0:
        return np.zeros_like(p)
    return np.vstack([legs[:1], legs])


@dataclass(frozen=True)
class Reference:
    """One UAV's continuous reference: knots at ``t_s`` (N+1,), states (N+1, 2), altitude."""

    kind: str
    t_s: np.ndarray
    pos_m: np.ndarray
    vel_mps: np.ndarray
    alt_m: float

    @classmethod
    def build(cls, kind: str, pos_m, dt_s: float, alt_m: float, v_start=(0.0, 0.0), v_end=(0.0, 0.0)) -> "Reference":
        p = np.asarray(pos_m, dtype=float)
        if kind == CUBIC:
            v = spline_velocities(p, dt_s, np.asarray(v_start, float), np.asarray(v_end, float))
        elif kind == LINEAR:
            v = linear_knot_velocities(p, dt_s)
        else:
            raise ValueError(f"reference kind: got {kind!r}; allowed: {LINEAR!r}, {CUBIC!r}")
        return cls(kind, np.arange(len(p)) * float(dt_s), p, v, float(alt_m))

    @property
    def dt_s(self) -> float:
        return float(self.t_s[1] - self.t_s[0]) if len(self.t_s) > 1 else 1.0

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

    @property
    def boundary_velocities(self) -> tuple[np.ndarray, np.ndarray]:
        """Velocity before t = 0 and after T (linear: hover at both ends)."""
        if self.kind == LINEAR:
            return np.zeros(2), np.zeros(2)
        return self.vel_mps[0], self.vel_mps[-1]

    @property
    def acc_mps2(self) -> np.ndarray:
        """Knot accelerations (N+1, 2): exact and continuous for ``cubic``, 0 for ``linear``."""
        if self.kind == LINEAR or len(self.pos_m) < 2:
            return np.zeros_like(self.pos_m)
        a0, a1 = knot_accelerations(self.pos_m[:-1], self.pos_m[1:], self.vel_mps[:-1], self.vel_mps[1:], self.dt_s)
        return np.vstack([a0, a1[-1:]])

    @property
    def jerk_mps3(self) -> np.ndarray:
        """Per-interval jerk (N, 2) (constant within an interval; 0 for ``linear``)."""
        if self.kind == LINEAR:
            return np.zeros((len(self.pos_m) - 1, 2))
        return interval_jerk(self.pos_m[:-1], self.pos_m[1:], self.vel_mps[:-1], self.vel_mps[1:], self.dt_s)

    def sample(self, t_s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (k, 3) [m, z = altitude], velocity (k, 3) and acceleration (k, 3) at times ``t_s``.

        ``t_s`` is time since t0 (t = n dt at slot n); vectorised over times.
        """
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        h, n = self.dt_s, len(self.pos_m) - 1
        p = np.empty((len(t), 2))
        v = np.empty((len(t), 2))
        a = np.zeros((len(t), 2))
        vb0, vb1 = self.boundary_velocities
        before, after = t < 0.0, t > self.duration_s
        inside = ~(before | after)
        if n == 0:
            inside[:] = False
            before = t <= 0.0
            after = ~before
        i = np.clip(np.floor(t[inside] / h).astype(int), 0, max(n - 1, 0))
        s = t[inside][:, None] - self.t_s[i][:, None]
        p0, p1 = self.pos_m[i], self.pos_m[np.minimum(i + 1, n)]
        if self.kind == LINEAR:
            vel = (p1 - p0) / h
            p[inside], v[inside] = p0 + vel * s, vel
        else:
            v0, v1 = self.vel_mps[i], self.vel_mps[np.minimum(i + 1, n)]
            c2 = (3.0 * (p1 - p0) / h - 2.0 * v0 - v1) / h
            c3 = (2.0 * (p0 - p1) / h + v0 + v1) / h**2
            p[inside] = p0 + v0 * s + c2 * s**2 + c3 * s**3
            v[inside] = v0 + 2.0 * c2 * s + 3.0 * c3 * s**2
            a[inside] = 2.0 * c2 + 6.0 * c3 * s
        p[before] = self.pos_m[0] + vb0 * t[before][:, None]
        v[before] = vb0
        p[after] = self.pos_m[-1] + vb1 * (t[after][:, None] - self.duration_s)
        v[after] = vb1
        z = np.full((len(t), 1), self.alt_m)
        zeros = np.zeros((len(t), 1))
        return np.hstack([p, z]), np.hstack([v, zeros]), np.hstack([a, zeros])
