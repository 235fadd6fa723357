"""EdgeParams defaults against seed 003 (Kneip, Fleischmann, Berns 2020), section by section."""
import dataclasses

import pytest

from rowpilot.errors import ConfigError
from rowpilot.nodes.edge.params import EdgeParams, parameter_table

# (field, the paper's value, where it says so)
PAPER = [
    ("gh", 50, "§8: gh = 50"),
    ("gw", 75, "§8: gw = 75"),
    ("ch", 0.25, "§8: ch = 0.25 m"),
    ("cw", 0.10, "§8: cw = 0.1 m"),
    ("buffer_size", 3, "§5: circular buffer of capacity three"),
    ("b", 0.8, "§5.2 eq. (3): b = 0.8"),
    ("gamma_cells", 5.0, "§7.2: γ = 5·cw"),
    ("w0", 0.4, "§7.3: w0 = 0.4"),
    ("w1", 0.4, "§7.3: w1 = 0.4"),
    ("w2", 0.2, "§7.3: w2 = 0.2"),
    ("empty_ratio", 0.9, "§7.4: a row is empty when ground exceeds 90 %"),
]


@pytest.mark.parametrize("name, value, where", PAPER, ids=[p[0] for p in PAPER])
def test_default_matches_the_paper(name, value, where):
    assert getattr(EdgeParams(), name) == pytest.approx(value), where


def test_gamma_is_five_cell_widths_and_follows_cw():
    assert EdgeParams().gamma == pytest.approx(0.5)
    assert EdgeParams(cw=0.15).gamma == pytest.approx(0.75)


def test_grid_reaches_the_papers_depth_cut_off():
    # Fig. 4: x_max = 12.5 m of grid (gh·ch) in front of its offset
    p = EdgeParams()
    assert p.gh * p.ch == pytest.approx(12.5)
    assert p.x_max - p.ox == pytest.approx(12.5)
    assert p.y_max - p.oy == pytest.approx(p.gw * p.cw)


def test_first_frame_mixture_comes_from_table_2():
    # Table 2, fields A-D: crop 0.58 0.62 0.42 0.67 m, ground 0.043 0.037 0.046 0.042 m
    p = EdgeParams()
    assert p.mu_crop0 == pytest.approx((0.58 + 0.62 + 0.42 + 0.67) / 4, abs=0.005)
    assert p.mu_ground0 == pytest.approx((0.043 + 0.037 + 0.046 + 0.042) / 4, abs=0.005)
    assert 0.014 <= p.sigma0 <= 0.054


def test_confidence_weights_sum_to_one():
    p = EdgeParams()
    assert p.w0 + p.w1 + p.w2 == pytest.approx(1.0)


@pytest.mark.parametrize("field, value, match", [
    ("b", 1.5, r"EdgeParams: b: expected a number in \(0, 1\], found 1.5"),
    ("gh", 0, r"EdgeParams: gh: expected an integer ≥ 1, found 0"),
    ("crop_side", "up", r"EdgeParams: crop_side: expected one of \('left', 'right'\), found 'up'"),
    ("x_max", 1.0, r"EdgeParams: x_max: expected more than ox = 6.0, found 1.0"),
])
def test_a_bad_value_names_the_field_and_what_was_found(field, value, match):
    with pytest.raises(ConfigError, match=match):
        EdgeParams(**{field: value})


def test_parameter_table_lists_every_field_with_a_source():
    table = parameter_table()
    for f in dataclasses.fields(EdgeParams):
        line = next(l for l in table.splitlines() if l.startswith(f"| `{f.name}` |"))
        assert len(line.split("|")[3].strip()) > 5, f.name
