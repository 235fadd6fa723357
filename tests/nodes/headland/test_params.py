"""HeadlandParams: the paper's values stay the defaults; bad values are named; README table current."""
from __future__ import annotations

from pathlib import Path

import pytest

from rowpilot.errors import ConfigError
from rowpilot.nodes.headland.params import HeadlandParams, parameter_table

# (field, value, where in Ren et al. 2025, seed 002)
PAPER = [
    ("row_spacing_m", 1.1, "§2.2: ridge bottom width 1.100 m"),
    ("in_ridge_spacing_m", 0.225, "§2.2: rows offset 0.225 m left and right of the ridge centre"),
    ("input_size_px", 640, "§3.1.1: 640 x 640 input"),
    ("class_id", 0, "§2.3.1: one category, headland"),
    ("detector", "geometric", "issue 9: no trained weights by default"),
    ("roi_height_px", 40, "§2.4.2: each ROI a strip the image's width, 40 px high"),
    ("roi_step_px", 60, "§2.4.2: ROIs shifted at 60-pixel intervals"),
]


@pytest.mark.parametrize("name,value,where", PAPER)
def test_defaults_are_the_papers(name, value, where):
    assert getattr(HeadlandParams(), name) == value, where


@pytest.mark.parametrize("kw,field", [({"detector": "yolo"}, "detector"), ({"turn": "up"}, "turn"),
                                      ({"r_min_m": 0.0}, "r_min_m"), ({"crop_off": 0.5}, "crop_off"),
                                      ({"min_strips": 20}, "min_strips"), ({"detector": "onnx"}, "model_path"),
                                      ({"rows_method": "hough"}, "rows_method"), ({"end_method": "x"}, "end_method"),
                                      ({"after_rule": "x"}, "after_rule")])
def test_bad_values_name_the_field(kw, field):
    with pytest.raises(ConfigError, match=field):
        HeadlandParams(**kw)


def test_readme_parameter_table_is_generated_from_the_dataclass():
    readme = (Path(__file__).resolve().parents[3] / "nodes" / "headland" / "README.md").read_text()
    assert parameter_table() in readme
