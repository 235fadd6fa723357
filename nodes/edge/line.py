"""Crop-edge line: Huber M-estimate by IRLS, its smoothing over time, gating and confidence.

Kneip, Fleischmann, Berns: "Crop edge detection based on stereo vision",
Robotics and Autonomous Systems 123 (2020) 103323. §7.1 eqs. (8), (9); §7.2 eq. (10);
§7.3 eqs. (11)-(14).

Readings:
- The line is y = b + m·x in the vehicle frame (x forward, y left), so b is the edge's lateral offset
  at the vehicle origin and atan(m) its heading relative to the vehicle's x axis.
- Eq. (9) prints ŷ_{t-1} on the right; we smooth with the previous *smoothed* line Y_{t-1}, which is
  what an EWMA is. Smoothing acts on the line's parameters (b, m).
- The residual scale of the Huber weights is the normalised MAD, floored at scale_min (with
  candidates quantised to a cell's width the MAD is often 0).
- Eq. (12) divides by γ·s, with each |Y_{t-1} − P| ≤ γ after the gate, so it lies in [0, 1]. On the
  first frame there is no Y_{t-1}: we use the line just fitted.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rowpilot.errors import ShapeError


@dataclass(frozen=True)
class Line:
    """y = b + m·x, metres, vehicle frame."""

    b: float
    m: float

    def y_at(self, x: np.ndarray | float):
        return self.b + self.m * np.asarray(x)

    @property
    def heading_rad(self) -> float:
        return float(np.arctan(self.m))


def huber_line(x_m: np.ndarray, y_m: np.ndarray, k: float = 1.345, iterations: int = 20,
               scale_min: float = 1e-6, tol: float = 1e-9) -> tuple[Line, np.ndarray]:
    """Robust line y = b + m·x through crop-edge candidates (§7.1, eq. 8), by IRLS.

    x_m, y_m: (N,) float64, metres, vehicle frame, N ≥ 2 with at least two distinct x.
    k: Huber threshold in residual scales. The paper cites Huber's book [31] but gives no value;
       1.345 is the usual 95 %-efficiency choice.
    scale_min: floor of the residual scale (m).
    Returns the line and the final IRLS weights (N,) in (0, 1].
    """
    x = np.asarray(x_m, dtype=np.float64)
    y = np.asarray(y_m, dtype=np.float64)
    if x.ndim != 1 or x.shape != y.shape:
        raise ShapeError(f"x_m and y_m must be equal (N,) arrays, found {x.shape} and {y.shape}")
    if x.size < 2 or np.ptp(x) == 0:
        raise ShapeError(f"a line needs two distinct x, found {x.size} points spanning {np.ptp(x) if x.size else 0} m")
    A = np.stack([np.ones_like(x), x], axis=1)
    w = np.ones_like(x)
    coef = np.zeros(2)
    for _ in range(max(iterations, 1)):
        # eq. (8) by weighted least squares: min Σ w_i (y_i − b − m·x_i)²
        sw = np.sqrt(w)
        new, *_ = np.linalg.lstsq(A * sw[:, None], y * sw, rcond=None)
        converged = np.all(np.abs(new - coef) < tol)
        coef = new
        r = y - A @ coef
        s = max(np.median(np.abs(r - np.median(r))) / 0.6745, scale_min)
        # Huber weight: w = 1 for |r| ≤ k·s, k·s / |r| beyond
        a = np.abs(r)
        w = np.where(a <= k * s, 1.0, k * s / np.maximum(a, 1e-300))
        if converged:
            break
    return Line(float(coef[0]), float(coef[1])), w


def ewma(previous: Line | None, new: Line, beta: float) -> Line:
    """Eq. (9): Y_t = β·ŷ_t + (1 − β)·Y_{t−1}, on the line's parameters; Y_0 = ŷ_0."""
    if previous is None:
        return new
    return Line(beta * new.b + (1 - beta) * previous.b, beta * new.m + (1 - beta) * previous.m)


def fit_covariance(x_m: np.ndarray, y_m: np.ndarray, line: Line, w: np.ndarray,
                   scale_min: float) -> np.ndarray:
    """Covariance (2, 2) of (b, m) from a weighted fit: s²·(AᵀWA)⁻¹, s the residuals' normalised MAD."""
    x = np.asarray(x_m, dtype=np.float64)
    r = np.asarray(y_m, dtype=np.float64) - line.y_at(x)
    s = max(np.median(np.abs(r - np.median(r))) / 0.6745, scale_min)
    A = np.stack([np.ones_like(x), x], axis=1)
    return s * s * np.linalg.inv(A.T @ (A * w[:, None]))


def kalman(previous: Line | None, P: np.ndarray | None, new: Line, R: np.ndarray,
           Q: np.ndarray) -> tuple[Line, np.ndarray]:
    """Departure from eq. (9) (smoothing="kalman"): a random-walk Kalman filter on (b, m).

    P: (2, 2) covariance of `previous`; R: of the new fit (fit_covariance); Q: process noise per frame.
    The gain K = P⁻(P⁻ + R)⁻¹ with P⁻ = P + Q weighs a line by how well its candidates pin it down,
    so the short far segment of a crop's start ahead moves the estimate less than a full grid.
    """
    z = np.array([new.b, new.m])
    if previous is None or P is None:
        return new, R.copy()
    x = np.array([previous.b, previous.m])
    Pm = P + Q
    K = Pm @ np.linalg.inv(Pm + R)
    x = x + K @ (z - x)
    Pn = (np.eye(2) - K) @ Pm
    return Line(float(x[0]), float(x[1])), 0.5 * (Pn + Pn.T)


def gate(x_m: np.ndarray, y_m: np.ndarray, predicted: Line | None, gamma: float) -> np.ndarray:
    """Eq. (10): a candidate is kept when it lies within ŷ ± γ of the predicted line. (N,) bool."""
    if predicted is None:
        return np.ones(np.shape(x_m), dtype=bool)
    return np.abs(np.asarray(y_m) - predicted.y_at(x_m)) <= gamma


@dataclass(frozen=True)
class Confidence:
    """Eq. (11) and its three parts, each in [0, 1]."""

    total: float
    model_compliance: float
    correlation: float
    valid: float


def confidence(x_m: np.ndarray, y_m: np.ndarray, r_max: np.ndarray, reference: Line | None,
               n_lines: int, gamma: float, w: tuple[float, float, float]) -> Confidence:
    """§7.3 over the s valid candidates (after the gate).

    x_m, y_m, r_max: (s,) the valid candidates and their correlation maxima.
    reference: Y_{t−1}, the smoothed line of the previous frame (or this frame's fit on the first).
    n_lines: m + 1, the number of scan lines. gamma: γ (m). w: (w0, w1, w2).
    """
    s = int(np.size(x_m))
    if s == 0:
        return Confidence(0.0, 0.0, 0.0, 0.0)
    if reference is None:
        compliance = 0.0
    else:
        # eq. (12): 1 − Σ |Y_{t−1}(x_i) − P_i,y| / (γ s)
        compliance = 1.0 - float(np.sum(np.abs(reference.y_at(x_m) - y_m))) / (gamma * s)
        compliance = min(max(compliance, 0.0), 1.0)
    # eq. (13): the mean of r_max over the valid lines
    correlation = float(np.clip(np.mean(r_max), 0.0, 1.0))
    # eq. (14): s / (m + 1)
    valid = s / n_lines
    # eq. (11)
    total = w[0] * compliance + w[1] * correlation + w[2] * valid
    return Confidence(float(total), compliance, correlation, float(valid))
