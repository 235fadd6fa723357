"""The truth the headland eval scores against: rowpilot.sim's Field.headland_x_m is where the rows
end as a camera sees them, the far edge of each row's last canopy, median over the rows (see
nodes/headland/README.md). Checked against the field's own rasterised colour map (an independent
path: the rasteriser draws the leaves; headland_x_m reads their list)."""
from __future__ import annotations

import numpy as np
import pytest

from rowpilot.sim import make_field


@pytest.mark.parametrize("seed", [2])
def test_headland_line_is_the_median_of_the_rows_far_canopy_edges_in_the_raster(seed):
    f = make_field("soybean", seed)
    H = f.headland_x_m
    L = f.params.row_length_m
    # soybean: stems stand 0.10-0.16 m before row_length_m, canopies reach 0.05-0.15 m past them
    assert L - 0.12 < H < L
    yr = f.row_y0_m + f.row_shift_m(H)
    pt = f.patch(H - 0.6, yr.min() - 0.2, H + 0.6, yr.max() + 0.2)
    b, g, r = (pt.bgr[..., i].astype(np.float64) for i in range(3))
    green = (g > 1.3 * r) & (g > 1.3 * b)                     # leaves, shaded or lit; soil is red-brown
    xs = pt.x0_m + (np.arange(green.shape[1]) + 0.5) * pt.texel_m
    ys = pt.y0_m + (np.arange(green.shape[0]) + 0.5) * pt.texel_m
    ends = []
    for y0 in yr:
        band = np.abs(ys - y0) <= 0.09
        cols = np.nonzero(green[band].any(axis=0))[0]
        x = xs[cols]
        # the row's run from 0.5 m before the line on, cut at the first 5 cm without green (a weed)
        x = x[x >= H - 0.5]
        cut = np.nonzero(np.diff(x) > 0.05)[0]
        ends.append((x[cut[0]] if cut.size else x[-1]) + pt.texel_m / 2)
    # one texel (4 mm) and a weed or two in a row's band
    assert float(np.median(ends)) == pytest.approx(H, abs=0.012)


def test_harvest_headland_is_the_end_of_the_crop():
    f = make_field("harvest", 1)
    assert f.headland_x_m == f.params.crop_end_x_m
