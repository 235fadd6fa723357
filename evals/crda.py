"""Crop Row Detection Accuracy (CRDA), a port of the dataset's `CRDA.m`.

Vidović, Cupec, Hocenski: "Crop row detection by global energy minimization",
Pattern Recognition 55 (2016) 68–86, §4 (the metric) and the Crop Row Benchmark Dataset's CRDA.m
(Vidović and Cupec, June 2015, permissive notice).

The MATLAB loops are written once as array expressions; the arithmetic is the same:
for each shift of the m detected rows against `adjacent_gt_rows` ground-truth rows, the score of an
image row is Σ max(0, 1 − ((u_gt − u) / (σ·d_v))²) over the m rows, averaged over rows and image rows,
and the image's CRDA is the best shift's score.

Reading: CRDA.m takes iShift in −floor(N/m)..floor(N/m) (−3..3 for N = 9, m = 3), which we keep.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from rowpilot.errors import ShapeError

IMG_HEIGHT = 240  # CRDA.m hard-codes the CRBD image size
IMG_WIDTH = 320


def crda(U: np.ndarray, gt_crp: np.ndarray, m: int = 3, sigma: float = 0.1, adjacent_gt_rows: int = 9) -> float:
    """CRDA of one image.

    U: (240, m) float, horizontal pixel coordinates of m adjacent detected rows at each image row.
    gt_crp: (240 − v0, 2) float, (c_v, d_v) per image row from the first row v0 with crops visible:
        c_v = centre row position relative to the image centre, d_v = row spacing, pixels.
    Returns CRDA in [0, 1].
    """
    U = np.asarray(U, dtype=np.float64)
    gt_crp = np.asarray(gt_crp, dtype=np.float64)
    if U.ndim != 2 or U.shape[1] != m:
        raise ShapeError(f"U must be (240, {m}) (one column per evaluated row), found {U.shape}")
    if U.shape[0] != IMG_HEIGHT:
        raise ShapeError(f"U must have {IMG_HEIGHT} image rows as CRDA.m assumes, found {U.shape[0]}")
    if m % 2 == 0:
        raise ValueError(f"m (rows evaluated) must be odd, found {m}")
    if gt_crp.ndim != 2 or gt_crp.shape[1] != 2 or not 0 < gt_crp.shape[0] <= IMG_HEIGHT:
        raise ShapeError(f"GT_CRP must be (n ≤ {IMG_HEIGHT}, 2) of (c_v, d_v), found {gt_crp.shape}")
    half_width = IMG_WIDTH / 2
    n_shift = adjacent_gt_rows // m
    v0 = IMG_HEIGHT - gt_crp.shape[0]
    c_gt, d_gt = gt_crp[:, 0:1], gt_crp[:, 1:2]  # (h, 1)
    i_row = np.arange(-(m - 1) // 2, (m - 1) // 2 + 1)[None, :]  # (1, m)
    u = U[v0:]  # (h, m)
    best = 0.0
    for i_shift in range(-n_shift, n_shift + 1):
        # uGT = cGT(v) + (iShift + iRow)·dGT(v) + halfWidth
        u_gt = c_gt + (i_shift + i_row) * d_gt + half_width
        # distance = 1 − ((uGT − u) / (σ·dGT(v)))², clipped at 0
        score = np.maximum(0.0, 1.0 - ((u_gt - u) / (sigma * d_gt)) ** 2)
        best = max(best, float(score.sum()) / (m * gt_crp.shape[0]))
    return best


def load_matrix(path: Path) -> np.ndarray:
    """A whitespace-separated numeric file (`.crp`, `.tmg`) as MATLAB's `load` reads it."""
    return np.loadtxt(path, dtype=np.float64, ndmin=2)


def write_tmg(path: Path, U: np.ndarray) -> None:
    """Write a (240, 3) result in the format of the dataset's `TMGEM results/*.tmg` (tab after each value)."""
    U = np.asarray(U, dtype=np.float64)
    if U.shape != (IMG_HEIGHT, 3):
        raise ShapeError(f"a .tmg result is ({IMG_HEIGHT}, 3), found {U.shape}")
    Path(path).write_text("".join("".join(f"{x:.6f}\t" for x in row) + "\n" for row in U))
