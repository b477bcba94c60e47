"""The flight around the mission: climb-out transit to the start point and the way back, as references.

A vehicle that boots on the ground (ArduCopter) takes off at its launch spot, then must reach the
plan's start point u[0] hovering before t0, and after T go back to a landing spot.  Those legs are
flown with the same setpoint stream as the mission, so they are references too:

* :class:`Transit` -- a straight line from rest to rest, jerk-limited (ruckig's time-optimal 1-D
  profile along the line, stretched to a given duration), sampled like
  :class:`planner.reference.Reference` (``sample(t) -> pos, vel, acc``, (k, 3) ENU);
* :class:`Timeline` -- consecutive pieces on one clock (mission time: t0 = 0), each active on
  [start, end): hover before the climb-out transit, the transit, the plan's own reference (which
  hovers at u[0] before t0 and at u[N] after T), the transit back, hover at the landing spot;
* :func:`min_separation` -- the closest approach of two timelines (3-D, sampled every 20 ms), so the
  ground station flies nothing around the mission that it has not checked against d_min.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Transit", "Timeline", "Hover", "transit", "min_separation", "TRANSIT_LIMITS"]

#: speed, acceleration, jerk of the legs around the mission (capped by the plan's own limits)
TRANSIT_LIMITS = (5.0, 2.0, 4.0)
_GRID_S = 0.005


@dataclass(frozen=True)
class Hover:
    """Hold ``pos`` (3,) for every t."""

    pos: np.ndarray

    def sample(self, t):
        t = np.atleast_1d(np.asarray(t, float))
        p = np.repeat(np.asarray(self.pos, float).reshape(1, 3), len(t), axis=0)
        return p, np.zeros_like(p), np.zeros_like(p)


@dataclass(frozen=True)
class Transit:
    """A straight rest-to-rest leg from ``p0`` to ``p1`` (3,) starting at ``t_start`` and lasting ``duration_s``."""

    p0: np.ndarray
    p1: np.ndarray
    t_start: float
    duration_s: float
    _s: np.ndarray = field(repr=False, default=None)  # progress along the line on the grid, metres
    _v: np.ndarray = field(repr=False, default=None)
    _a: np.ndarray = field(repr=False, default=None)

    @property
    def t_end(self) -> float:
        return self.t_start + self.duration_s

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(np.asarray(self.p1) - np.asarray(self.p0)))

    def sample(self, t):
        t = np.atleast_1d(np.asarray(t, float))
        u = np.asarray(self.p1, float) - np.asarray(self.p0, float)
        L = float(np.linalg.norm(u))
        k = len(t)
        if L < 1e-9 or self.duration_s <= 0:
            return Hover(self.p0).sample(t) if L < 1e-9 else Hover(self.p1).sample(t)
        d = u / L
        g = np.clip(t - self.t_start, 0.0, self.duration_s)
        grid = np.arange(len(self._s)) * _GRID_S
        s = np.interp(g, grid, self._s)
        inside = (t > self.t_start) & (t < self.t_end)
        v = np.where(inside, np.interp(g, grid, self._v), 0.0)
        a = np.where(inside, np.interp(g, grid, self._a), 0.0)
        pos = np.asarray(self.p0, float) + s[:, None] * d
        return pos.reshape(k, 3), v[:, None] * d, a[:, None] * d


def transit(p0, p1, t_start: float, *, limits=TRANSIT_LIMITS, duration_s: float | None = None) -> Transit:
    """The jerk-limited rest-to-rest leg p0 -> p1 (ruckig), at least ``duration_s`` long (to synchronise two)."""
    from ruckig import InputParameter, Result, Ruckig, Trajectory

    p0, p1 = np.asarray(p0, float).reshape(3), np.asarray(p1, float).reshape(3)
    L = float(np.linalg.norm(p1 - p0))
    if L < 1e-6:
        d = float(duration_s or 0.0)
        n = max(2, int(math.ceil(d / _GRID_S)) + 1)
        return Transit(p0, p1, float(t_start), d, np.zeros(n), np.zeros(n), np.zeros(n))
    v, a, j = (float(x) for x in limits)
    inp = InputParameter(1)
    inp.current_position, inp.target_position = [0.0], [L]
    inp.current_velocity = inp.current_acceleration = inp.target_velocity = inp.target_acceleration = [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v], [a], [j]
    if duration_s is not None:
        inp.minimum_duration = float(duration_s)
    traj = Trajectory(1)
    res = Ruckig(1).calculate(inp, traj)
    if res not in (Result.Working, Result.Finished):
        raise ValueError(f"transit {p0} -> {p1}: ruckig could not plan it ({res})")
    T = float(traj.duration)
    n = int(math.ceil(T / _GRID_S)) + 1
    grid = np.minimum(np.arange(n) * _GRID_S, T)
    s, vv, aa = (np.array(x) for x in zip(*(tuple(c[0] for c in traj.at_time(float(tt))) for tt in grid)))
    return Transit(p0, p1, float(t_start), T, s, vv, aa)


@dataclass(frozen=True)
class Timeline:
    """Pieces ``(start_s, end_s, reference)`` in time order; outside every piece the first piece holds before
    and the last after.  Samples like a Reference (mission time, t0 = 0)."""

    pieces: tuple

    @property
    def start_s(self) -> float:
        return float(self.pieces[0][0])

    @property
    def end_s(self) -> float:
        return float(self.pieces[-1][1])

    @property
    def duration_s(self) -> float:
        return self.end_s

    kind = "timeline"

    def sample(self, t):
        t = np.atleast_1d(np.asarray(t, float))
        pos, vel, acc = (np.zeros((len(t), 3)) for _ in range(3))
        starts = np.array([p[0] for p in self.pieces])
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.pieces) - 1)
        for i in np.unique(idx):
            sel = idx == i
            p, v, a = self.pieces[i][2].sample(t[sel])
            pos[sel], vel[sel], acc[sel] = p, v, a
        return pos, vel, acc


def min_separation(a: Timeline, b: Timeline, t_from: float, t_to: float, step_s: float = 0.02) -> tuple[float, float]:
    """(closest 3-D distance, its time) of two timelines over [t_from, t_to]."""
    t = np.arange(t_from, t_to + step_s / 2, step_s)
    pa, _, _ = a.sample(t)
    pb, _, _ = b.sample(t)
    d = np.linalg.norm(pa - pb, axis=1)
    i = int(np.argmin(d))
    return float(d[i]), float(t[i])
