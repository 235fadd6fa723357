"""Window-independent procedural noise for the field's textures.

Every value depends only on the field-frame position and a seed, never on which window of the
field is being generated, so two patches that overlap agree texel for texel (same seed, same
field, same frames).
"""
from __future__ import annotations

import cv2
import numpy as np

_M1 = np.uint64(0x9E3779B97F4A7C15)
_M2 = np.uint64(0xBF58476D1CE4E5B9)
_M3 = np.uint64(0x94D049BB133111EB)


def hash01(ix: np.ndarray, iy: np.ndarray, seed: int) -> np.ndarray:
    """Uniform [0, 1) float32 from integer lattice coordinates (any shape) and a seed (splitmix64)."""
    with np.errstate(over="ignore"):
        h = (ix.astype(np.int64).astype(np.uint64) * _M1) ^ (iy.astype(np.int64).astype(np.uint64) * _M3)
        h ^= np.uint64((seed * 0x2545F4914F6CDD1D + 0x1234567) & 0xFFFFFFFFFFFFFFFF)
        h ^= h >> np.uint64(30)
        h *= _M2
        h ^= h >> np.uint64(27)
        h *= _M3
        h ^= h >> np.uint64(31)
    return ((h >> np.uint64(40)).astype(np.float32) / np.float32(1 << 24))


def value_noise(x0: float, y0: float, texel_m: float, shape: tuple[int, int], cell_m: float,
                seed: int) -> np.ndarray:
    """Smooth value noise in [0, 1) on the texel grid of a patch, float32 (h, w).

    Texel (r, c) sits at field point (x0 + c·texel_m, y0 + r·texel_m). Lattice values are hashed
    from integer lattice coordinates (cell_m apart) and interpolated bicubically, so the result does
    not depend on the window.
    """
    h, w = shape
    ix0 = int(np.floor(x0 / cell_m)) - 2
    iy0 = int(np.floor(y0 / cell_m)) - 2
    nx = int(np.ceil((x0 + w * texel_m) / cell_m)) + 3 - ix0
    ny = int(np.ceil((y0 + h * texel_m) / cell_m)) + 3 - iy0
    gx, gy = np.meshgrid(np.arange(ix0, ix0 + nx), np.arange(iy0, iy0 + ny))
    lattice = hash01(gx, gy, seed)
    mx = ((x0 + np.arange(w) * texel_m) / cell_m - ix0).astype(np.float32)
    my = ((y0 + np.arange(h) * texel_m) / cell_m - iy0).astype(np.float32)
    mapx = np.broadcast_to(mx[None, :], (h, w)).copy()
    mapy = np.broadcast_to(my[:, None], (h, w)).copy()
    out = cv2.remap(lattice, mapx, mapy, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
    return np.clip(out, 0.0, 1.0)


def fbm(x0: float, y0: float, texel_m: float, shape: tuple[int, int], cell_m: float, seed: int,
        octaves: int = 4, gain: float = 0.5) -> np.ndarray:
    """Fractal sum of value noise (cell_m, cell_m/2, ...), scaled to about [0, 1), float32."""
    out = np.zeros(shape, np.float32)
    amp, total, cell = 1.0, 0.0, cell_m
    for k in range(octaves):
        if cell < texel_m * 1.5:
            break
        out += amp * value_noise(x0, y0, texel_m, shape, cell, seed * 31 + k)
        total += amp
        amp *= gain
        cell /= 2.0
    return out / max(total, 1e-9)
