"""Crop-edge candidates: each scan line correlated with a unit step at every delay.

Kneip, Fleischmann, Berns: "Crop edge detection based on stereo vision",
Robotics and Autonomous Systems 123 (2020) 103323. §6, eqs. (4)-(7).

Readings:
- Eq. (4) puts crop (1) before the step and ground (0) after it. Which side of the vehicle the crop
  stands on belongs to the run, so `crop_side` picks the orientation: "left" = crop at larger y
  (larger column j), the model g_d(j) = 1 for j ≥ d; "right" = g_d(j) = 1 for j < d.
- The step is defined over the whole scan line, so every delay d = 1 … gw − 1 (the step between
  columns d − 1 and d) correlates all of the line's cells; the "sample points outside the range of
  the model" that eq. (5) skips are the cells with no height (holes), left out of every sum.
- Eq. (7) puts the edge half a cell beside the centre of the arg-max cell; with the step between two
  columns, that is their common boundary y = oy + d·cw.
- A scan line is invalid when all its cells are crop or all ground (§6), when fewer than
  min_line_cells cells hold a height, or when no step correlates positively (r_max ≤ 0: the crop is
  on the wrong side of every step).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rowpilot.errors import ShapeError
from rowpilot.nodes.edge.params import EdgeParams


@dataclass(frozen=True)
class Candidates:
    """One crop-edge candidate per scan line (grid row), vehicle frame.

    x: (gh,) float64 m, the row centres; y: (gh,) float64 m, the edge (NaN where invalid);
    r_max: (gh,) float64, eq. (5)'s maximum (NaN where invalid); valid: (gh,) bool;
    d: (gh,) int64, the step's column: the edge lies between columns d − 1 and d.
    """

    x: np.ndarray
    y: np.ndarray
    r_max: np.ndarray
    valid: np.ndarray
    d: np.ndarray

    def without(self, drop: np.ndarray) -> "Candidates":
        """The same candidates with the rows in `drop` (gh,) bool made invalid."""
        keep = self.valid & ~drop
        return Candidates(self.x, np.where(keep, self.y, np.nan), np.where(keep, self.r_max, np.nan),
                          keep, self.d)


@dataclass(frozen=True)
class _StepModel:
    G: np.ndarray  # (gw, gw-1) float64: column d-1 is g for the step between columns d-1 and d


_models: dict[tuple[int, str], _StepModel] = {}


def _model(gw: int, crop_side: str) -> _StepModel:
    key = (gw, crop_side)
    if key not in _models:
        j = np.arange(gw)[:, None]
        d = np.arange(1, gw)[None, :]
        G = (j >= d) if crop_side == "left" else (j < d)
        _models[key] = _StepModel(G.astype(np.float64))
    return _models[key]


def step_correlation(labels: np.ndarray, observed: np.ndarray, p: EdgeParams) -> np.ndarray:
    """Eq. (5) for every scan line and delay: r (gh, gw − 1) float64, NaN where undefined.

    labels: (gh, gw) {0, 1} segmentation L(b); observed: (gh, gw) bool, cells holding a height.
    r[m, d − 1] is the Pearson correlation of scan line m with the step between columns d − 1 and d,
    over the observed cells only.
    """
    if labels.shape != observed.shape or labels.shape != (p.gh, p.gw):
        raise ShapeError(f"labels {labels.shape} and observed {observed.shape} must both be "
                         f"({p.gh}, {p.gw})")
    G = _model(p.gw, p.crop_side).G
    M = observed.astype(np.float64)
    S = labels.astype(np.float64) * M
    n = M.sum(axis=1)[:, None]
    s_s = S.sum(axis=1)[:, None]  # Σ S (= Σ S², labels are 0/1)
    s_g = M @ G  # Σ g (= Σ g²)
    s_sg = S @ G  # Σ S·g
    # eq. (5): r = Σ(g − ḡ)(S − S̄) / (√Σ(g − ḡ)² √Σ(S − S̄)²), in sums over the n observed cells
    num = n * s_sg - s_g * s_s
    den = (n * s_g - s_g ** 2) * (n * s_s - s_s ** 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = num / np.sqrt(den)
    r[~(den > 0)] = np.nan
    return r


def scanline_candidates(labels: np.ndarray, observed: np.ndarray, p: EdgeParams) -> Candidates:
    """The crop-edge candidate of every scan line (§6, eqs. 5-7)."""
    r = step_correlation(labels, observed, p)
    n = observed.sum(axis=1)
    n_crop = (labels.astype(bool) & observed).sum(axis=1)
    usable = (n >= p.min_line_cells) & (n_crop > 0) & (n_crop < n)
    r_filled = np.where(np.isnan(r), -np.inf, r)
    d = np.argmax(r_filled, axis=1) + 1  # eq. (6): arg max over the delays
    r_max = r_filled[np.arange(p.gh), d - 1]
    valid = usable & (r_max > 0)
    x = p.ox + (np.arange(p.gh) + 0.5) * p.ch
    # eq. (7): the edge sits half a cell beside the arg-max cell's centre, on the columns' boundary
    y = np.where(valid, p.oy + d * p.cw, np.nan)
    return Candidates(x=x, y=y, r_max=np.where(valid, r_max, np.nan), valid=valid, d=d)


def refine(c: Candidates, crop_fraction: np.ndarray, p: EdgeParams) -> Candidates:
    """Departure (line_method="refined"): move each candidate inside the two cells beside its step.

    crop_fraction: (gh, gw) share of each cell's points above the classes' midpoint this frame
    (NaN where the cell has no point). With crop on the left, the edge lies f_{d-1}·cw to the right
    of the step when the ground-side cell d − 1 holds a share f_{d-1} of crop points, and
    (1 − f_d)·cw to its left when the crop-side cell d lacks some: y = y_step + ((1 − f_d) − f_{d−1})·cw,
    mirrored for crop on the right. A cell without points contributes nothing.
    """
    rows = np.nonzero(c.valid)[0]
    d = c.d[rows]
    f_lo = crop_fraction[rows, d - 1]  # the cell right of the step (smaller y)
    f_hi = crop_fraction[rows, d]  # the cell left of it
    if p.crop_side == "left":  # ground at d − 1, crop at d
        shift = np.nan_to_num(1.0 - f_hi, nan=0.0) - np.nan_to_num(f_lo, nan=0.0)
    else:  # crop at d − 1, ground at d
        shift = np.nan_to_num(f_hi, nan=0.0) - np.nan_to_num(1.0 - f_lo, nan=0.0)
    y = c.y.copy()
    y[rows] = c.y[rows] + shift * p.cw
    return Candidates(c.x, y, c.r_max, c.valid, c.d)
