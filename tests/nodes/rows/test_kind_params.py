"""Each field kind's `rowpilot eval rows --method auto` parameters (evals/common.py ROWS_AUTO) on
simulated frames: the rows where the simulator put them (seed 004's success bounds), and nothing on bare soil."""
import dataclasses

import numpy as np
import pytest

from rowpilot import sim
from rowpilot.evals.common import ROWS_AUTO, ROWS_RIGS
from rowpilot.evals.rows import score_frame
from rowpilot.nodes.rows.detect import detect
from rowpilot.geometry import Camera
from rowpilot.nodes.rows.params import RowsParams


@pytest.mark.parametrize("kind", sorted(ROWS_AUTO))
def test_auto_parameters_find_the_rows_and_nothing_on_bare_soil(kind):
    chosen, spacing_from = ROWS_AUTO[kind]
    field = sim.make_field(kind, seed=2)
    rig = sim.rig_preset(ROWS_RIGS[kind], 320, 240)
    cam = Camera.from_info(rig.info(0))
    params = dataclasses.replace(RowsParams(**chosen), expected_spacing_m=float(getattr(field.params, spacing_from)))
    x = 15.0
    pose = (x, float(field.row_y0_m[3] + field.row_shift_m(x) + 0.05), np.deg2rad(5.0))
    bgr, depth = sim.render(field, pose, rig, seed=5)
    r, _ = detect(cam, params, bgr=bgr, depth_mm=depth)
    assert r.quality != "none", r.reason
    ang, lat = score_frame(r, sim.truth(field, pose, rig, 0))
    assert np.rad2deg(ang) < 10 and lat < 0.10
    bgr, depth = sim.render(field, (-12.0, 0.0, 0.0), rig, seed=6)  # before the field: bare soil
    r, _ = detect(cam, params, bgr=bgr, depth_mm=depth)
    assert r.quality == "none", r.detail


def test_beet_preset_finds_hard_beet_rows_and_nothing_on_hard_bare_soil():
    # --difficulty hard: colour noise ×2 passes TGI > 0.06 in ~3 % of the soil's pixels, four times the
    # weeds. On this frame the papers' segmentation (TGI > 0.06 raw, best 25 %) takes a spacing of
    # 0.33 m and misses the row by 0.2 m; the preset's smoothed, noise-thresholded index does not.
    chosen, spacing_from = ROWS_AUTO["beet"]
    field = sim.make_field("beet", seed=2, difficulty="hard")
    rig = sim.rig_preset(ROWS_RIGS["beet"], 320, 240)
    cam = Camera.from_info(rig.info(0))
    params = dataclasses.replace(RowsParams(**chosen), expected_spacing_m=float(getattr(field.params, spacing_from)))
    x = 22.0
    pose = (x, float(field.row_y0_m[3] + field.row_shift_m(x) - 0.1), np.deg2rad(-4.0))
    bgr, _ = sim.render(field, pose, rig, seed=5)
    t = sim.truth(field, pose, rig, 0)
    r, _ = detect(cam, params, bgr=bgr)
    ang, lat = score_frame(r, t)
    assert np.rad2deg(ang) < 10 and lat < 0.10
    paper, _ = detect(cam, RowsParams(theta_range_deg=20.0, expected_spacing_m=params.expected_spacing_m), bgr=bgr)
    assert score_frame(paper, t)[1] > lat
    bgr, _ = sim.render(field, (-12.0, 0.0, 0.0), rig, seed=6)
    r, _ = detect(cam, params, bgr=bgr)
    assert r.quality == "none", r.detail
