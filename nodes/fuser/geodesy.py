"""WGS84 geodetic coordinates to and from a local tangent plane (ENU) at a datum.

The fuser works in metres east/north/up of a datum (the first fix, or the `datum_*` params). The
conversion is the exact one through Earth-centred Earth-fixed coordinates (WGS84 ellipsoid, NIMA
TR8350.2 §3), so it stays right however far the rover drives from the datum; the inverse uses
Bowring's closed-form latitude followed by two Newton refinements (sub-micrometre at field scale).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

A_M = 6378137.0  # WGS84 semi-major axis, m
F = 1.0 / 298.257223563  # WGS84 flattening
E2 = F * (2.0 - F)  # first eccentricity squared


def geodetic_to_ecef(lat_deg, lon_deg, alt_m):
    """(lat, lon in degrees, ellipsoidal height in m) -> ECEF x, y, z in metres. Arrays broadcast."""
    lat = np.radians(lat_deg)
    lon = np.radians(lon_deg)
    s = np.sin(lat)
    n = A_M / np.sqrt(1.0 - E2 * s * s)  # prime vertical radius of curvature
    x = (n + alt_m) * np.cos(lat) * np.cos(lon)
    y = (n + alt_m) * np.cos(lat) * np.sin(lon)
    z = (n * (1.0 - E2) + alt_m) * s
    return x, y, z


def ecef_to_geodetic(x, y, z):
    """ECEF metres -> (lat_deg, lon_deg, alt_m)."""
    x, y, z = np.asarray(x, float), np.asarray(y, float), np.asarray(z, float)
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    b = A_M * (1.0 - F)
    ep2 = (A_M * A_M - b * b) / (b * b)
    theta = np.arctan2(z * A_M, p * b)
    lat = np.arctan2(z + ep2 * b * np.sin(theta) ** 3, p - E2 * A_M * np.cos(theta) ** 3)  # Bowring
    for _ in range(2):
        s = np.sin(lat)
        n = A_M / np.sqrt(1.0 - E2 * s * s)
        alt = p / np.cos(lat) - n
        lat = np.arctan2(z, p * (1.0 - E2 * n / (n + alt)))
    s = np.sin(lat)
    n = A_M / np.sqrt(1.0 - E2 * s * s)
    alt = p / np.cos(lat) - n
    return np.degrees(lat), np.degrees(lon), alt


@dataclass(frozen=True)
class Datum:
    """Origin of the local tangent plane."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def _rotation(self) -> np.ndarray:
        """(3, 3) rotation ECEF -> ENU at the datum."""
        lat, lon = np.radians(self.lat_deg), np.radians(self.lon_deg)
        sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
        return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])

    def to_enu(self, lat_deg, lon_deg, alt_m=None):
        """WGS84 -> (east_m, north_m, up_m) relative to this datum; alt defaults to the datum's."""
        alt_m = self.alt_m if alt_m is None else alt_m
        x, y, z = geodetic_to_ecef(lat_deg, lon_deg, alt_m)
        x0, y0, z0 = geodetic_to_ecef(self.lat_deg, self.lon_deg, self.alt_m)
        d = np.stack([np.asarray(x - x0), np.asarray(y - y0), np.asarray(z - z0)])
        enu = np.tensordot(self._rotation(), d, axes=1)
        return enu[0], enu[1], enu[2]

    def to_geodetic(self, east_m, north_m, up_m=0.0):
        """(east_m, north_m, up_m) relative to this datum -> (lat_deg, lon_deg, alt_m)."""
        enu = np.stack(np.broadcast_arrays(np.asarray(east_m, float), np.asarray(north_m, float),
                                           np.asarray(up_m, float)))
        d = np.tensordot(self._rotation().T, enu, axes=1)
        x0, y0, z0 = geodetic_to_ecef(self.lat_deg, self.lon_deg, self.alt_m)
        return ecef_to_geodetic(d[0] + x0, d[1] + y0, d[2] + z0)
