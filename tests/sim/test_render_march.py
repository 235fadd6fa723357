"""The ray march's first hits against a dense reference march on the same height field (issue 3:
"depth at a pixel matches the truth distance").

`march_misses` marches every 1/4-resolution ray of the renderer again in 2 mm steps on the same
bilinear height field and compares first-hit heights. A ray that lands more than 1 cm below the
reference's hit has passed through a surface: a hole in the canopy, depth up to 0.66 m too far.
Those whose chord through the surface is under one texel (4 mm) graze a corner of the bilinear
height field (sub-texel, not resolvable at that texel: 1.4 % of seed 000's rays); the rest are
errors. With the earlier 1.5 cm steps growing 20 % an iteration, 33 % of seed 000's rays at
1280x720 landed > 1 cm below (29.5 % errors) and 6.6 % > 10 cm (5.2 % errors); with one-texel steps
0.07 % / 0.01 % are errors. The thresholds (0.5 % errors > 1 cm, 1 % of all rays > 10 cm) sit well
above what is left and far below the old figures.
"""
import numpy as np

from rowpilot.sim import Renderer
from rowpilot.sim.render import march_misses, reference_hits


def test_march_finds_the_first_surface_a_dense_march_finds(cotton, rig_cotton):
    m = march_misses(Renderer(cotton, rig_cotton), cotton.start_pose())
    assert m["rays"] == (rig_cotton.width // 4) * (rig_cotton.height // 4)
    assert m["error_1cm"] < 0.005, m
    assert m["below_10cm"] < 0.01, m
    assert m["above_1cm"] < 0.01, m       # the secant step lands near the crossing, not above it


def test_the_reference_march_hits_a_flat_ground_at_its_height(beet, rig_beet):
    """The oracle itself: seedlings 1-5 cm on flat soil, so nearly every hit is within 5 cm of z = 0
    and none is below the soil's lowest texel."""
    r = Renderer(beet, rig_beet)
    band = r.bands[-1]
    pose = beet.start_pose()
    z, chord, down = reference_hits(r, band, pose)
    zz = z[down]
    assert np.mean(np.abs(zz) < 0.05) > 0.97
    assert zz.min() >= band.zmin - 0.006
