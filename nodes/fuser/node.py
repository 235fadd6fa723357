"""The fuser node: gnss/fix, rows, edge and steer/cmd in; `state` out (see README.md).

Inputs (graph names): fix (required), rows, edge, cmd (each optional: leave it out of the graph and
the fuser runs without it). A state is published after every fix and every vision update.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from rowpilot.errors import ConfigError
from rowpilot.messages.state import State
from rowpilot.nodes.fuser import fuser
from rowpilot.geodesy import Datum
from rowpilot.nodes.fuser.guidance import GuidanceLine
from rowpilot.nodes.fuser.params import FuserParams as Params

VISION_QUALITY = {"good": 1.0, "ok": 1.0, "moderate": 0.5, "held": 0.5, "none": 0.0}


def gnss_obs(msg) -> fuser.GnssObs:
    """rowpilot.messages.gnss.Fix -> GnssObs (ellipsoidal height where the geoid separation is known)."""
    alt = None if msg.alt_m is None else msg.alt_m + (msg.geoid_sep_m or 0.0)
    return fuser.GnssObs(msg.stamp_ns, msg.lat_deg if msg.lat_deg is not None else math.nan,
                         msg.lon_deg if msg.lon_deg is not None else math.nan, msg.quality, alt,
                         msg.lon_sigma_m, msg.lat_sigma_m, msg.speed_mps, msg.course_rad, msg.heading_rad)


def line_obs(msg, source: str) -> fuser.LineObs | None:
    """A rows or edge message -> LineObs; None when it carries no line. The line in the vehicle frame:
    RowsMsg's centre line between the rows (centre_offset_m / centre_heading_rad, the line a rover
    straddling a row follows), EdgeMsg's lateral_offset_m / heading_rad; confidence from
    `confidence` where the message has one (edge: eq. 11 of seed 003), else from its `quality` word."""
    if str(getattr(msg, "quality", "")) == "none":
        return None
    if hasattr(msg, "centre_offset_m"):
        y0 = msg.centre_offset_m
        phi = msg.centre_heading_rad if msg.centre_heading_rad is not None else msg.heading_rad
    else:
        y0, phi = getattr(msg, "lateral_offset_m", None), getattr(msg, "heading_rad", None)
    if y0 is None or phi is None:
        return None
    conf = getattr(msg, "confidence", None)
    if conf is None:
        conf = VISION_QUALITY.get(str(getattr(msg, "quality", "none")), 0.0)
    seen_x = getattr(msg, "seen_x_m", None)
    return fuser.LineObs(msg.stamp_ns, source, float(y0), float(phi), float(conf), float(seen_x or 0.0))


def load_map(path: str, datum: Datum, spacing_m: float) -> GuidanceLine:
    """Row 0 of guidance "map": a JSON list of [lat_deg, lon_deg] (WGS84), in driving order."""
    try:
        pts = json.loads(Path(path).read_text())
        lat = [float(p[0]) for p in pts]
        lon = [float(p[1]) for p in pts]
    except (OSError, ValueError, TypeError, IndexError) as e:
        raise ConfigError(path or "(map_file empty)", None, "fuser.params.map_file",
                          f"expected a JSON list of [lat_deg, lon_deg] points: {e}") from None
    e, n, _ = datum.to_enu(lat, lon)
    return GuidanceLine.from_path(np.stack([e, n], axis=1), spacing_m)


def to_message(out: fuser.Output) -> State:
    return State(
        stamp_ns=out.stamp_ns, datum_lat_deg=out.datum.lat_deg, datum_lon_deg=out.datum.lon_deg,
        datum_alt_m=out.datum.alt_m, x_east_m=float(out.x[0]), y_north_m=float(out.x[1]),
        yaw_rad=float(out.x[2]), speed_mps=float(out.x[3]), yaw_rate_radps=float(out.x[4]),
        lat_deg=out.lat_deg, lon_deg=out.lon_deg, covariance=[float(v) for v in out.P.ravel()],
        guidance=out.guidance, line_east_m=None if out.line_xy is None else out.line_xy[0],
        line_north_m=None if out.line_xy is None else out.line_xy[1], line_yaw_rad=out.line_yaw_rad,
        line_index=out.line_index, xte_m=out.xte_m, xte_sigma_m=out.xte_sigma_m,
        heading_error_rad=out.heading_error_rad, sources=out.sources, gnss_quality=out.gnss_quality,
        valid=out.valid, line_direction=out.line_direction, line_curvature_1pm=out.line_curvature_1pm,
        follow=out.follow, line_xte_m=out.line_xte_m, row_offset_m=out.row_offset_m,
        row_offset_sigma_m=out.row_offset_sigma_m, row_angle_rad=out.row_angle_rad)


def main(node) -> None:
    params = node.params(Params)
    st = fuser.empty(params)
    if params.guidance == "map":
        if st.datum is None:
            raise ConfigError("graph", None, "fuser.params.datum_lat_deg",
                              "guidance 'map' needs datum_lat_deg / datum_lon_deg; found nan")
        st = fuser.with_line(st, load_map(params.map_file, st.datum, params.row_spacing_m))
    names = [n for n in ("fix", "rows", "edge", "cmd") if n in node.spec.inputs]
    shown: dict = {}
    stream = node.inputs(*names)
    if len(names) == 1:  # one input yields bare messages
        stream = ((names[0], m) for m in stream)
    for name, msg in stream:
        if name == "cmd":
            st = fuser.on_command(st, fuser.CommandObs(msg.stamp_ns, msg.speed_mps, msg.curvature_1pm or 0.0,
                                                       getattr(msg, "turns", None), getattr(msg, "mode", "")), params)
            continue
        if name == "fix":
            st, results = fuser.on_gnss(st, gnss_obs(msg), params)
            stamp = msg.stamp_ns
        else:
            obs = line_obs(msg, name)
            if obs is None:
                node.count(f"{name}_no_line")
                continue
            st, _ = fuser.on_line(st, obs, params)
            stamp = max(msg.stamp_ns, st.est.stamp_ns if st.est is not None else 0)
        out = fuser.output(st, stamp, params)
        if out is not None:
            node.publish("state", to_message(out))
        for k, v in st.counters.items():  # the filter's counters (gated, resets, ...) into health
            if v != shown.get(k, 0):
                node.count(k, v - shown.get(k, 0))
                shown[k] = v
