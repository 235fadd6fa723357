"""The ray march's first hits against a dense reference march on the same height field (issue 3:
"depth at a pixel matches the truth distance").

`march_misses` marches every 1/4-resolution ray of the renderer again in 2 mm steps on the same
bilinear height field and compares first-hit heights. A ray that lands more than 1 cm below the
reference's hit has passed through a surface: a hole in the canopy, depth up to 0.66 m too far.
Those whose chord through the surface is under one texel (4 mm) graze a corner of the bilinear
height field (sub-texel, not resolvable at that texel: ~1.4 % of seed 000's rays); the rest are
errors. The default march (1.5 cm steps sideways growing 20 % an iteration): 33 % of the rays at
640x360 land > 1 cm below (29.7 % errors), 6.6 % > 10 cm (5.2 % errors), 8.5 % > 1 cm above (the
secant over a long step). One-texel steps without growth (Renderer.STEP_TEXELS = 1,
STEP_GROWTH = 1, STEP_MIN_M = 0.002): 0.07 % / 0.01 % errors, but a third of the frame rate, so not
the default yet. Thresholds: 0.5 % errors > 1 cm, 1 % of all rays > 10 cm, 1 % > 1 cm above: well
above what one-texel steps leave, far below the default's figures.
"""
import numpy as np
import pytest

from rowpilot.sim import Renderer
from rowpilot.sim.march import march_misses, reference_hits


def _check(m):
    assert m["error_1cm"] < 0.005, m
    assert m["below_10cm"] < 0.01, m
    assert m["above_1cm"] < 0.01, m       # the secant step lands near the crossing, not above it


@pytest.mark.xfail(strict=True, reason="default march steps over leaf edges (29.7 % of rays > 1 cm "
                   "below, 5.2 % > 10 cm, not sub-texel); the fix (one-texel steps) costs 1/3 of the fps")
def test_default_march_finds_the_first_surface_a_dense_march_finds(cotton, rig_cotton):
    _check(march_misses(Renderer(cotton, rig_cotton), cotton.start_pose()))


def test_one_texel_march_finds_the_first_surface_a_dense_march_finds(cotton, rig_cotton, monkeypatch):
    monkeypatch.setattr(Renderer, "STEP_TEXELS", 1.0)
    monkeypatch.setattr(Renderer, "STEP_GROWTH", 1.0)
    monkeypatch.setattr(Renderer, "STEP_MIN_M", 0.002)
    m = march_misses(Renderer(cotton, rig_cotton), cotton.start_pose())
    assert m["rays"] == (rig_cotton.width // 4) * (rig_cotton.height // 4)
    _check(m)


def test_the_reference_march_hits_a_flat_ground_at_its_height(beet, rig_beet):
    """The oracle itself: seedlings 1-5 cm on flat soil, so nearly every hit is within 5 cm of z = 0
    and none is below the soil's lowest texel."""
    r = Renderer(beet, rig_beet)
    band = r.bands[-1]
    z, chord, down = reference_hits(r, band, beet.start_pose())
    zz = z[down]
    assert np.mean(np.abs(zz) < 0.05) > 0.97
    assert zz.min() >= band.zmin - 0.006
