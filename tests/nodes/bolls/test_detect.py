"""§2.3 detection on hand-made frames whose blobs have known pixel counts and centroids."""
from __future__ import annotations

import numpy as np
import pytest

from rowpilot.errors import ShapeError
from rowpilot.nodes.bolls.detect import detect
from rowpilot.nodes.bolls.params import BollsParams


def frame_with_rects(rects, value=(250, 250, 250), size=(120, 200)):
    img = np.full(size + (3,), (90, 120, 40), np.uint8)
    for x, y, w, h in rects:
        img[y:y + h, x:x + w] = value
    return img


def test_centroid_and_pixel_count_of_each_blob():
    rects = [(10, 10, 4, 3), (50, 20, 7, 5), (100, 60, 1, 9)]
    det = detect(frame_with_rects(rects), BollsParams(M=5))
    got = sorted(zip(det.centroid_px[:, 0].round(6), det.centroid_px[:, 1].round(6), det.pixels))
    want = sorted((x + (w - 1) / 2, y + (h - 1) / 2, w * h) for x, y, w, h in rects)
    assert got == want


@pytest.mark.parametrize("M,kept", [(5, [5, 9, 15, 16]), (15, [15, 16])])
def test_contours_smaller_than_M_are_dropped(M, kept):
    rects = [(10, 10, 2, 2), (30, 10, 5, 1), (50, 10, 3, 3), (70, 10, 5, 3), (90, 10, 4, 4)]  # 4, 5, 9, 15, 16 px
    det = detect(frame_with_rects(rects), BollsParams(M=M))
    assert sorted(det.pixels.tolist()) == kept


def test_threshold_is_240_on_every_channel():
    p = BollsParams()
    assert len(detect(frame_with_rects([(10, 10, 5, 5)], (240, 240, 240)), p)) == 1
    assert len(detect(frame_with_rects([(10, 10, 5, 5)], (239, 255, 255)), p)) == 0
    assert len(detect(frame_with_rects([(10, 10, 5, 5)], (255, 255, 239)), p)) == 0


def test_a_blob_with_a_hole_counts_its_filled_contour():
    img = frame_with_rects([(20, 20, 9, 9)])
    img[23:26, 23:26] = (90, 120, 40)  # a 3x3 dark hole inside
    det = detect(img, BollsParams())
    assert det.pixels.tolist() == [81]
    assert det.centroid_px.tolist() == [[24.0, 24.0]]


def test_grey_frame_is_refused_with_its_shape():
    with pytest.raises(ShapeError, match=r"\(H, W, 3\) uint8, found \(10, 10\) uint8"):
        detect(np.zeros((10, 10), np.uint8), BollsParams())
