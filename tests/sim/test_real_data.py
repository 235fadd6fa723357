"""The simulator against the real frames in ../shared/data (BoniRob Kinect colour and depth)."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from rowpilot.sim import make_field, render, rig_preset

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
KINECT = DATA / "bonirob" / "kinect"


@pytest.mark.skipif(not KINECT.is_dir(), reason=f"{KINECT} (BoniRob Kinect frames) is absent")
def test_beet_soil_and_depth_match_the_bonirob_kinect_frames():
    """The bonirob rig over a beet field: soil colour and its spread, and the median depth, against
    the four real Kinect v2 frames (centre crop: no wheels, no frame of the robot)."""
    real_c = np.concatenate([cv2.imread(str(p))[40:330, 60:480].reshape(-1, 3)
                             for p in sorted((KINECT / "color").glob("*.png"))])
    real_d = np.concatenate([cv2.imread(str(p), cv2.IMREAD_UNCHANGED)[40:330, 60:480].ravel()
                             for p in sorted((KINECT / "depth").glob("*.png"))])
    f = make_field("beet", seed=0)
    rig = rig_preset("bonirob")
    x, y, yaw = f.start_pose()
    rgb, depth = render(f, (x + 2.0, y + 0.2, yaw), rig, seed=4)
    sim_c = rgb[40:330, 60:480].reshape(-1, 3)
    sim_d = depth[40:330, 60:480].ravel()
    # median soil colour within 12 counts per channel, spread (p90 - p10) within 35 %
    assert np.all(np.abs(np.median(sim_c, 0) - np.median(real_c, 0)) < 12), (np.median(sim_c, 0), np.median(real_c, 0))
    spread = lambda c: np.percentile(c, 90, 0) - np.percentile(c, 10, 0)
    assert np.all(np.abs(spread(sim_c) / spread(real_c) - 1) < 0.35), (spread(sim_c), spread(real_c))
    # median range 1.13 m as the real frames' (within 3 cm) and a few per cent holes like them
    assert abs(np.median(sim_d[sim_d > 0]) - np.median(real_d[real_d > 0])) < 30
    assert 0.001 < np.mean(sim_d == 0) < 0.1


@pytest.mark.skipif(not KINECT.is_dir(), reason=f"{KINECT} (BoniRob Kinect frames) is absent")
def test_beet_seedlings_colour_and_cover_match_the_bonirob_kinect_frames():
    """Plant pixels (excess green 2G - R - B > 40) in the real frames and in sim frames of the
    bonirob rig: their median colour within 30 counts per channel, their share of the image within
    a factor of 2 (the real seedlings are light, washed-out green, ~0.6 % of the centre crop)."""
    def plants(ims):
        c = np.concatenate([i[40:330, 60:480].reshape(-1, 3) for i in ims]).astype(int)
        g = c[2 * c[:, 1] - c[:, 0] - c[:, 2] > 40]
        return np.median(g, 0), len(g) / len(c)
    real_med, real_share = plants([cv2.imread(str(p)) for p in sorted((KINECT / "color").glob("*.png"))])
    f = make_field("beet", seed=0)
    rig = rig_preset("bonirob")
    x, y, yaw = f.start_pose()
    sims = [render(f, (x + dx, y + 0.2, yaw), rig, seed=4 + k)[0] for k, dx in enumerate((2.0, 5.0))]
    sim_med, sim_share = plants(sims)
    assert np.all(np.abs(sim_med - real_med) < 30), (sim_med, real_med)
    assert 0.5 < sim_share / real_share < 2.0, (sim_share, real_share)
