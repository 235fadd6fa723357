"""The field boundary: a polygon in WGS84 beyond which the pilot stops the vehicle (issue 16).

`load(points, path)` takes the polygon from the pilot's params (`boundary`: [[lat_deg, lon_deg], ...])
or from a GeoJSON file (`boundary_file`: a Polygon, or the first Polygon of a Feature or
FeatureCollection; GeoJSON writes [lon, lat], RFC 7946 §3.1.1; holes are ignored). It is held in a
local east/north plane at its first vertex (a spherical tangent plane with the WGS84 radii of
curvature there: under 1 mm over a 1 km field). `outside(fence, lat, lon, yaw, footprint)` says
whether any corner of the vehicle's footprint (reference point, ahead by `front_m`, behind by
`rear_m`, `half_width_m` either side, all moved `margin_m` further along the heading: the stopping
distance) lies outside. numpy only.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rowpilot.errors import ConfigError

_A = 6378137.0  # WGS84 semi-major axis, m
_E2 = 6.69437999014e-3  # WGS84 first eccentricity squared


@dataclass(frozen=True)
class Fence:
    """A polygon (N, 2) in metres east/north of (lat0_deg, lon0_deg)."""

    lat0_deg: float
    lon0_deg: float
    xy: np.ndarray

    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        lat0 = math.radians(self.lat0_deg)
        w = math.sqrt(1.0 - _E2 * math.sin(lat0) ** 2)
        n_radius, m_radius = _A / w, _A * (1.0 - _E2) / w**3
        return (math.radians(lon_deg - self.lon0_deg) * n_radius * math.cos(lat0),
                math.radians(lat_deg - self.lat0_deg) * m_radius)


def _bad(field: str, problem: str):
    raise ConfigError("pilot", None, field, problem)


def _geojson_ring(path: str) -> list:
    try:
        doc = json.loads(Path(path).read_text())
    except OSError as e:
        _bad("boundary_file", f"cannot read {path}: {e.strerror}")
    except json.JSONDecodeError as e:
        _bad("boundary_file", f"{path}: not JSON ({e.msg}, line {e.lineno})")
    geoms = []
    if isinstance(doc, dict) and doc.get("type") == "FeatureCollection":
        geoms = [f.get("geometry") for f in doc.get("features") or [] if isinstance(f, dict)]
    elif isinstance(doc, dict) and doc.get("type") == "Feature":
        geoms = [doc.get("geometry")]
    elif isinstance(doc, dict):
        geoms = [doc]
    for g in geoms:
        if isinstance(g, dict) and g.get("type") == "Polygon" and g.get("coordinates"):
            return [[float(p[1]), float(p[0])] for p in g["coordinates"][0]]  # [lon, lat] -> [lat, lon]
    _bad("boundary_file", f"{path}: expected a GeoJSON Polygon (or a Feature / FeatureCollection with one)")


def load(points, path: str = "") -> Fence | None:
    """The boundary from `points` ([[lat, lon], ...]) or a GeoJSON file; None when neither is given."""
    if points and path:
        _bad("boundary", "give the boundary as points or as boundary_file, not both")
    if path:
        points, field = _geojson_ring(path), "boundary_file"
    elif points:
        field = "boundary"
    else:
        return None
    pts = [tuple(map(float, p)) for p in points]
    if len(pts) > 1 and pts[0] == pts[-1]:
        pts = pts[:-1]  # a closed ring (GeoJSON's) repeats its first vertex
    if len(pts) < 3 or any(len(p) != 2 or not all(map(math.isfinite, p)) for p in pts):
        _bad(field, f"expected at least 3 [lat_deg, lon_deg] vertices, found {points!r}")
    if any(abs(p[0]) > 90 or abs(p[1]) > 180 for p in pts):
        _bad(field, f"a vertex is not a WGS84 [lat_deg, lon_deg]: {points!r}")
    fence = Fence(pts[0][0], pts[0][1], np.zeros((0, 2)))
    xy = np.array([fence.to_local(la, lo) for la, lo in pts])
    return Fence(pts[0][0], pts[0][1], xy)


def inside(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Even-odd rule: (M,) bool, each of pts (M, 2) inside the polygon (N, 2)."""
    x, y = pts[:, 0:1], pts[:, 1:2]
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    crosses = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return (np.count_nonzero(crosses & (x < xc), axis=1) % 2) == 1


def footprint(x: float, y: float, yaw: float, front_m: float, rear_m: float, half_width_m: float,
              margin_m: float) -> np.ndarray:
    """The footprint's 4 corners (4, 2) moved margin_m ahead along the heading."""
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[front_m + margin_m, half_width_m], [front_m + margin_m, -half_width_m],
                      [-rear_m + margin_m, half_width_m], [-rear_m + margin_m, -half_width_m]])
    return np.stack([x + c * local[:, 0] - s * local[:, 1], y + s * local[:, 0] + c * local[:, 1]], axis=1)


def outside(fence: Fence, lat_deg: float, lon_deg: float, yaw_rad: float, front_m: float, rear_m: float,
            half_width_m: float, margin_m: float) -> bool:
    """True when a corner of the footprint, margin_m further on, lies outside the boundary (yaw: ENU,
    from east counter-clockwise, which is the local plane's up to the meridians' convergence)."""
    x, y = fence.to_local(lat_deg, lon_deg)
    return not bool(np.all(inside(fence.xy, footprint(x, y, yaw_rad, front_m, rear_m, half_width_m, margin_m))))
