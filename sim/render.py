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

The parts: patches.py (patch streaming), march.py (the ray march), sensor.py (the sensor model),
pose.py (the vehicle's pose); this module sets them up per (field, rig) and runs the colour pass.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from rowpilot.errors import ShapeError
from rowpilot.sim.camera import CameraRig
from rowpilot.sim.field import Field
from rowpilot.sim.march import RayMarch
from rowpilot.sim.patches import PatchStream, _Band
from rowpilot.sim.pose import Pose, as_pose
from rowpilot.sim.sensor import SensorModel


def _check_out(arr, shape, dtype, name):
    if arr is None:
        return np.empty(shape, dtype)
    if arr.shape != shape or arr.dtype != dtype:
        raise ShapeError(f"render: {name} must be {shape} {np.dtype(dtype)}, found {arr.shape} {arr.dtype}")
    return arr


class Renderer(PatchStream, RayMarch, SensorModel):
    """Renders one field through one rig; keeps the pose-independent work and the patch cache.

    Image rows are split into bands by their distance to the ground; each band ray-casts its own
    level of detail (texel 1×, 4×, 16× the field's texel_m), chosen so that a texel stays about
    1/3 of the pixel footprint at the band's far end.
    """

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
        self._init_sensor(rng)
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

    STRIP_PIXELS = 65536    # pixels per strip of the colour pass (whole image rows)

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
