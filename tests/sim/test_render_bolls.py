"""Renderer: white in a cotton frame is bolls, and only bolls.

A height field holds a boll as a dome on a column down to the leaf below it; walls of the canopy
are drawn with its texture displaced. Both used to paint boll white where no boll is: down the
column (5-8 cm below the boll, 13-25 px beside it at 1280x720) and speckled over walls near bolls,
and the boll tracker followed those patches as bolls. Every blob the tracker's threshold finds must
be a boll of the field, centred on its projection.
"""
import sys

import cv2
import numpy as np
import pytest

from rowpilot.sim import Renderer, truth
from rowpilot.sim.pose import as_pose


def _blobs(rgb, m_px=5, low=240):
    """Centroids (N, 2) of the 8-connected blobs of >= m_px pixels with every channel >= low: the
    boll tracker's detection (seed 000 §2.3: 240-255 on R, G and B, contours of >= M pixels)."""
    n, _, st, cen = cv2.connectedComponentsWithStats(cv2.inRange(rgb, (low,) * 3, (255,) * 3), connectivity=8)
    keep = st[1:, cv2.CC_STAT_AREA] >= m_px
    return cen[1:][keep]


def _boll_pixels(field, pose, rig):
    """Every boll of the field projected: (N, 2) centre pixels and (N,) radii in pixels."""
    vehicle = sys.modules["rowpilot.sim.truth"]._to_vehicle
    p = as_pose(pose)
    b = field.bolls
    x, y = vehicle(p.x_m, p.y_m, p.yaw_rad, b.xyz_m[:, 0], b.xyz_m[:, 1])
    uv, z = rig.project(np.stack([x, y, b.xyz_m[:, 2]], 1))
    ok = z > 0.05
    return uv[ok], (b.diameter_m[ok] / 2) * rig.fx / z[ok]


@pytest.mark.parametrize("dx, seed", [(0.0, 1), (0.8, 2)])
def test_every_white_blob_is_a_boll_centred_on_its_projection(cotton, rig_cotton, dx, seed):
    x0, y0, yaw = cotton.start_pose()
    pose = (x0 + dx, y0 + 0.05, yaw + 0.03)
    rgb, _ = Renderer(cotton, rig_cotton).render(pose, seed)       # with noise, as the tracker sees it
    blobs = _blobs(rgb)
    uv, rad = _boll_pixels(cotton, pose, rig_cotton)
    t = truth(cotton, pose, rig_cotton)
    assert len(t.bolls) >= 30 and len(blobs) >= 20
    # nearest boll of the field (a boll half behind a leaf is not in truth's visible list, but its
    # visible half is white): the blob's centroid lies inside that boll's projected disc
    d = np.hypot(blobs[:, None, 0] - uv[None, :, 0], blobs[:, None, 1] - uv[None, :, 1])
    j = d.argmin(1)
    ratio = d[np.arange(len(blobs)), j] / np.maximum(rad[j], 3.0)
    stray = blobs[ratio > 1.0]
    assert stray.size == 0, f"{len(stray)} of {len(blobs)} white blobs lie off every boll: {np.round(stray).tolist()[:8]}"
    # and most blobs are the bolls truth reports visible, within 5 px of their projected centre
    vis = np.array([[b.u_px, b.v_px] for b in t.bolls])
    dv = np.hypot(blobs[:, None, 0] - vis[None, :, 0], blobs[:, None, 1] - vis[None, :, 1]).min(1)
    assert np.mean(dv <= 5.0) >= 0.75, f"only {np.mean(dv <= 5.0):.2f} of the blobs are within 5 px of a visible boll"
