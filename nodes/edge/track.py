"""One frame of the crop-edge estimator: `track, edge = step(track, cloud, params)`.

Kneip, Fleischmann, Berns: "Crop edge detection based on stereo vision",
Robotics and Autonomous Systems 123 (2020) 103323, Fig. 2: point cloud → elevation grid (§5) → EM
(§5.1) → Bayes filter (§5.2) → candidates (§6) → gate (§7.2) → Huber line (§7.1) → EWMA (eq. 9) →
confidence (§7.3); start/end of crop (§7.4) on the same labels.

Departure (ours, the paper gives none): after reacquire_frames frames in a row without a line, the
prediction is dropped, so the gate opens and a new edge can be taken up (the tramline of §8's
second field, where the paper's detector moved to the new edge within 30 frames).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rowpilot.errors import ShapeError
from rowpilot.nodes.edge.belief import bayes_update
from rowpilot.nodes.edge.candidates import Candidates, refine, scanline_candidates
from rowpilot.nodes.edge.elevation import Mixture, cell_heights, em_gmm, update_buffers
from rowpilot.nodes.edge.line import (Confidence, Line, confidence, ewma, fit_covariance, gate,
                                     huber_line, kalman)
from rowpilot.nodes.edge.params import EdgeParams
from rowpilot.nodes.edge.states import CropExtent, Machine, advance, crop_extent, row_status


@dataclass(frozen=True)
class EdgeTrack:
    """What the estimator carries from one frame to the next. Never changed in place."""

    buffer: np.ndarray  # (buffer_size, gh, gw) float64, each cell's last representatives, newest first
    logodds: np.ndarray  # (gh, gw) float64, Bayes-filter log-odds of crop
    mixture: Mixture  # θ of the previous frame (warm start of EM)
    line: Line | None = None  # Y_{t-1}, the smoothed line
    line_cov: np.ndarray | None = None  # (2, 2) its covariance (smoothing="kalman")
    line_ok: bool = False  # the last fit behind `line` had quality "ok"
    misses: int = 0  # frames in a row without a fitted line
    machine: Machine = field(default_factory=Machine)
    frames: int = 0

    @staticmethod
    def empty(p: EdgeParams) -> "EdgeTrack":
        return EdgeTrack(buffer=np.full((p.buffer_size, p.gh, p.gw), np.nan),
                         logodds=np.zeros((p.gh, p.gw)), mixture=Mixture.initial(p))


@dataclass(frozen=True)
class Edge:
    """One frame's result. `line` is None when quality == "none" (see `reason`)."""

    state: str
    quality: str
    reason: str
    line: Line | None
    line_cov: np.ndarray | None  # (2, 2) covariance of (b, m) of `line`
    mixture: Mixture
    confidence: Confidence
    candidates: Candidates
    inlier: np.ndarray  # (gh,) bool: valid candidates that passed the gate
    extent: CropExtent
    labels: np.ndarray  # (gh, gw) uint8 segmentation L(b)
    observed: np.ndarray  # (gh, gw) bool, cells holding a height
    filled_cells: int
    holes: int
    em_iterations: int

    def to_message(self, stamp_ns: int):
        from rowpilot.messages.edge import EdgeMsg

        c = self.candidates
        crop_seen = self.mixture.crop_seen
        return EdgeMsg(
            stamp_ns=int(stamp_ns), state=self.state, quality=self.quality, reason=self.reason,
            lateral_offset_m=None if self.line is None else self.line.b,
            heading_rad=None if self.line is None else self.line.heading_rad,
            lateral_offset_std_m=None if self.line_cov is None else float(np.sqrt(self.line_cov[0, 0])),
            heading_std_rad=None if self.line_cov is None or self.line is None else
            float(np.sqrt(self.line_cov[1, 1]) / (1.0 + self.line.m ** 2)),
            crop_height_m=float(self.mixture.mu[1]) if crop_seen else None,
            ground_height_m=float(self.mixture.mu[0]),
            confidence=self.confidence.total,
            confidence_model_compliance=self.confidence.model_compliance,
            confidence_correlation=self.confidence.correlation,
            confidence_valid=self.confidence.valid,
            crop_start_x_m=self.extent.start_x, crop_end_x_m=self.extent.end_x,
            candidates_x_m=c.x[c.valid].tolist(), candidates_y_m=c.y[c.valid].tolist(),
            candidates_inlier=self.inlier[c.valid].tolist(),
            filled_cells=self.filled_cells, holes=self.holes)


def step(track: EdgeTrack, cloud: np.ndarray, p: EdgeParams) -> tuple[EdgeTrack, Edge]:
    """One frame. cloud: (N, 3) float, metres, vehicle frame (see rowpilot.geometry.cloud_from_depth)."""
    if track.buffer.shape != (p.buffer_size, p.gh, p.gw):
        raise ShapeError(f"track was made for a ({track.buffer.shape}) buffer, params want "
                         f"({p.buffer_size}, {p.gh}, {p.gw}): build it with EdgeTrack.empty(params)")
    # §5: medians, buffers, holes
    heights = cell_heights(cloud, p)
    buffer, rep, filled = update_buffers(track.buffer, heights.median)
    observed = ~np.isnan(rep)
    holes = int(observed.size - np.count_nonzero(observed))
    # §5.1 EM, warm-started; §5.2 Bayes filter
    mixture, em_iterations = em_gmm(rep[observed], track.mixture, p)
    logodds, _, labels = bayes_update(track.logodds, rep, mixture, p)
    # §7.4 start / end of crop
    crop_like = labels
    if p.end_sigmas > 0 and mixture.crop_seen:
        # ours: for the rows' emptiness a crop cell must also stand near the crop class's height
        tall = rep >= mixture.mu[1] - p.end_sigmas * np.sqrt(mixture.var[1])
        crop_like = (labels.astype(bool) & tall).astype(np.uint8)
    extent = crop_extent(row_status(crop_like, observed, p), p)
    machine = advance(track.machine, extent, p)
    # §6 candidates, §7.2 gate against the prediction Y_{t-1}
    cand = scanline_candidates(labels, observed, p)
    if extent.end_x is not None and p.end_margin > 0:
        # departure: the crop's far end smears into the rows behind it; their candidates go
        cand = cand.without(cand.x > extent.end_x - p.end_margin)
    if p.line_method == "refined" and mixture.crop_seen:
        level = mixture.mu[0] + p.refine_level * (mixture.mu[1] - mixture.mu[0])
        cand = refine(cand, heights.fraction_above(level), p)
    inlier = cand.valid.copy()
    inlier[cand.valid] = gate(cand.x[cand.valid], cand.y[cand.valid], track.line, p.gamma)
    fitted: Line | None = None
    reason = ""
    if not mixture.crop_seen:
        reason = "no crop class in the elevation grid"
    elif np.count_nonzero(inlier) < p.min_candidates:
        reason = (f"{np.count_nonzero(inlier)} crop-edge candidates in the gate "
                  f"({np.count_nonzero(cand.valid)} valid), need {p.min_candidates}")
    else:
        # §7.1 Huber line by IRLS
        fitted, w = huber_line(cand.x[inlier], cand.y[inlier], p.huber_k, p.huber_iterations,
                               p.scale_min)
    if fitted is not None:
        R = fit_covariance(cand.x[inlier], cand.y[inlier], fitted, w, p.scale_min)
        if p.smoothing == "kalman":
            Q = np.diag([p.q_offset ** 2, p.q_slope ** 2])
            smoothed, line_cov = kalman(track.line, track.line_cov, fitted, R, Q)
        else:
            smoothed, line_cov = ewma(track.line, fitted, p.beta), R  # eq. (9); R: this fit's
        reference = track.line if track.line is not None else fitted
        conf = confidence(cand.x[inlier], cand.y[inlier], cand.r_max[inlier], reference, p.gh,
                          p.gamma, (p.w0, p.w1, p.w2))
        misses = 0
        # ours: a line the paper's own confidence (eq. 11) rates low goes out flagged "low"
        quality = "ok" if conf.total >= p.min_confidence else "low"
        if quality == "low":
            reason = f"confidence {conf.total:.2f} below min_confidence {p.min_confidence}"
    else:
        misses = track.misses + 1
        smoothed = track.line if misses < p.reacquire_frames else None
        line_cov = None if smoothed is None else track.line_cov
        conf = Confidence(0.0, 0.0, 0.0, 0.0)
        # a held line is as good as the last fit behind it
        quality = "none" if smoothed is None else ("held" if track.line_ok else "low")
    line_ok = (quality == "ok") if fitted is not None else (track.line_ok and smoothed is not None)
    new_track = EdgeTrack(buffer=buffer, logodds=logodds, mixture=mixture, line=smoothed, line_cov=line_cov,
                          line_ok=line_ok,
                          misses=misses, machine=machine, frames=track.frames + 1)
    edge = Edge(state=machine.state, quality=quality, reason=reason, line=smoothed, line_cov=line_cov,
                mixture=mixture,
                confidence=conf, candidates=cand, inlier=inlier, extent=extent, labels=labels,
                observed=observed, filled_cells=filled, holes=holes, em_iterations=em_iterations)
    return new_track, edge
