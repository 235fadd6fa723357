"""Depth frames in a recording: zstd over row differences, lossless or on a logarithmic grid.

A depth image (16UC1, mm, 0 = hole) becomes, row by row, the difference of each pixel from its left
neighbour (the first pixel of a row from 0), modulo 2^16; the differences are zigzag-mapped
(0, -1, 1, -2, ... -> 0, 1, 2, 3, ...) so that small steps of either sign have a zero high byte,
split into a plane of high bytes and one of low bytes, and compressed with zstd (level 1).
Decoding is the same steps back (a cumulative sum per row, modulo 2^16): bit-exact.

Chosen by measurement (720p, one frame per image, `python bench/record.py` frames; encode time on
one core of the shared 2-core machine):

| depth | PNG level 1 | zstd-1 of the raw pixels | RVL (Wilson 2017) | this: row differences, zigzag, byte planes, zstd-1 |
|---|---|---|---|---|
| BoniRob Kinect, scaled to 720p | 300 kB, 15 ms | 333 kB, 4 ms | 520 kB | 205 kB, 2.4 ms |
| simulator (seed002 rig, disparity noise) | 951 kB, 27 ms | 1288 kB, 3 ms | 818 kB | 708 kB, 1.7 ms |

RVL codes a run of zeros and each non-zero delta in 4-bit groups, which pays for a hole-free image
with noisy deltas; zstd over the byte planes finds the repeats a resampled image has.

Lossy (`rel_step` > 0, ours): a depth Z > 0 is stored as the code 1 + round(ln Z / ln(1 + rel_step))
and decoded as round((1 + rel_step)^(code - 1)), a grid even in ln Z like a stereo camera's own error
(ΔZ/Z ∝ Z). The error is at most sqrt(1 + rel_step) - 1 of Z plus 0.5 mm of rounding: with 0.01,
0.50 % + 0.5 mm (0.64 % at 0.35 m, the OAK-D's nearest). Holes stay 0. The codes then go through the
same row-difference coding.

The payload: HEADER (magic, mode, width, height, rel_step), then the zstd frame.
"""
from __future__ import annotations

import functools
import math
import struct

import numpy as np
import zstandard

from rowpilot.errors import ShapeError

MAGIC = b"RPZD"
HEADER = struct.Struct("<4sBHHf")  # magic, mode (0 lossless, 1 log grid), width, height, rel_step
FORMATS = ("zdepth", "zdepth-lossy")  # foxglove.CompressedImage `format` of the two modes
_ZSTD_LEVEL = 1  # level 3 saves ~1 % more at ~20 % more time (measured on the frames above)
_compressor = zstandard.ZstdCompressor(level=_ZSTD_LEVEL)
_decompressor = zstandard.ZstdDecompressor()


def max_relative_error(rel_step: float, depth_mm: float) -> float:
    """The worst |Z' - Z| / Z of the lossy mode at depth Z (mm): the half grid step and the mm rounding."""
    return math.sqrt(1.0 + rel_step) - 1.0 + 0.5 / depth_mm


@functools.lru_cache(maxsize=4)
def _code_table(rel_step: float) -> np.ndarray:
    """The code of every uint16 depth (one lookup per pixel instead of a logarithm)."""
    z = np.arange(65536, dtype=np.float64)
    z[0] = 1.0
    table = (1 + np.rint(np.log(z) / math.log1p(rel_step))).astype(np.uint16)
    table[0] = 0
    return table


def quantise(depth_mm: np.ndarray, rel_step: float) -> np.ndarray:
    """(H, W) uint16 mm -> (H, W) uint16 codes on the ln-Z grid, 1 + round(ln Z / ln(1 + rel_step));
    0 (a hole) stays 0."""
    return _code_table(float(rel_step))[depth_mm]


def dequantise(codes: np.ndarray, rel_step: float) -> np.ndarray:
    """Codes back to uint16 mm; 0 stays 0."""
    table = np.rint(np.power(1.0 + rel_step, np.arange(int(codes.max()) + 1, dtype=np.float64) - 1.0))
    table[0] = 0
    return np.clip(table, 0, 65535).astype(np.uint16)[codes]


def _row_difference_planes(x: np.ndarray) -> bytes:
    e = np.empty_like(x)
    e[:, 0] = x[:, 0]
    np.subtract(x[:, 1:], x[:, :-1], out=e[:, 1:])  # modulo 2^16
    s = e.view(np.int16)
    z = ((s << 1) ^ (s >> 15)).view(np.uint16)  # zigzag
    b = z.view(np.uint8).reshape(*z.shape, 2)  # little-endian: [..., 0] low, [..., 1] high
    return b[..., 1].tobytes() + b[..., 0].tobytes()


def _from_row_difference_planes(raw: bytes, width: int, height: int) -> np.ndarray:
    n = width * height
    if len(raw) != 2 * n:
        raise ValueError(f"{len(raw)} bytes for a {width}x{height} depth image, expected {2 * n}")
    b = np.frombuffer(raw, np.uint8)
    z = (b[:n].astype(np.uint16) << 8 | b[n:]).reshape(height, width)
    e = (z >> 1) ^ (np.uint16(0) - (z & 1))  # un-zigzag, modulo 2^16
    return np.cumsum(e, axis=1, dtype=np.uint16)  # modulo 2^16: the differences summed back


def encode(depth_mm: np.ndarray, rel_step: float = 0.0) -> bytes:
    """depth_mm: (H, W) uint16, mm, 0 = hole. rel_step 0: lossless; > 0: the ln-Z grid (see above)."""
    if depth_mm.ndim != 2 or depth_mm.dtype != np.uint16:
        raise ShapeError(f"depth must be (H, W) uint16, found {depth_mm.shape} {depth_mm.dtype}")
    if rel_step and not 0.001 <= rel_step <= 0.1:
        raise ValueError(f"depth rel_step must be 0 (lossless) or in [0.001, 0.1], found {rel_step}")
    h, w = depth_mm.shape
    x = quantise(depth_mm, rel_step) if rel_step > 0 else np.ascontiguousarray(depth_mm)
    return HEADER.pack(MAGIC, 1 if rel_step > 0 else 0, w, h, rel_step) + \
        _compressor.compress(_row_difference_planes(x))


def decode(payload: bytes | memoryview) -> np.ndarray:
    """A payload of `encode` back to (H, W) uint16 mm. ValueError when it is not one."""
    payload = bytes(payload)
    if len(payload) < HEADER.size or payload[:4] != MAGIC:
        raise ValueError("not a rowpilot depth payload (no RPZD header)")
    _, mode, w, h, rel_step = HEADER.unpack_from(payload)
    try:
        raw = _decompressor.decompress(payload[HEADER.size:], max_output_size=2 * w * h)
    except zstandard.ZstdError as e:
        raise ValueError(f"depth payload does not decompress ({e})") from None
    x = _from_row_difference_planes(raw, w, h)
    return dequantise(x, rel_step) if mode == 1 else x
