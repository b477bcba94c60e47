"""The emulated vehicle's local-level frame: metres east/north of home on a flat earth, up = height above home.

A real autopilot's local frame is not the tangent plane: PX4 projects latitude/longitude
onto a plane around its reference (``MapProjection``, azimuthal equidistant) and keeps the
vertical as height above home, so a waypoint 1000 km away at 50 m above home is flown
at 50 m, not 78 km below the tangent plane.  This module is that frame for the emulator
(pure math, WGS-84; degrees, metres):

* **vertical**: ``u`` = height above home (MAVLink's relative altitude; AMSL altitude
  minus home's), independent of the horizontal position -- the ground is ``u = 0``
  everywhere (no terrain);
* **horizontal**: ``(e, n)`` of a latitude/longitude is an azimuthal equidistant
  projection around home: the direction is the azimuth of the point seen from home (in
  home's tangent plane) and the length is the arc ``Rg * theta`` (``theta`` the angle at
  the centre of home's Gaussian sphere, radius ``Rg = sqrt(M N)``), so distances from home
  are great-circle distances to within the ellipsoid's flattening (< 0.5 %) and no point
  folds back (|(e, n)| <= pi Rg).  Near home it is home's tangent plane (pymap3d's ENU of
  the point at home's height) to within about ``d^3 / (4 R^2)``: 4e-9 m at 100 m, 4e-6 m
  at 1 km, 4 mm at 10 km.

:meth:`LocalFrame.to_local` is vectorised (mission items, fences, telemetry tracks);
:meth:`LocalFrame.to_global` is scalar pure math (the telemetry hot path: pymap3d costs
~0.5 ms per scalar call), the exact inverse to below 1e-6 m.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["LocalFrame"]

_A = 6378137.0
_F = 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)
_INVERSE_ITERATIONS = 8  # bounded; near home the first guess is already exact to < 1e-9 m
_INVERSE_TOL_M = 1e-7


class LocalFrame:
    """The local-level frame around home (``lat_deg``, ``lon_deg``, ellipsoidal height ``h_m``); module docstring."""

    def __init__(self, lat_deg: float, lon_deg: float, h_m: float):
        self.lat_deg, self.lon_deg, self.h_m = float(lat_deg), float(lon_deg), float(h_m)
        phi, lam = math.radians(self.lat_deg), math.radians(self.lon_deg)
        self._sp, self._cp, self._sl, self._cl = math.sin(phi), math.cos(phi), math.sin(lam), math.cos(lam)
        w = math.sqrt(1.0 - _E2 * self._sp * self._sp)
        n_radius, m_radius = _A / w, _A * (1.0 - _E2) / w ** 3
        self.radius_m = math.sqrt(n_radius * m_radius) + self.h_m  # Gaussian radius at home's height
        self._p0 = _ecef(self._sp, self._cp, self._sl, self._cl, self.h_m)

    # ---------------------------------------------------------------------------------- forward
    def to_local(self, lat_deg, lon_deg):
        """Latitude/longitude (degrees; scalars or arrays) -> (e_m, n_m) of the local frame."""
        if np.ndim(lat_deg) == 0 and np.ndim(lon_deg) == 0:
            return self._to_local_scalar(float(lat_deg), float(lon_deg))
        phi, lam = np.radians(np.asarray(lat_deg, dtype=float)), np.radians(np.asarray(lon_deg, dtype=float))
        sp, cp, sl, cl = np.sin(phi), np.cos(phi), np.sin(lam), np.cos(lam)
        x, y, z = _ecef(sp, cp, sl, cl, self.h_m)
        e1, n1, u1 = self._rotate(x - self._p0[0], y - self._p0[1], z - self._p0[2])
        rho = np.hypot(e1, n1)
        theta = np.arctan2(rho, self.radius_m + u1)
        with np.errstate(invalid="ignore", divide="ignore"):
            scale = np.where(rho > 0.0, self.radius_m * theta / np.where(rho > 0.0, rho, 1.0), 1.0)
        return e1 * scale, n1 * scale

    def _to_local_scalar(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        phi, lam = math.radians(lat_deg), math.radians(lon_deg)
        x, y, z = _ecef(math.sin(phi), math.cos(phi), math.sin(lam), math.cos(lam), self.h_m)
        e1, n1, u1 = self._rotate(x - self._p0[0], y - self._p0[1], z - self._p0[2])
        rho = math.hypot(e1, n1)
        if rho == 0.0:
            return 0.0, 0.0
        scale = self.radius_m * math.atan2(rho, self.radius_m + u1) / rho
        return e1 * scale, n1 * scale

    def _rotate(self, dx, dy, dz):
        """ECEF difference -> home's tangent-plane ENU."""
        sp, cp, sl, cl = self._sp, self._cp, self._sl, self._cl
        return (-sl * dx + cl * dy, -sp * cl * dx - sp * sl * dy + cp * dz, cp * cl * dx + cp * sl * dy + sp * dz)

    # ---------------------------------------------------------------------------------- inverse
    def to_global(self, e_m: float, n_m: float) -> tuple[float, float]:
        """(e_m, n_m) of the local frame -> (lat_deg, lon_deg); scalar, the inverse of :meth:`to_local`.

        A guess on home's Gaussian sphere, corrected by the forward map's residual (at most
        :data:`_INVERSE_ITERATIONS` passes; one near home).
        """
        e_m, n_m = float(e_m), float(n_m)
        ge, gn = e_m, n_m
        lat = lon = 0.0
        for _ in range(_INVERSE_ITERATIONS):
            lat, lon = self._guess(ge, gn)
            fe, fn = self._to_local_scalar(lat, lon)
            re, rn = e_m - fe, n_m - fn
            if abs(re) < _INVERSE_TOL_M and abs(rn) < _INVERSE_TOL_M:
                break
            ge, gn = ge + re, gn + rn
        return lat, lon

    def to_global_array(self, e_m, n_m) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`to_global` for arrays (vectorised; the same guess and correction, all points at once)."""
        e_m, n_m = np.asarray(e_m, dtype=float), np.asarray(n_m, dtype=float)
        ge, gn = e_m.copy(), n_m.copy()
        lat, lon = self._guess_array(ge, gn)
        for _ in range(_INVERSE_ITERATIONS):
            fe, fn = self.to_local(lat, lon) if lat.ndim else self._to_local_scalar(float(lat), float(lon))
            re, rn = e_m - fe, n_m - fn
            if not (np.any(np.abs(re) >= _INVERSE_TOL_M) or np.any(np.abs(rn) >= _INVERSE_TOL_M)):
                break
            ge, gn = ge + re, gn + rn
            lat, lon = self._guess_array(ge, gn)
        return lat, lon

    def _guess_array(self, e_m: np.ndarray, n_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_guess` for arrays."""
        s = np.hypot(e_m, n_m)
        theta = np.minimum(s / self.radius_m, math.pi)
        rho = self.radius_m * np.sin(theta)
        with np.errstate(invalid="ignore", divide="ignore"):
            safe = np.where(s > 0, s, 1.0)
            ue, un = np.where(s > 0, e_m / safe, 0.0), np.where(s > 0, n_m / safe, 0.0)
        e1, n1, u1 = ue * rho, un * rho, self.radius_m * (np.cos(theta) - 1.0)
        sp, cp, sl, cl = self._sp, self._cp, self._sl, self._cl
        x = self._p0[0] - sl * e1 - sp * cl * n1 + cp * cl * u1
        y = self._p0[1] + cl * e1 - sp * sl * n1 + cp * sl * u1
        z = self._p0[2] + cp * n1 + sp * u1
        return _geodetic_array(x, y, z)

    def _guess(self, e_m: float, n_m: float) -> tuple[float, float]:
        """The latitude/longitude below the point at arc (e, n) on home's Gaussian sphere."""
        s = math.hypot(e_m, n_m)
        if s == 0.0:
            return self.lat_deg, self.lon_deg
        theta = min(s / self.radius_m, math.pi)
        rho = self.radius_m * math.sin(theta)
        e1, n1, u1 = e_m / s * rho, n_m / s * rho, self.radius_m * (math.cos(theta) - 1.0)
        sp, cp, sl, cl = self._sp, self._cp, self._sl, self._cl
        x = self._p0[0] - sl * e1 - sp * cl * n1 + cp * cl * u1
        y = self._p0[1] + cl * e1 - sp * sl * n1 + cp * sl * u1
        z = self._p0[2] + cp * n1 + sp * u1
        return _geodetic(x, y, z)

    def horizontal_distance_m(self, a, b) -> float:
        """Distance (m) between two local-frame points (their first two coordinates)."""
        return math.hypot(float(a[0]) - float(b[0]), float(a[1]) - float(b[1]))


def _ecef(sp, cp, sl, cl, h):
    """ECEF of latitude/longitude (given as sines and cosines) at ellipsoidal height ``h`` (numpy or floats)."""
    n = _A / (1.0 - _E2 * sp * sp) ** 0.5
    return (n + h) * cp * cl, (n + h) * cp * sl, (n * (1.0 - _E2) + h) * sp


def _geodetic(x: float, y: float, z: float) -> tuple[float, float]:
    """ECEF -> (lat_deg, lon_deg), WGS-84 (fixed-point iteration; < 1e-12 rad within a few passes)."""
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1.0 - _E2))
    for _ in range(8):
        s = math.sin(lat)
        nn = _A / math.sqrt(1.0 - _E2 * s * s)
        h = p / math.cos(lat) - nn if abs(lat) < 1.5 else z / s - nn * (1.0 - _E2)
        lat = math.atan2(z, p * (1.0 - _E2 * nn / (nn + h)))
    return math.degrees(lat), math.degrees(lon)


def _geodetic_array(x, y, z) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_geodetic` for arrays."""
    x, y, z = np.asarray(x, dtype=float), np.asarray(y, dtype=float), np.asarray(z, dtype=float)
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    lat = np.arctan2(z, p * (1.0 - _E2))
    for _ in range(8):
        s = np.sin(lat)
        nn = _A / np.sqrt(1.0 - _E2 * s * s)
        with np.errstate(invalid="ignore", divide="ignore"):
            h = np.where(np.abs(lat) < 1.5, p / np.cos(lat) - nn, z / s - nn * (1.0 - _E2))
        lat = np.arctan2(z, p * (1.0 - _E2 * nn / (nn + h)))
    return np.degrees(lat), np.degrees(lon)
