"""Local ENU metres <-> WGS-84 around the mission's geodetic origin (home), with pymap3d.

Units: metres, degrees, WGS-84.  ``e_m``/``n_m``/``u_m`` are east/north/up of the origin;
``lat_deg``/``lon_deg`` geodetic; ``h_m`` ellipsoidal height; ``alt_rel_m`` height above
the origin (MAVLink frame 3, GLOBAL_RELATIVE_ALT, with home = origin).  ``*_e7`` are
MAVLink's int32 degE7.  All functions take scalars or numpy arrays.

The MAVLink altitude of a point is ``h - origin.alt_m`` (relative to home), not ``u``:
the two differ by d^2 / (2 R), below a millimetre over a 100 m mission area, and
:func:`enu_to_global`/:func:`global_to_enu` are exact inverses either way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d

__all__ = ["Origin", "enu2geodetic", "geodetic2enu", "enu_to_global", "global_to_enu", "deg_to_e7", "e7_to_deg"]


@dataclass(frozen=True)
class Origin:
    """Geodetic origin of the local ENU frame: latitude, longitude (deg), ellipsoidal height (m)."""

    lat_deg: float
    lon_deg: float
    alt_m: float

    @classmethod
    def from_scenario(cls, sc) -> "Origin":
        return cls(float(sc.origin_lat_deg), float(sc.origin_lon_deg), float(sc.origin_alt_m))

    @property
    def lat_e7(self) -> int:
        return int(deg_to_e7(self.lat_deg))

    @property
    def lon_e7(self) -> int:
        return int(deg_to_e7(self.lon_deg))


def enu2geodetic(e_m, n_m, u_m, origin: Origin):
    """ENU metres -> (lat_deg, lon_deg, h_m) around ``origin``."""
    return pymap3d.enu2geodetic(e_m, n_m, u_m, origin.lat_deg, origin.lon_deg, origin.alt_m)


def geodetic2enu(lat_deg, lon_deg, h_m, origin: Origin):
    """(lat_deg, lon_deg, h_m) -> ENU metres (e, n, u) around ``origin``."""
    return pymap3d.geodetic2enu(lat_deg, lon_deg, h_m, origin.lat_deg, origin.lon_deg, origin.alt_m)


def deg_to_e7(deg):
    """Degrees -> int degE7, rounded to nearest (numpy int64 array or scalar)."""
    return np.rint(np.asarray(deg, dtype=float) * 1e7).astype(np.int64)


def e7_to_deg(e7):
    """int degE7 -> degrees."""
    return np.asarray(e7, dtype=np.int64) / 1e7


def enu_to_global(e_m, n_m, u_m, origin: Origin):
    """ENU metres -> (lat_e7, lon_e7, alt_rel_m): what a MISSION_ITEM_INT in frame 3 carries."""
    lat, lon, h = enu2geodetic(e_m, n_m, u_m, origin)
    return deg_to_e7(lat), deg_to_e7(lon), np.asarray(h, dtype=float) - origin.alt_m


def global_to_enu(lat_e7, lon_e7, alt_rel_m, origin: Origin):
    """(lat_e7, lon_e7, alt_rel_m) -> ENU metres (e, n, u); the inverse of :func:`enu_to_global`."""
    return geodetic2enu(e7_to_deg(lat_e7), e7_to_deg(lon_e7), np.asarray(alt_rel_m, dtype=float) + origin.alt_m, origin)
