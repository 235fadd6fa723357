"""Field frame (ENU, metres) <-> WGS84 geodetic, around a datum.

Local tangent plane with the datum's meridian and prime-vertical radii of curvature: exact at the
datum, below 1 mm horizontal error within 1 km (the fields are ≤ a few hundred metres). Up is
height above the ellipsoid minus the datum's; the curvature drop (d²/2R, 8 cm at 1 km) is ignored.
"""
from __future__ import annotations

import math

import numpy as np

WGS84_A = 6378137.0
WGS84_F = 1 / 298.257223563
WGS84_E2 = WGS84_F * (2 - WGS84_F)


def radii(lat_deg: float) -> tuple[float, float]:
    """(M, N): meridian and prime-vertical radii of curvature at a latitude, metres."""
    s = math.sin(math.radians(lat_deg))
    w = math.sqrt(1 - WGS84_E2 * s * s)
    return WGS84_A * (1 - WGS84_E2) / w ** 3, WGS84_A / w


def enu_to_geodetic(e_m, n_m, u_m, lat0_deg: float, lon0_deg: float, alt0_m: float):
    """(lat_deg, lon_deg, alt_m) of field point (e, n, u); arrays or floats."""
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
