"""Renderer: colour + metric depth of a field from a camera rig at a vehicle pose.

The field is a height field (ground, ridges, leaves, bolls, standing crop), rasterised top-down into
a cached `Patch` (height + lit colour). Each pixel's ray is intersected with it by a three-level
march: 1/4 resolution over the whole height range, 1/2 resolution inside the coarse bracket with a
secant step, and the hit height is upsampled to full resolution, where colour and depth are read.
Because the vehicle only yaws in the plane, a pixel's ray slope dz is constant: everything that does
not depend on the pose is computed once per (field, rig).

Depth is the optical-frame z of the hit (what a stereo camera's depth image holds), in mm, with
stereo error σ_Z = Z²·σ_d / (f·b) (spatially correlated like block matching), holes where the right
camera cannot see the point (occlusion), on untextured or saturated surfaces, at random and outside
[min_range_m, max_range_m]. Colour gets vignetting, an exposure change per frame and noise.
"""
from __future__ import annotations

import atexit
import math
import threading
import weakref
from dataclasses import dataclass

import cv2
import numpy as np

from rowpilot.errors import ShapeError
from rowpilot.sim.camera import CameraRig
from rowpilot.sim import field as field_mod
from rowpilot.sim.field import Field, Patch, seam_margin_m

SILHOUETTE_JUMP_M = 0.15  # hit heights this far apart in a 3x3 neighbourhood: an occluding edge


@dataclass(frozen=True)
class Pose:
    """The vehicle's pose in the field frame: origin (ground under the rear axle) and yaw from +x."""

    x_m: float
    y_m: float
    yaw_rad: float


def as_pose(pose) -> Pose:
    """Pose from a Pose, anything with x_m/y_m/yaw_rad (VehicleState), or an (x, y, yaw) tuple."""
    if isinstance(pose, Pose):
        return pose
    if hasattr(pose, "x_m"):
        return Pose(float(pose.x_m), float(pose.y_m), float(pose.yaw_rad))
    x, y, yaw = pose
    return Pose(float(x), float(y), float(yaw))


def T_field_vehicle(pose) -> np.ndarray:
    p = as_pose(pose)
    c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[0, 3], T[1, 3] = p.x_m, p.y_m
    return T


def _check_out(arr, shape, dtype, name):
    if arr is None:
        return np.empty(shape, dtype)
    if arr.shape != shape or arr.dtype != dtype:
        raise ShapeError(f"render: {name} must be {shape} {np.dtype(dtype)}, found {arr.shape} {arr.dtype}")
    return arr


class _Band:
    """A run of image rows rendered from one level of detail (texel size) of the field."""

    def __init__(self, r0, r1, texel_m, range_m, ax, ay, w, down):
        self.r0, self.r1, self.texel_m, self.range_m = r0, r1, texel_m, range_m
        self.levels = []
        for k in (Renderer.COARSE, Renderer.FINE, 1):
            if k == 1:
                self.levels.append((ax, ay, w, down))
                continue
            H, W = max(1, ax.shape[0] // k), max(1, ax.shape[1] // k)
            sl = (slice(k // 2, k // 2 + H * k, k), slice(k // 2, k // 2 + W * k, k))
            self.levels.append((np.ascontiguousarray(ax[sl]), np.ascontiguousarray(ay[sl]),
                                np.ascontiguousarray(w[sl]), np.ascontiguousarray(down[sl])))
        self.patch: Patch | None = None
        self.top: np.ndarray | None = None       # local maximum of the patch height (wall detection)
        self.hull: np.ndarray | None = None      # footprint hull, vehicle frame (pose-independent)
        self.job: _Job | None = None             # the patch being built ahead of the vehicle
        self.last_pose: Pose | None = None
        self.back = False                        # the vehicle last moved backwards
        self.turn = 0.0                          # the sign of the last yaw change (0: not turning)
        self.moved = False                       # the view has moved since its first pose


class _Job:
    """A patch being built in a background thread for the window `win`."""

    def __init__(self, win):
        self.win = win
        self.thread: threading.Thread | None = None
        self.result: dict | None = None
        self.error: BaseException | None = None
        self.turn = 0.0                             # the turn it was planned for
        self.started = False

    def start(self) -> None:
        self.started = True
        self.thread.start()


class Renderer:
    """Renders one field through one rig; keeps the pose-independent work and the patch cache.

    Image rows are split into bands by their distance to the ground; each band ray-casts its own
    level of detail (texel 1×, 4×, 16× the field's texel_m), chosen so that a texel stays about
    1/3 of the pixel footprint at the band's far end.
    """

    COARSE = 8          # coarse march resolution divisor
    SEAM_ROWS = 32      # image rows over which neighbouring levels of detail are cross-faded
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

    def __init__(self, field: Field, rig: CameraRig, *, prefetch: bool = False, disk_cache: bool = False):
        self.field, self.rig = field, rig
        self.prefetch = prefetch
        # each band's first patch (the one a first frame waits for) is read from and written to
        # rowpilot.sim.cache: a camera that starts again on the same field does not rasterise it
        self.disk_cache = disk_cache
        self.disk_hits = 0         # first patches read from the disk cache
        self.prefetch_hits = 0     # patches that were ready (or being built) when the view needed them
        self.sync_builds = 0       # patches built inside a frame
        self.prefetch_starts = 0   # background builds started (a dropped one too)
        H, W = rig.height, rig.width
        rays = rig.rays()                                   # optical frame, z = 1
        Tvc = rig.T()
        dv = (rays.reshape(-1, 3) @ Tvc[:3, :3].T.astype(np.float32)).reshape(H, W, 3)   # vehicle frame
        self.cam_v = Tvc[:3, 3].copy()
        dz = dv[..., 2]
        self.down = dz < -1e-6                              # rays that can reach the ground
        dzs = np.where(self.down, dz, -1e-6).astype(np.float32)
        self.ax_v = (dv[..., 0] / -dzs).astype(np.float32)  # horizontal travel per metre of descent
        self.ay_v = (dv[..., 1] / -dzs).astype(np.float32)
        self.w = (1.0 / -dzs).astype(np.float32)            # depth (optical z) per metre of descent
        self.render_range_m = rig.max_range_m * 1.5
        self.bands = self._make_bands()
        self._gains: dict = {}
        # every ray meets the ground within the render range: no sky, no far field to paint
        self.all_near = bool(self.down.all() and (self.cam_v[2] * self.w).max() < self.render_range_m * 0.9)
        rng = np.random.default_rng([field.seed, 9173, W, H])
        pad = 64
        self.pad = pad
        # colour noise (around 128), correlated depth noise (unit σ) and speckle-hole field, each
        # larger than the frame; a frame uses a random window of them
        self._cnoise = np.clip(128 + rng.normal(0, 1, (H + pad, W + pad, 3)) * field.params.color_noise_sigma,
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
        r2 = ((xx - rig.cx) ** 2 + (yy - rig.cy) ** 2) / float(rig.cx ** 2 + rig.cy ** 2)
        self._vignette = (1.0 - 0.15 * r2).astype(np.float32)
        f_b = rig.fx * rig.baseline_m
        self.depth_k = (rig.disparity_sigma_px / f_b if f_b > 0 else 0.0) * field.params.depth_noise_scale
        self.sky = self._sky()
        def smooth(k):
            n = cv2.resize(rng.normal(0, 1, (H // k + 2, W // k + 2)).astype(np.float32), (W, H),
                           interpolation=cv2.INTER_CUBIC)
            return (n / (n.std() + 1e-9)).astype(np.float32)
        self._wall_jx, self._wall_jy = smooth(5), smooth(5)
        self.has_bolls = field.bolls is not None and field.bolls.ids.size > 0
        self.wall_texture = field.params.kind in ("cotton", "soybean", "harvest")
        self.wall_amp_m = 0.05 if field.params.kind != "harvest" else 0.3
        self.far_bgr = np.array(field.params.soil_bgr, np.float32) * 0.6 + np.array([200, 195, 190], np.float32) * 0.4

    # ---------------------------------------------------------------- set-up
    def _make_bands(self):
        H = self.rig.height
        t0 = self.cam_v[2] * self.w                         # optical z where each ray meets z = 0
        t0 = np.where(self.down, t0, np.inf)
        # level of detail by pixel footprint: a band's texel stays above 1/3 of the footprint
        # Z / fx of its farthest pixels (finer would alias, coarser would blur)
        base = self.field.params.texel_m * self.rig.fx * 3.0
        nlev = 3
        row_far = t0.max(axis=1)
        lev = np.zeros(H, int)
        for k in range(1, nlev):
            lev[row_far > base * 4 ** (k - 1)] = k
        blk = 4 * self.COARSE
        bl = [int(lev[i:i + blk].max()) for i in range(0, H, blk)]
        bands, start = [], 0
        for j in range(1, len(bl) + 1):
            if j == len(bl) or bl[j] != bl[start]:
                r0, r1 = start * blk, min(H, j * blk)
                k = bl[start]
                sl = slice(r0, r1)
                # a band but the last also casts the first SEAM_ROWS rows of the next one, so the
                # two levels of detail are cross-faded there rather than meeting at a seam
                r1e = min(H, r1 + self.SEAM_ROWS) if j < len(bl) else r1
                sl = slice(r0, r1e)
                band = _Band(r0, r1, self.field.params.texel_m * 4 ** k,
                             min(base * 4 ** k, self.render_range_m) if k < nlev - 1 else self.render_range_m,
                             self.ax_v[sl], self.ay_v[sl], self.w[sl], self.down[sl])
                band.r1e = r1e
                bands.append(band)
                start = j
        return bands

    def _sky(self):
        H, W = self.rig.height, self.rig.width
        top = np.array([215, 190, 160], np.float32)   # BGR pale blue
        hor = np.array([225, 222, 215], np.float32)
        v = np.linspace(0, 1, H, dtype=np.float32)[:, None, None]
        return np.broadcast_to(top * (1 - v) + hor * v, (H, W, 3)).astype(np.uint8)

    def _camera_in_field(self, pose: Pose):
        c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
        cx = pose.x_m + c * self.cam_v[0] - s * self.cam_v[1]
        cy = pose.y_m + s * self.cam_v[0] + c * self.cam_v[1]
        return cx, cy, float(self.cam_v[2]), c, s

    def _zrange(self):
        p = self.field.params
        zhi = 1.7 if p.kind == "harvest" else max(p.plant_height_m[1] * 1.25, 0.06) + p.ridge_height_m * (p.ridge_spacing_m > 0)
        return -0.05, zhi

    def _footprint_hull(self, band: _Band) -> np.ndarray:
        """Vehicle-frame points (K, 2) whose bounding box under any yaw is the band's footprint.

        The rays' ground points (clipped at the band's range) for the lowest and highest surface
        height, and the camera itself, do not depend on the pose (the vehicle only yaws in the
        plane); their convex hull has the same bounding box as all of them under any rotation."""
        if band.hull is None:
            ax, ay, w, down = band.levels[0]
            a, b, ww = ax[down].astype(np.float64), ay[down].astype(np.float64), w[down].astype(np.float64)
            Cz = float(self.cam_v[2])
            pts = [np.zeros((1, 2))]
            zlo, zhi = self._zrange()
            for z in (zlo, min(zhi, Cz - 0.05)):
                desc = Cz - z
                if desc <= 0 or a.size == 0:
                    continue
                t = desc * ww
                scale = np.where(t > band.range_m, band.range_m / t, 1.0) * desc
                pts.append(np.stack([a * scale, b * scale], 1))
            P = np.concatenate(pts)
            hull = cv2.convexHull(P.astype(np.float32)).reshape(-1, 2).astype(np.float64)
            # the hull in float32 may miss an extreme by rounding: keep the exact extremes too
            ext = P[[P[:, 0].argmin(), P[:, 0].argmax(), P[:, 1].argmin(), P[:, 1].argmax()]]
            band.hull = np.concatenate([hull, ext, P[:1]]) + self.cam_v[None, :2]
        return band.hull

    def _footprint(self, band: _Band, pose: Pose):
        """Field-frame bounding box (x0, y0, x1, y1) of what the band's rays can hit from `pose`."""
        H = self._footprint_hull(band)
        c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
        px = pose.x_m + c * H[:, 0] - s * H[:, 1]
        py = pose.y_m + s * H[:, 0] + c * H[:, 1]
        return px.min(), py.min(), px.max(), py.max()

    def _window(self, band: _Band, pose: Pose):
        """The field window rasterised for a band at `pose`: the footprint with margins, longer
        ahead of the vehicle (it drives forward) than behind."""
        x0, y0, x1, y1 = self._footprint(band, pose)
        mx = max(0.5, 0.25 * (x1 - x0))
        my = max(0.5, 0.25 * (y1 - y0))
        c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
        ex, ey = 3.0 * mx * c, 3.0 * my * s
        return (x0 - mx + min(ex, 0), y0 - my + min(ey, 0), x1 + mx + max(ex, 0), y1 + my + max(ey, 0))

    def _rasterise(self, win, texel_m, pad_m=(0.0, 0.0, 0.0, 0.0), progress=None) -> Patch:
        P = self.field.patch(*win, texel_m, pad_m=pad_m, progress=progress)
        gain = self._lod_gain(texel_m)
        if gain is not None:
            cv2.multiply(P.bgr, gain, dst=P.bgr, dtype=cv2.CV_8U)
        return P

    def _first_patch(self, win, t: float, progress=None) -> Patch:
        """A whole patch of window `win`: from the disk cache when `disk_cache` holds it (same
        bytes: the key is everything it is rasterised from), else rasterised (and stored)."""
        if not self.disk_cache:
            return self._rasterise(win, t, progress=progress)
        from rowpilot.sim import cache

        fine = min(b.texel_m for b in self.bands)   # the colour gain of a coarser band depends on it
        ix = (math.floor(win[0] / t), math.floor(win[1] / t), math.ceil(win[2] / t), math.ceil(win[3] / t))
        key = (self.field.seed, repr(self.field.params), t, fine, ix)
        P = cache.load("patch", key)
        if isinstance(P, Patch):
            self.disk_hits += 1
            return P
        P = self._rasterise(win, t, progress=progress)
        cache.store("patch", key, P)
        return P

    def _assemble(self, win, t: float, old: Patch | None, progress=None) -> Patch:
        """The patch of window `win`: what it shares with the `old` patch is copied, only the rest
        is rasterised (each piece padded on its inner sides by `seam_margin_m`, and the copied part
        shrunk by it where the old patch ended, so the lighting is that of a whole patch)."""
        ix0, iy0 = math.floor(win[0] / t), math.floor(win[1] / t)
        ix1, iy1 = max(ix0 + 1, math.ceil(win[2] / t)), max(iy0 + 1, math.ceil(win[3] / t))
        if old is None or abs(old.texel_m - t) > 1e-12:
            return self._first_patch(win, t, progress)
        oh, ow = old.height_m.shape
        ox0, oy0 = int(round(old.x0_m / t)), int(round(old.y0_m / t))
        ox1, oy1 = ox0 + ow, oy0 + oh
        f = self.field
        zmax = float(old.height_m.max()) - min(0.0, float(old.height_m.min()))
        m = lambda nx, ny: math.ceil(seam_margin_m(f, nx, ny, zmax) / t)   # noqa: E731
        # the trusted part of the old patch: inside the new window, shrunk where the old one ended
        tx0 = max(ix0, ox0 + (m(-1, 0) if ox0 > ix0 else 0))
        ty0 = max(iy0, oy0 + (m(0, -1) if oy0 > iy0 else 0))
        tx1 = min(ix1, ox1 - (m(1, 0) if ox1 < ix1 else 0))
        ty1 = min(iy1, oy1 - (m(0, 1) if oy1 < iy1 else 0))
        W, H = ix1 - ix0, iy1 - iy0
        if tx1 - tx0 <= 0 or ty1 - ty0 <= 0 or (tx1 - tx0) * (ty1 - ty0) < 0.2 * W * H:
            return self._rasterise(win, t)
        height = np.empty((H, W), np.float32)
        bgr = np.empty((H, W, 3), np.uint8)
        ground = np.empty((H, W), np.float32)
        boll = np.zeros((H, W), np.uint8)
        dst = (slice(ty0 - iy0, ty1 - iy0), slice(tx0 - ix0, tx1 - ix0))
        src = (slice(ty0 - oy0, ty1 - oy0), slice(tx0 - ox0, tx1 - ox0))
        height[dst], bgr[dst], ground[dst] = old.height_m[src], old.bgr[src], old.ground_m[src]
        if old.boll_mask is not None:
            boll[dst] = old.boll_mask[src]
        # the rest: full-height strips left and right of the trusted part, then below and above it
        pieces = [(ix0, iy0, tx0, iy1, (0, 0, 1, 0)), (tx1, iy0, ix1, iy1, (1, 0, 0, 0)),
                  (tx0, iy0, tx1, ty0, (1, 0, 1, 1)), (tx0, ty1, tx1, iy1, (1, 1, 1, 0))]
        normals = ((-1, 0), (0, -1), (1, 0), (0, 1))
        for a0, b0, a1, b1, inner in pieces:
            if a1 <= a0 or b1 <= b0:
                continue
            # pad the sides inside the new window (not its outer sides: a whole patch has none there)
            edge = (a0 > ix0, b0 > iy0, a1 < ix1, b1 < iy1)
            pad = tuple(m(*n) * t if (k and e) else 0.0 for k, e, n in zip(inner, edge, normals))
            # (a quarter texel inside: Field.patch snaps outwards to the same texels)
            P = self._rasterise(((a0 + 0.25) * t, (b0 + 0.25) * t, (a1 - 0.25) * t, (b1 - 0.25) * t), t, pad)
            d = (slice(b0 - iy0, b1 - iy0), slice(a0 - ix0, a1 - ix0))
            height[d], bgr[d], ground[d] = P.height_m, P.bgr, P.ground_m
            if P.boll_mask is not None:
                boll[d] = P.boll_mask
        return Patch(ix0 * t, iy0 * t, t, height, bgr, ground, boll)

    def _build(self, band: _Band, win, old: Patch | None = None, progress=None) -> dict:
        """Rasterise a window for a band (reusing what it shares with `old`) and everything the
        ray-caster derives from it (pure: no state is touched, so a background thread may run it).
        progress(fraction) as the rasterisation goes (a first patch)."""
        patch = self._assemble(win, band.texel_m, old, progress)
        hm = patch.height_m
        d = {"patch": patch}
        d["top"] = cv2.dilate(hm, np.ones((5, 5), np.uint8))   # top within 2 texels
        d["top3"] = cv2.dilate(hm, np.ones((3, 3), np.uint8))  # within 1 texel
        # colour for the ray-caster: BGRA (remap is faster on 4 channels than on 3); with bolls,
        # a second copy below it with the bolls painted out, which walls are drawn from
        bm = patch.boll_mask if patch.boll_mask is not None and self.has_bolls and patch.boll_mask.any() else None
        d.update(self._wall_layers(patch, d["top"], bm))
        r_dil_m = max(0.03, 3 * band.texel_m)
        r = max(1, int(math.ceil(r_dil_m / band.texel_m)))
        d["r_dil_m"] = r_dil_m
        dil = cv2.dilate(hm, np.ones((2 * r + 1, 2 * r + 1), np.uint8))
        # a max pyramid by dilation radius (2.5 texels, r, 9r) for long safe jumps of the rays
        r0 = 2.5 * band.texel_m
        rr0 = max(1, int(math.ceil(r0 / band.texel_m)))
        levels = [(r0, cv2.dilate(hm, np.ones((2 * rr0 + 1, 2 * rr0 + 1), np.uint8))), (r_dil_m, dil)]
        for k in self.PYRAMID:
            rk = r_dil_m * 3 ** k
            rr = max(1, int(math.ceil(rk / band.texel_m)))
            levels.append((rk, cv2.dilate(hm, np.ones((2 * rr + 1, 2 * rr + 1), np.uint8))))
        d["dil_levels"] = levels
        # the surface and its dilations in one image (remap takes up to 4 channels)
        assert len(levels) <= 3, "Renderer.PYRAMID: at most one extra level"
        # everything the ray-caster samples is stored transposed (field y along rows): an image
        # row of a camera looking along the rows walks along field y, so its samples then lie in
        # neighbouring texels of one row of memory, not one row each (remaps take maps (my, mx))
        # (OpenCV's merge and transpose: the same arrays as numpy's dstack and .T copied, in a
        # third of the time, which a camera's first frame waits for)
        d["surf4"] = cv2.transpose(cv2.merge([hm] + [Hk for _, Hk in levels]))
        d["dil"] = cv2.transpose(dil)
        d["heightT"] = cv2.transpose(hm)
        for k in ("bgra", "wall_ref", "wall_ceil"):
            if d.get(k) is not None:
                d[k] = cv2.transpose(np.ascontiguousarray(d[k]))
        d["zmin"], d["zmax"] = float(hm.min()), float(hm.max())
        return d

    # a boll's height-field column is white down to this fraction of its radius below its centre:
    # seen at θ from the vertical, dome + column (depth a) span the sphere's outline where
    # a = r·tan(θ/2), 0.2-0.45 r over the seed 000 rig's field of view
    BOLL_SIDE = 0.35
    WALL_M = 0.015      # a surface this far below its texel neighbourhood's top is a wall
    BOLL_AIR_M = 0.01   # a ray this far above a boll texel's surface is not on the boll

    def _wall_layers(self, patch: Patch, top: np.ndarray, bm: np.ndarray | None) -> dict:
        """What the colour pass samples: `bgra` (2h, w, 4) uint8 (or (h, w, 4) without bolls): the
        lit colour, and below it (rows h..2h) the same with every boll texel painted over with the
        canopy colour around it; `wall_ref` (h, w) float32: the height below which a hit is on a
        wall (the local top less WALL_M; on a boll, its centre less BOLL_SIDE radii); `wall_rows`:
        the row offset of the boll-free copy (0: none).

        A height field holds a boll as a dome on a column down to whatever is below it. The dome and
        the top of the column are the boll's upper half and its side; the rest of the column is not
        the boll and is drawn as a wall (canopy texture displaced), and walls take their colour from
        the boll-free copy, so no boll is painted on a leaf or a wall beside, behind or under it."""
        h, w = patch.height_m.shape
        ref = top - np.float32(self.WALL_M)
        if bm is None:
            return {"bgra": cv2.cvtColor(patch.bgr, cv2.COLOR_BGR2BGRA), "wall_ref": ref, "wall_ceil": None, "wall_rows": 0}
        t = patch.texel_m
        b = self.field.bolls
        r_m = b.diameter_m / 2
        x0, y0 = patch.x0_m, patch.y0_m
        sel = np.nonzero((b.xyz_m[:, 0] > x0 - 0.1) & (b.xyz_m[:, 0] < x0 + w * t + 0.1)
                         & (b.xyz_m[:, 1] > y0 - 0.1) & (b.xyz_m[:, 1] < y0 + h * t + 0.1))[0]
        # each boll's side floor, drawn where the field draws it (same centre, sub-texel shift 4),
        # in the field's painter's order (by the dome's top), half a texel wider
        floor = np.full((h, w), -1e3, np.float32)
        if sel.size:
            xb, yb = b.xyz_m[sel, 0], b.xyz_m[sel, 1]
            gz = self.field.ground_height_m(xb, yb)
            zc = b.xyz_m[sel, 2] + gz
            rs = r_m[sel]
            fl = zc - self.BOLL_SIDE * rs
            # (plain Python numbers in the loop: indexing arrays per boll cost 1.5 s for the forward
            # camera's 15000 far bolls)
            cxs = ((xb - x0) / t * 16).astype(np.int64).tolist()
            cys = ((yb - y0) / t * 16).astype(np.int64).tolist()
            rad = np.maximum(1, ((rs / t + 0.5) * 16).astype(np.int64)).tolist()
            fls = fl.tolist()
            for j in np.argsort(zc + rs, kind="stable").tolist():
                cv2.circle(floor, (cxs[j], cys[j]), rad[j], fls[j], -1, cv2.LINE_8, 4)
        on = bm > 0
        np.copyto(ref, np.minimum(floor, ref + np.float32(self.WALL_M)), where=on & (floor > -1e2))
        # above a boll texel by more than BOLL_AIR_M: not on the boll
        ceil = np.where(on, patch.height_m + np.float32(self.BOLL_AIR_M), np.float32(1e3)).astype(np.float32)
        # boll-free colour: the mean colour of the non-boll texels around (box of ~8 cm at 1/4
        # resolution), over the boll texels
        k = 4
        sw, shh = max(1, w // k), max(1, h // k)
        keep = np.where(on, 0, 255).astype(np.uint8)
        num = cv2.resize(cv2.bitwise_and(patch.bgr, patch.bgr, mask=keep), (sw, shh), interpolation=cv2.INTER_AREA)
        den = cv2.resize(keep, (sw, shh), interpolation=cv2.INTER_AREA)
        box = max(3, int(round(0.08 / (t * k))) | 1)
        num = cv2.blur(num.astype(np.float32), (box, box))
        den = cv2.blur(den.astype(np.float32), (box, box))
        fill = num / np.maximum(den, 1.0)[..., None] * 255.0
        # no canopy at all around (a cluster of bolls): the shaded canopy's mean
        none = den < 8.0
        if none.any():
            mean = patch.bgr[~on].reshape(-1, 3).mean(0) if (~on).any() else np.array([40.0, 60.0, 45.0])
            fill[none] = mean
        fill = cv2.resize(np.clip(fill, 0, 255).astype(np.uint8), (w, h), interpolation=cv2.INTER_LINEAR)
        wall = patch.bgr.copy()
        np.copyto(wall, fill, where=on[..., None])
        bgra = np.empty((2 * h, w, 4), np.uint8)
        cv2.cvtColor(patch.bgr, cv2.COLOR_BGR2BGRA, dst=bgra[:h])
        cv2.cvtColor(wall, cv2.COLOR_BGR2BGRA, dst=bgra[h:])
        return {"bgra": bgra, "wall_ref": ref, "wall_ceil": ceil, "wall_rows": h}

    @staticmethod
    def _install(band: _Band, built: dict) -> None:
        for k, v in built.items():
            setattr(band, k, v)

    @staticmethod
    def _covers(win, fp) -> bool:
        return win[0] <= fp[0] and win[1] <= fp[1] and win[2] >= fp[2] and win[3] >= fp[3]

    def ensure_patch(self, pose, band: _Band | None = None, progress=None) -> Patch:
        """The cached patch of a band (default: the nearest) around the camera's footprint,
        rasterised again when the view leaves it. progress(fraction): how far a patch built here is.

        With `prefetch`, the next patch ahead of the vehicle is built by a background thread
        while the current one still covers the view (numpy and OpenCV release the GIL for most of
        it); a frame waits only when the view outruns it or leaves the predicted path."""
        pose = as_pose(pose)
        if band is None:
            band = min(self.bands, key=lambda b: b.texel_m)
        fp = self._footprint(band, pose)
        P = band.patch
        if P is None or not self._covers((P.x0_m, P.y0_m, P.x1_m, P.y1_m), fp):
            job = band.job
            band.job = None
            if job is not None and self._covers(job.win, fp):
                if not job.started:
                    job.start()
                job.thread.join()
                if job.error is not None:
                    raise job.error
                self._install(band, job.result)
                self.prefetch_hits += 1
            else:
                self._install(band, self._build(band, self._window(band, pose), band.patch, progress))
                self.sync_builds += 1
        if self.prefetch:
            self._prefetch(band, pose, fp)
        return band.patch

    def prepare(self, pose, progress=None) -> None:
        """Build every band's patch that a frame at `pose` needs, so that the frame renders without
        building one. progress(fraction): how far, weighed by each band's window area in texels."""
        pose = as_pose(pose)
        sizes = []
        for band in self.bands:
            x0, y0, x1, y1 = self._window(band, pose)
            sizes.append((x1 - x0) * (y1 - y0) / band.texel_m ** 2)
        total, done = sum(sizes) or 1.0, 0.0
        for band, size in zip(self.bands, sizes):
            step = None if progress is None else (lambda q, d=done, s=size: progress((d + q * s) / total))
            self.ensure_patch(pose, band, step)
            done += size
            if progress is not None:
                progress(done / total)

    TURN_AHEAD_RAD = math.pi / 4   # a turning view's prefetched patch covers this much more yaw
    # yaw change between two frames above which the view counts as turning: a headland turn or one
    # on the spot, not a pilot's steering corrections (0.003 rad a frame at 5 Hz), which would
    # otherwise flip the turn's sign and re-plan (and rebuild) the next patch every frame
    TURN_MIN_RAD = 0.01

    def _prefetch(self, band: _Band, pose: Pose, fp) -> None:
        """Start building the patch for where the view will leave the current one.

        The build is planned at once but started only once the view has moved: a vehicle standing
        at its start (the default graph's first frames, until the pilot's first command) needs it
        metres of driving later, and it would share the CPU with every node's start (the same
        window is built either way, so the frames are the same)."""
        last = band.last_pose
        band.last_pose = pose
        if not band.moved and last is not None and last != pose:
            band.moved = True
        if band.moved and band.job is not None and not band.job.started:
            band.job.start()
        c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
        if last is not None:
            dx, dy = pose.x_m - last.x_m, pose.y_m - last.y_m
            moved = dx * dx + dy * dy > 1e-6
            if moved:
                band.back = dx * c + dy * s < 0
            dyaw = math.remainder(pose.yaw_rad - last.yaw_rad, math.tau)
            if abs(dyaw) > self.TURN_MIN_RAD:
                band.turn = math.copysign(1.0, dyaw)
            elif moved:
                band.turn = 0.0
        if band.job is not None:
            if band.job.turn == band.turn or not band.turn:
                return  # planned for this; a turning job also covers the view that stops turning
            # the view started turning (or turns the other way) after this job was planned: plan
            # again (the old build finishes in its thread and is dropped)
            band.job = None
        ux, uy = (-c, -s) if band.back else (c, s)
        P = band.patch
        # distance along (ux, uy) before the footprint leaves the patch
        d = math.inf
        for lo, hi, u, plo, phi in ((fp[0], fp[2], ux, P.x0_m, P.x1_m), (fp[1], fp[3], uy, P.y0_m, P.y1_m)):
            if u > 1e-9:
                d = min(d, (phi - hi) / u)
            elif u < -1e-9:
                d = min(d, (lo - plo) / -u)
        d = max(0.0, d)
        ahead = Pose(pose.x_m + ux * d, pose.y_m + uy * d, pose.yaw_rad)
        win = self._window(band, ahead)
        turn = band.turn
        if turn:
            # turning (on the spot, or at a headland): the view sweeps round; the window also
            # covers the next TURN_AHEAD_RAD of yaw from here
            for k in range(1, 4):
                wk = self._window(band, Pose(pose.x_m, pose.y_m, pose.yaw_rad + turn * self.TURN_AHEAD_RAD * k / 3))
                win = (min(win[0], wk[0]), min(win[1], wk[1]), max(win[2], wk[2]), max(win[3], wk[3]))
        job = _Job(win)
        job.turn = turn
        old = band.patch

        def run():
            try:
                job.result = self._build(band, win, old)
            except BaseException as e:  # noqa: BLE001 -- handed to the frame that needs the patch
                job.error = e
        job.thread = threading.Thread(target=run, name="sim-patch-prefetch", daemon=True)
        self.prefetch_starts += 1
        band.job = job
        _JOBS.add(job)
        if band.moved:
            job.start()

    def _lod_gain(self, texel_m: float):
        """Colour gain (B, G, R) that makes a coarser level of detail as bright as the finest one.

        Texture octaves and micro-relief shading finer than a texel vanish at coarse texels, which
        shifts the mean colour; the gain is measured once on a fixed 1.5 m window of the field."""
        fine = min(b.texel_m for b in self.bands)
        if texel_m <= fine * 1.01:
            return None
        key = round(texel_m / fine)
        if key not in self._gains:
            x0, y0, _ = self.field.start_pose()
            a = self.field.patch(x0 + 2.0, y0 - 0.75, x0 + 3.5, y0 + 0.75, fine).bgr.reshape(-1, 3).mean(0)
            b = self.field.patch(x0 + 2.0, y0 - 0.75, x0 + 3.5, y0 + 0.75, texel_m).bgr.reshape(-1, 3).mean(0)
            self._gains[key] = tuple(float(v) for v in np.clip(a / np.maximum(b, 1.0), 0.5, 2.0)) + (1.0,)
        return self._gains[key]

    @property
    def patch(self) -> Patch | None:
        """The finest band's current patch."""
        return min(self.bands, key=lambda b: b.texel_m).patch

    # ---------------------------------------------------------------- rendering
    STRIP_PIXELS = 65536    # pixels per strip of the colour pass (whole image rows)

    def _depth_error(self, Zm, noise, Zn):
        """Zn := depth in mm with stereo error, 1000 Z + k Z² noise (OpenCV's fused calls)."""
        cv2.multiply(Zm, Zm, dst=Zn)
        cv2.multiply(Zn, noise, dst=Zn, scale=self.depth_k * 1000.0)
        cv2.scaleAdd(Zm, 1000.0, Zn, dst=Zn)

    def _colour_rows(self, band, a, b, zb, desc, out, Cx, Cy, Cz, c, s, gain, ideal, buf, noise=None):
        """Colour (into out, (b - a, W, 3)) and depth (desc, metres) of image rows a..b cast by a
        band; zb (their hit heights) is sharpened in place. noise: (colour noise, depth noise, Zn)
        rows a..b of the frame's windows: the colour noise is added and Zn gets the depth with its
        error (else neither is done here)."""
        n = b - a
        P = band.patch
        j0, j1 = a - band.r0, b - band.r0
        lev = band.levels[2]
        ax, ay, wb = lev[0][j0:j1], lev[1][j0:j1], lev[2][j0:j1]
        px, py, mx, my, bx, by = (buf[k][:n] for k in ("px", "py", "mx", "my", "bx", "by"))
        Czf = np.float32(Cz)
        inv = 1.0 / P.texel_m
        kx = np.float32((Cx - P.x0_m) * inv - 0.5)
        ky = np.float32((Cy - P.y0_m) * inv - 0.5)
        # texel travel per metre of descent: the rays' vehicle-frame slopes turned by the yaw
        cv2.addWeighted(ax, c * inv, ay, -s * inv, 0.0, dst=bx)
        cv2.addWeighted(ax, s * inv, ay, c * inv, 0.0, dst=by)

        def maps():
            # texel coordinates of each ray at height zb
            np.subtract(Czf, zb, out=desc)
            np.multiply(bx, desc, out=mx)
            np.add(mx, kx, out=mx)
            np.multiply(by, desc, out=my)
            np.add(my, ky, out=my)
        maps()
        # the hit height comes upsampled from 1/4 resolution: a fixed-point step on the full
        # resolution height field sharpens small things (bolls, leaf tips, gaps) where it stays
        # near the same surface (within SHARPEN_M), and the depth follows
        hz, u8 = buf["hz"][:n], buf["u8"][:n]
        for _ in range(self.SHARPEN_STEPS):
            cv2.remap(band.heightT, my, mx, cv2.INTER_LINEAR, dst=hz, borderMode=cv2.BORDER_REPLICATE)
            cv2.absdiff(zb, hz, dst=px)
            cv2.compare(px, self.SHARPEN_M, cv2.CMP_LE, dst=u8)
            cv2.copyTo(hz, u8, zb)
            maps()
        # walls of the height field (the sides of leaves and plants): a height field would smear
        # the rim texel down the wall; instead the wall shows the canopy texture displaced (by a
        # fixed smooth screen-space field: leaves at other depths) and darkens with depth below
        # the top of its own texel neighbourhood (more than WALL_M below it: a wall). A boll's
        # column is white down to a little below its centre, a wall below that (`_wall_layers`)
        below = buf["below"][:n]
        cv2.remap(band.wall_ref, my, mx, cv2.INTER_NEAREST, dst=below, borderMode=cv2.BORDER_REPLICATE)
        cv2.subtract(below, zb, dst=below)
        if band.wall_rows:
            # (and a ray left in the air above a boll, by the upsampling or the sharpening, is not
            # on it: drawn as a wall, from the boll-free colour)
            cv2.remap(band.wall_ceil, my, mx, cv2.INTER_NEAREST, dst=hz, borderMode=cv2.BORDER_REPLICATE)
            cv2.compare(zb, hz, cv2.CMP_GT, dst=u8)
            np.maximum(below, np.float32(1e-3), out=below, where=u8.view(bool))
        np.clip(below, 0.0, 0.35, out=below)
        if self.wall_texture:
            np.minimum(below, np.float32(0.02), out=hz)      # the displacement's amplitude
            jx, jy = self._wall_jitter(band, P.texel_m)
            cv2.multiply(hz, jx[j0:j1], dst=px)
            cv2.add(mx, px, dst=mx)
            cv2.multiply(hz, jy[j0:j1], dst=py)
            cv2.add(my, py, dst=my)
        if band.wall_rows:
            # walls read the boll-free copy of the colour (rows wall_rows.. of `bgra`)
            cv2.threshold(below, 0.0, float(band.wall_rows), cv2.THRESH_BINARY, dst=py)
            cv2.add(my, py, dst=my)
        bgra = buf["bgra"][:n]
        cv2.remap(band.bgra, my, mx, cv2.INTER_LINEAR, dst=bgra, borderMode=cv2.BORDER_REPLICATE)
        sh = buf["sh"][:n]
        cv2.addWeighted(below, -1.3, below, 0.0, 1.0, dst=sh)
        if not ideal:
            cv2.multiply(sh, self._vignette[a:b], dst=sh, scale=gain)
        cv2.cvtColor(bgra, cv2.COLOR_BGRA2BGR, dst=out)
        sh3 = buf["sh3"][:n]
        cv2.cvtColor(sh, cv2.COLOR_GRAY2BGR, dst=sh3)
        cv2.multiply(out, sh3, dst=out, dtype=cv2.CV_8U)
        np.multiply(desc, wb, out=desc)
        if noise is not None:
            cv2.addWeighted(out, 1.0, noise[0], 1.0, -128.0, dst=out)
            if noise[2] is not None:
                self._depth_error(desc, noise[1], noise[2])

    def _wall_jitter(self, band: _Band, texel_m: float):
        """The wall texture's displacement per metre below the top (texels), fixed per band."""
        key = (band.r0, texel_m)
        j = getattr(band, "_jitter", None)
        if j is None or j[0] != key:
            k = np.float32(self.wall_amp_m / texel_m / 0.02)
            sl = slice(band.r0, band.r1e)
            j = band._jitter = (key, self._wall_jx[sl] * k, self._wall_jy[sl] * k)
        return j[1], j[2]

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

    @staticmethod
    def _march_constants(band: _Band):
        """(steepest ray slope of level 0, level 1's step and safe descent per ray): they depend on
        the rays' slope magnitudes, which the vehicle's yaw does not change, so once per band."""
        key = (band.r_dil_m, Renderer.STEP_SIDE_M, Renderer.STEP_TEXELS, Renderer.STEP_MIN_M)
        cached = getattr(band, "_march", None)
        if cached is not None and cached[0] == key:
            return cached[1:]
        lev0, lev1 = band.levels[0], band.levels[1]
        amax = float(np.sqrt(lev0[0] ** 2 + lev0[1] ** 2)[lev0[3]].max()) if lev0[3].any() else 1.0
        amag = np.sqrt(lev1[0] ** 2 + lev1[1] ** 2).ravel()
        side = Renderer.STEP_TEXELS * band.texel_m if Renderer.STEP_TEXELS > 0 else Renderer.STEP_SIDE_M
        step = np.clip(np.float32(side) / np.maximum(amag, 1e-3),
                       Renderer.STEP_MIN_M, 0.05).astype(np.float32)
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

    def render(self, pose, seed: int | np.random.Generator = 0, out_rgb: np.ndarray | None = None,
               out_depth: np.ndarray | None = None, *, ideal: bool = False):
        """(bgr8 (H, W, 3) uint8, depth 16UC1 (H, W) uint16 mm, 0 = hole) at `pose`.

        seed: an int (this frame's noise seed; same seed, same bytes) or a Generator.
        out_rgb / out_depth: arrays to render into (e.g. loaned shared-memory frames); returned.
        ideal: no colour noise, exposure change or depth error/holes (for ground-truth checks).
        """
        rig = self.rig
        H, W = rig.height, rig.width
        rgb = _check_out(out_rgb, (H, W, 3), np.uint8, "out_rgb")
        depth = _check_out(out_depth, (H, W), np.uint16, "out_depth")
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng([int(seed), 5])
        pose = as_pose(pose)
        Cx, Cy, Cz, c, s = self._camera_in_field(pose)
        z = self.hit_height(pose)
        pr = self.field.params
        gain = 1.0 if ideal else float(math.exp(rng.normal(0, pr.exposure_sigma)))
        Zm = np.empty((H, W), np.float32)                  # optical-frame depth, metres
        # the colour pass goes through the image in strips of rows, so that its temporaries stay
        # in the CPU's cache (every step is per pixel)
        S = max(1, min(H, self.STRIP_PIXELS // W))
        buf = {k: np.empty((S, W), np.float32) for k in ("px", "py", "mx", "my", "hz", "below", "sh", "bx", "by")}
        buf["u8"] = np.empty((S, W), np.uint8)
        buf["bgra"] = np.empty((S, W, 4), np.uint8)
        buf["sh3"] = np.empty((S, W, 3), np.float32)
        noise = None
        if self.all_near and not ideal:
            # no far field or sky to paint over the colour: its noise and the depth's error are
            # added strip by strip too (windows drawn in the same order as below)
            oy, ox = int(rng.integers(0, self.pad)), int(rng.integers(0, self.pad))
            oy2, ox2 = int(rng.integers(0, self.pad)), int(rng.integers(0, self.pad))
            Zn = np.empty((H, W), np.float32)
            noise = (self._cnoise[oy:oy + H, ox:ox + W], self._dnoise[oy2:oy2 + H, ox2:ox2 + W], Zn)
        fades = []
        for band in self.bands:
            for a in range(band.r0, band.r1, S):
                b = min(band.r1, a + S)
                nz = None if noise is None else (noise[0][a:b], noise[1][a:b], noise[2][a:b])
                self._colour_rows(band, a, b, z[a:b], Zm[a:b], rgb[a:b], Cx, Cy, Cz, c, s, gain, ideal, buf, nz)
            if band.r1e > band.r1:
                # the next band's first rows at this level of detail, to cross-fade with
                a, b = band.r1, band.r1e
                ext = np.empty((b - a, W, 3), np.uint8)
                nz = None if noise is None else (noise[0][a:b], None, None)
                self._colour_rows(band, a, b, band.z_ext, np.empty((b - a, W), np.float32), ext,
                                  Cx, Cy, Cz, c, s, gain, ideal, buf, nz)
                fades.append((a, b, ext))
        for a, b, ext in fades:
            # from this level of detail at the seam to the next one SEAM_ROWS rows below it
            t = ((np.arange(b - a, dtype=np.float32) + 0.5) / (b - a))[:, None, None]
            rgb[a:b] = np.clip(ext * (1 - t) + rgb[a:b] * t + 0.5, 0, 255).astype(np.uint8)
        zlo, zhi = cv2.minMaxLoc(Zm)[:2]
        everywhere = self.all_near and zhi < self.render_range_m     # every pixel inside the range
        inside = self.down if everywhere else self.down & (Zm < self.render_range_m)
        if not self.all_near:
            far = self.down & ~inside
            np.copyto(rgb, self.far_bgr.astype(np.uint8), where=far[..., None])
            np.copyto(rgb, self.sky, where=~self.down[..., None])
        if ideal:
            dmm = np.where(inside, Zm * 1000.0 + 0.5, 0)
            np.copyto(depth, np.clip(dmm, 0, 65535), casting="unsafe")
            return rgb, depth
        if noise is None:
            # ---- colour noise
            oy, ox = int(rng.integers(0, self.pad)), int(rng.integers(0, self.pad))
            cv2.addWeighted(rgb, 1.0, self._cnoise[oy:oy + H, ox:ox + W], 1.0, -128.0, dst=rgb)
            # ---- depth: stereo error ∝ Z²
            oy2, ox2 = int(rng.integers(0, self.pad)), int(rng.integers(0, self.pad))
            Zn = np.empty((H, W), np.float32)
            self._depth_error(Zm, self._dnoise[oy2:oy2 + H, ox2:ox2 + W], Zn)
        else:
            Zn = noise[2]
        # ---- depth holes
        holes = self._holes(rgb, Zm, None if everywhere else inside, rng)
        if zlo < rig.min_range_m or zhi > rig.max_range_m:
            holes |= (Zm < rig.min_range_m) | (Zm > rig.max_range_m)
        if not self.all_near:
            holes |= ~inside
        np.copyto(Zn, np.float32(0.0), where=holes)
        cv2.add(Zn, 0.0, dst=depth, dtype=cv2.CV_16U)
        return rgb, depth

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


_JOBS: "weakref.WeakSet[_Job]" = weakref.WeakSet()


def reference_hits(r: Renderer, band: _Band, pose, step_m: float = 0.002):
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


def march_misses(r: Renderer, pose, step_m: float = 0.002) -> dict:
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


@atexit.register
def _stop_jobs() -> None:
    # a daemon thread still inside OpenCV when the interpreter finalises aborts the process: stop
    # the rasterisations in flight (they check at every stage) and wait for them
    field_mod.EXITING.set()
    for job in list(_JOBS):
        if job.started:
            try:
                job.thread.join(5.0)
            except BaseException:  # noqa: BLE001 -- a node's second stop signal (Stopped): exit now
                return


_CACHE: dict = {}


def renderer_for(field: Field, rig: CameraRig, *, prefetch: bool = False, disk_cache: bool = False) -> Renderer:
    """A cached Renderer per (field, rig) (the patch and noise buffers are reused; `truth` finds
    the camera's bolls in the same patch). prefetch=True: it builds patches ahead (see
    `Renderer.ensure_patch`); disk_cache=True: first patches come from rowpilot.sim.cache."""
    key = (id(field), rig)
    r = _CACHE.get(key)
    if r is None or r.field is not field:
        if len(_CACHE) > 8:
            _CACHE.clear()
        r = _CACHE[key] = Renderer(field, rig)
    if prefetch:
        r.prefetch = True
    if disk_cache:
        r.disk_cache = True
    return r


def render(field: Field, pose, rig: CameraRig, seed: int | np.random.Generator = 0,
           out_rgb: np.ndarray | None = None, out_depth: np.ndarray | None = None, *, ideal: bool = False):
    """Render colour (bgr8 (H, W, 3) uint8) and depth (16UC1 (H, W) uint16 mm, 0 = hole).

    pose: Pose, VehicleState or (x_m, y_m, yaw_rad) of the vehicle in the field frame.
    seed: this frame's noise seed (int) or a Generator. out_rgb/out_depth: caller's arrays to fill.
    """
    return renderer_for(field, rig).render(pose, seed, out_rgb, out_depth, ideal=ideal)


def render_pair(field: Field, pose, rig: CameraRig, seed: int = 0):
    """Left and right colour images of the stereo pair (for host-side stereo matching) + left depth.

    Returns (left bgr8, right bgr8, left depth 16UC1)."""
    left, depth = render(field, pose, rig, seed)
    right, _ = render(field, pose, rig.right(), seed + 1_000_003)
    return left, right, depth
