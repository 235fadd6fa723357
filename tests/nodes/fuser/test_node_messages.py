"""The fuser's shell adapters against the real message types, and the State message's schema."""
from __future__ import annotations

import math

import msgspec
import numpy as np

from rowpilot.messages import decode, encode, json_schema
from rowpilot.messages.edge import EdgeMsg
from rowpilot.messages.gnss import Fix
from rowpilot.messages.state import STATE_FIELDS, State
from rowpilot.nodes.fuser import fuser
from rowpilot.nodes.fuser.node import gnss_obs, line_obs, to_message
from rowpilot.nodes.fuser.params import FuserParams


def test_edge_message_becomes_a_line_observation_and_none_lines_are_skipped():
    msg = EdgeMsg(stamp_ns=5, state="guidance", quality="ok", lateral_offset_m=3.9, heading_rad=-0.02,
                  confidence=0.8)
    obs = line_obs(msg, "edge")
    assert obs == fuser.LineObs(5, "edge", 3.9, -0.02, 0.8)
    assert line_obs(EdgeMsg(stamp_ns=6, state="detect_start", quality="none", reason="no crop"), "edge") is None


def test_fix_message_keeps_compass_angles_and_gst_sigmas():
    fix = Fix(stamp_ns=1, quality="rtk-fixed", lat_deg=31.0, lon_deg=-83.0, alt_m=64.0, geoid_sep_m=47.5,
              lat_sigma_m=0.012, lon_sigma_m=0.011, speed_mps=0.8, course_rad=math.pi / 2, heading_rad=None)
    obs = gnss_obs(fix)
    assert (obs.sigma_north_m, obs.sigma_east_m, obs.alt_m) == (0.012, 0.011, 111.5)
    assert fuser._yaw_observation(obs, FuserParams())[0] == 0.0  # course 90 deg true = east = ENU yaw 0


def test_state_message_round_trips_with_its_schema():
    p = FuserParams()
    st = fuser.empty(p)
    st, _ = fuser.on_gnss(st, fuser.GnssObs(0, 31.0, -83.0, "rtk-fixed", speed_mps=0.8, course_rad=0.0), p)
    msg = to_message(fuser.output(st, 0, p))
    back = decode(encode(msg), State)
    assert back == msg and len(back.covariance) == len(STATE_FIELDS) ** 2
    P = np.asarray(back.covariance).reshape(5, 5)
    assert np.allclose(P, P.T) and np.all(np.linalg.eigvalsh(P) > 0)
    schema = json_schema(State)
    assert schema["title"] == "State" and "xte_m" in schema["properties"]
    assert back.yaw_rad == msgspec.structs.asdict(back)["yaw_rad"] == math.pi / 2  # course north = ENU 90 deg


def test_rows_message_gives_its_centre_line_and_none_quality_gives_nothing():
    from rowpilot.messages.rows import RowsMsg

    msg = RowsMsg(stamp_ns=7, method="depth-window", quality="good", confidence=0.8, nearest_row_offset_m=0.41,
                  centre_offset_m=-0.05, centre_heading_rad=0.02, heading_rad=0.03, row_spacing_m=0.914)
    obs = line_obs(msg, "rows")
    assert (obs.stamp_ns, obs.lateral_offset_m, obs.heading_rad, obs.confidence) == (7, -0.05, 0.02, 0.8)
    none = RowsMsg(stamp_ns=8, method="depth-window", quality="none", confidence=0.0, reason="bare soil")
    assert line_obs(none, "rows") is None
