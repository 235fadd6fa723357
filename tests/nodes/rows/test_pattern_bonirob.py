"""Seed 004's pattern methods on the real BoniRob Kinect frames (three rows of ~1 cm sugar beets)."""
import cv2
import numpy as np
import pytest

from rowpilot.geometry import Camera
from rowpilot.nodes.rows.params import RowsParams
from rowpilot.nodes.rows.pattern import detect_pattern


def kinect_camera() -> Camera:
    # Kinect v2 depth camera (data README: fx = fy ≈ 365, cx ≈ 256, cy ≈ 212), looking straight down
    # from 1.13 m (the sim's bonirob rig), image up = forward: optical x → −y, y → −x, z → −z.
    K = np.array([[365.0, 0, 256], [0, 365.0, 212], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[0, -1, 0], [-1, 0, 0], [0, 0, -1]])
    T[:3, 3] = [0, 0, 1.13]
    return Camera(K, np.zeros(5), T, 512, 424)


def frames(d):
    for i in range(4):
        yield cv2.imread(str(d / "color" / f"color_{i:05d}.png")), cv2.imread(str(d / "depth" / f"depth_{i:05d}.png"), -1)


PARAMS = dict(expected_spacing_m=0.50, map_x_min_m=-1.0, map_x_max_m=1.0, map_y_half_m=1.0)


@pytest.mark.parametrize("algorithm", ["pattern-hough", "ransac"])
def test_pattern_finds_three_parallel_rows_with_one_spacing_across_the_four_frames(bonirob_dir, algorithm):
    params = RowsParams(pattern_algorithm=algorithm, **PARAMS)
    spacings, offsets = [], []
    for bgr, depth in frames(bonirob_dir):
        r = detect_pattern(kinect_camera(), params, bgr=bgr, depth_mm=depth)
        assert r.quality == "good", r.reason
        assert len(r.rows) == 3
        # parallel by construction of the pattern; the rows run along the robot within 5°
        assert abs(np.rad2deg(r.heading_rad)) < 5
        spacings.append(r.spacing_m)
        offsets.append([row.offset_m for row in r.rows])
    # 2 cm = twice the Hough resolution of seed 004 §V
    assert max(spacings) - min(spacings) <= 0.02
    # sugar beet at BoniRob is sown ~0.45–0.50 m apart
    assert 0.44 <= np.mean(spacings) <= 0.52
    # the robot barely moves between the frames: the rows stay put within 2 cm
    assert np.ptp(np.array(offsets), axis=0).max() <= 0.02


def test_pattern_ransac_is_reproducible_with_its_seed(bonirob_dir):
    bgr, depth = next(frames(bonirob_dir))
    a = detect_pattern(kinect_camera(), RowsParams(pattern_algorithm="ransac", seed=3, **PARAMS), bgr=bgr)
    b = detect_pattern(kinect_camera(), RowsParams(pattern_algorithm="ransac", seed=3, **PARAMS), bgr=bgr)
    assert a.detail == b.detail


def test_pattern_on_bare_soil_reports_none(bonirob_dir):
    bgr, _ = next(frames(bonirob_dir))
    soil = np.full_like(bgr, (90, 110, 130))  # brown, TGI < 0.06 everywhere
    r = detect_pattern(kinect_camera(), RowsParams(**PARAMS), bgr=soil)
    assert r.quality == "none" and r.rows == () and "feature" in r.reason
