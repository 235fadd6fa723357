"""Bayes filter over the elevation grid: each cell's belief in holding crop.

Kneip, Fleischmann, Berns: "Crop edge detection based on stereo vision",
Robotics and Autonomous Systems 123 (2020) 103323. §5.2, eqs. (2) and (3).

Reading of eq. (2): p(C_ij | h^(1:t)) = 1 − 1 / (1 + exp(l_t)) is the sigmoid of a log-odds l_t that
sums, as in an occupancy grid, each frame's evidence: the EM log-likelihood ratio
log N(h_t; μ_crop, σ²_crop) − log N(h_t; μ_ground, σ²_ground) of the cell's representative h_t.
Departures (ours, the paper gives no values): each frame's evidence is clipped to ±evidence_max and
the sum to ±logodds_max, so that the filter remembers "a short time frame" (abstract) and a cell can
change class within a few frames as the vehicle moves; and a height is clamped to [μ_ground, μ_crop]
before its ratio is taken, so that a height beyond the crop mean never counts as ground merely because
the ground Gaussian is the wider one. Cells without a representative keep their log-odds.
"""
from __future__ import annotations

import numpy as np

from rowpilot.errors import ShapeError
from rowpilot.nodes.edge.elevation import Mixture
from rowpilot.nodes.edge.params import EdgeParams


def evidence(rep: np.ndarray, mix: Mixture, p: EdgeParams) -> np.ndarray:
    """Per-cell log-likelihood ratio crop : ground, clipped (gh, gw) float64; 0 where rep is NaN."""
    h = np.clip(np.nan_to_num(rep, nan=mix.mu[0]), mix.mu[0], mix.mu[1])
    logn = mix.log_densities(h)
    e = np.clip(logn[1] - logn[0], -p.evidence_max, p.evidence_max)
    e[np.isnan(rep)] = 0.0
    return e


def bayes_update(logodds: np.ndarray, rep: np.ndarray, mix: Mixture, p: EdgeParams):
    """One Bayes-filter step (§5.2).

    logodds: (gh, gw) float64, the previous log-odds of crop (0 = belief 0.5).
    rep: (gh, gw) float64 representatives (m), NaN = hole.
    mix: this frame's mixture.
    Returns (logodds (new array), belief (gh, gw) in [0, 1], labels (gh, gw) uint8: 1 crop, 0 ground).
    """
    if logodds.shape != rep.shape:
        raise ShapeError(f"logodds {logodds.shape} and representatives {rep.shape} differ")
    l_t = np.clip(logodds + evidence(rep, mix, p), -p.logodds_max, p.logodds_max)
    # eq. (2): p(C | h^(1:t)) = 1 − 1 / (1 + e^(l_t))
    belief = 1.0 - 1.0 / (1.0 + np.exp(l_t))
    # eq. (3): L(b) = 1 where p ≥ b
    labels = (belief >= p.b).astype(np.uint8)
    return l_t, belief, labels
