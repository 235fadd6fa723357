"""The pieces the evaluations share: the loop's rates, the receiver of a run, the modelled rows
vision, the Fix -> fuser observation, and the rigs and presets of the per-node evaluations.

- rates: `NS`, `PHYSICS_HZ`, `GNSS_HZ`, `VISION_HZ`, `PILOT_HZ` of the in-process closed loop
  (evals/guidance.py, evals/turn.py);
- `VisionModel`: sim truth plus noise modelled on a real rows detector (evals/guidance.py's
  docstring says how it was modelled); `gnss_params_for`: the simulator's receiver of a run;
  `gnss_obs`: a parsed Fix as the fuser's GnssObs;
- rigs: `ROWS_RIGS`, each field kind's camera of `rowpilot eval rows`; `headland_rig`, the headland
  evaluation's camera (also the turn's, the headland tests' and bench/headland.py's);
- presets: `ROWS_AUTO`, each field kind's best rows method and parameters (`rowpilot eval rows
  --method auto`, the default graph's rows node, bench/rows.py).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from rowpilot.nodes.fuser import fuser

NS = 1_000_000_000
PHYSICS_HZ = 50
GNSS_HZ = 10
VISION_HZ = 10
PILOT_HZ = 10


# ------------------------------------------------------------------------------------ vision
@dataclass
class VisionModel:
    """Sim truth + detector-like noise (evals/guidance.py's docstring)."""

    rng: np.random.Generator
    sigma_white_m: float = 0.02
    sigma_white_rad: float = math.radians(1.0)
    sigma_slow_m: float = 0.015
    tau_slow_s: float = 1.0
    p_drop: float = 0.05
    p_outlier: float = 0.03
    _slow: float = 0.0

    def measure(self, d_true_m: float, phi_true_rad: float, dt: float):
        """d_true_m: vehicle's signed distance (left +) from the centre line; phi: line angle in the
        vehicle frame. Returns (lateral_offset_m, heading_rad, confidence) or None (no detection)."""
        a = math.exp(-dt / self.tau_slow_s)
        self._slow = a * self._slow + math.sqrt(1 - a * a) * self.sigma_slow_m * self.rng.normal()
        u = self.rng.random()
        if u < self.p_drop:
            return None
        y0 = -d_true_m / math.cos(phi_true_rad) + self._slow + self.rng.normal(0, self.sigma_white_m)
        if u < self.p_drop + self.p_outlier:
            y0 += self.rng.choice([-1.0, 1.0]) * self.rng.uniform(0.20, 0.45)
        conf = float(np.clip(self.rng.normal(0.85, 0.1), 0.0, 1.0))
        return y0, phi_true_rad + self.rng.normal(0, self.sigma_white_rad), conf


def gnss_params_for(difficulty: str, outage):
    """The receiver of a run: RTK fixed, single-point over `outage` (start_s, end_s) or None;
    "hard": noise doubled and receiver faults (evals/guidance.py's docstring)."""
    from rowpilot.sim import gnss as simgnss

    script = (simgnss.Degradation(outage[0], outage[1], "single"),) if outage else ()
    if difficulty == "hard":
        return simgnss.GnssParams(script=script, noise_scale=2.0, garble_probability=0.01,
                                  truncate_probability=0.01, drop_probability=0.02)
    if difficulty != "default":
        raise ValueError(f"difficulty: expected 'default' or 'hard', found {difficulty!r}")
    return simgnss.GnssParams(script=script)


def gnss_obs(msg, stamp_ns) -> fuser.GnssObs:
    """rowpilot.messages.gnss.Fix -> the fuser's GnssObs (alt: ellipsoidal where the geoid is known)."""
    alt = None if msg.alt_m is None else msg.alt_m + (msg.geoid_sep_m or 0.0)
    return fuser.GnssObs(stamp_ns, msg.lat_deg if msg.lat_deg is not None else math.nan,
                         msg.lon_deg if msg.lon_deg is not None else math.nan, msg.quality, alt,
                         msg.lon_sigma_m, msg.lat_sigma_m, msg.speed_mps, msg.course_rad, msg.heading_rad)


# ------------------------------------------------------------------------------------ rigs and presets
# the rows evaluation's camera of each field kind
ROWS_RIGS = {"cotton": "seed000", "soybean": "seed002", "beet": "seed004"}
# `rowpilot eval rows --method auto` (the default): per kind, the method and parameters that score best
# there (ours, from those evaluations at seed 1; nodes/rows/README.md has the scores), and the field parameter that gives
# the expected spacing. Soybean rows come in threes 0.225 m apart on ridges 1.1 m apart: the pattern
# there is the ridges' (its lines are the middle rows). `--method seed` runs the seeds' own methods
# with the papers' values (cotton depth-window, soybean centreline, beet pattern).
# Depth features: bare soil's noise makes patterns of 10–25 cells, rows 200–700: min_pattern_cells 100.
ROWS_AUTO = {
    # pattern_refine "lsq": the Hough's best bin over wide canopies seen 1.5 m long is up to 13° off;
    # the rows' weighted centre lines are not (soybean: the ridge's middle row only, band < 0.1125 m).
    "cotton": (dict(method="pattern", feature="depth", keep_depth=0.5, min_height_m=0.15, min_pattern_cells=100,
                    theta_range_deg=20.0, pattern_refine="lsq"), "row_spacing_m"),
    "soybean": (dict(method="pattern", feature="depth", min_height_m=0.20, min_pattern_cells=100,
                     theta_range_deg=20.0, pattern_refine="lsq", refine_band=0.10), "ridge_spacing_m"),
    # Beet: the colour noise alone passes TGI > 0.06 (hard: 5 000–8 000 speckles against a few hundred
    # seedling pixels); smoothed, thresholded at the soil's median + 3σ, all cells kept, spacings
    # scored by their excess over a row-free map, 150 cells on the pattern (bare soil: 15–35).
    "beet": (dict(method="pattern", theta_range_deg=20.0, colour_smooth_px=1.0, colour_threshold="noise",
                  colour_noise_k=3.0, keep_colour=1.0, hough_score="excess", min_pattern_cells=150),
             "row_spacing_m"),
}

# the headland evaluation's camera
HEADLAND_EVAL_SIZE = (640, 480)


def headland_rig(pitch_deg: float | None = None):
    """The headland evaluation's camera: rig preset "seed002-headland" at 640×480, or (pitch_deg
    given) the seed002 lens pitched pitch_deg below the horizontal."""
    from rowpilot.sim.camera import mount_transform, rig_preset

    if pitch_deg is None:
        return rig_preset("seed002-headland").resized(*HEADLAND_EVAL_SIZE)
    rig = rig_preset("seed002", *HEADLAND_EVAL_SIZE)
    T = rig.T()
    return dataclasses.replace(rig, T_vehicle_camera=tuple(
        mount_transform(T[0, 3], T[1, 3], T[2, 3], pitch_deg).ravel()))
