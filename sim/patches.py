"""Patch streaming: the field rasterised top-down around the camera's footprint, band by band.

Image rows are split into bands by their distance to the ground (`_make_bands`); each band keeps a
`Patch` (height + lit colour, rowpilot.sim.field) of the field around what its rays can hit from
the pose (`_footprint`), built again when the view leaves it, reusing what the old patch shares
(`_assemble`), and with `prefetch` built ahead of the vehicle in a background thread
(`_prefetch`). `_build` also derives what the ray march samples (dilations, the max pyramid) and
the colour layers (`_wall_layers`). A mixin of rowpilot.sim.render.Renderer (its march constants
and camera rays live there).
"""
from __future__ import annotations

import atexit
import math
import threading
import weakref

import cv2
import numpy as np

from rowpilot.sim import field as field_mod
from rowpilot.sim.field import Patch, seam_margin_m
from rowpilot.sim.pose import Pose, as_pose


class _Band:
    """A run of image rows rendered from one level of detail (texel size) of the field."""

    def __init__(self, r0, r1, texel_m, range_m, ax, ay, w, down, divisors):
        self.r0, self.r1, self.texel_m, self.range_m = r0, r1, texel_m, range_m
        self.levels = []
        for k in divisors:                        # the march's resolution divisors, full last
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


class PatchStream:
    """The patches of a Renderer's bands (see the module docstring)."""

    SEAM_ROWS = 32      # image rows over which neighbouring levels of detail are cross-faded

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
                             self.ax_v[sl], self.ay_v[sl], self.w[sl], self.down[sl], (self.COARSE, self.FINE, 1))
                band.r1e = r1e
                bands.append(band)
                start = j
        return bands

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


_JOBS: "weakref.WeakSet[_Job]" = weakref.WeakSet()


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
