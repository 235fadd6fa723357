"""Point cloud, elevation grid map and its EM segmentation.

Kneip, Fleischmann, Berns: "Crop edge detection based on stereo vision",
Robotics and Autonomous Systems 123 (2020) 103323. §3 (point cloud in the vehicle frame:
rowpilot.geometry.cloud_from_depth, the camera model every node shares),
§5 (elevation grid map, median per cell, circular buffer, hole filling), §5.1 (EM, two Gaussians).

Grid convention: cell (i, j) covers x in [ox + i·ch, ox + (i+1)·ch) and y in [oy + j·cw, oy + (j+1)·cw)
of the vehicle frame (x forward, y left, z up); row i = 0 is nearest the vehicle; a grid row is a
§6 scan line across the edge.

Readings:
- §5 "if ... it is not possible to compute a height representative and a cell's buffer consists of
  more than two representatives, one is dropped": we drop the oldest representative on every frame
  a cell goes without one, so a hole is filled from at most the last buffer_size − 1 frames and a cell
  unseen for buffer_size frames is a true hole (no height, excluded from EM). Dropping only while the
  buffer is full would keep two stale heights in a cell for ever, the "lag and distortion" §5 avoids.
- §5.1 EM runs on "all cells holding a representative", the filled holes included.
- Medians are exact up to 0.1 mm: heights are packed into an integer sort key with their cell.
Departure: when the two fitted means are closer than min_separation (no crop in view: the end of the
field, §4's failure case) the crop component of the last mixture that had one is kept and the ground
is one Gaussian over the cells; otherwise EM would split bare ground into two "classes".
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rowpilot.errors import ShapeError
from rowpilot.nodes.edge.params import EdgeParams

_Z_QUANTUM_M = 1e-4  # height quantum of the median sort key
_Z_OFFSET_Q = 1 << 27  # keys hold heights from -13.4 m to +13.4 m


@dataclass(frozen=True)
class CellHeights:
    """The points of one frame sorted into the grid (§5): per-cell medians and the sorted heights.

    median: (gh, gw) float64, NaN where the cell got fewer than min_points points;
    counts: (gh, gw) int64 points per cell. `fraction_above(t)` is the share of each cell's points
    higher than t (m), (gh, gw) float64, NaN where the cell has no point.
    """

    median: np.ndarray
    counts: np.ndarray
    _keys: np.ndarray  # sorted (cell << 28 | quantised height)
    _start: np.ndarray  # (gh·gw,) index of each cell's first key

    def fraction_above(self, t_m: float) -> np.ndarray:
        n_cells = self.counts.size
        zq = int(np.clip(np.rint(t_m / _Z_QUANTUM_M) + _Z_OFFSET_Q, 0, 2 * _Z_OFFSET_Q - 1))
        first_above = np.searchsorted(self._keys, (np.arange(n_cells, dtype=np.int64) << 28) | zq,
                                      side="right")
        c = self.counts.ravel()
        above = self._start + c - first_above
        with np.errstate(invalid="ignore", divide="ignore"):
            f = np.where(c > 0, above / c, np.nan)
        return f.reshape(self.counts.shape)


def cell_heights(points: np.ndarray, p: EdgeParams) -> CellHeights:
    """Sort a cloud into the grid and take each cell's median height (§5).

    points: (N, 3) float, metres, vehicle frame.
    """
    if points.ndim != 2 or points.shape[1] != 3:
        raise ShapeError(f"points must be (N, 3), found {points.shape}")
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    keep = (x >= p.ox) & (x < min(p.x_max, p.ox + p.gh * p.ch)) & (y >= p.oy) & \
           (y < min(p.y_max, p.oy + p.gw * p.cw))
    i = ((x[keep] - p.ox) * (1.0 / p.ch)).astype(np.int64)
    j = ((y[keep] - p.oy) * (1.0 / p.cw)).astype(np.int64)
    np.minimum(i, p.gh - 1, out=i)  # float rounding at the far edge
    np.minimum(j, p.gw - 1, out=j)
    cell = i * p.gw + j
    zq = np.clip(np.rint(z[keep] * (1.0 / _Z_QUANTUM_M)).astype(np.int64) + _Z_OFFSET_Q, 0,
                 2 * _Z_OFFSET_Q - 1)
    key = np.sort((cell << 28) | zq)
    n_cells = p.gh * p.gw
    counts = np.bincount(cell, minlength=n_cells)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    has = counts >= max(p.min_points, 1)
    med = np.full(n_cells, np.nan)
    c, s = counts[has], start[has]
    zs = ((key & ((1 << 28) - 1)) - _Z_OFFSET_Q).astype(np.float64) * _Z_QUANTUM_M
    lo = zs[s + (c - 1) // 2]
    hi = zs[s + c // 2]
    med[has] = 0.5 * (lo + hi)
    return CellHeights(med.reshape(p.gh, p.gw), counts.reshape(p.gh, p.gw), key, start)


def cell_medians(points: np.ndarray, p: EdgeParams) -> tuple[np.ndarray, np.ndarray]:
    """Median height per grid cell (§5): (gh, gw) float64 (NaN where the cell got fewer than
    p.min_points points) and the points per cell (gh, gw) int64. See cell_heights."""
    h = cell_heights(points, p)
    return h.median, h.counts


def update_buffers(buffer: np.ndarray, h_median: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Push this frame's medians into each cell's circular buffer and fill the holes (§5).

    buffer: (K, gh, gw) float64, newest first, NaN = empty slot (K = buffer_size).
    h_median: (gh, gw) float64, NaN where the cell has no representative this frame.
    Returns the new buffer (a new array), the representatives (gh, gw) float64 (this frame's median,
    else the mean of what the buffer still holds, else NaN: a true hole) and the number of holes
    filled from the buffers.
    """
    if buffer.ndim != 3 or buffer.shape[1:] != h_median.shape:
        raise ShapeError(f"buffer must be (K, {h_median.shape[0]}, {h_median.shape[1]}), "
                         f"found {buffer.shape}")
    has = ~np.isnan(h_median)
    new = np.empty_like(buffer)
    # a cell with a new representative: it goes in front, the oldest falls out
    new[0] = np.where(has, h_median, buffer[0])
    new[1:] = np.where(has, buffer[:-1], buffer[1:])
    # a cell without one: the oldest it still holds is dropped (see the module's reading)
    count = np.sum(~np.isnan(buffer), axis=0)
    miss = ~has & (count > 0)
    if np.any(miss):
        ii, jj = np.nonzero(miss)
        kept = buffer[:, ii, jj].copy()
        kept[count[ii, jj] - 1, np.arange(ii.size)] = np.nan
        new[:, ii, jj] = kept
    filled_cells = miss & np.any(~np.isnan(new), axis=0)
    with np.errstate(invalid="ignore"):
        rep = np.where(has, h_median, np.nan)
        if np.any(filled_cells):
            rep[filled_cells] = np.nanmean(new[:, filled_cells], axis=0)
    return new, rep, int(np.count_nonzero(filled_cells))


@dataclass(frozen=True)
class Mixture:
    """θ of §5.1: weights, means (m) and variances (m²) of ground (index 0) and crop (index 1)."""

    pi: tuple[float, float]
    mu: tuple[float, float]
    var: tuple[float, float]
    crop_seen: bool = True  # False when this frame's cells showed no second (crop) class

    @staticmethod
    def initial(p: EdgeParams) -> "Mixture":
        return Mixture((0.5, 0.5), (p.mu_ground0, p.mu_crop0), (p.sigma0 ** 2, p.sigma0 ** 2))

    def log_densities(self, h: np.ndarray) -> np.ndarray:
        """log N(h; μ_k, σ_k²) for both components: (2,) + h.shape."""
        mu = np.asarray(self.mu).reshape((2,) + (1,) * h.ndim)
        var = np.asarray(self.var).reshape((2,) + (1,) * h.ndim)
        return -0.5 * (np.log(2 * np.pi * var) + (h[None] - mu) ** 2 / var)


def em_gmm(h: np.ndarray, prior: Mixture, p: EdgeParams) -> tuple[Mixture, int]:
    """Two-component 1-D Gaussian mixture by EM (§5.1, [29]), warm-started from `prior`.

    h: (N,) float64 heights (m), the cells' representatives; NaN entries are ignored.
    prior: the previous frame's mixture (or Mixture.initial).
    Returns the fitted mixture (ground = the lower mean) and the iterations run.
    """
    h = np.asarray(h, dtype=np.float64).ravel()
    h = h[~np.isnan(h)]
    if h.size < 4:
        return prior, 0
    var_min = p.sigma_min ** 2
    # a prior without a crop class (pi = (1, 0)) would never grow one back
    pi = np.array(prior.pi if prior.crop_seen else (0.5, 0.5), dtype=np.float64)
    mu = np.array(prior.mu, dtype=np.float64)
    var = np.array(prior.var, dtype=np.float64)
    last = -np.inf
    it = 0
    for it in range(1, p.em_iterations + 1):
        # E-step: responsibilities γ_k(h) = π_k N(h; μ_k, σ_k²) / Σ_l π_l N(h; μ_l, σ_l²)
        logp = np.log(np.maximum(pi, 1e-300))[:, None] - 0.5 * (
            np.log(2 * np.pi * var)[:, None] + (h[None] - mu[:, None]) ** 2 / var[:, None])
        top = np.max(logp, axis=0)
        ll = top + np.log(np.sum(np.exp(logp - top), axis=0))
        resp = np.exp(logp - ll)
        # M-step: π_k = N_k / N, μ_k = Σ γ h / N_k, σ_k² = Σ γ (h − μ_k)² / N_k
        nk = np.sum(resp, axis=1) + 1e-12
        pi = nk / h.size
        mu = (resp @ h) / nk
        var = np.maximum(np.sum(resp * (h[None] - mu[:, None]) ** 2, axis=1) / nk, var_min)
        mean_ll = float(np.mean(ll))
        if abs(mean_ll - last) < p.em_tol:
            break
        last = mean_ll
    order = np.argsort(mu)
    pi, mu, var = pi[order], mu[order], var[order]
    if mu[1] - mu[0] < p.min_separation or pi[1] < 1e-3:
        # no crop in view: one Gaussian over the cells is the ground; keep the last crop class
        return Mixture((1.0, 0.0), (float(np.mean(h)), prior.mu[1]),
                       (max(float(np.var(h)), var_min), prior.var[1]), crop_seen=False), it
    return Mixture(tuple(pi.tolist()), tuple(mu.tolist()), tuple(var.tolist())), it
