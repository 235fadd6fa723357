"""The geometric detector on rendered soybean frames (rowpilot.sim ground truth), and seed 003's
machine over frames."""
from __future__ import annotations

import math

import numpy as np
import pytest

from rowpilot.errors import ShapeError
from rowpilot.evals.common import headland_rig
from rowpilot.nodes.headland.detect import Calib, Detection, HeadlandTrack, detect, track_step
from rowpilot.nodes.headland.params import HeadlandParams
from rowpilot.sim import make_field, render, truth


@pytest.fixture(scope="module")
def scene():
    # the seed002 lens pitched 37 deg (0.96-11.6 m): the eval's preset (30 deg) sees 45 m of field and
    # costs ~10x the rendering; the detector is the same
    field = make_field("soybean", 2)
    rig = headland_rig(37.0)
    return field, rig, Calib.from_info(rig.info(0)), {}


def frame(field, rig, d_cam_m, dy=0.04, yaw_deg=1.0, seed=3, cache=None):
    key = (d_cam_m, rig.name, rig.T_vehicle_camera)
    if cache is not None and key in cache:
        return cache[key]
    X = field.headland_x_m - rig.T()[0, 3] - d_cam_m
    pose = (X, float(field.row_shift_m(X)) + dy, float(np.arctan(field.row_slope(X))) + math.radians(yaw_deg))
    bgr, depth = render(field, pose, rig, seed=seed)
    out = bgr, depth, truth(field, pose, rig)
    if cache is not None:
        cache[key] = out
    return out


# seed 002 §3.1.5: the paper's error bounds (2 % within 3 m, 4 % at 3-7 m) hold for every frame here
@pytest.mark.parametrize("d_cam,bound", [(1.6, 0.02), (6.0, 0.04)])
def test_row_end_distance_position_and_rows_against_the_simulators_truth(scene, d_cam, bound):
    field, rig, calib, cache = scene
    bgr, depth, t = frame(field, rig, d_cam, cache=cache)
    det = detect(bgr, depth, calib)
    assert det.detected, det.reason
    cam_x = rig.T()[0, 3]
    # the truth is Field.headland_x_m: the rows' far canopy edge (median over the rows)
    assert abs(det.distance_m - t.headland_distance_m) <= bound * (t.headland_distance_m - cam_x)
    assert det.p_vehicle[0] == pytest.approx(det.distance_m - det.p_vehicle[1] * math.tan(det.rows.heading_rad))
    assert 0.0 < det.p_vehicle[2] < 0.7                       # on the plants on the ridge
    # the rows: heading within 0.5 deg, the followed row's offset within 3 cm
    assert math.degrees(det.rows.heading_rad) == pytest.approx(math.degrees(t.nearest_row_heading_rad), abs=0.5)
    assert det.rows.offset_m == pytest.approx(t.nearest_row_offset_m, abs=0.03)
    assert 0.2 < det.confidence <= 1.0


def test_the_bands_ends_alone_land_short_near_the_vehicle(scene):
    """end_method="bands" (the scan-line ends without the rows' own ends) stays selectable; 1.6 m
    ahead it lands more than 1.5 % short, where the rows' ends keep within 1 % (tall plants in
    front hide the last canopy from the bands' last scan lines)."""
    field, rig, calib, cache = scene
    bgr, depth, t = frame(field, rig, 1.6, cache=cache)
    det = detect(bgr, depth, calib, HeadlandParams(end_method="bands"))
    assert det.detected, det.reason
    assert det.distance_m - t.headland_distance_m < -0.015 * 1.6


def test_the_papers_per_contour_line_fit_is_selectable_and_within_its_error(scene):
    """rows_method="contours": seed 002 §2.4.2-2.4.3 as printed. Its heading error stays within the
    paper's own maximum (7 deg, §3.2.3); the profile's (ours) within 0.5 deg (the test above)."""
    field, rig, calib, cache = scene
    bgr, depth, t = frame(field, rig, 6.0, cache=cache)
    det = detect(bgr, depth, calib, HeadlandParams(rows_method="contours"))
    assert det.detected, det.reason
    assert det.rows.n >= 2 and len(det.rows.centres_m) == det.rows.n
    assert abs(math.degrees(det.rows.heading_rad - t.nearest_row_heading_rad)) <= 7.0


def test_no_headland_when_the_rows_run_out_of_view(scene):
    # the seed002 lens pitched 37 deg sees the ground to 11.6 m: a row end 20 m ahead is out of view
    field, rig, calib, cache = scene
    bgr, depth, _ = frame(field, rig, 20.0, cache=cache)
    det = detect(bgr, depth, calib)
    assert not det.detected and det.reason and det.distance_m is None and det.rows_seen


def test_bad_input_raises_with_both_shapes(scene):
    _, _, calib, _ = scene
    with pytest.raises(ShapeError, match="uint16"):
        detect(np.zeros((480, 640, 3), np.uint8), np.zeros((480, 640), np.float32), calib)
    with pytest.raises(ShapeError, match="same size"):
        detect(np.zeros((240, 320, 3), np.uint8), np.zeros((240, 320), np.uint16), calib)


def test_confirmation_and_seed_003_states_over_frames():
    p = HeadlandParams(confirm_frames=2)
    seen = Detection(True, distance_m=5.0, rows_seen=True)
    miss = Detection(False, reason="x", rows_seen=True)
    empty = Detection(False, reason="x", rows_seen=False)
    tr = HeadlandTrack.empty()
    tr, ok1 = track_step(tr, seen, p)
    tr, ok2 = track_step(tr, seen, p)
    assert (ok1, ok2) == (False, True) and tr.machine.state == "guidance"
    tr, ok3 = track_step(tr, miss, p)
    assert not ok3
    for _ in range(2):
        tr, _ = track_step(tr, empty, p)
    assert tr.machine.state == "end"
