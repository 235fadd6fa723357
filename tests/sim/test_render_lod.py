"""Renderer levels of detail: the forward view shows no seam where one meets the next."""
import numpy as np

from rowpilot.sim import Renderer, make_field, rig_preset


def test_no_seam_between_levels_of_detail_in_the_forward_view():
    """seed002-headland looks 1.3-45 m ahead through three levels of detail (texels 4, 16, 64 mm).
    At each band boundary the change from one image row to the next is no larger than between
    the rows around it (before the cross-fade, at 320x240: 1.34x the median at the 64/16 mm seam;
    at 640x480 a 13 % brightness step there and 1.6x at the 16/4 mm one)."""
    field = make_field("soybean", seed=0)
    r = Renderer(field, rig_preset("seed002-headland", 320, 240))
    x0, y0, yaw = field.start_pose()
    rgb, _ = r.render((x0 + 20.0, y0, yaw), 0, ideal=True)
    assert len(r.bands) >= 3
    img = rgb.astype(np.float32)
    step = np.abs(np.diff(img, axis=0)).mean(axis=(1, 2))       # step[i]: row i to row i + 1
    level = img.mean(axis=(1, 2))
    for band in r.bands[1:]:
        i = band.r0 - 1                                           # the last row above the boundary
        around = np.r_[step[i - 12:i - 1], step[i + 2:i + 13]]
        assert step[i] < 1.3 * np.median(around), (band.r0, step[i], np.median(around))
        # and no brightness step: the boundary row pair differs like its neighbours do
        jumps = np.abs(np.diff(level[i - 12:i + 13]))
        assert abs(level[i + 1] - level[i]) <= max(1.5, 2.0 * np.median(jumps)), (band.r0, level[i - 2:i + 4])
