"""Our CRDA port against the dataset's own baseline: TMGEM's shipped results must score as published."""
import numpy as np
import pytest

from rowpilot.errors import ShapeError
from rowpilot.evals.crbd import read_split
from rowpilot.evals.crda import crda, load_matrix, write_tmg


def _mean_tmgem(crbd_dir, split):
    names = [k for k, s in read_split(crbd_dir).items() if s == split]
    return np.mean([crda(load_matrix(crbd_dir / "TMGEM results" / f"{k}.tmg"),
                         load_matrix(crbd_dir / "GT data" / f"{k}.crp")) for k in names]), len(names)


@pytest.mark.parametrize("split,expected,count", [("test", 0.745, 75), ("train", 0.765, 56)])
def test_crda_port_reproduces_tmgem_baseline(crbd_dir, split, expected, count):
    mean, n = _mean_tmgem(crbd_dir, split)
    assert n == count
    assert abs(mean - expected) < 1e-3


def test_crda_of_ground_truth_itself_is_one_and_a_shift_by_a_row_is_forgiven(crbd_dir):
    gt = load_matrix(crbd_dir / "GT data" / "crop_row_001.crp")
    v0 = 240 - len(gt)
    c, d = np.full(240, np.nan), np.full(240, np.nan)
    c[v0:], d[v0:] = gt[:, 0] + 160, gt[:, 1]
    U = np.stack([c - d, c, c + d], axis=1)
    assert crda(U, gt) == pytest.approx(1.0)
    assert crda(U + d[:, None], gt) == pytest.approx(1.0)  # one row over: CRDA.m's shifts
    # 5 % of the spacing off everywhere: 1 − 0.5² = 0.75 (closed form of the score)
    assert crda(U + 0.05 * d[:, None], gt) == pytest.approx(0.75)


def test_tmg_round_trip_and_shape_errors(tmp_path, crbd_dir):
    U = load_matrix(crbd_dir / "TMGEM results" / "crop_row_001.tmg")
    write_tmg(tmp_path / "x.tmg", U)
    np.testing.assert_allclose(load_matrix(tmp_path / "x.tmg"), U, atol=1e-6)
    with pytest.raises(ShapeError, match=r"\(240, 3\).*\(240, 2\)"):
        crda(U[:, :2], load_matrix(crbd_dir / "GT data" / "crop_row_001.crp"))
