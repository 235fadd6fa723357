"""The three methods on simulated frames, where the simulator knows where the rows are."""
import numpy as np
import pytest

from rowpilot import sim
from rowpilot.evals.rows import score_frame
from rowpilot.nodes.rows.detect import detect
from rowpilot.geometry import Camera
from rowpilot.nodes.rows.params import RowsParams

pytestmark = pytest.mark.slow  # each renders a simulated field (~10 s on a loaded 2-core machine)


def _frame(kind, rig, pose_fn, w=640, h=360):
    field = sim.make_field(kind, seed=1)
    r = sim.rig_preset(rig, w, h)
    pose = pose_fn(field)
    rgb, depth = sim.render(field, pose, r, seed=3)
    return field, Camera.from_info(r.info(0)), rgb, depth, sim.truth(field, pose, r, 0)


def _in_row(field, x=20.0, k=3, dy=0.1, yaw=0.05):
    return (x, float(field.row_y0_m[k] + field.row_shift_m(x) + dy), yaw)


def test_depth_window_reports_none_on_bare_soil():
    field, cam, rgb, depth, t = _frame("cotton", "seed000", lambda f: (-12.0, 0.0, 0.0))
    r, _ = detect(cam, RowsParams(method="depth-window"), depth_mm=depth)
    assert r.quality == "none" and r.rows == () and r.reason


def test_pattern_hough_meets_seed_004s_success_bounds_on_simulated_beet():
    field, cam, rgb, depth, t = _frame("beet", "seed004", _in_row)
    r, _ = detect(cam, RowsParams(expected_spacing_m=field.row_spacing_m), bgr=rgb)
    ang, lat = score_frame(r, t)
    assert r.quality == "good"
    assert np.rad2deg(ang) < 10 and lat < 0.10
    assert r.spacing_m == pytest.approx(field.row_spacing_m, abs=0.02)


def test_pattern_reports_none_past_the_field_end():
    field, cam, rgb, depth, t = _frame("beet", "seed004", lambda f: (f.params.row_length_m + 12.0, 0.0, 0.0))
    r, _ = detect(cam, RowsParams(expected_spacing_m=field.row_spacing_m), bgr=rgb)
    assert r.quality == "none"


def test_centreline_finds_the_soybean_rows_ahead():
    field, cam, rgb, depth, t = _frame("soybean", "seed002", _in_row)
    r, _ = detect(cam, RowsParams(method="centreline"), bgr=rgb)
    assert r.quality in ("good", "moderate")
    ang, lat = score_frame(r, t)
    assert np.rad2deg(ang) < 10 and lat < 0.10
