"""Closed-form scenes for tests and the benchmark (no simulator needed).

A textured planar "field" with white discs (bolls) at known places, seen through known homographies:
frame k is the field warped by H_k, so every boll's true pixel position in every frame is H_k applied
to its field position, and the true frame-to-frame homography is H_k H_{k-1}^-1.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Field:
    """texture: (Hf, Wf, 3) uint8 RGB; bolls_xy: (N, 2) field pixels; radius_px: (N,) disc radii;
    base: the texture without the bolls."""

    texture: np.ndarray
    bolls_xy: np.ndarray
    radius_px: np.ndarray
    base: np.ndarray

    def without(self, hidden) -> "Field":
        """The same field with the bolls whose indices are in `hidden` painted out (occluded)."""
        tex = self.texture.copy()
        for i in hidden:
            x, y = self.bolls_xy[i]
            r = int(self.radius_px[i]) + 3
            y0, y1, x0, x1 = int(y) - r, int(y) + r + 1, int(x) - r, int(x) + r + 1
            tex[y0:y1, x0:x1] = self.base[y0:y1, x0:x1]
        return Field(tex, self.bolls_xy, self.radius_px, self.base)


def make_field(width: int, height: int, n_bolls: int, seed: int, radius_px: tuple[float, float] = (4.0, 9.0)) -> Field:
    """Soil-and-leaf-like texture (blurred noise at two scales, greens and browns, never white) with
    n_bolls white discs kept apart from each other by at least 40 px."""
    rng = np.random.default_rng(seed)
    coarse = cv2.resize(rng.random((height // 16 + 1, width // 16 + 1)).astype(np.float32), (width, height),
                        interpolation=cv2.INTER_CUBIC)
    fine = cv2.GaussianBlur(rng.random((height, width)).astype(np.float32), (0, 0), 1.5)
    t = np.clip(0.6 * coarse + 0.4 * (fine - fine.mean()) * 4 + 0.2, 0, 1)
    r = (60 + 120 * t).astype(np.uint8)
    g = (50 + 150 * t).astype(np.uint8)
    b = (30 + 70 * t).astype(np.uint8)
    base = np.dstack((r, g, b))
    tex = base.copy()
    xy: list[tuple[float, float]] = []
    radii: list[float] = []
    while len(xy) < n_bolls:
        p = (rng.uniform(30, width - 30), rng.uniform(30, height - 30))
        if all((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2 > 40 ** 2 for q in xy):
            xy.append(p)
            radii.append(rng.uniform(*radius_px))
    for (x, y), rad in zip(xy, radii):
        cv2.circle(tex, (int(round(x * 16)), int(round(y * 16))), int(round(rad * 16)), (250, 250, 250),
                   thickness=-1, lineType=cv2.LINE_AA, shift=4)
    return Field(tex, np.asarray(xy, np.float64), np.asarray(radii, np.float64), base)


def translation(dx: float, dy: float) -> np.ndarray:
    return np.array([[1.0, 0, dx], [0, 1.0, dy], [0, 0, 1.0]])


def render(field: Field, H_frame_field: np.ndarray, width: int, height: int) -> np.ndarray:
    """(height, width, 3) uint8 view of the field through H (field pixels -> frame pixels)."""
    return cv2.warpPerspective(field.texture, H_frame_field, (width, height), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REFLECT)
