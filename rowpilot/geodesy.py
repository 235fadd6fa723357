"""WGS84 geodetic coordinates to and from a local east/north/up frame at a datum: the one geodesy
of the fuser (which reads NMEA) and the simulator (which writes it).

`Datum` is the exact conversion through Earth-centred Earth-fixed coordinates (WGS84 ellipsoid,
NIMA TR8350.2 §3), so it stays right however far the rover drives from the datum; the inverse uses
Bowring's closed-form latitude followed by two Newton refinements (sub-micrometre at field scale).
The fuser works in metres east/north/up of a datum (the first fix, or the `datum_*` params).

`enu_to_geodetic` / `geodetic_to_enu` are the simulator's field frame: a plane with the datum's
meridian and prime-vertical radii of curvature, exact at the datum. Against `Datum` it is off by
1.3 mm within 50 m of the datum, 7 mm within 200 m and 11 cm within 1 km (horizontal; up ignores
the curvature drop d²/2R, 6 mm at 200 m). The simulator's figures (docs/results.md) were measured
with it, so it stays what the simulator writes NMEA with until they are measured again.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

A_M = 6378137.0  # WGS84 semi-major axis, m
F = 1.0 / 298.257223563  # WGS84 flattening
E2 = F * (2.0 - F)  # first eccentricity squared


def radii(lat_deg: float) -> tuple[float, float]:
    """(M, N): meridian and prime-vertical radii of curvature at a latitude, metres."""
    s = math.sin(math.radians(lat_deg))
    w = math.sqrt(1 - E2 * s * s)
    return A_M * (1 - E2) / w ** 3, A_M / w


def enu_to_geodetic(e_m, n_m, u_m, lat0_deg: float, lon0_deg: float, alt0_m: float):
    """(lat_deg, lon_deg, alt_m) of field point (e, n, u) in the simulator's plane; arrays or floats."""
    M, N = radii(lat0_deg)
    lat = lat0_deg + np.degrees(np.asarray(n_m, np.float64) / M)
    lon = lon0_deg + np.degrees(np.asarray(e_m, np.float64) / (N * math.cos(math.radians(lat0_deg))))
    return lat, lon, alt0_m + np.asarray(u_m, np.float64)


def geodetic_to_enu(lat_deg, lon_deg, alt_m, lat0_deg: float, lon0_deg: float, alt0_m: float):
    """Inverse of enu_to_geodetic."""
    M, N = radii(lat0_deg)
    n = np.radians(np.asarray(lat_deg, np.float64) - lat0_deg) * M
    e = np.radians(np.asarray(lon_deg, np.float64) - lon0_deg) * N * math.cos(math.radians(lat0_deg))
    return e, n, np.asarray(alt_m, np.float64) - alt0_m


def yaw_to_heading_deg(yaw_rad: float) -> float:
    """ENU yaw (from east, counter-clockwise) -> true heading (from north, clockwise), [0, 360)."""
    return (90.0 - math.degrees(yaw_rad)) % 360.0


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
