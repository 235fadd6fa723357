"""Ray march: the first surface each pixel's ray meets in a band's patch.

Three levels: 1/8 resolution over the whole height range against the patch dilated (conservative),
1/4 resolution from there on the true height field with a secant step, and the hit height upsampled
to full resolution. Because the vehicle only yaws in the plane, a pixel's ray slope is constant:
what does not depend on the pose is computed once per band (`_march_constants`). `reference_hits`
and `march_misses` measure it against a dense march (tests, `bench/sim.py --misses`). A mixin of
rowpilot.sim.render.Renderer.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from rowpilot.sim.field import Patch
from rowpilot.sim.patches import _Band
from rowpilot.sim.pose import Pose, as_pose

SILHOUETTE_JUMP_M = 0.15  # hit heights this far apart in a 3x3 neighbourhood: an occluding edge


class RayMarch:
    """First-hit heights of a Renderer's rays (see the module docstring)."""

    COARSE = 8          # coarse march resolution divisor
    FINE = 4            # resolution divisor of the per-ray refinement
    SHARPEN_M = 0.05    # largest height change of the full-resolution fixed-point steps
    SHARPEN_STEPS = 1
    PYRAMID = (2,)       # extra max-pyramid levels: radius r_dil_m * 3**k
    COARSE_MARCH = True  # False: the refinement starts every ray at the top (the max pyramid jumps)
    LEVELS = 28         # coarse height levels
    FINE_STEPS = 3      # half-resolution steps inside the coarse bracket
    # level-1 march near surfaces: a fixed step of STEP_SIDE_M sideways (or, if STEP_TEXELS > 0, of
    # that many texels of the band), at least STEP_MIN_M down, times STEP_GROWTH**iteration.
    # `march_misses` against a dense 2 mm march (cotton seed 0, seed 000's rig, 1280x720): these
    # defaults step over leaf edges: 33 % of the rays land > 1 cm below the first hit (29.5 % not
    # sub-texel), 6.6 % > 10 cm; STEP_TEXELS = 1, STEP_GROWTH = 1, STEP_MIN_M = 0.002 leave 0.07 %
    # (0.01 %) but cost a third of the frame rate (bench/sim.py: 13.1 against 19.6 fps): not the default
    STEP_SIDE_M = 0.015
    STEP_TEXELS = 0.0
    STEP_GROWTH = 1.2
    STEP_MIN_M = 0.004

    @staticmethod
    def _slopes(level, P: Patch, c, s):
        """Per-frame texel travel per metre of descent (bx, by) for a level, float32."""
        ax, ay = level[0], level[1]
        inv = np.float32(1.0 / P.texel_m)
        bx = ax * np.float32(c * inv)
        bx -= ay * np.float32(s * inv)
        by = ax * np.float32(s * inv)
        by += ay * np.float32(c * inv)
        return bx, by

    @staticmethod
    def _maps(bxy, P: Patch, Cx, Cy, Cz, z, out=None):
        """Texel coordinates of each pixel's ray at height z (array or scalar) in patch P."""
        bx, by = bxy
        kx = np.float32((Cx - P.x0_m) / P.texel_m - 0.5)
        ky = np.float32((Cy - P.y0_m) / P.texel_m - 0.5)
        if np.isscalar(z):
            desc = np.float32(Cz - z)
        else:
            desc = np.float32(Cz) - z
        if out is None:
            out = (np.empty_like(bx), np.empty_like(by))
        mx, my = out
        np.multiply(bx, desc, out=mx)
        mx += kx
        np.multiply(by, desc, out=my)
        my += ky
        return mx, my

    def _march_constants(self, band):
        """(steepest ray slope of level 0, level 1's step and safe descent per ray): they depend on
        the rays' slope magnitudes, which the vehicle's yaw does not change, so once per band."""
        key = (band.r_dil_m, self.STEP_SIDE_M, self.STEP_TEXELS, self.STEP_MIN_M)
        cached = getattr(band, "_march", None)
        if cached is not None and cached[0] == key:
            return cached[1:]
        lev0, lev1 = band.levels[0], band.levels[1]
        amax = float(np.sqrt(lev0[0] ** 2 + lev0[1] ** 2)[lev0[3]].max()) if lev0[3].any() else 1.0
        amag = np.sqrt(lev1[0] ** 2 + lev1[1] ** 2).ravel()
        side = self.STEP_TEXELS * band.texel_m if self.STEP_TEXELS > 0 else self.STEP_SIDE_M
        step = np.clip(np.float32(side) / np.maximum(amag, 1e-3),
                       self.STEP_MIN_M, 0.05).astype(np.float32)
        # descent that keeps the ray within the dilation radius sideways
        safe = (np.float32(band.r_dil_m * 0.9) / np.maximum(amag, 1e-4)).astype(np.float32)
        band._march = (key, amax, step, safe)
        return amax, step, safe

    def _band_height(self, band: _Band, pose: Pose) -> np.ndarray:
        """First-hit heights of a band's rays.

        1. 1/8 resolution, conservative: march the height levels against the patch dilated by
           `band.r_dil_m` (no ray can pass a surface between two levels or two coarse pixels
           unnoticed), giving a start height above the true hit for every ray;
        2. 1/4 resolution: from there, step each ray down (fixed steps sideways near surfaces, STEP_SIDE_M) on the
           true height field until it crosses it, only the rays still in flight; a secant step
           between the last two samples gives the hit; 3. bilinear upsampling to full resolution.
        """
        P = self.ensure_patch(pose, band)
        Cx, Cy, Cz, c, s = self._camera_in_field(pose)
        zmin = float(band.zmin) - 0.005
        zmax = min(float(band.zmax) + 0.005, Cz - 0.05)
        BV = -1e3
        lev = band.levels[0]
        shape = lev[3].shape
        bxy = self._slopes(lev, P, c, s)
        amax, step, safe = self._march_constants(band)
        K = int(min(400, max(8, math.ceil((zmax - zmin) * amax / (1.0 * band.r_dil_m)))))
        zs = np.linspace(zmax, zmin, K + 1, dtype=np.float32)
        start = np.full(shape, zmin if self.COARSE_MARCH else zmax, np.float32)
        if self.COARSE_MARCH:
            # a batch of levels per remap, for the rays not found yet (laid out 1024 to a row)
            n_lev = K + 1
            per = 12
            kx0 = np.float32((Cx - P.x0_m) / P.texel_m - 0.5)
            ky0 = np.float32((Cy - P.y0_m) / P.texel_m - 0.5)
            desc_all = (Cz - zs.astype(np.float64)).astype(np.float32)
            act = np.arange(shape[0] * shape[1])
            bx0, by0 = bxy[0].ravel(), bxy[1].ravel()
            sflat = start.ravel()
            # map buffers for the largest batch, reused (a batch's rays are a prefix of them)
            mcap = per * (-(-act.size // 1024) * 1024)
            mbx, mby = np.empty(mcap, np.float32), np.empty(mcap, np.float32)
            # the first level of a batch that a ray's dilated surface reaches: levels weighted
            # per - k (first = largest), a max over the batch (argmax over axis 0 is 20x slower)
            wts = np.arange(per, 0, -1, dtype=np.uint8)[:, None]
            for k0 in range(0, n_lev, per):
                if act.size == 0:
                    break
                k1 = min(n_lev, k0 + per)
                nb = k1 - k0
                d = desc_all[k0:k1, None]
                n = act.size
                m = -(-n // 1024) * 1024
                mx = mbx[:nb * m].reshape(nb, m)
                my = mby[:nb * m].reshape(nb, m)
                mx[:, n:] = -10
                my[:, n:] = -10
                np.multiply(bx0[act][None], d, out=mx[:, :n])
                mx[:, :n] += kx0
                np.multiply(by0[act][None], d, out=my[:, :n])
                my[:, :n] += ky0
                h = cv2.remap(band.dil, my.reshape(-1, 1024), mx.reshape(-1, 1024), cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=BV).reshape(nb, m)[:, :n]
                hit = h >= zs[k0:k1, None]
                first = np.multiply(hit.view(np.uint8), wts[:nb]).max(axis=0)
                anyhit = first > 0
                kf = (per - first[anyhit].astype(np.int64)) + k0
                sflat[act[anyhit]] = zs[np.maximum(0, kf - 1)]
                act = act[~anyhit]
        # level 1: half resolution, active rays only
        lev = band.levels[1]
        h1, w1 = lev[3].shape
        z = cv2.resize(start, (w1, h1), interpolation=cv2.INTER_NEAREST).ravel()
        bx, by = (a.ravel() for a in self._slopes(lev, P, c, s))
        kx = np.float32((Cx - P.x0_m) / P.texel_m - 0.5)
        ky = np.float32((Cy - P.y0_m) / P.texel_m - 0.5)
        Czf = np.float32(Cz)

        mbuf = np.empty((2, -(-z.size // 1024) * 1024), np.float32)
        BV4 = (BV, BV, BV, BV)

        def sample(img, zv, bxv, byv):
            # remap wants 2-D maps under 32767 rows: lay the active rays out 1024 to a row
            n = zv.size
            m = -(-n // 1024) * 1024
            mxv, myv = mbuf[0, :m], mbuf[1, :m]
            d = Czf - zv
            np.multiply(bxv, d, out=mxv[:n])
            mxv[:n] += kx
            np.multiply(byv, d, out=myv[:n])
            myv[:n] += ky
            mxv[n:] = -10
            myv[n:] = -10
            r = cv2.remap(img, myv.reshape(-1, 1024), mxv.reshape(-1, 1024), cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=BV4)
            return r.reshape(m, -1)[:n] if r.ndim == 3 else r.ravel()[:n]

        out = np.full(z.size, zmin, np.float32)
        idx = np.arange(z.size)
        # the true surface and the dilated ones (radius r_k) in one 4-channel image: a ray is
        # sampled once per step, where it lands, for its test against the surface and, if it goes
        # on, for its next jump
        s4 = sample(band.surf4, z, bx, by)                                # (n, 1 + levels)
        fz = z - s4[:, 0]
        hit0 = fz <= 0
        out[idx[hit0]] = z[hit0]
        keep = ~hit0
        # everything per ray travels in one array (one gather per iteration): z, f(z), the index
        # (exact in float32 below 2**24), bx, by, step, safe, the dilated surfaces at z
        nl = s4.shape[1] - 1
        go = np.flatnonzero(keep)
        A = np.empty((7 + nl, go.size), np.float32)
        for r, v in enumerate((z, fz, idx, bx, by, step, safe)):
            A[r] = np.take(v, go)
        A[7:] = np.take(s4, go, axis=0)[:, 1:].T
        jump = [np.float32(rk / band.r_dil_m) for rk, _ in band.dil_levels]
        self._active = []
        for it in range(400):
            n_act = A.shape[1]
            self._active.append(n_act)
            if n_act == 0:
                break
            z, fz, fidx, bx, by, step, safe = A[:7]
            # a fixed step sideways (STEP_SIDE_M: 1.5 cm steps over leaf edges, see STEP_TEXELS), growing
            # STEP_GROWTH an iteration for the few rays that graze a wall for long; and where a dilated surface
            # (radius r_k) is below the ray, no surface lies above it within r_k sideways, so the
            # ray may jump down to it as far as r_k sideways allows: take the longest of these
            zn = np.multiply(step, np.float32(self.STEP_GROWTH ** it)) if self.STEP_GROWTH != 1.0 else step.copy()
            np.subtract(z, zn, out=zn)
            tmp = np.empty_like(zn)
            for k in range(nl):
                # (where hk >= z, max(hk, ...) >= z > zn: the minimum keeps zn, no mask needed)
                np.multiply(safe, jump[k], out=tmp)
                np.subtract(z, tmp, out=tmp)
                np.maximum(A[7 + k], tmp, out=tmp)
                np.minimum(zn, tmp, out=zn)
            np.maximum(zn, np.float32(zmin), out=zn)
            s4 = sample(band.surf4, zn, bx, by)
            fn = np.subtract(zn, s4[:, 0])
            ci = np.flatnonzero(fn <= 0)
            if ci.size:
                # secant between (z, f > 0) and (zn, fn <= 0), for the rays that crossed
                zc_, zn_, fz_ = z[ci], zn[ci], fz[ci]
                out[fidx[ci].astype(np.int64)] = zc_ - fz_ * (zc_ - zn_) / np.maximum(fz_ - fn[ci], 1e-6)
            keep = zn > zmin
            keep[ci] = False
            # the rays going on, with their new z, f(z) and dilated surfaces (np.take with indices:
            # 5-8x faster than boolean indexing of 2-D arrays)
            go = np.flatnonzero(keep)
            B = np.empty((A.shape[0], go.size), np.float32)
            np.take(zn, go, out=B[0])
            np.take(fn, go, out=B[1])
            np.take(A[2:7], go, axis=1, out=B[2:7])
            B[7:] = np.take(s4, go, axis=0)[:, 1:].T
            A = B
        zz = out.reshape(h1, w1)
        band.z_coarse = zz                       # the marched heights (level 1), for march_misses()
        size = (band.levels[2][0].shape[1], band.levels[2][0].shape[0])
        smooth = cv2.resize(zz, size, interpolation=cv2.INTER_LINEAR)
        # across a silhouette (a crop wall's top against the ground behind it) interpolated heights
        # would fill what the wall hides with a ramp: keep the nearest sample where heights jump
        # (thresholded at low resolution, then upsampled: nearest upsampling commutes with it)
        k = np.ones((3, 3), np.uint8)
        jump = ((cv2.dilate(zz, k) - cv2.erode(zz, k)) > SILHOUETTE_JUMP_M).view(np.uint8)
        if jump.any():
            cv2.copyTo(cv2.resize(zz, size, interpolation=cv2.INTER_NEAREST),
                       cv2.resize(jump, size, interpolation=cv2.INTER_NEAREST), smooth)
        return smooth

    def hit_height(self, pose) -> np.ndarray:
        """Per-pixel height (H, W) float32 of the first surface each ray meets."""
        pose = as_pose(pose)
        out = np.empty((self.rig.height, self.rig.width), np.float32)
        for band in self.bands:
            zb = self._band_height(band, pose)
            n = band.r1 - band.r0
            out[band.r0:band.r1] = zb[:n]
            band.z_ext = zb[n:]                  # the next band's first rows, at this level of detail
        return out


def reference_hits(r, band, pose, step_m: float = 0.002):
    """Dense reference march of a band's level-1 rays (those `_band_height` marches) on the same
    height field (band.heightT, cv2 bilinear like the renderer): steps of `step_m` along the ray
    (at least half a texel sideways in coarse bands, where finer steps resolve nothing), from the
    band's top down; a secant step at the first crossing.

    Returns (z_hit (h1, w1) float32 m, chord_m (h1, w1) float32: how far the ray travels sideways
    inside the surface after that first hit before it leaves it again (inf: it never does, within
    the height range), down (h1, w1) bool). Slow (a remap per step): for tests and `bench/sim.py
    --misses`, not for frames.
    """
    pose = as_pose(pose)
    P = r.ensure_patch(pose, band)
    Cx, Cy, Cz, c, s = r._camera_in_field(pose)
    lev = band.levels[1]
    h1, w1 = lev[3].shape
    bx, by = (a.ravel().astype(np.float64) for a in r._slopes(lev, P, c, s))
    amag = np.hypot(lev[0], lev[1]).ravel().astype(np.float64)      # metres sideways per metre down
    kx = (Cx - P.x0_m) / P.texel_m - 0.5
    ky = (Cy - P.y0_m) / P.texel_m - 0.5
    zmin = float(band.zmin) - 0.005
    zmax = min(float(band.zmax) + 0.005, Cz - 0.05)
    side = max(step_m, band.texel_m / 2)
    dz = np.minimum(step_m / np.sqrt(1 + amag ** 2), side / np.maximum(amag, 1e-9))

    def f(zv, ii):
        d = Cz - zv
        mx = (bx[ii] * d + kx).astype(np.float32)
        my = (by[ii] * d + ky).astype(np.float32)
        n = mx.size
        m = -(-n // 1024) * 1024
        MX = np.full(m, -10, np.float32)
        MY = np.full(m, -10, np.float32)
        MX[:n], MY[:n] = mx, my
        h = cv2.remap(band.heightT, MY.reshape(-1, 1024), MX.reshape(-1, 1024), cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_CONSTANT, borderValue=-1e3).ravel()[:n]
        return zv - h

    n = h1 * w1
    zhit = np.full(n, zmin, np.float64)
    zexit = np.full(n, -np.inf, np.float64)
    idx = np.arange(n)
    z = np.full(n, zmax, np.float64)
    fz = f(z, idx)
    inside = fz <= 0
    zhit[inside] = zmax
    # phase 1: to the first crossing; phase 2 (the rays inside): to where they leave the surface
    state = inside.astype(np.int8)                   # 0 in the air, 1 inside after the hit
    while idx.size:
        zn = np.maximum(z - dz[idx], zmin)
        fn = f(zn, idx)
        air = state == 0
        cross = air & (fn <= 0)
        zc = z[cross] - fz[cross] * (z[cross] - zn[cross]) / np.maximum(fz[cross] - fn[cross], 1e-12)
        zhit[idx[cross]] = zc
        leave = (~air) & (fn > 0)
        zexit[idx[leave]] = zn[leave]
        state = np.where(cross, 1, state).astype(np.int8)
        keep = (zn > zmin) & ~leave
        idx, z, fz, state = idx[keep], zn[keep], fn[keep], state[keep]
    chord = np.where(np.isfinite(zexit), (zhit - zexit) * amag, np.inf)
    return (zhit.reshape(h1, w1).astype(np.float32), chord.reshape(h1, w1).astype(np.float32),
            lev[3].copy())


def march_misses(r, pose, step_m: float = 0.002) -> dict:
    """The renderer's marched first-hit heights (level 1, before upsampling) against
    `reference_hits`, over every band's own rows: fractions of the down-looking rays that land more
    than 1 cm / 10 cm below the reference's first hit, and of those 1 cm misses the ones whose
    chord through the surface is under one texel sideways (grazing a corner of the bilinear height
    field: sub-texel) and the rest (a surface the march stepped over: an error)."""
    r.hit_height(pose)
    below, chord, texel = [], [], []
    for band in r.bands:
        zr = band.z_coarse
        zh, ch, down = reference_hits(r, band, pose, step_m)
        nrow = -(-(band.r1 - band.r0) // r.FINE)
        below.append((zh - zr)[:nrow][down[:nrow]])
        chord.append(ch[:nrow][down[:nrow]])
        texel.append(np.full(below[-1].size, band.texel_m, np.float32))
    b, ch, tx = (np.concatenate(a) for a in (below, chord, texel))
    miss = b > 0.01
    sub = miss & (ch < tx)
    return {"rays": int(b.size), "below_1cm": float(miss.mean()), "below_10cm": float((b > 0.10).mean()),
            "below_66cm": float((b > 0.66).mean()), "subtexel_1cm": float(sub.mean()),
            "error_1cm": float((miss & ~sub).mean()), "error_10cm": float(((b > 0.10) & ~sub).mean()),
            "above_1cm": float((b < -0.01).mean())}
