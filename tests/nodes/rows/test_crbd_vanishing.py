"""The image-space CRBD detector (`vanishing.py`) on real CRBD photos, and its pieces against closed forms."""
import cv2
import numpy as np
import pytest

from rowpilot.evals.crbd import CRBD_PIXEL_ORIGIN_PX, VARIANTS
from rowpilot.evals.crda import crda, load_matrix
from rowpilot.nodes.rows.vanishing import VanishingParams, _whittaker, detect_image_pattern


def _image(crbd_dir, stem):
    path = next(p for p in (crbd_dir / "Images").iterdir() if p.stem == stem)
    return cv2.imread(str(path), cv2.IMREAD_COLOR)


def test_whittaker_keeps_a_line_and_fills_gaps_linearly():
    v = np.arange(50, dtype=np.float64)
    y = 3.0 + 0.5 * v
    w = np.zeros(50)
    w[[10, 20, 30]] = 1.0  # three samples only: the rest (and both ends) is the line through them
    np.testing.assert_allclose(_whittaker(np.where(w > 0, y, 0.0), w, 1e3), y, atol=1e-4)


def test_session1_variant_reproduces_its_per_image_score(crbd_dir):
    """`--variant session1` is the first session's detector: crop_row_001 scored 0.8491 then."""
    params, origin = VARIANTS["session1"]
    assert origin == 0.0
    U = detect_image_pattern(_image(crbd_dir, "crop_row_001"), params).central_rows(320) + origin
    assert crda(U, load_matrix(crbd_dir / "GT data" / "crop_row_001.crp")) == pytest.approx(0.8491, abs=1e-4)


def test_pixel_origin_on_a_picture_drawn_as_create_gt_image_draws_it(crbd_dir):
    """Green rows painted where createGTImage.m paints the ground truth (0-based pixel floor(u)) are found
    half a pixel left of the ground-truth value: adding CRBD_PIXEL_ORIGIN_PX scores higher than not."""
    gt = load_matrix(crbd_dir / "GT data" / "crop_row_089.crp")
    H, W = 240, 320
    img = np.full((H, W, 3), (60, 90, 120), np.uint8)  # brown soil (BGR)
    v0 = H - len(gt)
    for i, (c, d) in enumerate(gt):
        for k in range(-6, 7):
            u = int(np.floor(c + k * d + W / 2))
            half = max(int(0.08 * d), 0)  # rows about 16 % of the spacing wide, centred on pixel u
            lo, hi = max(u - half, 0), min(u + half + 1, W)
            if lo < hi:
                img[v0 + i, lo:hi] = (40, 170, 50)
    U = detect_image_pattern(img, VanishingParams()).central_rows(W)
    assert crda(U + CRBD_PIXEL_ORIGIN_PX, gt) > crda(U, gt) > 0.95
    # the detected rows sit half a pixel left of the ground-truth value (median over rows and image rows)
    c, d = gt[:, 0:1] + W / 2, gt[:, 1:2]
    u = U[v0:]
    k = np.round((u - c) / d)
    assert np.median(u - (c + k * d)) == pytest.approx(-CRBD_PIXEL_ORIGIN_PX, abs=0.2)


@pytest.mark.parametrize("stem,at_least", [("crop_row_089", 0.95), ("crop_row_001", 0.80)])
def test_default_detector_on_train_images(crbd_dir, stem, at_least):
    """Per-image CRDA of `rowpilot eval crbd --split train` (0.9612 and 0.8237), with a margin."""
    params, origin = VARIANTS["default"]
    U = detect_image_pattern(_image(crbd_dir, stem), params).central_rows(320) + origin
    assert crda(U, load_matrix(crbd_dir / "GT data" / f"{stem}.crp")) >= at_least


def test_cross_validation_scores_each_fold_with_the_choice_made_without_it():
    from rowpilot.evals.crbd import cross_validate

    # "lucky" is best on train overall only thanks to one image; chosen without that image, "steady" wins
    table = {f"img{i}": {"steady": 0.8, "lucky": 0.7} for i in range(4)}
    table["img4"] = {"steady": 0.8, "lucky": 1.3}
    mean, per_fold = cross_validate(table, 5)  # leave-one-out
    assert [c for c, _ in per_fold] == ["lucky"] * 4 + ["steady"]
    assert mean == pytest.approx((4 * 0.7 + 0.8) / 5)
    # on every image "lucky" has the better mean (0.82 against 0.80): the held-out figure is below it
    assert mean < np.mean([t["lucky"] for t in table.values()])
    # ties go to the first candidate (the default)
    assert cross_validate({f"i{k}": {"a": 0.5, "b": 0.5} for k in range(3)}, 3)[1][0][0] == "a"
    with pytest.raises(ValueError, match="folds"):
        cross_validate(table, 6)


def test_cv_refuses_the_test_split(crbd_dir, capsys):
    from rowpilot.evals.crbd import main

    assert main([str(crbd_dir), "--cv", "--split", "test"]) == 2
    assert "train images only" in capsys.readouterr().err
