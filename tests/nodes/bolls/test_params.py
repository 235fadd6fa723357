"""BollsParams against seed 000's values, with the section each comes from."""
from __future__ import annotations

import dataclasses

import pytest

from rowpilot.errors import ConfigError
from rowpilot.nodes.bolls.params import BollsParams

# (field, value in the paper, section)
PAPER = [
    ("rgb_low", 240, "§2.3 'color range/threshold was set to 240-255 in the red, green, and blue channel'"),
    ("rgb_high", 255, "§2.3"),
    ("M", 5, "§2.3 M in {5, 15}; §3.2 M = 5 detected all 65 bolls"),
    ("ransac_threshold_px", 5.0, "§2.4 'inliers threshold ... at least 5 pixels'"),
    ("min_inlier_ratio", 0.2, "§2.4 'assuming only 20% of the features to match'"),
    ("tilt_deg", 81.9, "§2.1, §2.4 'inclined at 81.9 deg from horizontal'"),
    ("fov_v_deg", 54.0, "§2.4 Phi = 54 deg vertically"),
    ("fov_h_deg", 96.0, "§2.4 96 deg horizontally"),
    ("parallax_alpha", 0.0, "§2.4 bolls propagated by the homography alone"),
    ("height_window", 0, "§3.2 'Multiple values obtained were averaged' (all observations)"),
]

# Departures from the paper, each with the reason it is in params.py.
DEPARTURES = {
    "ransac_max_iters": (8, "§2.4 step 3: 8 iterations, set by the CUDA blocks; OpenCV's 4-point RANSAC needs more"),
    "centre_offset_m": (0.0, "§2.4 eq. (7): the height of the surface the camera sees; ours, the centre"),
    "height_gate_m": (0.0, "§2.4 associates by the homography alone; ours also by height"),
    "fragment_px": (0.0, "§2.4: every unmatched detection is a new boll; ours merges split contours"),
    "orb_scale": (1.0, "the paper runs ORB on the whole frame; ours is resized for 30 frames/s on one core"),
    "predict": ("homography", "§2.4 propagates every boll by the homography; ours by the camera motion and its 3-D centre"),
    "merge_m": (0.0, "§2.4: every unmatched detection is a new boll; ours merges bolls tracked twice"),
}


@pytest.mark.parametrize("field,value,section", PAPER)
def test_default_is_the_papers(field, value, section):
    assert getattr(BollsParams(), field) == value, section


def test_departures_are_the_only_fields_with_paper_values_not_kept():
    p = BollsParams()
    for field, (paper, why) in DEPARTURES.items():
        assert getattr(p, field) != paper, f"{field} now equals the paper's value; move it to PAPER ({why})"


def test_every_field_is_paper_departure_or_ours():
    ours = {"orb_features", "orb_fast_threshold", "gate_px", "max_missed", "border_px", "min_matches", "blur_ratio", "sharpness_alpha",
            "jerk_px", "jerk_deg", "jerk_m", "reidentify", "max_scale_change", "max_consecutive_bad", "camera_height_m", "height_method", "eq5_reading",
            "eq7_depth", "depth_percentile", "seed"}
    fields = {f.name for f in dataclasses.fields(BollsParams)}
    assert fields == {f for f, _, _ in PAPER} | set(DEPARTURES) | ours


def test_params_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        BollsParams().M = 15  # type: ignore[misc]


@pytest.mark.parametrize("kwargs,match", [
    ({"rgb_low": 250, "rgb_high": 240}, r"BollsParams: rgb_low: expected 0 <= rgb_low <= rgb_high <= 255, found 250, 240"),
    ({"M": 0}, r"BollsParams: M: expected at least 1 pixel, found 0"),
    ({"height_method": "lidar"}, r"height_method: expected 'extrinsics' or 'eq7', found 'lidar'"),
    ({"eq5_reading": "x"}, r"eq5_reading: expected 'printed' or 'corrected', found 'x'"),
    ({"eq7_depth": "x"}, r"eq7_depth: expected 'z' or 'range'"),
    ({"orb_scale": 2.0}, r"orb_scale: expected 0.05..1.0, found 2.0"),
    ({"parallax_alpha": 1.5}, r"parallax_alpha: expected 0..1, found 1.5"),
    ({"predict": "kalman"}, r"predict: expected 'homography' or 'motion', found 'kalman'"),
    ({"merge_m": -0.01}, r"merge_m: expected >= 0 m, found -0.01"),
])
def test_bad_params_are_refused_naming_the_field(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        BollsParams(**kwargs)


def test_readme_parameter_table_is_the_dataclass():
    from pathlib import Path

    from rowpilot.nodes.bolls.params import markdown_table

    readme = Path(__file__).resolve().parents[3] / "nodes" / "bolls" / "README.md"
    assert markdown_table() in readme.read_text(), "regenerate: python -m rowpilot.nodes.bolls.params"
