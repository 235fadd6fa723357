"""Image-space row pattern: parallel equidistant rows seen through an uncalibrated camera.

Parallel, equally spaced lines on a flat ground project to lines through one vanishing point
(u_vp, v_vp), equally spaced along every image row: row k crosses image row v at

    u_k(v) = u_vp + (v − v_vp)·τ·(ψ + k)            k ∈ ℤ,  spacing d(v) = τ·(v − v_vp)

This is seed 004's pattern p_{o,θ,s} (eq. 2) carried through a perspective camera when the camera's
calibration is unknown, which is the case of the CRBD photos. It is the image-space detector of
`rowpilot eval crbd`; it is our method, not one of the papers'.

Score. Each image row's vegetation profile f_v(u) (excess green, mean removed) is correlated with a
periodic template cos(2π(u − u_k(v))/d(v)), i.e. its Fourier coefficient at the row frequency 1/d(v).
For fixed (v_vp, τ, u_vp) the best phase ψ follows in closed form, so the pattern search is
3-D (a coarse grid, like seed 004's Pattern Hough over angle, offset and spacing) and is then refined
with a curvature term by Nelder–Mead:

    S(v_vp, τ, u_vp) = | Σ_v Z_v(d(v)) · exp(2πi·(u_vp − u_ref)/d(v)) |,
    Z_v(d) = Σ_u f_v(u)·exp(−2πi·(u − u_ref)/d)

Refinement (`refine`): "poly" (session 1) folds each 12-row band over the pattern's phase for a grid
of spacing scales ρ, takes one line ρ(v) for the image and fits a cubic c(v) to the bands' peaks;
"track" (default) picks ρ per band on a Viterbi path, unwraps the bands' shifts from the bottom up
and Whittaker-smooths c(v), d(v), so curved rows are followed. The refinement reads CIVE
(`refine_index`), the coarse search ExG. Tuned on CRBD `train`: see the package README.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

from rowpilot.errors import ShapeError


@dataclass(frozen=True)
class VanishingParams:
    """Tunables of the image-space pattern. None of these come from a paper: tuned on CRBD `train`."""

    smooth_px: float = 1.5  # Gaussian σ on the vegetation index before profiles, px
    row_step: int = 4  # image rows used by the coarse search (every n-th), 1 = all
    spacing_min_px: float = 25.0  # row spacing at the bottom image row, search range, px
    spacing_max_px: float = 250.0
    spacing_top_min_px: float = 5.0  # image rows where the pattern's spacing is below this are not scored
    vp_min_px: float = -600.0  # vanishing-point image row range (negative = above the image)
    vp_max_px: float = 40.0
    vp_steps: int = 24  # coarse grid over v_vp (uniform in 1/(h − 1 − v_vp))
    spacing_steps: int = 60  # coarse grid over the bottom spacing (geometric)
    max_slope: float = 2.0  # |du/dv| of the centre row at most, px/px
    band_px: int = 12  # refinement bands, image rows
    refine_spacing: float = 0.15  # spacing scale searched per band, ± fraction
    refine_steps: int = 31
    refine_passes: int = 2
    fold_bins: int = 40  # phase bins of the per-band fold
    fold_smooth_bins: float = 1.5  # Gaussian σ of the fold's smoothing, bins
    deg_c: int = 3  # polynomial degrees of c(v) and d(v) after refinement
    deg_d: int = 2
    normalise_rows: bool = True  # divide each image row's profile by its standard deviation
    index: str = "exg"  # vegetation index: "exg" (excess green on chromaticities) | "exgr" | "cive"
    refine_index: str = "cive"  # index of the refinement stage ("" = `index`)
    coarse_fft: bool = True  # coarse search's Fourier sums by FFT (False: the direct sums of session 1)
    refine: str = "track"  # "poly": global cubic c(v) / quadratic d(v); "track": per-band, smoothed
    track_rho_penalty: float = 0.001  # "track": penalty per squared ρ grid step between bands
    # "track": Whittaker smoothing of c(v) (per image row, px²); 1e4 chosen over 1e3 by `eval crbd --cv`
    # on train (0.82341 against 0.82338: a tie, the smoother one kept)
    track_lambda_c: float = 1e4
    track_lambda_d: float = 1e5  # "track": same for d(v)
    track_smoothing: str = "fixed"  # "fixed": the λ above; "gcv": λ per image by generalised cross-validation


@dataclass(frozen=True)
class ImagePattern:
    """An image-space row pattern: row k crosses image row v at u_k(v) = c_px[v] + k·d_px[v].

    c_px, d_px: (H,) float64, pixels; rows above `v_top` (where the pattern's spacing falls below
    `spacing_top_min_px`, towards the horizon) are extrapolated and carry no evidence.
    score: template correlation per scored image row (≈ 0 on an image without rows).
    """

    c_px: np.ndarray
    d_px: np.ndarray
    v_top: int
    score: float
    u_vp: float  # the straight-line pattern of the coarse search (vanishing point, px)
    v_vp: float

    @property
    def height(self) -> int:
        return int(self.c_px.shape[0])

    def u(self, k, v=None) -> np.ndarray:
        v = slice(None) if v is None else v
        return self.c_px[v] + np.asarray(k, dtype=np.float64) * self.d_px[v]

    def central_rows(self, width: int, m: int = 3) -> np.ndarray:
        """(H, m) horizontal coordinates of the m adjacent rows around the image centre (CRBD `.tmg`).

        The central row is the one nearest the image's vertical centre line at the bottom image row.
        """
        k0 = np.round((width / 2 - self.c_px[-1]) / self.d_px[-1])
        ks = k0 + np.arange(m) - (m - 1) // 2
        return np.stack([self.u(k) for k in ks], axis=1)


def vegetation_index(bgr: np.ndarray, index: str = "exg") -> np.ndarray:
    """Excess green 2g − r − b on chromatic coordinates (Woebbecke et al. 1995).

    bgr: (H, W, 3) uint8. Returns (H, W) float32 in [−1, 2].
    """
    if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
        raise ShapeError(f"colour image must be (H, W, 3) uint8, found {bgr.shape} {bgr.dtype}")
    f = bgr.astype(np.float32)
    s = f.sum(axis=2) + 1e-6
    b, g, r = f[..., 0] / s, f[..., 1] / s, f[..., 2] / s
    exg = 2 * g - r - b
    if index == "exg":
        return exg
    if index == "exgr":
        return exg - (1.4 * r - g)
    if index == "cive":
        # colour index of vegetation extraction (Kataoka et al. 2003), sign flipped: vegetation high
        return -(0.441 * f[..., 2] - 0.811 * f[..., 1] + 0.385 * f[..., 0] + 18.78745) / 255.0
    raise ValueError(f"vegetation index must be 'exg', 'exgr' or 'cive', found {index!r}")


def _profiles(bgr: np.ndarray, params: VanishingParams) -> np.ndarray:
    f = vegetation_index(bgr, params.index)
    if params.smooth_px > 0:
        f = cv2.GaussianBlur(f, (0, 0), params.smooth_px)
    f = f - f.mean(axis=1, keepdims=True)
    if params.normalise_rows:
        f = f / (f.std(axis=1, keepdims=True) + 1e-3)
    return f.astype(np.float64)


def _coarse(f: np.ndarray, params: VanishingParams) -> tuple[float, float, float, float]:
    """Straight pattern through a vanishing point maximising S (module docstring): (S, u_vp, v_vp, τ).

    For fixed v_vp the phase term exp(2πi·(u_vp − u_ref)/d(v)) = exp(2πi·a·w_v) with a = (u_vp − u_ref)/τ
    and w_v = 1/(v − v_vp), so S over a grid of (τ, a) is one matrix product per v_vp.
    """
    H, W = f.shape
    u_ref = W / 2
    rows = np.arange(H - 1, -1, -params.row_step, dtype=np.float64)[::-1]
    if params.coarse_fft:
        # the same sums on the grid 1/d = k/8192 (step 1.22e-4) by one zero-padded FFT per image row
        n_fft = 8192
        step = 1.0 / n_fft
        k = np.arange(int(np.ceil(n_fft / 400)), int(n_fft / params.spacing_top_min_px) + 2)
        inv_d = k * step
        F = np.fft.rfft(f[rows.astype(int)], n=n_fft, axis=1)[:, k]
        Z = F * np.exp(2j * np.pi * u_ref * inv_d)[None, :]  # (R, J)
    else:
        step = 1.2e-4  # 1/d grid: moves the phase of a pixel ≤ 160 px from the centre by ≤ 0.02 cycles
        inv_d = np.arange(1 / 400, 1 / params.spacing_top_min_px + step, step)
        u = np.arange(W, dtype=np.float64) - u_ref
        Z = f[rows.astype(int)] @ np.exp(-2j * np.pi * u[:, None] * inv_d[None, :])  # (R, J)
    vb = H - 1.0
    v_vps = vb - 1.0 / np.linspace(1 / (vb - params.vp_min_px), 1 / (vb - params.vp_max_px), params.vp_steps)
    d_bottom = np.geomspace(params.spacing_min_px, params.spacing_max_px, params.spacing_steps)
    best = (-1.0, u_ref, v_vps[0], d_bottom[0] / (vb - v_vps[0]))
    for v_vp in v_vps:
        taus = d_bottom / (vb - v_vp)
        d = taus[:, None] * (rows[None, :] - v_vp)  # (T, R)
        ok = d > params.spacing_top_min_px
        j = np.clip(np.rint((1 / np.maximum(d, 1e-6) - inv_d[0]) / step).astype(int), 0, len(inv_d) - 1)
        zr = np.where(ok, Z[np.arange(len(rows))[None, :], j], 0)  # (T, R)
        n_ok = np.maximum(ok.sum(axis=1), 1)
        w = 1.0 / np.maximum(rows - v_vp, 1e-6)  # (R,)
        w_span = w[ok.any(axis=0)].max() - w.min() if ok.any() else 1.0
        # u_vp within ±max_slope px/px of the image centre at the bottom row
        a_max = params.max_slope * (vb - v_vp) / taus.min()
        a = np.arange(-a_max, a_max, 0.08 / max(w_span, 1e-9))
        E = np.exp(2j * np.pi * w[:, None] * a[None, :])  # (R, A)
        s = np.abs(zr @ E) / np.sqrt(n_ok)[:, None]  # (T, A)
        # a is only feasible where |u_vp − u_ref| = |a|·τ ≤ max_slope·(vb − v_vp)
        s[np.abs(a[None, :]) * taus[:, None] > params.max_slope * (vb - v_vp)] = 0
        it, ia = np.unravel_index(int(np.argmax(s)), s.shape)
        if s[it, ia] > best[0]:
            best = (float(s[it, ia]), float(u_ref + a[ia] * taus[it]), float(v_vp), float(taus[it]))
    return best


def _fold_setup(params):
    """(the spacing scales ρ tried about the prediction, the FFT of the fold's Gaussian smoothing kernel)."""
    rhos = np.linspace(1 - params.refine_spacing, 1 + params.refine_spacing, params.refine_steps)
    nb = params.fold_bins
    kernel = np.exp(-0.5 * (np.arange(-nb // 2, nb // 2) / params.fold_smooth_bins) ** 2)
    return rhos, np.fft.rfft(np.fft.ifftshift(kernel / kernel.sum()))


def _band_folds(f: np.ndarray, c: np.ndarray, d: np.ndarray, v_top: int, params: VanishingParams):
    """Per band of `band_px` image rows, the profile folded over the phase of the pattern scaled by ρ.

    Returns (bands, folds, rhos): bands a list of image-row index arrays (top to bottom), folds
    (Bn, P, fold_bins) the smoothed mean profile per phase bin for each of the P spacing scales ρ.
    """
    H, W = f.shape
    u_ref = W / 2
    u = np.arange(W, dtype=np.float64)
    rhos, K = _fold_setup(params)
    nb = params.fold_bins
    P = len(rhos)
    bands, folds = [], []
    for v0 in range(v_top, H, params.band_px):
        v = np.arange(v0, min(v0 + params.band_px, H))
        # pattern scaled about the centre line: u_k' = u_ref + ρ·(u_k − u_ref)
        c_r = u_ref + rhos[:, None] * (c[v] - u_ref)[None, :]  # (P, B)
        d_r = rhos[:, None] * d[v][None, :]
        ph = (u[None, None, :] - c_r[..., None]) / d_r[..., None]  # (P, B, W), cycles from row 0
        bi = (np.floor((ph % 1.0) * nb).astype(np.int64) % nb) + (np.arange(P) * nb)[:, None, None]
        fw = np.broadcast_to(f[v][None], ph.shape)
        fold = np.bincount(bi.ravel(), fw.ravel(), P * nb).reshape(P, nb)
        cnt = np.bincount(bi.ravel(), None, P * nb).reshape(P, nb)
        fold = np.fft.irfft(np.fft.rfft(fold / np.maximum(cnt, 1), axis=1) * K, nb, axis=1)
        bands.append(v)
        folds.append(fold)
    return bands, (np.asarray(folds) if folds else np.zeros((0, P, nb))), rhos


def _fold_peak(fold: np.ndarray, params: VanishingParams) -> float:
    """Phase of a fold's maximum, cycles in [−0.5, 0.5) (parabola through the maximum, sub-bin)."""
    nb = fold.shape[0]
    j = int(np.argmax(fold))
    y0, y1, y2 = fold[j - 1], fold[j], fold[(j + 1) % nb]
    den = y0 - 2 * y1 + y2
    off = 0.5 * (y0 - y2) / den if den < 0 else 0.0
    return ((j + 0.5 + off) / nb + 0.5) % 1.0 - 0.5


def _band_refine(f: np.ndarray, c: np.ndarray, d: np.ndarray, v_top: int, params: VanishingParams):
    """One pass of refinement of c(v) (row 0's position) and d(v) (spacing), pixels, (H,) each.

    The image is cut into bands of `band_px` rows. In each band the profile is folded over the phase
    of the pattern scaled by ρ about the image centre (a 1-D Pattern Hough per band, seed 004 §IV-C),
    for a grid of ρ. The spacing scale is one smooth function ρ(v) = ρ_a + ρ_b·t for the whole image,
    chosen to maximise the sum of the bands' fold peaks; each band's peak then gives a sample of c,
    and c(v) is a polynomial of degree `deg_c` fitted to the samples, weighted by peak height.
    """
    H, W = f.shape
    u_ref = W / 2
    bands, folds, rhos = _band_folds(f, c, d, v_top, params)
    P = len(rhos)
    if len(bands) <= params.deg_c + 1:
        return c, d
    peak = folds.max(axis=2) - folds.mean(axis=2)  # (Bn, P)
    vs = np.array([v.mean() for v in bands])
    t = (vs - (H - 1)) / H  # (Bn,) in (−1, 0]
    # ρ(t) = ρ_a + ρ_b·t over a grid; each band's peak read at the nearest ρ
    ra = rhos[:, None, None]
    rb = np.linspace(-params.refine_spacing, params.refine_spacing, params.refine_steps)[None, :, None]
    idx = np.clip(np.rint((ra + rb * t[None, None, :] - rhos[0]) / (rhos[1] - rhos[0])).astype(int), 0, P - 1)
    total = peak[np.arange(len(bands))[None, None, :], idx].sum(axis=2)  # (P, P)
    ia, ib = np.unravel_index(int(np.argmax(total)), total.shape)
    sel = idx[ia, ib]  # (Bn,)
    cs, ws = np.empty(len(bands)), np.empty(len(bands))
    for n, (v, i) in enumerate(zip(bands, sel)):
        psi = _fold_peak(folds[n, i], params)  # shift of the rows, cycles of d
        vm = v.mean()
        d_m = rhos[i] * float(np.interp(vm, v, d[v]))
        cs[n] = u_ref + rhos[i] * (float(np.interp(vm, v, c[v])) - u_ref) + psi * d_m
        ws[n] = max(float(peak[n, i]), 0.0)
    tt = (np.arange(H) - (H - 1)) / H
    rho_v = ra[ia, 0, 0] + rb[0, ib, 0] * tt
    wt = np.maximum(ws, 1e-9)
    pc = np.polyfit(t, cs, params.deg_c, w=np.sqrt(wt))  # weighted least squares
    # the new c is row 0 of the scaled pattern: u_ref + ρ·(c − u_ref) + shift, so d scales with ρ
    return np.polyval(pc, tt), rho_v * d


def _whittaker(y: np.ndarray, w: np.ndarray, lam: float) -> np.ndarray:
    """Whittaker smoother: argmin_z Σ w·(y − z)² + lam·Σ (Δ²z)². y, w: (N,). Returns (N,).

    Where w = 0 the result is the smooth (linear at the ends) interpolation of its neighbours.
    """
    n = len(y)
    D = np.diff(np.eye(n), 2, axis=0)
    A = np.diag(w) + lam * D.T @ D
    return np.linalg.solve(A + 1e-9 * np.eye(n), w * y)


# λ tried by generalised cross-validation (`track_smoothing="gcv"`): per image row, px²
GCV_LAMBDAS = np.logspace(0, 7, 15)


def _whittaker_gcv(y: np.ndarray, w: np.ndarray, lambdas: np.ndarray = GCV_LAMBDAS) -> np.ndarray:
    """Whittaker smoother with λ chosen by generalised cross-validation (Craven and Wahba 1979).

    GCV(λ) = n·RSS_w / (n − tr S)², over the n samples with w > 0, S the smoother's hat matrix on them:
    the λ whose fit best predicts each sample from the others, chosen from the image itself.
    """
    n = len(y)
    D = np.diff(np.eye(n), 2, axis=0)
    DD = D.T @ D
    obs = w > 0
    m = int(obs.sum())
    best, best_z = np.inf, None
    for lam in lambdas:
        A_inv = np.linalg.inv(np.diag(w) + lam * DD + 1e-9 * np.eye(n))
        z = A_inv @ (w * y)
        trace = float((np.diag(A_inv) * w)[obs].sum())
        if m - trace <= 1e-6:
            continue
        g = m * float((w * (y - z) ** 2)[obs].sum()) / (m - trace) ** 2
        if g < best:
            best, best_z = g, z
    return best_z if best_z is not None else _whittaker(y, w, float(lambdas[-1]))


def _band_track(f: np.ndarray, c: np.ndarray, d: np.ndarray, v_top: int, params: VanishingParams):
    """One pass of curvature-following refinement of c(v) and d(v), pixels, (H,) each.

    Same per-band folds as `_band_refine`, but the spacing scale ρ is chosen per band (a Viterbi path
    over the bands with a penalty `track_rho_penalty` per squared grid step between neighbouring bands,
    in units of the median band peak), the band's shift is unwrapped from the bottom band upwards (so
    a row that curves by more than half a spacing stays the same row), and c(v), d(v) are Whittaker-
    smoothed per image row (`track_lambda_c`, `track_lambda_d`, weights = fold peak heights) instead of
    a global polynomial. Rows above the first band are the smoother's linear continuation.
    """
    H, W = f.shape
    u_ref = W / 2
    bands, folds, rhos = _band_folds(f, c, d, v_top, params)
    Bn, P = folds.shape[:2]
    if Bn < 3:
        return c, d
    peak = np.maximum(folds.max(axis=2) - folds.mean(axis=2), 0.0)  # (Bn, P)
    scale = max(float(np.median(peak.max(axis=1))), 1e-9)
    steps = np.arange(P)
    trans = params.track_rho_penalty * scale * (steps[:, None] - steps[None, :]) ** 2  # (to, from)
    # Viterbi over bands, bottom to top
    acc = peak[-1].copy()
    back = np.zeros((Bn, P), dtype=np.int64)
    for n in range(Bn - 2, -1, -1):
        m = acc[None, :] - trans
        back[n] = np.argmax(m, axis=1)
        acc = m[steps, back[n]] + peak[n]
    sel = np.empty(Bn, dtype=np.int64)
    sel[0] = int(np.argmax(acc))
    for n in range(1, Bn):
        sel[n] = back[n - 1][sel[n - 1]]
    cs, ds, ws, vs = np.empty(Bn), np.empty(Bn), np.empty(Bn), np.empty(Bn)
    prev = None
    for n in range(Bn - 1, -1, -1):
        v, i = bands[n], sel[n]
        psi = _fold_peak(folds[n, i], params)
        if prev is not None:
            psi += np.round(prev - psi)  # unwrap: the same row as the band below
        prev = psi
        vm = v.mean()
        ds[n] = rhos[i] * float(np.interp(vm, v, d[v]))
        cs[n] = u_ref + rhos[i] * (float(np.interp(vm, v, c[v])) - u_ref) + psi * ds[n]
        ws[n] = float(peak[n, i]) / scale
        vs[n] = vm
    # per image row, band samples at their centre rows, the rest interpolated by the smoother
    y_c, y_d, w = np.zeros(H), np.zeros(H), np.zeros(H)
    rows = np.clip(np.rint(vs).astype(int), 0, H - 1)
    w[rows] = np.maximum(ws, 1e-6)
    y_c[rows], y_d[rows] = cs, ds
    if params.track_smoothing == "gcv":
        c_new, d_new = _whittaker_gcv(y_c, w), _whittaker_gcv(y_d, w)
    elif params.track_smoothing == "fixed":
        c_new = _whittaker(y_c, w, params.track_lambda_c)
        d_new = _whittaker(y_d, w, params.track_lambda_d)
    else:
        raise ValueError(f"track_smoothing must be 'fixed' or 'gcv', found {params.track_smoothing!r}")
    # spacing stays positive (rows converge towards the horizon, they do not cross)
    d_new = np.maximum(d_new, 0.5 * params.spacing_top_min_px)
    return c_new, d_new


def detect_image_pattern(bgr: np.ndarray, params: VanishingParams = VanishingParams()) -> ImagePattern:
    """Best image-space row pattern of a colour image.

    bgr: (H, W, 3) uint8. Returns the ImagePattern (pixels).
    """
    f = _profiles(bgr, params)
    coarse = _coarse(f, params)
    if params.refine_index and params.refine_index != params.index:
        f = _profiles(bgr, dataclasses.replace(params, index=params.refine_index))
    return _refined(f, coarse, params)


def _refined(f: np.ndarray, coarse: tuple[float, float, float, float], params: VanishingParams) -> ImagePattern:
    """The ImagePattern refined from the coarse straight pattern (S, u_vp, v_vp, τ) of `_coarse`."""
    H, W = f.shape
    s, u_vp, v_vp, tau = coarse
    v = np.arange(H, dtype=np.float64)
    d = tau * (v - v_vp)
    # phase of the straight pattern, closed form over all rows where it is scored
    ok = d > params.spacing_top_min_px
    u = np.arange(W, dtype=np.float64)
    ph = (u[None, :] - u_vp) / np.maximum(d[ok], 1e-6)[:, None]
    z = (f[ok] * np.exp(-2j * np.pi * ph)).sum()
    psi = -np.angle(z) / (2 * np.pi)
    c = u_vp + d * psi
    v_top = int(np.argmax(ok)) if ok.any() else H - 1
    if params.refine not in ("poly", "track"):
        raise ValueError(f"refine must be 'poly' or 'track', found {params.refine!r}")
    step = _band_refine if params.refine == "poly" else _band_track
    for _ in range(params.refine_passes):
        c, d = step(f, c, d, v_top, params)
    # final score of the pattern: template correlation per scored row
    ph = (u[None, :] - c[v_top:, None]) / np.maximum(d[v_top:], 1e-6)[:, None]
    score = float(np.real((f[v_top:] * np.exp(-2j * np.pi * ph)).sum())) / max(H - v_top, 1) / W
    return ImagePattern(c_px=c, d_px=d, v_top=v_top, score=score, u_vp=u_vp, v_vp=v_vp)
