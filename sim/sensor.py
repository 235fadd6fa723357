"""Sensor model: what a stereo camera adds to the ideal colour and depth.

Depth error σ_Z = Z²·σ_d / (f·b), spatially correlated like block matching (`_depth_error`); holes
where the right camera cannot see the point (occlusion), on untextured or saturated surfaces and at
random (speckle, more far away) (`_holes`); vignetting, an exposure change per frame and colour
noise (drawn once per renderer, `_init_sensor`; a frame uses a random window of them). A mixin of
rowpilot.sim.render.Renderer.
"""
from __future__ import annotations

import cv2
import numpy as np


class SensorModel:
    """The noise fields and the depth error and holes of a Renderer's frames."""

    def _init_sensor(self, rng: np.random.Generator) -> None:
        """The sensor's fixed fields, drawn from `rng` (the renderer's, in this order): colour noise,
        correlated depth noise, speckle, vignetting, and the depth error's scale."""
        H, W = self.rig.height, self.rig.width
        pad = 64
        self.pad = pad
        # colour noise (around 128), correlated depth noise (unit σ) and speckle-hole field, each
        # larger than the frame; a frame uses a random window of them
        self._cnoise = np.clip(128 + rng.normal(0, 1, (H + pad, W + pad, 3)) * self.field.params.color_noise_sigma,
                               0, 255).astype(np.uint8)
        small = rng.normal(0, 1, ((H + pad) // 4 + 2, (W + pad) // 4 + 2)).astype(np.float32)
        dn = cv2.resize(small, (W + pad, H + pad), interpolation=cv2.INTER_CUBIC)
        dn = 0.85 * dn / (dn.std() + 1e-9) + 0.5 * rng.normal(0, 1, dn.shape).astype(np.float32)
        self._dnoise = (dn / dn.std()).astype(np.float32)
        sp = cv2.GaussianBlur(rng.random((H + pad, W + pad)).astype(np.float32), (0, 0), 1.2)
        self._speckle = ((sp - sp.mean()) / (sp.std() + 1e-9)).astype(np.float32)
        # a pixel is a speckle hole where speckle + 0.08 min(Z, 15) > 2.6: only where the speckle
        # exceeds 2.6 - 0.08 * 15 can it be one (~8 % of them): those, row-sorted, per frame
        rr, cc = np.nonzero(self._speckle > np.float32(1.39))
        self._speck = (rr.astype(np.int32), cc.astype(np.int32), self._speckle[rr, cc])
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        r2 = ((xx - self.rig.cx) ** 2 + (yy - self.rig.cy) ** 2) / float(self.rig.cx ** 2 + self.rig.cy ** 2)
        self._vignette = (1.0 - 0.15 * r2).astype(np.float32)
        f_b = self.rig.fx * self.rig.baseline_m
        self.depth_k = (self.rig.disparity_sigma_px / f_b if f_b > 0 else 0.0) * self.field.params.depth_noise_scale

    def _depth_error(self, Zm, noise, Zn):
        """Zn := depth in mm with stereo error, 1000 Z + k Z² noise (OpenCV's fused calls)."""
        cv2.multiply(Zm, Zm, dst=Zn)
        cv2.multiply(Zn, noise, dst=Zn, scale=self.depth_k * 1000.0)
        cv2.scaleAdd(Zm, 1000.0, Zn, dst=Zn)

    def _holes(self, rgb, Zm, inside, rng):
        """Stereo holes: occlusion in the right camera, untextured or saturated patches, speckle."""
        rig = self.rig
        H, W = rig.height, rig.width
        k = 4
        h, w = H // k, W // k
        # (nearest: the same pixels of both, so the masking can follow the resize)
        Zs = cv2.resize(Zm, (w, h), interpolation=cv2.INTER_NEAREST)
        if inside is not None:      # (None: every pixel is inside)
            Zs[cv2.resize(inside.view(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) == 0] = 1e3
        holes_s = np.zeros((h, w), bool)
        if rig.baseline_m > 0:
            # a left pixel is hidden from the right camera when a pixel to its right is nearer by
            # more disparity than their distance: d(u + j) - d(u) >= j (all in pixels)
            disp = (rig.fx * rig.baseline_m / np.maximum(Zs, 1e-3)) / k
            maxj = int(min(w - 1, np.ceil(disp.max() - disp.min())))
            for j in range(1, min(maxj, 48) + 1):
                holes_s[:, :-j] |= (disp[:, j:] - disp[:, :-j]) >= j
        gray = cv2.cvtColor(cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2GRAY)
        lap = np.abs(cv2.Laplacian(gray, cv2.CV_16S, ksize=3)).astype(np.float32)
        tex = cv2.blur(lap, (5, 5))
        holes_s |= (tex < 2.5) | (cv2.blur(gray, (3, 3)) >= 250)
        holes = cv2.resize(holes_s.view(np.uint8), (W, H), interpolation=cv2.INTER_NEAREST).view(bool)
        oy, ox = int(rng.integers(0, self.pad)), int(rng.integers(0, self.pad))
        # more speckle far away: speckle + 0.08 min(Z, 15) > 2.6, tested where it can pass
        rr, cc, sv = self._speck
        a, b = np.searchsorted(rr, (oy, oy + H))
        rr, cc, sv = rr[a:b], cc[a:b], sv[a:b]
        m = (cc >= ox) & (cc < ox + W)
        flat = (rr[m] - oy) * W + (cc[m] - ox)
        t = np.minimum(np.take(Zm.reshape(-1), flat), np.float32(15.0))
        t *= np.float32(0.08)
        t += sv[m]
        holes.reshape(-1)[flat[t > np.float32(2.6)]] = True
        return holes
