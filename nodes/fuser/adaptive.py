"""Vision measurement noise adapted online, and re-acquisition after a run of refused lines.

Plain numpy functions on small arrays handed in and back (fuser.py keeps them per source in its
`FuserState`). Two questions a refused or surprising vision line raises, answered from the
innovations r = z - h(x) and their predicted covariance H P H' (ekf.UpdateResult.S - R):

1. Is vision noisier than `sigma_vision_*` says? Covariance matching (Mehra 1972, "Approaches to
   adaptive filtering", IEEE TAC 17(5) §IV; Mohamed & Schwarz 1999, J. Geodesy 73, eq. 27:
   E[r r'] = H P H' + R): per component k (lateral, heading) the variance factor lambda_k >= 1 on
   the nominal R_k that makes the window's innovations consistent,

       median_i( r_ik^2 / (HPH'_ik + lambda_k R_ik) ) = median of chi-square(1) = 0.4549,

   in closed form (noise_factors). The median, not the mean, so the outliers a gate exists for (a weed line,
   a neighbouring feature) do not inflate R; the innovations are taken about their window median,
   so a filter that is off (a common bias, question 2) is not mistaken for noise. Innovations of
   refused lines count too: a gate tuned to too small an R refuses exactly the lines that would
   show R is too small.

2. Is the filter off, not vision? `reacquire_factor`: when the last n lines of a source were all
   refused and agree with each other (their spread about their mean is what R predicts, chi-square
   test), the common offset is the filter's error: its covariance on the states the line sees is
   inflated by the fading factor alpha (a fading-memory / strong-tracking filter's, Sorenson &
   Sacks 1971; Zhou & Frank 1996) that makes their mean innovation m an ordinary one,
   m' (alpha HPH' + R)^-1 m = 2 (the mean of chi-square(2)), and the line is then updated as usual.

The same matching serves the receiver's heading (HDT), course and speed over ground, whose noise
NMEA does not report (fuser.py: their windows restart when the fix quality changes).

Shapes: a window is (n, 3 k) rows [r_1..r_k, HPH'_11..HPH'_kk, R_11..R_kk], for vision (n, 6):
[r_y_m, r_phi_rad, hph_y_m2, hph_phi_rad2, R_y_m2, R_phi_rad2];
a refused run is (n, 2 + 4 + 4): r (2), HPH' (2x2, row-major), R (2x2, row-major).
"""
from __future__ import annotations

import numpy as np
from scipy.stats import chi2

MEDIAN_CHI2_1 = float(chi2.ppf(0.5, 1))  # 0.45494


def push(window: np.ndarray | None, row, n_max: int) -> np.ndarray:
    """The window with `row` appended, at most n_max rows kept (the newest). A row with a
    non-finite value is not kept: one inf or nan would make every median of the window nan, and
    the source's noise (so its gate) nan until the filter restarts (issue 20)."""
    row = np.asarray(row, float)[None, :]
    if not np.all(np.isfinite(row)):
        return window if window is not None else row[:0]
    if window is None or len(window) == 0:
        return row
    return np.vstack([window[-(n_max - 1):] if n_max > 1 else window[:0], row])


def noise_factors(window: np.ndarray | None, max_scale: float, min_samples: int) -> tuple[float, ...]:
    """Variance factors in [1, max_scale^2] on the nominal R, one per component, from a (n, 3 k)
    window of rows [r_1..r_k, hph_1..hph_k, R_1..R_k] (module docstring, question 1; vision: k = 2,
    lateral and heading); all 1 below min_samples rows (or with no window).

    Closed form: r_i^2 / (hph_i + lambda R_i) <= m exactly when lambda >= lambda_i =
    (r_i^2 / m - hph_i) / R_i, so the median of the ratios reaches m where half the lambda_i
    lie below lambda: lambda = median_i(lambda_i), m = 0.4549 (chi-square(1)'s median)."""
    if window is None or len(window) < max(min_samples, 1):
        k = 2 if window is None else window.shape[1] // 3
        return (1.0,) * k
    k = window.shape[1] // 3
    r = window[:, :k] - np.median(window[:, :k], axis=0)
    lam = (r * r / MEDIAN_CHI2_1 - np.maximum(window[:, k:2 * k], 0.0)) / np.maximum(window[:, 2 * k:], 1e-30)
    return tuple(float(v) for v in np.clip(np.median(lam, axis=0), 1.0, max_scale**2))


def refused_row(r, S, R) -> np.ndarray:
    """One row of a refused run: innovation r (2,), HPH' = S - R (2, 2), R (2, 2)."""
    S, R = np.asarray(S, float), np.asarray(R, float)
    return np.concatenate([np.asarray(r, float), (S - R).ravel(), R.ravel()])


def reacquire_factor(run: np.ndarray, agree_prob: float = 0.99) -> float | None:
    """The fading factor alpha > 1 for the filter's covariance (module docstring, question 2), or
    None when the refused lines of `run` (n, 10) do not agree with each other (their deviations from
    their mean fail the chi-square(2 (n - 1)) test at agree_prob against R) or need no inflation."""
    n = len(run)
    if n < 2:
        return None
    r = run[:, :2]
    hph = run[:, 2:6].reshape(n, 2, 2).mean(axis=0)
    R = run[:, 6:10].reshape(n, 2, 2).mean(axis=0)
    m = r.mean(axis=0)
    dev = r - m
    spread = float(np.einsum("ij,ij->", dev @ np.linalg.inv(R), dev))
    if spread > chi2.ppf(agree_prob, 2 * (n - 1)):
        return None  # scattered: vision, not the filter (the gate was right)
    target = 2.0  # E[chi-square(2)]

    def d2(alpha: float) -> float:
        return float(m @ np.linalg.solve(alpha * hph + R, m))

    if d2(1.0) <= target:
        return None
    lo, hi = 0.0, 30.0  # log alpha: up to e^30
    if d2(np.exp(hi)) > target:  # R alone refuses the mean: no covariance makes it fit
        return None
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if d2(np.exp(mid)) > target else (lo, mid)
    return float(np.exp(hi))


def inflate(P: np.ndarray, idx, alpha: float) -> np.ndarray:
    """P with the variances of the states idx scaled by alpha and their correlations kept:
    D P D, D = diag(sqrt(alpha) on idx, 1 elsewhere); H D = sqrt(alpha) H when H's columns
    outside idx are zero, so H P' H' = alpha H P H'."""
    d = np.ones(P.shape[0])
    d[list(idx)] = np.sqrt(alpha)
    return P * np.outer(d, d)
