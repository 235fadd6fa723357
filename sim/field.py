"""The field world: rows of plants, bolls, weeds, ridges, a crop edge and a headland.

Field frame: x east, y north, z up, metres (ENU around the field's GNSS datum). Rows run along +x
from x = 0 to x = row_length_m; the headland line is x = row_length_m. A field is a description
(row centre lines, plant and leaf lists, bolls, edge, datum, sun) plus `patch()`, which rasterises
any window of it into an orthographic height map and colour map; the renderer ray-casts those.
Everything comes from `make_field(kind, seed, difficulty)`: same arguments, same field, same bytes.

Geometry from the seeds (../shared/seeds):
- cotton (seed 000/001): rows 76-102 cm apart (91.4 cm in 000 §2.5), canopy 0.6-1.2 m, bolls
  3-5 cm, skips where plants are missing (000 §3.1 false negatives);
- soybean V3-V8 (seed 002 §2.1, Fig. 2B): three rows on each ridge, ridge base 1.100 m, top
  0.700 m, height 0.250 m, rows 0.225 m either side of the ridge centre, headland at the field end;
- sugar beet seedlings (seed 004, BoniRob): plants 1-5 cm across on bare soil, rows 45-50 cm;
- cereal / rapeseed at harvest (seed 003 §7.4, §8): standing crop 0.5-1.5 m beside stubble,
  straight or gently curving edge, flattened patches, tramlines, start and end of the crop.
"""
from __future__ import annotations

import dataclasses
import math
import threading
from dataclasses import dataclass, field as dc_field

import cv2
import numpy as np

from rowpilot.errors import ConfigError
from rowpilot.sim import noise

KINDS = ("cotton", "soybean", "beet", "harvest")
DIFFICULTIES = ("default", "hard")


@dataclass(frozen=True)
class FieldParams:
    """Every knob of a field. Defaults are per kind (see `kind_defaults`); units in the names."""

    kind: str = "cotton"
    crop: str = "cotton"                  # cotton | soybean | beet | wheat | rapeseed
    difficulty: str = "default"
    n_rows: int = 8
    row_spacing_m: float = 0.914          # seed 000 §2.5: 91.4 cm
    row_length_m: float = 60.0            # rows from x = 0 to x = row_length_m (headland line)
    headland_m: float = 12.0              # bare / grass strip beyond the row ends
    curve_amplitude_m: float = 0.15       # rows: y += A sin(2πx/λ + φ), all rows parallel
    curve_wavelength_m: float = 60.0
    row_jitter_m: float = 0.02            # plant stems off the row centre line, 1σ
    plant_spacing_m: float = 0.15
    plant_height_m: tuple[float, float] = (0.6, 1.2)   # canopy top above the ground
    plant_width_m: tuple[float, float] = (0.45, 0.75)  # canopy diameter
    leaf_size_m: tuple[float, float] = (0.06, 0.12)    # leaf length
    leaves_per_plant: int = 28
    gap_probability: float = 0.04         # chance that a gap (run of missing plants) starts
    gap_length_plants: float = 3.0        # mean gap length, in plants
    weeds_per_m2: float = 0.3
    weed_size_m: tuple[float, float] = (0.03, 0.12)
    bolls_per_plant: float = 6.0
    boll_diameter_m: tuple[float, float] = (0.03, 0.05)
    ridge_spacing_m: float = 0.0          # 0 = flat field
    ridge_base_m: float = 1.1
    ridge_top_m: float = 0.7
    ridge_height_m: float = 0.25
    rows_per_ridge: int = 3
    soil_bgr: tuple[int, int, int] = (88, 118, 150)     # dry loam
    soil_relief_m: float = 0.012          # micro-relief amplitude (clods)
    soil_contrast: float = 1.0            # scales the soil's tone variation (BoniRob soil: 1.9)
    stones_per_m2: float = 2.0
    leaf_bgr: tuple[int, int, int] = (48, 112, 62)
    leaf_senescent: float = 0.25          # fraction of yellow / brown leaves (undefoliated cotton)
    # harvest
    crop_height_m: float = 0.9
    crop_height_variation: float = 0.15   # standing crop height ± this share (smooth, ~2 m patches)
    crop_thin_per_ha: float = 0.0         # thin, short patches of crop per hectare (hard: 6)
    headland_stubble: bool = True         # harvest: headlands cut first (stubble); False: bare soil
    stubble_height_m: float = 0.15
    edge_y_m: float = 0.0                 # standing crop where y > edge(x)
    edge_curve_amplitude_m: float = 0.0
    crop_start_x_m: float = 0.0
    crop_end_x_m: float = 140.0
    flattened_patches: int = 4
    tramline_spacing_m: float = 18.0
    tramline_offset_m: float = 6.0
    # light
    sun_elevation_deg: float = 50.0
    sun_azimuth_deg: float = 200.0        # from north, clockwise
    shadow_strength: float = 0.55         # 0 = overcast, 1 = black shadows
    ambient: float = 0.45
    exposure_sigma: float = 0.06          # frame-to-frame exposure change, 1σ relative
    color_noise_sigma: float = 3.0        # per-pixel colour noise, 1σ in 8-bit counts
    depth_noise_scale: float = 1.0        # multiplies the stereo depth error
    # GNSS datum of the field origin (WGS84)
    lat0_deg: float = 31.4667
    lon0_deg: float = -83.5167
    alt0_m: float = 110.0
    texel_m: float = 0.004                # resolution of the orthographic patches


def kind_defaults(kind: str, crop: str | None = None) -> FieldParams:
    """The default FieldParams of one kind of field (and crop for "harvest")."""
    if kind not in KINDS:
        raise ConfigError("make_field", None, "kind", f"expected one of {KINDS}, found {kind!r}")
    if kind == "cotton":
        return FieldParams()
    if kind == "soybean":
        # seed 002 §2.1: Heihe, Heilongjiang (48°52'N 125°25'E); V3-V8 plants are small
        return FieldParams(
            kind="soybean", crop="soybean", n_rows=15, row_spacing_m=0.225, row_length_m=40.0,
            headland_m=15.0, curve_amplitude_m=0.08, curve_wavelength_m=50.0, row_jitter_m=0.012,
            plant_spacing_m=0.06, plant_height_m=(0.12, 0.30), plant_width_m=(0.10, 0.22),
            leaf_size_m=(0.035, 0.07), leaves_per_plant=9, gap_probability=0.03,
            weeds_per_m2=1.0, weed_size_m=(0.02, 0.08), bolls_per_plant=0.0, ridge_spacing_m=1.1,
            soil_bgr=(60, 74, 92), leaf_bgr=(70, 146, 100), leaf_senescent=0.02,
            lat0_deg=48.8714, lon0_deg=125.4193, alt0_m=180.0, texel_m=0.004, stones_per_m2=0.5)
    if kind == "beet":
        # seed 004 / BoniRob Sugar Beets 2016 (Bonn): seedlings on bare, cloddy soil
        return FieldParams(
            kind="beet", crop="beet", n_rows=8, row_spacing_m=0.475, row_length_m=40.0,
            headland_m=8.0, curve_amplitude_m=0.05, curve_wavelength_m=40.0, row_jitter_m=0.008,
            plant_spacing_m=0.18, plant_height_m=(0.01, 0.03), plant_width_m=(0.01, 0.05),
            leaf_size_m=(0.008, 0.025), leaves_per_plant=4, gap_probability=0.08,
            gap_length_plants=1.5, weeds_per_m2=4.0, weed_size_m=(0.005, 0.03),
            bolls_per_plant=0.0, soil_bgr=(184, 189, 190), soil_relief_m=0.012, soil_contrast=1.9,
            stones_per_m2=1400.0, leaf_bgr=(140, 205, 160), leaf_senescent=0.0,
            lat0_deg=50.6203, lon0_deg=6.9848, alt0_m=70.0, texel_m=0.0025)
    crop = crop or "wheat"
    if crop not in ("wheat", "rapeseed"):
        raise ConfigError("make_field", None, "crop", f"expected 'wheat' or 'rapeseed', found {crop!r}")
    # seed 003 §8: wheat and rapeseed, 8 m header, edge ~4 m beside the combine
    return FieldParams(
        kind="harvest", crop=crop, n_rows=0, row_spacing_m=0.0, row_length_m=140.0, headland_m=20.0,
        curve_amplitude_m=0.0, plant_height_m=(0.5, 1.5), bolls_per_plant=0.0, weeds_per_m2=0.05,
        crop_height_m=0.9 if crop == "wheat" else 1.3, stubble_height_m=0.15,
        edge_curve_amplitude_m=0.6, soil_bgr=(96, 128, 160),
        leaf_bgr=(70, 160, 200) if crop == "wheat" else (60, 120, 140),
        lat0_deg=49.4447, lon0_deg=7.7517, alt0_m=240.0, texel_m=0.02, stones_per_m2=0.0)


def _hard(p: FieldParams) -> FieldParams:
    """difficulty="hard": every kind of variation scaled up, and the sensor noise.

    Rows: more curvature and stem jitter. Plants: wider spread of sizes (height and width; for
    harvest the standing crop's height), more gaps (harvest: thin, short patches and more
    flattened ones), four times the weeds, more senescent leaves. Soil: darker, wetter, higher
    contrast. Light: a low sun (25°), darker shadows, less sky light. Sensors: exposure changes
    ×2.5, colour noise ×2, depth error ×2 (the GNSS noise is doubled by drivers/sim_gnss).
    """
    lo, hi = p.plant_height_m
    wlo, whi = p.plant_width_m
    return dataclasses.replace(
        p, difficulty="hard", curve_amplitude_m=p.curve_amplitude_m * 2.5,
        curve_wavelength_m=p.curve_wavelength_m * 0.7, row_jitter_m=p.row_jitter_m * 1.8,
        gap_probability=min(0.5, p.gap_probability * 2.5), gap_length_plants=p.gap_length_plants * 1.5,
        weeds_per_m2=p.weeds_per_m2 * 4.0, plant_height_m=(lo * 0.8, hi * 1.1),
        plant_width_m=(wlo * 0.75, whi * 1.15),
        crop_height_variation=min(0.4, p.crop_height_variation * 2.0),
        crop_thin_per_ha=max(p.crop_thin_per_ha, 6.0) if p.kind == "harvest" else p.crop_thin_per_ha,
        edge_curve_amplitude_m=p.edge_curve_amplitude_m * 2.0, flattened_patches=p.flattened_patches * 3,
        soil_bgr=tuple(int(round(c * k)) for c, k in zip(p.soil_bgr, (0.84, 0.82, 0.80))),
        soil_contrast=p.soil_contrast * 1.4,
        sun_elevation_deg=25.0, shadow_strength=0.75, ambient=p.ambient * 0.8,
        exposure_sigma=p.exposure_sigma * 2.5,
        color_noise_sigma=p.color_noise_sigma * 2.0, depth_noise_scale=p.depth_noise_scale * 2.0,
        leaf_senescent=min(0.6, p.leaf_senescent * 1.6))


@dataclass(frozen=True)
class Patch:
    """An orthographic raster of a field window: texel (r, c) is at (x0 + c·texel, y0 + r·texel).

    height_m: (h, w) float32 top surface above the datum; bgr: (h, w, 3) uint8, lit and shadowed;
    ground_m: (h, w) float32 bare-ground height (for the truth of canopy heights).
    """

    x0_m: float
    y0_m: float
    texel_m: float
    height_m: np.ndarray
    bgr: np.ndarray
    ground_m: np.ndarray
    boll_mask: np.ndarray | None = None     # (h, w) uint8, 1 where a boll is the top surface

    @property
    def x1_m(self) -> float:
        return self.x0_m + self.height_m.shape[1] * self.texel_m

    @property
    def y1_m(self) -> float:
        return self.y0_m + self.height_m.shape[0] * self.texel_m


@dataclass(frozen=True)
class Bolls:
    """Cotton bolls: ids (N,) int64, xyz_m (N, 3) float64 field frame (centre), diameter_m (N,)."""

    ids: np.ndarray
    xyz_m: np.ndarray
    diameter_m: np.ndarray


@dataclass
class Field:
    """A generated field. Build it with `make_field`; treat it as read-only."""

    params: FieldParams
    seed: int
    row_y0_m: np.ndarray                 # (R,) row centre offsets at x where the curve term is 0
    curve_phase_rad: float
    edge_phase_rad: float
    # leaves / primitives, sorted by top height (painter's order for the ortho raster)
    prim_xy_m: np.ndarray = dc_field(repr=False, default=None)     # (L, 2)
    prim_z_m: np.ndarray = dc_field(repr=False, default=None)      # (L,) top height above the local ground
    prim_size_m: np.ndarray = dc_field(repr=False, default=None)   # (L, 2) semi-axes
    prim_angle_rad: np.ndarray = dc_field(repr=False, default=None)
    prim_bgr: np.ndarray = dc_field(repr=False, default=None)      # (L, 3) uint8
    prim_shape: np.ndarray = dc_field(repr=False, default=None)    # (L,) 0 ellipse, 1 lobed leaf, 2 boll dome
    plants_xyz_m: np.ndarray = dc_field(repr=False, default=None)  # (P, 3) stem base + canopy top height in z
    bolls: Bolls = dc_field(repr=False, default=None)
    flattened_xyr_m: np.ndarray = dc_field(repr=False, default=None)   # (F, 3) harvest patches

    # ---------- geometry ----------
    @property
    def kind(self) -> str:
        return self.params.kind

    @property
    def row_spacing_m(self) -> float:
        return self.params.row_spacing_m

    def row_shift_m(self, x_m: np.ndarray | float) -> np.ndarray:
        """Lateral shift of every row at x (the gentle curve), metres."""
        p = self.params
        if p.curve_amplitude_m == 0.0:
            return np.zeros_like(np.asarray(x_m, dtype=np.float64))
        return p.curve_amplitude_m * np.sin(2 * np.pi * np.asarray(x_m, np.float64) / p.curve_wavelength_m
                                            + self.curve_phase_rad)

    def row_slope(self, x_m):
        """dy/dx of the rows at x."""
        p = self.params
        if p.curve_amplitude_m == 0.0:
            return np.zeros_like(np.asarray(x_m, dtype=np.float64))
        k = 2 * np.pi / p.curve_wavelength_m
        return p.curve_amplitude_m * k * np.cos(k * np.asarray(x_m, np.float64) + self.curve_phase_rad)

    def row_polylines(self, step_m: float = 0.5) -> list[np.ndarray]:
        """Row centre lines in the field frame: list of (N, 2) float64 arrays (x, y), one per row."""
        x = np.arange(0.0, self.params.row_length_m + 1e-9, step_m)
        s = self.row_shift_m(x)
        return [np.stack([x, y0 + s], axis=1) for y0 in self.row_y0_m]

    def edge_y_m(self, x_m):
        """Crop edge (harvest): standing crop where y > edge_y_m(x)."""
        p = self.params
        x = np.asarray(x_m, np.float64)
        return p.edge_y_m + p.edge_curve_amplitude_m * np.sin(2 * np.pi * x / 90.0 + self.edge_phase_rad)

    def edge_slope(self, x_m):
        p = self.params
        k = 2 * np.pi / 90.0
        return p.edge_curve_amplitude_m * k * np.cos(k * np.asarray(x_m, np.float64) + self.edge_phase_rad)

    def edge_polyline(self, step_m: float = 0.5) -> np.ndarray:
        """Crop edge in the field frame, (N, 2), from the start to the end of the crop."""
        p = self.params
        x = np.arange(p.crop_start_x_m, p.crop_end_x_m + 1e-9, step_m)
        return np.stack([x, self.edge_y_m(x)], axis=1)

    @property
    def headland_x_m(self) -> float:
        """The headland line is x = headland_x_m: the boundary of crop and headland.

        Harvest fields: the end of the standing crop, crop_end_x_m. Row crops: where the rows end
        as a camera sees them, seed 002's "crop row ridge head" (§2.1, Fig. 1; §2.3.3 takes the
        headland's position from the depth of what is seen): for each row the far edge of its
        last plants' canopy (the farthest x any of its leaves reaches: leaf centre plus the
        leaf's extent along x), and the median over the rows (a row whose last plants are missing
        ends early; the line is where the rows end, perpendicular to them). Plants stand up to
        row_length_m − 0.1 (their stems 0.10-0.16 m before it), so on soybean the line lies about
        0.06 m before row_length_m, on cotton (wider plants) past it. row_length_m where no
        plants are planted. Computed once per field."""
        p = self.params
        if p.kind == "harvest":
            return p.crop_end_x_m
        cached = self.__dict__.get("_headland_x_cache")
        if cached is not None:
            return cached
        x_line = float(p.row_length_m)
        P = self.plants_xyz_m
        if P is not None and len(P) and self.prim_xy_m is not None and len(self.prim_xy_m) and self.row_y0_m.size:
            rows = np.argmin(np.abs(P[:, 1:2] - (self.row_y0_m[None, :] + self.row_shift_m(P[:, 0])[:, None])), 1)
            r_max = p.plant_width_m[1] / 2 + 1e-6
            a, b, th = self.prim_size_m[:, 0], self.prim_size_m[:, 1], self.prim_angle_rad
            reach = self.prim_xy_m[:, 0] + np.sqrt((a * np.cos(th)) ** 2 + (b * np.sin(th)) ** 2)
            ends = []
            for k in range(self.row_y0_m.size):
                stems = P[rows == k]
                if not len(stems):
                    continue
                # the last stems whose canopies can reach past the last one's
                last = stems[stems[:, 0] >= stems[:, 0].max() - 2 * r_max]
                near = np.nonzero((self.prim_xy_m[:, 0] >= last[:, 0].min() - r_max)
                                  & (np.abs(self.prim_xy_m[:, 1] - last[:, 1].mean()) <= 3 * r_max))[0]
                d = np.hypot(self.prim_xy_m[near, None, 0] - last[None, :, 0],
                             self.prim_xy_m[near, None, 1] - last[None, :, 1])
                mine = near[(d <= r_max).any(axis=1)]
                if mine.size:
                    ends.append(float(reach[mine].max()))
            if ends:
                x_line = float(np.median(ends))
        self.__dict__["_headland_x_cache"] = x_line
        return x_line

    def ground_height_m(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """Bare-ground height (ridges, no micro-relief), float64, broadcast shape of x, y."""
        p = self.params
        x = np.asarray(x_m, np.float64)
        y = np.asarray(y_m, np.float64)
        if p.ridge_spacing_m <= 0:
            return np.zeros(np.broadcast(x, y).shape)
        # trapezoid ridges centred on every ridge centre line (seed 002 Fig. 2B)
        yl = y - self.row_shift_m(x)
        d = np.abs(((yl + p.ridge_spacing_m / 2) % p.ridge_spacing_m) - p.ridge_spacing_m / 2)
        half_top, half_base = p.ridge_top_m / 2, p.ridge_base_m / 2
        prof = np.clip((half_base - d) / (half_base - half_top), 0.0, 1.0) * p.ridge_height_m
        # ridges end at the headland line with a 1 m ramp; the headland is flat
        ramp = np.clip((p.row_length_m + 0.5 - x), 0.0, 1.0) * np.clip(x + 1.0, 0.0, 1.0)
        return prof * ramp

    def start_pose(self):
        """A sensible starting pose (x_m, y_m, yaw_rad) for this kind of field."""
        p = self.params
        if p.kind == "harvest":
            x = p.crop_start_x_m - 6.0
            return (x, float(self.edge_y_m(x + 8.0)) - 4.0, 0.0)
        x = 3.0
        y = float(self.row_shift_m(x))
        if p.kind == "soybean":
            y += 0.0   # straddle the centre ridge (its middle row is at y = 0)
        return (x, y, float(np.arctan(self.row_slope(x))))

    # ---------- rasterising ----------
    def patch(self, x0_m: float, y0_m: float, x1_m: float, y1_m: float, texel_m: float | None = None,
              *, pad_m: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0), progress=None) -> Patch:
        """Rasterise the window [x0, x1) × [y0, y1) of the field (orthographic, top-down).

        The window is snapped to the texel grid, so a patch's content does not depend on where the
        window starts (but for the lighting near its sides: a shadow cast from outside the window
        is missing). pad_m (x0, y0, x1, y1 sides, metres): rasterise that much further beyond each
        side and crop it off again, so the lighting there sees beyond it (`seam_margin_m` says how
        much is enough). Cost grows with the area; the renderer caches patches. progress: called
        with the fraction done (0-1) as the rasterisation goes (a camera shows it while it starts).
        """
        t = float(texel_m or self.params.texel_m)
        ix0, iy0 = math.floor(x0_m / t), math.floor(y0_m / t)
        ix1, iy1 = math.ceil(x1_m / t), math.ceil(y1_m / t)
        w, h = max(1, ix1 - ix0), max(1, iy1 - iy0)
        px0, py0, px1, py1 = (max(0, math.ceil(v / t - 1e-9)) for v in pad_m)
        if (w + px0 + px1) * (h + py0 + py1) > 40_000_000:
            raise ConfigError("Field.patch", None, "window", f"{w}x{h} texels is too large; use a smaller window or a coarser texel")
        if not (px0 or py0 or px1 or py1):
            return _rasterise(self, ix0 * t, iy0 * t, t, (h, w), progress)
        P = _rasterise(self, (ix0 - px0) * t, (iy0 - py0) * t, t, (h + py0 + py1, w + px0 + px1), progress)
        sl = (slice(py0, py0 + h), slice(px0, px0 + w))
        return Patch(ix0 * t, iy0 * t, t, P.height_m[sl], P.bgr[sl], P.ground_m[sl],
                     None if P.boll_mask is None else P.boll_mask[sl])


def make_field(kind: str, seed: int = 0, difficulty: str = "default", crop: str | None = None,
               *, progress=None, **overrides) -> Field:
    """Build a field of `kind` ("cotton" | "soybean" | "beet" | "harvest"), deterministic per seed.

    difficulty: "default" | "hard" (more curvature, gaps, weeds, harsher light, more sensor noise).
    crop: for "harvest", "wheat" (default) or "rapeseed".
    progress: called with the fraction done (0-1) as the rows are planted.
    overrides: any FieldParams field, applied last (e.g. row_spacing_m=0.76, curve_amplitude_m=0).
    """
    if difficulty not in DIFFICULTIES:
        raise ConfigError("make_field", None, "difficulty", f"expected one of {DIFFICULTIES}, found {difficulty!r}")
    p = kind_defaults(kind, crop)
    if difficulty == "hard":
        p = _hard(p)
    names = {f.name for f in dataclasses.fields(FieldParams)}
    for k in overrides:
        if k not in names:
            raise ConfigError("make_field", None, k, f"unknown field parameter; expected one of {sorted(names)}")
    p = dataclasses.replace(p, **overrides)
    rng = np.random.default_rng([int(seed), KINDS.index(kind), DIFFICULTIES.index(difficulty)])
    if p.kind == "cotton" and "row_spacing_m" not in overrides and seed != 0:
        # cotton rows are 76-102 cm apart (issue 3); seed 0 keeps seed 000's 91.4 cm
        p = dataclasses.replace(p, row_spacing_m=float(rng.uniform(0.76, 1.02)))
    curve_phase = float(rng.uniform(0, 2 * np.pi))
    edge_phase = float(rng.uniform(0, 2 * np.pi))
    if p.kind == "soybean":
        n_ridges = max(1, p.n_rows // p.rows_per_ridge)
        centres = (np.arange(n_ridges) - (n_ridges - 1) / 2) * p.ridge_spacing_m
        off = (np.arange(p.rows_per_ridge) - (p.rows_per_ridge - 1) / 2) * p.row_spacing_m
        row_y0 = (centres[:, None] + off[None, :]).ravel()
    elif p.n_rows > 0:
        row_y0 = (np.arange(p.n_rows) - (p.n_rows - 1) / 2) * p.row_spacing_m
    else:
        row_y0 = np.zeros(0)
    f = Field(params=p, seed=int(seed), row_y0_m=row_y0, curve_phase_rad=curve_phase,
              edge_phase_rad=edge_phase)
    _populate(f, rng, progress)
    return f


# ---------------------------------------------------------------- generation
def _leaf_colours(rng, n, base, senescent):
    base = np.asarray(base, np.float64)
    c = base[None, :] * rng.uniform(0.75, 1.25, (n, 1)) + rng.normal(0, 8, (n, 3))
    if senescent > 0:
        m = rng.random(n) < senescent
        yellow = np.array([50, 150, 170.0]) * rng.uniform(0.7, 1.1, (n, 1))
        brown = np.array([45, 70, 120.0]) * rng.uniform(0.7, 1.1, (n, 1))
        pick = np.where(rng.random((n, 1)) < 0.5, yellow, brown)
        c[m] = pick[m]
    return np.clip(c, 0, 255).astype(np.uint8)


def _populate(f: Field, rng: np.random.Generator, progress=None) -> None:
    p = f.params
    xy, z, size, ang, bgr, shape = [], [], [], [], [], []
    plants = []
    boll_xyz, boll_d = [], []
    if p.kind != "harvest":
        for row, y0 in enumerate(f.row_y0_m):
            if progress is not None:
                progress(row / len(f.row_y0_m))
            xs = np.arange(0.2, p.row_length_m - 0.1, p.plant_spacing_m)
            xs = xs + rng.normal(0, p.plant_spacing_m * 0.15, xs.size)
            keep = np.ones(xs.size, bool)
            i = 0
            while i < xs.size:   # gaps: runs of missing plants
                if rng.random() < p.gap_probability:
                    n = 1 + int(rng.exponential(p.gap_length_plants))
                    keep[i:i + n] = False
                    i += n
                i += 1
            xs = xs[keep]
            ys = y0 + f.row_shift_m(xs) + rng.normal(0, p.row_jitter_m, xs.size)
            hs = rng.uniform(*p.plant_height_m, xs.size)
            ws = rng.uniform(*p.plant_width_m, xs.size)
            for px, py, ph, pw in zip(xs, ys, hs, ws):
                plants.append((px, py, ph))
                n = max(2, int(rng.poisson(p.leaves_per_plant * (0.6 + 0.8 * pw / np.mean(p.plant_width_m)) / 1.4)))
                r = (pw / 2) * np.sqrt(rng.random(n))
                th = rng.uniform(0, 2 * np.pi, n)
                lx, ly = px + r * np.cos(th), py + r * np.sin(th)
                # leaves high in the middle, lower at the rim: a rounded canopy
                # a dome: leaves near the top in the middle, down to the ground at the rim
                rr = r / (pw / 2 + 1e-9)
                lz = ph * np.sqrt(np.clip(1 - rr ** 2, 0.02, 1)) * rng.uniform(0.5, 1.0, n) ** 0.35
                ls = rng.uniform(*p.leaf_size_m, n)
                ratio = rng.uniform(0.6, 0.95, n)
                spin = rng.uniform(0, np.pi, n)
                if p.kind == "beet":
                    # seedlings: cotyledons and first leaves, narrow, radiating from the stem (the
                    # BoniRob frames), not round blobs scattered over the plant's disc
                    rad = ls / 2 * (0.75 + 0.25 * rr)
                    lx, ly = px + rad * np.cos(th), py + rad * np.sin(th)
                    ratio = ratio * 0.7
                xy.append(np.stack([lx, ly], 1))
                z.append(lz)
                size.append(np.stack([ls / 2, ls / 2 * ratio], 1))
                ang.append(th if p.kind in ("soybean", "beet") else spin)
                shape.append(np.full(n, 1 if p.kind == "cotton" else 0, np.int8))
                bgr.append(_leaf_colours(rng, n, p.leaf_bgr, p.leaf_senescent))
                if p.bolls_per_plant > 0:
                    nb = int(rng.poisson(p.bolls_per_plant))
                    if nb:
                        br = (pw / 2) * 0.85 * np.sqrt(rng.random(nb))
                        bt = rng.uniform(0, 2 * np.pi, nb)
                        bz = ph * (0.45 + 0.6 * rng.random(nb) ** 0.6)
                        bd = rng.uniform(*p.boll_diameter_m, nb)
                        boll_xyz.append(np.stack([px + br * np.cos(bt), py + br * np.sin(bt), bz], 1))
                        boll_d.append(bd)
    # weeds: off the rows, anywhere in the rasterised field (also in the headland)
    if p.weeds_per_m2 > 0:
        if p.kind == "harvest":
            area_x, area_y = (p.crop_start_x_m - 30, p.crop_end_x_m + p.headland_m), (p.edge_y_m - 30, p.edge_y_m + 30)
        else:
            half = (np.ptp(f.row_y0_m) if f.row_y0_m.size else 0) / 2 + 1.5
            area_x, area_y = (-5.0, p.row_length_m + p.headland_m), (-half, half)
        nw = int(rng.poisson(p.weeds_per_m2 * np.ptp(area_x) * np.ptp(area_y)))
        wx = rng.uniform(*area_x, nw)
        wy = rng.uniform(*area_y, nw)
        for cx, cy in zip(wx, wy):
            ws = rng.uniform(*p.weed_size_m)
            n = int(rng.integers(3, 8))
            r = ws / 2 * np.sqrt(rng.random(n))
            th = rng.uniform(0, 2 * np.pi, n)
            xy.append(np.stack([cx + r * np.cos(th), cy + r * np.sin(th)], 1))
            z.append(ws * rng.uniform(0.1, 0.6, n))
            ls = ws * rng.uniform(0.25, 0.5, n)
            size.append(np.stack([ls, ls * rng.uniform(0.2, 0.6, n)], 1))
            ang.append(rng.uniform(0, np.pi, n))
            shape.append(np.zeros(n, np.int8))
            bgr.append(_leaf_colours(rng, n, (80, 165, 115), 0.05))
    if boll_xyz:
        bxyz = np.concatenate(boll_xyz)
        bd = np.concatenate(boll_d)
        f.bolls = Bolls(ids=np.arange(bxyz.shape[0], dtype=np.int64), xyz_m=bxyz, diameter_m=bd)
        xy.append(bxyz[:, :2])
        z.append(bxyz[:, 2] + bd / 2)
        size.append(np.stack([bd / 2, bd / 2], 1))
        ang.append(np.zeros(bd.size))
        shape.append(np.full(bd.size, 2, np.int8))
        white = np.clip(np.array([232, 238, 240.0]) * rng.uniform(0.92, 1.05, (bd.size, 1)), 0, 255)
        bgr.append(white.astype(np.uint8))
    else:
        f.bolls = Bolls(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0))
    if xy:
        allz = np.concatenate(z)
        order = np.argsort(allz, kind="stable")
        f.prim_xy_m = np.concatenate(xy)[order]
        f.prim_z_m = allz[order]
        f.prim_size_m = np.concatenate(size)[order]
        f.prim_angle_rad = np.concatenate(ang)[order]
        f.prim_bgr = np.concatenate(bgr)[order]
        f.prim_shape = np.concatenate(shape)[order]
    else:
        f.prim_xy_m = np.zeros((0, 2)); f.prim_z_m = np.zeros(0); f.prim_size_m = np.zeros((0, 2))
        f.prim_angle_rad = np.zeros(0); f.prim_bgr = np.zeros((0, 3), np.uint8); f.prim_shape = np.zeros(0, np.int8)
    f.plants_xyz_m = np.asarray(plants, np.float64).reshape(-1, 3)
    if p.kind == "harvest" and p.flattened_patches > 0:
        fx = rng.uniform(p.crop_start_x_m + 10, p.crop_end_x_m - 10, p.flattened_patches)
        fy = f.edge_y_m(fx) + rng.uniform(1.0, 12.0, p.flattened_patches)
        fr = rng.uniform(0.8, 2.5, p.flattened_patches)
        f.flattened_xyr_m = np.stack([fx, fy, fr], 1)
    else:
        f.flattened_xyr_m = np.zeros((0, 3))


# ---------------------------------------------------------------- rasteriser
_LOBED = None


def _lobed_template() -> np.ndarray:
    """Unit palmate (cotton) leaf outline: (K, 2), five lobes, radius ≤ 1."""
    global _LOBED
    if _LOBED is None:
        th = np.linspace(0, 2 * np.pi, 40, endpoint=False)
        r = 0.78 + 0.22 * np.cos(5 * th)
        _LOBED = np.stack([r * np.cos(th), r * np.sin(th)], 1)
    return _LOBED


def _soil(f: Field, x0, y0, t, shape):
    """Soil colour (h, w, 3) float32 in [0, 255] and micro-relief height (h, w) float32."""
    p, s = f.params, f.seed * 7919 + 17
    coarse = noise.fbm(x0, y0, t, shape, 1.6, s + 1, octaves=3)
    clods = noise.fbm(x0, y0, t, shape, 0.15, s + 2, octaves=3)
    fine = noise.value_noise(x0, y0, t, shape, max(t * 2.2, 0.006), s + 3)
    relief = (clods - 0.5) * 2 * p.soil_relief_m + (fine - 0.5) * p.soil_relief_m * 0.15
    tone = 0.78 + 0.38 * coarse + 0.22 * (clods - 0.5) + 0.25 * (fine - 0.5)
    tone = 0.97 + p.soil_contrast * (tone - 0.97)
    # moisture: darker, browner soil in the low parts
    wet = np.clip(0.5 - coarse, 0, 0.5)[..., None] * np.array([0.25, 0.18, 0.10], np.float32)
    base = np.asarray(p.soil_bgr, np.float32)
    col = base[None, None, :] * tone[..., None] * (1 - wet)
    return col, relief.astype(np.float32)


EXITING = threading.Event()   # set at interpreter exit: a rasterisation in a background thread stops


def _check_exit() -> None:
    if EXITING.is_set():
        raise RuntimeError("rasterisation stopped: the interpreter is exiting")


def _rasterise(f: Field, x0: float, y0: float, t: float, shape: tuple[int, int], progress=None) -> Patch:
    p = f.params
    h, w = shape
    # the share of the time done after each stage (cotton at 4 mm: soil 45 %, plants 20 %, light 27 %)
    done = progress or (lambda fraction: None)
    xs = x0 + (np.arange(w) + 0.5) * t
    ys = y0 + (np.arange(h) + 0.5) * t
    ground = f.ground_height_m(xs[None, :], ys[:, None]).astype(np.float32)
    _check_exit()
    done(0.07)
    col, relief = _soil(f, x0, y0, t, shape)
    _check_exit()
    done(0.5)
    height = ground + relief
    if p.kind == "soybean":
        # ridge flanks catch light differently; the furrow bottoms are darker and damper
        col *= (0.8 + 0.2 * ground / max(p.ridge_height_m, 1e-6))[..., None]
    if p.kind == "harvest":
        height, col = _harvest_surface(f, xs, ys, t, height, col)
    # stones (bright, slightly raised): a hashed 0.5 m lattice, so windows agree
    if p.stones_per_m2 > 0:
        bump = np.zeros((h, w), np.float32)
        cell = 0.5
        ix0, iy0 = int(np.floor(x0 / cell)) - 1, int(np.floor(y0 / cell)) - 1
        ix1, iy1 = int(np.ceil((x0 + w * t) / cell)) + 1, int(np.ceil((y0 + h * t) / cell)) + 1
        gx, gy = np.meshgrid(np.arange(ix0, ix1), np.arange(iy0, iy1))
        k = max(1, int(round(p.stones_per_m2 * cell * cell)))
        base = np.asarray(p.soil_bgr, np.float64)
        for j in range(k):
            u = noise.hash01(gx, gy, f.seed * 101 + j * 4 + 1).ravel()
            v = noise.hash01(gx, gy, f.seed * 101 + j * 4 + 2).ravel()
            g = noise.hash01(gx, gy, f.seed * 101 + j * 4 + 3).ravel()
            a = noise.hash01(gx, gy, f.seed * 101 + j * 4 + 4).ravel()
            sx = ((gx.ravel() + u) * cell - x0) / t
            sy = ((gy.ravel() + v) * cell - y0) / t
            rad_m = 0.002 + 0.014 * g ** 2.5
            rad = rad_m / t
            # stones under 1.5 texels are below this level of detail's pixel footprint: left out
            ok = (rad >= 1.5) & (sx > -rad) & (sx < w + rad) & (sy > -rad) & (sy < h + rad)
            if not ok.any():
                continue
            cols = np.clip(base[None, :] * (1 + p.soil_contrast * (0.6 * a[ok, None] - 0.3))
                           * np.array([0.97, 1.0, 1.03]), 0, 255)
            for cx, cy, rr, rm, aa, cc in zip(sx[ok], sy[ok], rad[ok], rad_m[ok], a[ok], cols):
                ctr = (int(cx * 16), int(cy * 16))
                axes = (max(1, int(rr * 16)), max(1, int(rr * 16 * (0.55 + 0.45 * aa))))
                ang = float(aa * 360)
                cv2.ellipse(col, ctr, axes, ang, 0, 360, (float(cc[0]), float(cc[1]), float(cc[2])), -1, cv2.LINE_8, 4)
                cv2.ellipse(bump, ctr, axes, ang, 0, 360, float(rm * 0.6), -1, cv2.LINE_8, 4)
        height = height + cv2.GaussianBlur(bump, (0, 0), 1.0)
    _check_exit()
    done(0.52)
    # plants: leaves and bolls in painter's order (low first)
    ident = np.zeros((h, w), np.uint8)     # what is on top: 0 soil, 1 leaf, 2 boll
    if f.prim_z_m.size:
        m = ((f.prim_xy_m[:, 0] > x0 - 0.2) & (f.prim_xy_m[:, 0] < x0 + w * t + 0.2)
             & (f.prim_xy_m[:, 1] > y0 - 0.2) & (f.prim_xy_m[:, 1] < y0 + h * t + 0.2))
        idx = np.nonzero(m)[0]
        if idx.size:
            gz = f.ground_height_m(f.prim_xy_m[idx, 0], f.prim_xy_m[idx, 1])
            _draw_prims(f, idx, gz, x0, y0, t, height, col, ident, lambda q: done(0.52 + 0.2 * q))
    bolls = (ident == 2).astype(np.uint8)
    _check_exit()
    done(0.72)
    bgr = _light(f, height, col, t, bolls)
    done(1.0)
    return Patch(x0, y0, t, height.astype(np.float32), bgr, ground, bolls)


def _draw_prims(f, idx, gz, x0, y0, t, height, col, ident, progress=None):
    """Paint the primitives `idx` (painter's order, low first) into height, colour and identity.

    Each primitive (and each of a boll's four rings) is painted once, as its label, into one
    int32 label image; height, colour and identity are then looked up per texel from the label of
    the primitive on top (the same texels as painting all three images primitive by primitive)."""
    sh = 4  # fixed-point bits for sub-texel drawing
    one = 1 << sh
    h, w = height.shape
    n = idx.size
    cx = (f.prim_xy_m[idx, 0] - x0) / t
    cy = (f.prim_xy_m[idx, 1] - y0) / t
    ab = f.prim_size_m[idx] / t
    zt = (f.prim_z_m[idx] + gz).astype(np.float64)
    kind = f.prim_shape[idx]
    th = f.prim_angle_rad[idx]
    # label = 4·j + ring + 1 (ring 0 for leaves), 0 = nothing drawn
    label = np.zeros((h, w), np.int32)
    # per-label height: leaves their top; boll rings their spherical dome height
    ring_q = np.array([1.0, 0.75, 0.5, 0.25])
    zlab = np.empty((n, 4), np.float64)
    zlab[:] = zt[:, None]
    bol = kind == 2
    if bol.any():
        zlab[bol] = zt[bol, None] - f.prim_size_m[idx[bol], 0][:, None] * (1 - np.sqrt(1 - ring_q * ring_q))[None, :]
    ci = (cx * one).astype(np.int64)     # int() truncation, as before
    cj = (cy * one).astype(np.int64)
    lobed = _lobed_template()
    lob = np.nonzero((kind == 1) & ~((ab[:, 0] < 0.5) & (ab[:, 1] < 0.5)))[0]
    polys = None
    if lob.size:
        ca, sa = np.cos(th[lob]), np.sin(th[lob])
        px = lobed[None, :, 0] * ab[lob, 0:1]
        py = lobed[None, :, 1] * ab[lob, 1:2]
        X = cx[lob, None] + px * ca[:, None] - py * sa[:, None]
        Y = cy[lob, None] + px * sa[:, None] + py * ca[:, None]
        polys = (np.stack([X, Y], 2) * one).astype(np.int32)
    pslot = np.full(n, -1, np.int64)
    pslot[lob] = np.arange(lob.size)
    rr1 = np.maximum(ab[:, 0], 0.6)
    axes_a = np.maximum(1, (ab[:, 0] * one).astype(np.int64))
    axes_b = np.maximum(1, (ab[:, 1] * one).astype(np.int64))
    deg = np.degrees(th)
    fill, ellipse, circle = cv2.fillPoly, cv2.ellipse, cv2.circle
    L8 = cv2.LINE_8
    for j in range(n):
        if not j & 1023:
            _check_exit()
            if progress is not None:
                progress(j / n)
        k = kind[j]
        if k == 2:
            c = (int(ci[j]), int(cj[j]))
            r = rr1[j]
            b = 4 * j + 1
            circle(label, c, max(1, int(r * one)), b, -1, L8, sh)
            circle(label, c, max(1, int(r * 0.75 * one)), b + 1, -1, L8, sh)
            circle(label, c, max(1, int(r * 0.5 * one)), b + 2, -1, L8, sh)
            circle(label, c, max(1, int(r * 0.25 * one)), b + 3, -1, L8, sh)
        elif k == 1:
            q = pslot[j]
            if q >= 0:
                fill(label, [polys[q]], 4 * j + 1, L8, sh)
        elif not (ab[j, 0] < 0.5 and ab[j, 1] < 0.5):
            ellipse(label, (int(ci[j]), int(cj[j])), (int(axes_a[j]), int(axes_b[j])), float(deg[j]), 0, 360,
                    4 * j + 1, -1, L8, sh)
    m = label > 0
    if not m.any():
        return
    lab = label[m] - 1
    j = lab >> 2
    height[m] = zlab.ravel()[lab].astype(np.float32)
    col[m] = f.prim_bgr[idx[j]].astype(np.float32)
    ident[m] = np.where(kind[j] == 2, 2, 1).astype(np.uint8)


def _harvest_surface(f, xs, ys, t, height, col):
    """Standing crop (y > edge), stubble elsewhere, tramlines, flattened patches, crop start/end.

    The crop's start and end are walls, as a standing crop is where the headland was cut first:
    every drill row (0.15 m apart, along x) stops within a few cm of the line (1σ 5 cm; one row in
    ten a plant or two short), and a few stray stems and nodding ears stand up to ~0.6 m beyond
    it. The headlands before the start and after the end (headland_m) are stubble.
    """
    p = f.params
    X = xs[None, :]
    Y = ys[:, None]
    h, w = height.shape
    x0, y0 = xs[0] - t / 2, ys[0] - t / 2
    s = f.seed * 7919 + 99
    # ragged ends: each drill row's own offset (hashed by row index, so windows agree), plus a
    # little per-plant wobble along the row
    rows = np.floor(Y / 0.15).astype(np.int64)
    zero = np.zeros_like(rows)

    def row_offset(k):
        g = (noise.hash01(rows, zero, s + k) + noise.hash01(rows, zero + 1, s + k)
             + noise.hash01(rows, zero + 2, s + k) - 1.5) * 0.1          # ~N(0, 0.05 m)
        short = noise.hash01(rows, zero + 3, s + k) < 0.1
        return g - np.where(short, 0.05 + 0.3 * noise.hash01(rows, zero + 4, s + k), 0.0)

    wobble = (noise.value_noise(x0, y0, t, (h, w), 0.06, s + 7) - 0.5) * 0.06
    x_end = p.crop_end_x_m + row_offset(11) + wobble
    x_start = p.crop_start_x_m - row_offset(13) - wobble
    inside_x = (X >= x_start) & (X <= x_end)
    crop_side = Y > f.edge_y_m(X)
    standing = crop_side & inside_x
    # tramlines: pairs of 0.5 m wheel tracks, 1.8 m apart, every tramline_spacing_m
    d = (Y - (p.edge_y_m + p.tramline_offset_m)) % p.tramline_spacing_m
    tram = (np.abs(d - 0.9) < 0.25) | (np.abs(d + 0.9 - p.tramline_spacing_m) < 0.25) | (np.abs(d - p.tramline_spacing_m + 0.9) < 0.25)
    tram = tram & np.ones_like(X, bool)
    ear = noise.value_noise(x0, y0, t, (h, w), 0.05, s + 1)
    lump = noise.fbm(x0, y0, t, (h, w), 2.0, s + 2, octaves=3)
    var = p.crop_height_variation
    crop_h = p.crop_height_m * (1.0 + 2 * var * (lump - 0.5)) + 0.06 * (ear - 0.5)
    if p.crop_thin_per_ha > 0:
        # thin, short patches (poor establishment, waterlogging): hashed on a 10 m lattice
        cell = 10.0
        gx = np.floor(X / cell).astype(np.int64) + zero
        gy = np.floor(Y / cell).astype(np.int64) + np.zeros_like(X, np.int64)
        thin = np.zeros((h, w), bool)
        for k in range(2):
            gxk, gyk = gx + k * 7919, gy
            on = noise.hash01(gxk, gyk, s + 20) < p.crop_thin_per_ha * cell * cell / 1e4
            cxm = (gx + noise.hash01(gxk, gyk, s + 21)) * cell
            cym = (gy + noise.hash01(gxk, gyk, s + 22)) * cell
            rad = 0.8 + 2.2 * noise.hash01(gxk, gyk, s + 23)
            thin |= on & ((X - cxm) ** 2 + (Y - cym) ** 2 < rad * rad)
        crop_h = np.where(thin, crop_h * (0.55 + 0.3 * ear), crop_h)
    flat = np.zeros((h, w), bool)
    for fx, fy, fr in f.flattened_xyr_m:
        flat |= (X - fx) ** 2 + ((Y - fy) * 1.4) ** 2 < fr * fr
    crop_h = np.where(flat, 0.25 + 0.1 * ear, crop_h)
    # stray stems and nodding ears beyond the ends: single texels of crop, thinning out with the
    # distance from the wall (too small to draw at the coarse levels of detail)
    beyond = np.where(X > x_end, X - x_end, np.where(X < x_start, x_start - X, 0.0))
    stem = np.zeros((h, w), bool)
    if t <= 0.1:
        ix = np.round(X / t).astype(np.int64) + zero
        iy = np.round(Y / t).astype(np.int64) + np.zeros_like(X, np.int64)
        u = noise.hash01(ix, iy, s + 9)
        stem = crop_side & (beyond > 0) & (beyond < 0.6) & (u < 0.18 * np.exp(-beyond / 0.15))
        stem_h = crop_h * (0.5 + 0.45 * noise.hash01(ix, iy, s + 10))
    # stubble: drilled rows 0.15 m apart along x, straw lying between; the headlands are stubble too
    rowsig = 0.5 + 0.5 * np.cos(2 * np.pi * Y / 0.15)
    stub_h = p.stubble_height_m * (0.75 + 0.25 * rowsig) * (0.7 + 0.6 * ear)
    hl = p.headland_m if p.headland_stubble else 0.0
    harvested = ((~standing) & (X >= p.crop_start_x_m - hl) & (X <= p.crop_end_x_m + hl)
                 & (Y > f.edge_y_m(X) - 60))
    top = np.where(standing & ~tram, crop_h, np.where(harvested, stub_h, 0.0))
    if stem.any():
        top = np.where(stem, np.maximum(top, stem_h), top)
    top = (height + top).astype(np.float32)
    straw = np.array([150, 190, 215], np.float32)
    crop_c = np.asarray(p.leaf_bgr, np.float32)
    cc = crop_c[None, None, :] * (0.75 + 0.5 * ear[..., None]) * (0.85 + 0.3 * lump[..., None])
    cc = np.where(flat[..., None], cc * 0.85, cc)
    sc = straw[None, None, :] * (0.78 + 0.25 * ear[..., None] + 0.08 * rowsig[..., None])
    sc = sc * 0.7 + col * 0.3
    out = np.where(((standing & ~tram) | stem)[..., None], cc, np.where(harvested[..., None], sc, col))
    return top, out.astype(np.float32)


def seam_margin_m(f: Field, nx: float, ny: float, zmax_m: float = 0.0) -> float:
    """How far beyond a side of a window (outward normal (nx, ny)) the lighting of texels near it
    looks: ambient occlusion and blurs (0.2 m) plus, where the sun lies beyond that side, the
    longest cast shadow (surfaces up to zmax_m, or the kind's tallest, above the lowest ground).

    A patch assembled from pieces rasterised with this much padding on every inner side shades
    like one rasterised whole."""
    p = f.params
    el, az = math.radians(p.sun_elevation_deg), math.radians(p.sun_azimuth_deg)
    if el <= 0.05 or p.shadow_strength <= 0:
        return 0.2
    tall = p.plant_height_m[1] + p.ridge_height_m * (p.ridge_spacing_m > 0) + p.soil_relief_m
    if p.kind == "harvest":
        tall = max(tall, p.crop_height_m * 1.6 + p.stubble_height_m)
    reach = min((max(tall, zmax_m) + 0.1) / math.tan(el), 200 * max(0.02, p.texel_m))
    toward = math.sin(az) * nx + math.cos(az) * ny
    return 0.2 + reach * max(0.0, toward)


def _light(f: Field, height: np.ndarray, col: np.ndarray, t: float, bolls: np.ndarray | None = None) -> np.ndarray:
    """Lambert shading, cast shadows from the sun and canopy ambient occlusion -> bgr uint8."""
    p = f.params
    el, az = math.radians(p.sun_elevation_deg), math.radians(p.sun_azimuth_deg)
    sun = np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)])  # ENU
    gx = cv2.Sobel(height, cv2.CV_32F, 1, 0, ksize=3) / (8 * t)
    gy = cv2.Sobel(height, cv2.CV_32F, 0, 1, ksize=3) / (8 * t)
    nz = 1.0 / np.sqrt(1 + gx * gx + gy * gy)
    lam = np.clip((-gx * sun[0] - gy * sun[1] + sun[2]) * nz, 0, 1)
    # cast shadows on a coarse grid: a texel is shadowed when the surface towards the sun rises above
    # the sun ray through it
    k = max(1, int(round(0.02 / t)))
    hc = cv2.resize(height, (max(1, height.shape[1] // k), max(1, height.shape[0] // k)), interpolation=cv2.INTER_AREA)
    tc = t * height.shape[1] / hc.shape[1]
    zmax = float(hc.max() - hc.min())
    shadow = np.zeros(hc.shape, np.float32)
    if zmax > 0.01 and el > 0.05:
        length = zmax / math.tan(el)
        n = int(min(200, length / tc)) + 1
        dx, dy = sun[0] / math.hypot(sun[0], sun[1]), sun[1] / math.hypot(sun[0], sun[1])
        for s in range(1, n + 1):
            ox, oy = int(round(dx * s)), int(round(dy * s))
            shifted = np.full_like(hc, -1e9)
            H, W = hc.shape
            ys0, ys1 = max(0, -oy), min(H, H - oy)
            xs0, xs1 = max(0, -ox), min(W, W - ox)
            if ys1 <= ys0 or xs1 <= xs0:
                break
            shifted[ys0:ys1, xs0:xs1] = hc[ys0 + oy:ys1 + oy, xs0 + ox:xs1 + ox]
            rise = shifted - hc - s * tc * math.tan(el)
            shadow = np.maximum(shadow, np.clip(rise / 0.03, 0, 1))
        shadow = cv2.GaussianBlur(shadow, (0, 0), 1.0)
        shadow = cv2.resize(shadow, (height.shape[1], height.shape[0]), interpolation=cv2.INTER_LINEAR)
    else:
        shadow = np.zeros_like(height)
    # ambient occlusion: texels far below their neighbourhood's top see less sky
    r = max(1, int(round(0.08 / tc)))
    top = cv2.dilate(hc, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    top = cv2.resize(top, (height.shape[1], height.shape[0]), interpolation=cv2.INTER_LINEAR)
    ao = np.clip(1 - (top - height) / 0.6, 0.35, 1.0)
    direct = lam * (1 - p.shadow_strength * shadow)
    light = (p.ambient * ao + (1 - p.ambient) * direct * 1.25)
    if bolls is not None and bolls.any():
        # lint is a diffuse-specular white: in direct sun it saturates the camera (seed 000 §2.3
        # thresholds at 240 on every channel for that reason), greyer in shadow
        light = np.where(bolls > 0, 1.0 + 0.3 * lam - 0.35 * p.shadow_strength * shadow, light)
    out = col * light[..., None]
    return np.clip(out, 0, 255).astype(np.uint8)
