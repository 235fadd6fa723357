"""Feature maps on the ground plane and the crop-row pattern detectors of seed 004.

Winterhalter, Fleckenstein, Dornhege, Burgard: "Crop row detection on tiny plants with the Pattern
Hough transform", IEEE Robotics and Automation Letters 3(4), 2018. §III (feature maps), §IV-A Line
Hough, §IV-B Dual-Line Hough (eq. 4), §IV-C Pattern Hough (eqs. 2, 5), §IV-D Pattern RANSAC, §V
(resolutions 0.57° and 1 cm, RANSAC 2 500 / 5 000 / 25 000 iterations).

A line is r = x·cos θ + y·sin θ (eq. 1, vehicle frame: x forward, y left); a pattern p_{o,θ,s} is the
lines r = n·s + o, o ∈ [0, s) (eq. 2). Rows along the vehicle's x axis have θ ≈ 90°.

Readings and departures:
* TGI (§III-a cites Hunt et al. 2011) is taken in its camera form TGI = G − 0.39·R − 0.61·B on colours
  in [0, 1] (Hunt et al. 2013), on which the paper's threshold 0.06 is meaningful.
* "Re-weight by the squared distance from the camera" (§III-a): cell weight × (distance / 1 m)².
* Height features (§III-b): the paper takes heights in the robot frame; a real camera's mounting is
  never exact, so heights are taken above a least-squares ground plane fitted to the lowest 50 % of
  points (ours), then the highest 10 % are kept with their height as weight.
* The Pattern Hough histogram is computed per θ by binning r at the 1 cm resolution, then folding the
  1-D histogram at each spacing s (bin index mod s): the same bins as mapping each cell onto H_P(c).
  Its maximum is searched coarse to fine (ours, `hough_search`): a bound per block of θ prunes the
  (θ, s) folds that cannot hold it, and the result is the exhaustive search's (`pattern_hough`).
* Pattern RANSAC counts an iteration per candidate evaluated (samples whose spacing falls outside
  [s−, s+] are redrawn, at most 20× the iterations); a cell lies on a pattern when its distance to the
  nearest line is within `ransac_tolerance_m` (the paper gives no value).
* `theta_range_deg` < 180 searches θ only that far either side of 90° (rows roughly ahead), a speed
  option; 180 is the paper's θ ∈ [0, π).

Not in the paper (ours, all off by default; `rowpilot eval rows`'s presets use them):
* `segment_colour`: the index (`colour_index`: TGI, or ExG / ExG−ExR / CIVE as the CRBD detector
  computes them) smoothed by a Gaussian of `colour_smooth_px`, thresholded at the paper's fixed 0.06,
  at the soil's median + `colour_noise_k` robust σ ("noise"), or by Otsu ("otsu"; with seedlings on
  ~0.5 % of the pixels Otsu splits the soil instead). Per-pixel colour noise of σ = 6 counts alone
  puts 2 % of the soil above TGI 0.06; smoothed and cut at 3σ, 0.1 %.
* `hough_score="excess"`: H_P − total weight / s, the support over what a row-free map gives (the mean
  of H_P over o at any θ): with the paper's plain support a finer comb collects more weeds and noise
  and s− wins on sparse seedlings. The same bound holds after subtracting (it depends on s only).
* `pattern_refine="lsq"`: the pattern's rows re-fitted as weighted centre lines (`refine_pattern`).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rowpilot.errors import ShapeError
from rowpilot.geometry import Camera
from rowpilot.nodes.rows.geometry import Row, RowsResult, summarise
from rowpilot.nodes.rows.params import RowsParams


@dataclass(frozen=True)
class FeatureMap:
    """Sparse feature map: cell centres (N, 2) m in the vehicle frame and weights (N,) > 0."""

    xy_m: np.ndarray
    weight: np.ndarray
    cell_m: float

    @property
    def empty(self) -> bool:
        return len(self.weight) == 0


@dataclass(frozen=True)
class Pattern:
    """p_{o,θ,s}: o, s in m, θ in rad (normal angle); support = accumulated weight on the pattern."""

    o: float
    theta: float
    s: float
    support: float
    total: float  # total feature weight
    contrast: float  # (support − mean support over offsets at this θ, s) / support, in [0, 1]


def tgi(bgr: np.ndarray) -> np.ndarray:
    """Triangular greenness index, camera form: G − 0.39 R − 0.61 B on [0, 1]. bgr: (H, W, 3) uint8."""
    if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
        raise ShapeError(f"colour image must be (H, W, 3) uint8, found {bgr.shape} {bgr.dtype}")
    b, g, r = cv2.split(bgr)
    return cv2.addWeighted(cv2.addWeighted(g, 1 / 255, r, -0.39 / 255, 0, dtype=cv2.CV_32F), 1.0,
                           b, -0.61 / 255, 0, dtype=cv2.CV_32F)


def _grid(xy: np.ndarray, w: np.ndarray, params: RowsParams) -> FeatureMap:
    """Sum the weights (N,) of ground points xy (N, 2) m into `cell_m` cells; cells in row-major order."""
    c = params.cell_m
    nx = int(np.ceil((params.map_x_max_m - params.map_x_min_m) / c))
    ny = int(np.ceil(2 * params.map_y_half_m / c))
    ix = np.floor((xy[:, 0] - params.map_x_min_m) / c).astype(np.int64)
    iy = np.floor((xy[:, 1] + params.map_y_half_m) / c).astype(np.int64)
    ok = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    # the occupied cells only (sorted, as a dense nx·ny bincount would list them, without its 300 k bins)
    cells, inv = np.unique(ix[ok] * ny + iy[ok], return_inverse=True)
    weight = np.bincount(inv.ravel(), w[ok], len(cells))
    nz = weight != 0
    cells, weight = cells[nz], weight[nz]
    xy_c = np.column_stack([params.map_x_min_m + (cells // ny + 0.5) * c, -params.map_y_half_m + (cells % ny + 0.5) * c])
    return FeatureMap(xy_c, weight, c)


def _keep_best(fm: FeatureMap, fraction: float) -> FeatureMap:
    if fm.empty:
        return fm
    thr = np.quantile(fm.weight, 1 - fraction)
    keep = fm.weight >= thr
    return FeatureMap(fm.xy_m[keep], fm.weight[keep], fm.cell_m)


def _otsu(values: np.ndarray, bins: int = 256) -> float:
    """Otsu's threshold of `values` (1-D float): the cut maximising the between-class variance."""
    lo, hi = float(values.min()), float(values.max())
    if hi <= lo:
        return hi
    hist, edges = np.histogram(values, bins, (lo, hi))
    p = hist / hist.sum()
    mids = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(p)
    m0 = np.cumsum(p * mids)
    mt = m0[-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (mt * w0 - m0) ** 2 / (w0 * (1 - w0))
    return float(edges[1:][int(np.nanargmax(between[:-1]))])


def segment_colour(bgr: np.ndarray, params: RowsParams = RowsParams()) -> tuple[np.ndarray, float, float]:
    """The vegetation index of `bgr` (H, W, 3) uint8 per `params` and its threshold. Returns the index
    (H, W) float32, the threshold (pixels above it are vegetation) and the floor subtracted from the
    index for the weight (0 with the paper's fixed threshold, where the weight is TGI itself; the
    soil's median otherwise, so that any index gives soil ≈ 0)."""
    if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
        raise ShapeError(f"colour image must be (H, W, 3) uint8, found {bgr.shape} {bgr.dtype}")
    if params.colour_index == "tgi":
        g = tgi(bgr)
    else:
        from rowpilot.nodes.rows.vanishing import vegetation_index

        g = vegetation_index(bgr, params.colour_index)
    if params.colour_smooth_px > 0:
        # per-pixel colour noise alone passes a threshold; plants span pixels. The index is smoothed
        # (one float channel: half the time of the colour image's three, and the same for the linear
        # TGI and CIVE up to the 8-bit rounding of a smoothed image)
        g = cv2.GaussianBlur(g, (0, 0), params.colour_smooth_px)
    if params.colour_threshold == "fixed":
        return g, float(params.tgi_threshold), 0.0
    sample = g[::4, ::4].ravel()  # the statistics on 1/16 of the pixels, for speed
    med = _median(sample)
    if params.colour_threshold == "otsu":
        return g, _otsu(sample), med
    sigma = 1.4826 * _median(np.abs(sample - med))
    return g, med + params.colour_noise_k * sigma, med


def _median(v: np.ndarray) -> float:
    """The upper median of a 1-D array (np.partition: ~10× np.median's time on these sizes)."""
    k = len(v) // 2
    return float(np.partition(v, k)[k])


def feature_map_colour(bgr: np.ndarray, camera: Camera, params: RowsParams = RowsParams()) -> FeatureMap:
    """§III-a: TGI > threshold (`segment_colour`; the paper's by default), each pixel's ray meets the
    ground in a cell whose weight grows by the index (above the soil's median, for the adaptive
    thresholds); weights × squared distance from the camera; the best `keep_colour` of cells kept."""
    if bgr.shape[:2] != (camera.height, camera.width):
        raise ShapeError(f"colour image {bgr.shape[:2]} does not match the calibration ({camera.height}, {camera.width})")
    g, thr, floor = segment_colour(bgr, params)
    idx = np.flatnonzero(g.ravel() > thr)  # row-major, as np.nonzero, ~10× faster
    if len(idx) > params.max_feature_points:
        idx = idx[np.linspace(0, len(idx) - 1, params.max_feature_points).astype(np.int64)]
    vv, uu = np.divmod(idx, g.shape[1])
    if len(vv) == 0:
        return FeatureMap(np.zeros((0, 2)), np.zeros(0), params.cell_m)
    xy, ok = camera.pixels_to_ground(np.column_stack([uu, vv]).astype(np.float64))
    w = (g[vv, uu].astype(np.float64) - floor)[ok]
    xy = xy[ok]
    cam = camera.T_vehicle_camera[:3, 3]
    dist2 = (xy[:, 0] - cam[0]) ** 2 + (xy[:, 1] - cam[1]) ** 2 + cam[2] ** 2
    return _keep_best(_grid(xy, w * dist2, params), params.keep_colour)


def feature_map_depth(depth_mm: np.ndarray, camera: Camera, params: RowsParams = RowsParams()) -> FeatureMap:
    """§III-b: 3-D points (every `depth_stride`-th pixel), height above the ground plane, the highest
    `keep_depth` kept, weight = height."""
    p, _ = camera.points_from_depth(depth_mm, params.depth_stride)
    inside = (p[:, 0] >= params.map_x_min_m) & (p[:, 0] < params.map_x_max_m) & (np.abs(p[:, 1]) < params.map_y_half_m)
    p = p[inside]
    if len(p) < 10:
        return FeatureMap(np.zeros((0, 2)), np.zeros(0), params.cell_m)
    # ground plane z = a·x + b·y + c through the lower half of the points (ours, see module docstring)
    low = p[p[:, 2] <= np.median(p[:, 2])]
    A = np.column_stack([low[:, 0], low[:, 1], np.ones(len(low))])
    coef, *_ = np.linalg.lstsq(A, low[:, 2], rcond=None)
    h = p[:, 2] - (coef[0] * p[:, 0] + coef[1] * p[:, 1] + coef[2])
    thr = np.quantile(h, 1 - params.keep_depth)
    # the paper keeps the highest 10 % whatever they are; on bare soil those are clods, so heights
    # under `min_height_m` can be dropped too (ours, 0 = off)
    keep = (h >= thr) & (h > max(params.min_height_m, 0.0))
    return _grid(p[keep, :2], h[keep], params)


def _thetas(params: RowsParams) -> np.ndarray:
    step = np.deg2rad(params.theta_res_deg)
    if params.theta_range_deg >= 180:
        return np.arange(0, np.pi, step)
    half = np.deg2rad(params.theta_range_deg)
    return np.pi / 2 + np.arange(-half, half + step / 2, step)


def _r_hist(fm: FeatureMap, thetas: np.ndarray, res: float):
    """Histogram of r = x cos θ + y sin θ at resolution `res` per θ: (Θ, L) and r of bin 0."""
    r = fm.xy_m[:, 0][None, :] * np.cos(thetas)[:, None] + fm.xy_m[:, 1][None, :] * np.sin(thetas)[:, None]
    r0 = float(r.min())
    bins = np.floor((r - r0) / res).astype(np.int64)
    L = int(bins.max()) + 1
    flat = bins + (np.arange(len(thetas)) * L)[:, None]
    h = np.bincount(flat.ravel(), np.broadcast_to(fm.weight, r.shape).ravel(), len(thetas) * L)
    return h.reshape(len(thetas), L), r0


def _spacings(params: RowsParams) -> np.ndarray:
    res = params.offset_res_m
    lo = params.expected_spacing_m - params.spacing_tolerance_m
    hi = params.expected_spacing_m + params.spacing_tolerance_m
    return np.arange(np.round(lo / res), np.round(hi / res) + 1).astype(np.int64)  # in bins


def _line_histogram(fm: FeatureMap, thetas: np.ndarray, res: float) -> tuple[np.ndarray, float]:
    """H_L: weight of the cells at r = x cos θ + y sin θ, binned at `res` from r0 (a multiple of res)
    common to all θ. Returns h (Θ, L) and r0 m."""
    T = len(thetas)
    r = fm.xy_m[:, 0][None, :] * np.cos(thetas)[:, None] + fm.xy_m[:, 1][None, :] * np.sin(thetas)[:, None]
    r0 = float(np.floor(r.min() / res) * res)
    rb = np.floor((r - r0) / res).astype(np.int64)  # (Θ, N)
    L = int(rb.max()) + 1
    rb += (np.arange(T, dtype=np.int64) * L)[:, None]
    h = np.bincount(rb.ravel(), np.broadcast_to(fm.weight, r.shape).ravel(), T * L)
    return h.reshape(T, L), r0


def _fold(h: np.ndarray, s: int, shift: int) -> np.ndarray:
    """(Θ, L) line histogram folded into (Θ, s) offset bins: bin b → offset bin (b + shift) mod s.

    Each output is a sum over the comb b ≡ o − shift (mod s) taken in increasing b, whatever Θ is:
    folding a subset of rows gives bit for bit the rows of folding all of them."""
    T, L = h.shape
    n = -(-(L + shift) // s)
    padded = np.zeros((T, n * s))
    padded[:, shift:shift + L] = h
    return np.add.reduce(padded.reshape(T, n, s), axis=1)


def _pattern(best: tuple, thetas: np.ndarray, res: float, fm: FeatureMap) -> Pattern:
    support, t, o, s, mean = best
    return Pattern(o=(o + 0.5) * res, theta=float(thetas[t]), s=s * res, support=support,
                   total=float(fm.weight.sum()), contrast=max(0.0, (support - mean) / max(support, 1e-12)))


def pattern_hough_exhaustive(fm: FeatureMap, params: RowsParams = RowsParams()) -> Pattern | None:
    """§IV-C as written: H_P over every θ, s ∈ [s−, s+] and o ∈ [0, s); its maximum. The reference
    for `pattern_hough` (same (θ, o, s), same ties: the smallest s, then θ, then o)."""
    if fm.empty:
        return None
    res = params.offset_res_m
    thetas = _thetas(params)
    h, r0 = _line_histogram(fm, thetas, res)
    base = int(round(r0 / res))
    best, best_v = (-1.0, 0, 0, 0, 0.0), -np.inf
    for s in _spacings(params):
        s = int(s)
        # a cell at r = r0 + b·res belongs to offset bin (b + r0/res) mod s, so that o ∈ [0, s)
        H = _fold(h, s, base % s)
        t, o = np.unravel_index(int(np.argmax(H)), H.shape)
        v = float(H[t, o]) - _null_support(fm, s, params)
        if v > best_v:
            best, best_v = (float(H[t, o]), int(t), int(o), s, float(H[t].mean())), v
    return _pattern(best, thetas, res, fm)


def _null_support(fm: FeatureMap, s_bins: int, params: RowsParams) -> float:
    """What `hough_score` subtracts from H_P at spacing s (bins): 0 for "support" (the paper); for
    "excess" (ours) the mean of H_P over o at any (θ, s), i.e. the support a map without rows puts on a
    pattern, total weight / s — the same for every θ and o, so it only reorders spacings: without it
    a finer comb collects more of the weeds and noise (s− wins on sparse seedlings)."""
    return float(fm.weight.sum()) / s_bins if params.hough_score == "excess" else 0.0


def pattern_hough(fm: FeatureMap, params: RowsParams = RowsParams(), stats: dict | None = None) -> Pattern | None:
    """§IV-C: the maximum of H_P over θ, s ∈ [s−, s+] and o ∈ [0, s), jointly, found coarse to fine.

    `hough_search="exhaustive"` runs `pattern_hough_exhaustive`. Otherwise (branch and bound, ours):
    the θ axis is cut into blocks of `hough_theta_block` angles; the fold of the block's bin-wise
    maximum of H_L bounds every H_P entry of the block from above (each comb sum of maxima ≥ the comb
    sum at any one θ of the block; the fold adds in the same order, and float addition is monotone).
    (block, s) pairs are then folded exactly in decreasing order of their bound until the bound falls
    below the best entry found: the result is the exhaustive search's maximum, ties broken the same way.
    `stats`, if given, receives the number of exact (block, s) folds and of (block, s) pairs."""
    if params.hough_search == "exhaustive":
        return pattern_hough_exhaustive(fm, params)
    if fm.empty:
        return None
    res = params.offset_res_m
    thetas = _thetas(params)
    T = len(thetas)
    h, r0 = _line_histogram(fm, thetas, res)
    base = int(round(r0 / res))
    B = max(1, int(params.hough_theta_block))
    starts = np.arange(0, T, B)
    full = (T // B) * B
    hmax = h[:full].reshape(T // B, B, -1).max(axis=1)  # (Θ/B, L) bin-wise maximum over each block
    if full < T:
        hmax = np.vstack([hmax, h[full:].max(axis=0)])
    spacings = [int(s) for s in _spacings(params)]
    bound = np.empty((len(starts), len(spacings)))
    for j, s in enumerate(spacings):
        bound[:, j] = _fold(hmax, s, base % s).max(axis=1)
    # relative slack for the rounding of sums of positive weights (< 1e-13 at these sizes)
    bound *= 1 + 1e-9
    null = np.array([_null_support(fm, s, params) for s in spacings])
    bound -= null[None, :]
    best_v, key, mean, sup = -np.inf, (0, 0, 0), 0.0, -1.0
    folds = 0
    for idx in np.argsort(-bound, axis=None, kind="stable"):
        bi, j = divmod(int(idx), len(spacings))
        if bound[bi, j] < best_v:
            break
        s, t0 = spacings[j], int(starts[bi])
        H = _fold(h[t0:t0 + B], s, base % s)
        folds += 1
        t, o = np.unravel_index(int(np.argmax(H)), H.shape)
        v, k = float(H[t, o]) - null[j], (s, t0 + int(t), int(o))
        if v > best_v or (v == best_v and k < key):
            best_v, key, mean, sup = v, k, float(H[t].mean()), float(H[t, o])
    if stats is not None:
        stats["exact_folds"] = folds
        stats["block_pairs"] = len(starts) * len(spacings)
    s, t, o = key
    return _pattern((sup, t, o, s, mean), thetas, res, fm)


def line_hough(fm: FeatureMap, params: RowsParams = RowsParams()):
    """§IV-A: the best single line (θ*, r*) and the (Θ, L) histogram with its r of bin 0."""
    thetas = _thetas(params)
    h, r0 = _r_hist(fm, thetas, params.offset_res_m)
    t, b = np.unravel_index(int(np.argmax(h)), h.shape)
    return thetas, h, r0, int(t), int(b)


def _pattern_from_line(theta: float, r: float, s: float, support: float, total: float, contrast: float) -> Pattern:
    return Pattern(o=float(r % s), theta=float(theta), s=float(s), support=support, total=total, contrast=contrast)


def line_hough_pattern(fm: FeatureMap, params: RowsParams = RowsParams()) -> Pattern | None:
    """§IV-A with the pre-given spacing s* = expected_spacing_m."""
    if fm.empty:
        return None
    thetas, h, r0, t, b = line_hough(fm, params)
    r = r0 + (b + 0.5) * params.offset_res_m
    sup = float(h[t, b])
    return _pattern_from_line(thetas[t], r, params.expected_spacing_m, sup, float(fm.weight.sum()),
                              max(0.0, 1 - float(h[t].mean()) / max(sup, 1e-12)))


def dual_line_hough(fm: FeatureMap, params: RowsParams = RowsParams()) -> Pattern | None:
    """§IV-B eq. 4: the best parallel line at s− ≤ |r* − r'| ≤ s+ gives the spacing."""
    if fm.empty:
        return None
    thetas, h, r0, t, b = line_hough(fm, params)
    sp = _spacings(params)
    cand = np.concatenate([b - sp[::-1], b + sp])
    cand = cand[(cand >= 0) & (cand < h.shape[1])]
    if len(cand) == 0:
        return line_hough_pattern(fm, params)
    b2 = int(cand[np.argmax(h[t, cand])])
    res = params.offset_res_m
    r = r0 + (b + 0.5) * res
    sup = float(h[t, b] + h[t, b2])
    return _pattern_from_line(thetas[t], r, abs(b2 - b) * res, sup, float(fm.weight.sum()),
                              max(0.0, 1 - 2 * float(h[t].mean()) / max(sup, 1e-12)))


def pattern_ransac(fm: FeatureMap, params: RowsParams = RowsParams(), iterations: int | None = None,
                   rng: np.random.Generator | None = None) -> Pattern | None:
    """§IV-D: three cells → line through the first two, spacing = the third's distance; keep the
    candidate with the most weight within `ransac_tolerance_m` of its lines. Seeded by `params.seed`."""
    if fm.empty or len(fm.weight) < 3:
        return None
    n_iter = params.ransac_iterations if iterations is None else iterations
    rng = np.random.default_rng(params.seed) if rng is None else rng
    lo = params.expected_spacing_m - params.spacing_tolerance_m
    hi = params.expected_spacing_m + params.spacing_tolerance_m
    xy, w = fm.xy_m, fm.weight
    N = len(w)
    cands = []
    drawn = 0
    while sum(len(c[0]) for c in cands) < n_iter and drawn < 20 * n_iter:
        k = max(n_iter, 256)
        drawn += k
        i = rng.integers(0, N, size=(k, 3))
        p1, p2, p3 = xy[i[:, 0]], xy[i[:, 1]], xy[i[:, 2]]
        d = p2 - p1
        norm = np.hypot(d[:, 0], d[:, 1])
        ok = norm > 1e-9
        nrm = np.column_stack([-d[:, 1], d[:, 0]]) / np.where(ok, norm, 1)[:, None]  # unit normal
        theta = np.arctan2(nrm[:, 1], nrm[:, 0])
        r = (p1 * nrm).sum(axis=1)
        s = np.abs(((p3 - p1) * nrm).sum(axis=1))
        ok &= (s >= lo) & (s <= hi)
        cands.append((theta[ok], r[ok], s[ok]))
    theta = np.concatenate([c[0] for c in cands])[:n_iter]
    r = np.concatenate([c[1] for c in cands])[:n_iter]
    s = np.concatenate([c[2] for c in cands])[:n_iter]
    if len(theta) == 0:
        return None
    best_sup, best_i = -1.0, 0
    tol = params.ransac_tolerance_m
    for start in range(0, len(theta), 512):
        sl = slice(start, start + 512)
        rr = xy[:, 0][None, :] * np.cos(theta[sl])[:, None] + xy[:, 1][None, :] * np.sin(theta[sl])[:, None]
        frac = (rr - r[sl, None]) / s[sl, None]
        dist = np.abs(frac - np.round(frac)) * s[sl, None]
        sup = ((dist <= tol) * w[None, :]).sum(axis=1)
        j = int(np.argmax(sup))
        if sup[j] > best_sup:
            best_sup, best_i = float(sup[j]), start + j
    th, rb, sb = float(theta[best_i]), float(r[best_i]), float(s[best_i])
    if th < 0:  # normal angle in [0, π)
        th, rb = th + np.pi, -rb
    # contrast: support against the mean support of the same (θ, s) shifted by a random offset
    rr = xy[:, 0] * np.cos(th) + xy[:, 1] * np.sin(th)
    shifts = np.linspace(0, sb, 16, endpoint=False)
    frac = (rr[None, :] - rb - shifts[:, None]) / sb
    mean = float(((np.abs(frac - np.round(frac)) * sb <= tol) * w[None, :]).sum(axis=1).mean())
    return Pattern(o=rb % sb, theta=th, s=sb, support=best_sup, total=float(w.sum()),
                   contrast=max(0.0, (best_sup - mean) / max(best_sup, 1e-12)))


DETECTORS = {
    "pattern-hough": pattern_hough,
    "line-hough": line_hough_pattern,
    "dual-line-hough": dual_line_hough,
    "ransac": pattern_ransac,
}


def refine_pattern(pat: Pattern, fm: FeatureMap, params: RowsParams, passes: int = 2) -> Pattern:
    """Least-squares refinement of a pattern (ours, `pattern_refine="lsq"`): the cells within
    `refine_band` × s of a line are assigned to it; one common slope b of the across-line coordinate
    against the along-line one (each line about its own weighted mean) turns θ by −atan b; then the
    lines' weighted mean r against their index n gives o and s (s kept with one line). The Hough's
    1-cm / 0.57° bins and its maximum over wide canopies (a 0.5 m canopy seen over 1.5 m tilts the
    best bin by up to 10°) are replaced by the weighted centre lines of the rows."""
    xy, w = fm.xy_m, fm.weight
    theta, o, s = pat.theta, pat.o, pat.s
    for _ in range(passes):
        c, sn = np.cos(theta), np.sin(theta)
        r = xy[:, 0] * c + xy[:, 1] * sn
        t = -xy[:, 0] * sn + xy[:, 1] * c
        n = np.round((r - o) / s).astype(np.int64)
        d = r - (n * s + o)
        on = np.abs(d) <= params.refine_band * s
        if on.sum() < 3:
            return pat
        n, r, t, ww = n[on], r[on], t[on], w[on]
        ids, inv = np.unique(n, return_inverse=True)
        W = np.bincount(inv, ww)
        tm = np.bincount(inv, ww * t) / W
        rm = np.bincount(inv, ww * r) / W
        dt, dr = t - tm[inv], r - rm[inv]
        den = float((ww * dt * dt).sum())
        if den <= 0:
            return pat
        b = float((ww * dt * dr).sum()) / den
        theta = theta - np.arctan(b)
        c, sn = np.cos(theta), np.sin(theta)
        rr = xy[on][:, 0] * c + xy[on][:, 1] * sn
        rm = np.bincount(inv, ww * rr) / W
        if len(ids) >= 2:
            A = np.column_stack([np.ones(len(ids)), ids.astype(np.float64)]) * np.sqrt(W)[:, None]
            (o_new, s_new), *_ = np.linalg.lstsq(A, rm * np.sqrt(W), rcond=None)
            lo = params.expected_spacing_m - params.spacing_tolerance_m
            hi = params.expected_spacing_m + params.spacing_tolerance_m
            if lo <= s_new <= hi:
                o, s = float(o_new), float(s_new)
            else:
                o = float(np.average(rm - ids * s, weights=W))
        else:
            o = float(rm[0] - ids[0] * s)
    if theta < 0 or theta >= np.pi:  # normal angle in [0, π)
        k = np.floor(theta / np.pi)
        theta, o = theta - k * np.pi, o * (-1 if int(k) % 2 else 1)
    return Pattern(o=float(o % s), theta=float(theta), s=float(s), support=pat.support, total=pat.total,
                   contrast=pat.contrast)


def pattern_rows(pat: Pattern, fm: FeatureMap, camera: Camera | None, params: RowsParams) -> list[Row]:
    """The pattern's lines that carry features (≥ 5 % of the support within max(2 bins, s/10) of the
    line), as Rows (vehicle frame + image polylines)."""
    c, s_ = np.cos(pat.theta), np.sin(pat.theta)
    if abs(s_) < 1e-6:  # lines along the y axis have no offset at x = 0
        return []
    r_f = fm.xy_m[:, 0] * c + fm.xy_m[:, 1] * s_
    n_lo, n_hi = int(np.floor((r_f.min() - pat.o) / pat.s)), int(np.ceil((r_f.max() - pat.o) / pat.s))
    tol = max(2 * params.offset_res_m, 0.1 * pat.s)
    ns = np.arange(n_lo, n_hi + 1)
    if tol < 0.5 * pat.s:  # each cell is near one line at most: one pass over the cells
        n_c = np.round((r_f - pat.o) / pat.s).astype(np.int64)
        on = np.abs(r_f - (n_c * pat.s + pat.o)) <= tol
        line_w = np.bincount(n_c[on] - n_lo, fm.weight[on], len(ns))
    else:
        line_w = np.array([fm.weight[np.abs(r_f - (n * pat.s + pat.o)) <= tol].sum() for n in ns])
    ns = ns[line_w >= 0.05 * pat.support]
    # line r = x cos θ + y sin θ → y = r/sin θ − x·cos θ/sin θ
    offsets = (ns * pat.s + pat.o) / s_
    heading = float(np.arctan2(-c, s_))
    polys = [np.zeros((0, 2))] * len(ns)
    if camera is not None and len(ns):
        xs = np.linspace(max(params.map_x_min_m, 0.05), params.map_x_max_m, 12)
        ground = np.stack([np.broadcast_to(xs, (len(ns), len(xs))), offsets[:, None] + np.tan(heading) * xs], axis=-1)
        uv, ok = camera.ground_to_pixels(ground.reshape(-1, 2))
        inside = ok & (uv[:, 0] >= 0) & (uv[:, 0] < camera.width) & (uv[:, 1] >= 0) & (uv[:, 1] < camera.height)
        uv, inside = uv.reshape(len(ns), len(xs), 2), inside.reshape(len(ns), len(xs))
        polys = [uv[i][inside[i]] for i in range(len(ns))]
    return [Row(float(off), heading, poly) for off, poly in zip(offsets, polys)]


def detect_pattern(camera: Camera, params: RowsParams = RowsParams(), bgr: np.ndarray | None = None,
                   depth_mm: np.ndarray | None = None) -> RowsResult:
    """Feature map (colour or depth, `params.feature`) → pattern (`params.pattern_algorithm`) → rows."""
    if params.feature == "colour":
        if bgr is None:
            raise ShapeError("feature='colour' needs the colour image, found None")
        fm = feature_map_colour(bgr, camera, params)
    else:
        if depth_mm is None:
            raise ShapeError("feature='depth' needs the depth image, found None")
        fm = feature_map_depth(depth_mm, camera, params)
    if fm.empty or len(fm.weight) < 10:
        return RowsResult.none(f"{len(fm.weight)} feature cells", features=len(fm.weight))
    pat = DETECTORS[params.pattern_algorithm](fm, params)
    if pat is None:
        return RowsResult.none("no pattern within the spacing range", features=len(fm.weight))
    # cells on the pattern (within one Hough bin of a line): a handful of weeds on bare soil also make
    # a high-contrast pattern, so confidence needs `min_pattern_cells` of them (ours)
    rr = fm.xy_m[:, 0] * np.cos(pat.theta) + fm.xy_m[:, 1] * np.sin(pat.theta)
    frac = (rr - pat.o) / pat.s
    on = int((np.abs(frac - np.round(frac)) * pat.s <= params.offset_res_m).sum())
    conf = pat.contrast * min(1.0, on / max(params.min_pattern_cells, 1))
    quality = "good" if conf >= params.good_confidence else "moderate" if conf >= params.moderate_confidence else "none"
    detail = dict(cells_on_pattern=on, o_m=pat.o, theta_rad=pat.theta, s_m=pat.s, support=pat.support, features=len(fm.weight))
    if quality == "none":
        return RowsResult.none(f"pattern confidence {conf:.2f} < {params.moderate_confidence} ({on} cells on it)", conf, **detail)
    if params.pattern_refine == "lsq":
        pat = refine_pattern(pat, fm, params)
    return summarise(pattern_rows(pat, fm, camera, params), quality, conf, spacing_m=pat.s, **detail)
