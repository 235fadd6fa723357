"""The defaults are the papers' values, section by section."""
from rowpilot.nodes.rows.params import RowsParams

PAPER = {
    # seed 000 §2.2 / seed 001 Table 1
    "dw_src": ((0.65, 0.65), (1.0, 1.0), (0.0, 1.0), (0.40, 0.40)),
    "dw_dst": ((0.75, 0.0), (0.75, 1.0), (0.25, 1.0), (0.25, 0.0)),
    "dw_ref_width_px": 960,
    "dw_percentile": 70.0, "dw_spread_lo": 10.0, "dw_spread_hi": 90.0, "dw_spread_min": 60.0,
    "dw_window_w_px": 100, "dw_window_h_px": 50, "dw_good_pct": 60.0, "dw_none_pct": 100.0,
    # seed 004 §III, §IV-B, §V
    "tgi_threshold": 0.06, "keep_colour": 0.25, "keep_depth": 0.10,
    "theta_res_deg": 0.57, "offset_res_m": 0.01, "spacing_tolerance_m": 0.15,
    "ransac_iterations": 5000, "pattern_algorithm": "pattern-hough", "theta_range_deg": 180.0,
    "min_height_m": 0.0,  # §III-b keeps the highest 10 % whatever their height
    # §III-a segments raw pixels at TGI > 0.06; §IV-C maximises H_P itself
    "colour_index": "tgi", "colour_smooth_px": 0.0, "colour_threshold": "fixed", "hough_score": "support",
    "pattern_refine": "none",
    # seed 002 §2.4
    "cl_roi_height_px": 40, "cl_roi_step_px": 60, "cl_open_sizes": (1, 3, 5),
}


def test_defaults_are_the_papers_values():
    p = RowsParams()
    assert {k: getattr(p, k) for k in PAPER} == PAPER


def test_readme_parameter_table_is_the_dataclass():
    from pathlib import Path

    from rowpilot.nodes.rows.params import markdown_table

    readme = (Path(__file__).resolve().parents[3] / "nodes" / "rows" / "README.md").read_text()
    assert markdown_table() in readme
