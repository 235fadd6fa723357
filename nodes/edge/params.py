"""Parameters of the crop-edge estimator, with the paper's values as defaults.

Kneip, Fleischmann, Berns: "Crop edge detection based on stereo vision",
Robotics and Autonomous Systems 123 (2020) 103323.

Every field says where its default comes from: a section of the paper, or "ours" with the reason
where the paper gives no value. tests/nodes/edge/test_params.py checks the paper's values, and the
README's parameter table is generated from this class (`python -m rowpilot.nodes.edge.params`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from rowpilot.errors import ConfigError

CROP_SIDES = ("left", "right")
LINE_METHODS = ("faithful", "refined")
SMOOTHINGS = ("ewma", "kalman")


@dataclass(frozen=True)
class EdgeParams:
    # §5 elevation grid map: gh x gw cells of ch x cw, origin at o = (ox, oy) in the vehicle frame.
    gh: int = 50  # grid rows (along x, forward)                       defined §5, value §8
    gw: int = 75  # grid columns (along y, left)                       §5, §8
    ch: float = 0.25  # cell height (extent along x), m                §5 (20-25 cm), §8
    cw: float = 0.10  # cell width (extent along y), m                 §5 (10-15 cm), §8
    ox: float = 6.0  # grid near edge, m ahead of the vehicle origin; §5 names o, gives no value:
    #                  ours, where the seed-003 rig (sim/camera.py) first sees the ground at the edge
    oy: float = 0.25  # grid right edge, m (y left); §5 names o, gives no value: ours, centres the grid
    #                   on the left header divider, half of §8's 8 m header beside the vehicle
    x_max: float = 18.5  # depth cut-off in the vehicle frame, m: Fig. 4's 12.5 m of grid (gh·ch)
    #                      beyond ox
    y_max: float = 7.75  # lateral cut-off, m; §5 names it, gives no value: ours, oy + gw·cw
    buffer_size: int = 3  # circular buffer of a cell's last representatives          §5
    min_points: int = 1  # points a cell needs for a median this frame; §5 takes the median of
    #                      whatever falls in: ours, 1
    pixel_stride: int = 1  # use every n-th depth pixel in u and v; 1 = the whole image (§3)

    # §5.1 EM with a two-component Gaussian mixture, warm-started from the previous frame.
    em_iterations: int = 10  # EM iterations per frame at most; the paper gives none: ours
    em_tol: float = 1e-4  # stop when the mean log-likelihood per cell changes less: ours
    mu_ground0: float = 0.04  # first-frame ground mean, m: Table 2, mean over fields A-D (0.042)
    mu_crop0: float = 0.57  # first-frame crop mean, m: Table 2, mean over fields A-D (0.5725)
    sigma0: float = 0.03  # first-frame sigma of both classes, m: Table 2 (0.014-0.054)
    sigma_min: float = 0.03  # floor of a class's sigma, m: ours, Table 2's typical class sigma; cell
    #    medians are far tighter than a class's spread, and a collapsed class (the bare soil before
    #    the crop's start, a third height beside stubble and crop) would hand the stubble to the crop
    min_separation: float = 0.15  # crop mean - ground mean below this = no crop in view; §4 says the
    #                               method fails without a height difference: ours, a quarter of
    #                               Table 2's smallest difference (0.37 m)

    # §5.2 Bayes filter over the grid.
    b: float = 0.8  # belief in crop a cell needs to be labelled crop, eq. (3)      §5.2
    evidence_max: float = 4.0  # per-frame log-likelihood ratio clipped to ±this: ours, so one frame
    #                            cannot outweigh the last few ("a short time frame", abstract)
    logodds_max: float = 6.0  # accumulated log-odds clipped to ±this: ours (belief 0.9975)

    # §6 crop-edge candidates.
    crop_side: Literal["left", "right"] = "left"  # side of the edge the crop stands on ("left":
    #    y > edge); §6 eq. (4) puts crop before the step; the side is the run's: ours
    min_line_cells: int = 10  # observed cells a scan line needs to be correlated: ours

    # §7 linear crop-edge model.
    huber_k: float = 1.345  # Huber threshold in residual scales; §7.1 cites [31], no value: the usual
    #                         95 %-efficiency choice
    huber_iterations: int = 20  # IRLS iterations at most: ours
    scale_min: float = 0.029  # residual scale floor, m: ours, cw/sqrt(12), the candidates' quantisation
    beta: float = 0.5  # EWMA weight of the new line, eq. (9); the paper gives none: ours
    smoothing: Literal["ewma", "kalman"] = "kalman"  # "ewma": eq. (9) with beta; "kalman":
    #    ours, a random-walk Kalman filter on (b, m) weighing each fit by its covariance
    q_offset: float = 0.02  # "kalman": process noise of the offset per frame (10 Hz), m: ours
    q_slope: float = 0.003  # "kalman": process noise of the slope per frame (10 Hz, ~0.17°): ours
    gamma_cells: float = 5.0  # gate half-width around the predicted line in cell widths, γ = 5·cw  §7.2
    min_candidates: int = 5  # valid candidates a frame needs for a new line: ours
    reacquire_frames: int = 10  # frames without a line before the prediction is dropped: ours, so a
    #                             new edge (a tramline, §8 second field) can be taken up
    line_method: Literal["faithful", "refined"] = "refined"  # "faithful": candidates on the
    #    cells' boundaries, eq. (7); "refined": ours, moved inside the two cells beside the step
    #    by their share of points above refine_level
    refine_level: float = 0.5  # "refined": the height, as a share of the way from the ground mean to
    #                            the crop mean, above which a point counts as crop: ours
    min_confidence: float = 0.7  # a fitted line whose confidence (eq. 11) is lower goes out with
    #    quality "low" (§7.3: the confidence may "influence the subsequent guidance system"): ours
    w0: float = 0.4  # confidence weight of model compliance, eq. (11)            §7.3
    w1: float = 0.4  # confidence weight of correlation, eq. (11)                  §7.3
    w2: float = 0.2  # confidence weight of the valid ratio, eq. (11)             §7.3

    # §7.4 start and end of crop.
    empty_ratio: float = 0.9  # a grid row is empty when this share of its cells is ground     §7.4
    min_row_coverage: float = 0.5  # share of a row's cells that must hold a height for the row to
    #                                count as seen at all: ours (holes are neither crop nor ground)
    end_margin: float = 2.5  # candidates in the rows this far (m) before a seen crop end are
    #                          dropped: ours (the end's silhouette smears in depth; §8 saw the line
    #                          curve at the field end); 0 = the paper
    end_sigmas: float = 1.0  # for a row's emptiness (§7.4) a crop cell must also be within this many
    #    sigmas below the crop mean: ours (depth smears a crop's far end into a ramp of lower
    #    heights behind it); 0 = the labels alone, the paper
    confirm_frames: int = 3  # frames a start or an end must be seen before the state changes: ours

    @property
    def gamma(self) -> float:
        """γ of eq. (10), m."""
        return self.gamma_cells * self.cw

    def __post_init__(self):
        def bad(field: str, problem: str):
            raise ConfigError("EdgeParams", None, field, problem)

        for name in ("gh", "gw", "buffer_size", "min_points", "pixel_stride", "em_iterations",
                     "huber_iterations", "min_candidates", "reacquire_frames", "confirm_frames",
                     "min_line_cells"):
            if getattr(self, name) < 1:
                bad(name, f"expected an integer ≥ 1, found {getattr(self, name)!r}")
        for name in ("ch", "cw", "sigma0", "sigma_min", "gamma_cells", "huber_k", "scale_min",
                     "evidence_max", "logodds_max"):
            if not getattr(self, name) > 0:
                bad(name, f"expected a number > 0, found {getattr(self, name)!r}")
        for name in ("b", "beta", "empty_ratio", "min_row_coverage"):
            if not 0 < getattr(self, name) <= 1:
                bad(name, f"expected a number in (0, 1], found {getattr(self, name)!r}")
        if self.x_max <= self.ox:
            bad("x_max", f"expected more than ox = {self.ox}, found {self.x_max}")
        if self.y_max <= self.oy:
            bad("y_max", f"expected more than oy = {self.oy}, found {self.y_max}")
        if self.crop_side not in CROP_SIDES:
            bad("crop_side", f"expected one of {CROP_SIDES}, found {self.crop_side!r}")
        if self.line_method not in LINE_METHODS:
            bad("line_method", f"expected one of {LINE_METHODS}, found {self.line_method!r}")
        if self.smoothing not in SMOOTHINGS:
            bad("smoothing", f"expected one of {SMOOTHINGS}, found {self.smoothing!r}")
        if self.mu_crop0 - self.mu_ground0 < self.min_separation:
            bad("mu_crop0", f"expected at least min_separation = {self.min_separation} m above "
                            f"mu_ground0 = {self.mu_ground0}, found {self.mu_crop0}")


def parameter_table() -> str:
    """The README's parameter table, from the dataclass and the comments in this file."""
    from rowpilot.params import param_table

    return param_table(EdgeParams, columns=("name", "default", "meaning and source"), continued=True, spaces="one")


if __name__ == "__main__":
    print(parameter_table())
