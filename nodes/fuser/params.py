"""Parameters of the fuser node, one frozen dataclass (README's table is generated from it).

The seeds (000 and 001 introductions, 002 §1) give the architecture, not numbers: RTK-GNSS is the
primary sensor and vision must keep the rover in the row when RTK degrades. Every value below is
therefore marked with where it comes from: a receiver data sheet, the issue (#8), or ours (chosen on
the simulator, `rowpilot eval guidance`, seeds 0-4).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from rowpilot.params import param


@dataclass(frozen=True)
class FuserParams:
    # --- datum of the local tangent plane (ENU); nan = the first fix
    datum_lat_deg: float = float("nan")  # WGS84 datum of the tangent plane; nan = the first fix
    datum_lon_deg: float = float("nan")  # (the simulator's field datum when driving the sim)
    datum_alt_m: float = float("nan")  # ellipsoidal height of the datum; nan = 0 or the first fix

    # --- guidance line. "ab": the AB line below; "first-pass": learned from the first RTK-fixed pass
    # (#8: "from params or taken from the first RTK pass"); the rows are parallel to it, row_spacing_m apart.
    guidance: Literal["ab", "first-pass", "map"] = "first-pass"  # see README: where the line comes from
    map_file: str = ""  # guidance "map": JSON [[lat_deg, lon_deg], ...] of row 0's centre line
    ab_a_lat_deg: float = float("nan")  # guidance "ab": point A of row 0 (WGS84)
    ab_a_lon_deg: float = float("nan")
    ab_b_lat_deg: float = float("nan")  # guidance "ab": point B; the line runs A -> B
    ab_b_lon_deg: float = float("nan")
    first_pass_length_m: float = param(10.0, gt=0)  # RTK-fixed distance driven before the line is fitted, ours
    first_pass_max_rms_m: float = param(0.05, gt=0)  # the fitted line is accepted only if the track is this straight, ours
    row_spacing_m: float = param(0.762, gt=0)  # spacing of the guided lines; 30 in, seed 000 §1 ("30 to 40 inches (76 to 101.6 cm)")
    row_switch_m: float = param(1.5, gt=0)  # follow another row only when this far from the current one, ours
    edge_offset_m: float = 0.0  # lateral offset of the guidance line from the crop edge (+ = edge left of it)

    # --- antenna lever arm, vehicle frame (x fwd, y left), m
    antenna_x_m: float = 0.0  # GNSS antenna ahead of the vehicle origin, m
    antenna_y_m: float = 0.0  # GNSS antenna left of the vehicle origin, m

    # --- GNSS position 1-sigma per fix quality, m, used when the fix carries no GST sigma.
    # u-blox ZED-F9P data sheet (UBX-17051259): PVT 1.5 m CEP, SBAS 1.0 m CEP, RTK 0.01 m + 1 ppm CEP;
    # CEP = 1.1774 sigma for a circular 2-D Gaussian. rtk-float and dead-reckoning: ours.
    sigma_rtk_fixed_m: float = param(0.0085, gt=0)  # 0.01 m CEP, ZED-F9P data sheet
    sigma_rtk_float_m: float = param(0.40, gt=0)  # ours
    sigma_dgps_m: float = param(0.85, gt=0)  # 1.0 m CEP (SBAS), ZED-F9P data sheet
    sigma_single_m: float = param(1.27, gt=0)  # 1.5 m CEP (PVT), ZED-F9P data sheet
    sigma_dead_reckoning_m: float = param(10.0, gt=0)  # ours
    # The fix errors are correlated in time (model.py): a share of the sigma is white, the rest a
    # first-order Gauss-Markov process with these time constants. Ours: RTK multipath decorrelates
    # in seconds, single-point errors (ionosphere, orbits, clocks) over minutes.
    gnss_white_fraction: float = param(0.3, ge=0, le=1)  # share of the fix sigma that is white noise, ours
    tau_rtk_fixed_s: float = param(10.0, gt=0)  # correlation time of the RTK-fixed error, ours
    tau_rtk_float_s: float = param(30.0, gt=0)  # ours
    tau_dgps_s: float = param(60.0, gt=0)  # ours
    tau_single_s: float = param(60.0, gt=0)  # ours
    tau_dead_reckoning_s: float = param(60.0, gt=0)  # ours
    sigma_floor_m: float = param(0.005, gt=0)  # lower bound on any GNSS sigma (GST may report 0.001), ours
    gnss_gate_prob: float = param(0.9999, gt=0, lt=1)  # chi-square gate on the 2-D position innovation, ours
    gnss_reset_after: int = param(10, ge=1)  # consecutive gated fixes before the filter re-initialises on GNSS, ours

    # --- heading
    sigma_hdt_rad: float = param(0.0035, gt=0)  # dual-antenna heading, 0.2 deg: the order of an F9P moving base on a 1 m baseline
    initial_yaw_from_line: bool = True  # no heading source at start: face along the guidance line
    sigma_initial_yaw_rad: float = param(0.1, gt=0)  # ... with this 1-sigma (about 6 deg), ours
    cog_min_speed_mps: float = param(0.4, ge=0)  # course over ground used only above this speed, ours
    sigma_sog_mps: float = param(0.05, gt=0)  # speed over ground 1-sigma (F9P data sheet: 0.05 m/s)
    sigma_cog_floor_rad: float = param(0.01, gt=0)  # COG sigma = max(floor, sigma_sog / speed)

    # --- vision (rows, edge): lateral offset and heading of the line in the vehicle frame
    sigma_vision_lateral_m: float = param(0.02, gt=0)  # at confidence 1; sigma grows as 1/sqrt(confidence), ours
    sigma_vision_heading_rad: float = param(0.02, gt=0)  # ours
    # Where a line's lateral offset is compared: "seen" where the camera saw it (RowsMsg.seen_x_m;
    # its error there is the detector's, independent of the angle's), "axle" at x = 0 as the rows
    # message gives it (the first sessions': the angle's error times the distance ahead comes on top).
    vision_offset_at: Literal["seen", "axle"] = "seen"  # "seen": the offset where the camera saw the line (RowsMsg.seen_x_m); "axle": at x = 0 (the first sessions'), ours
    vision_min_confidence: float = param(0.3, ge=0, le=1)  # below this a measurement is not used, ours
    # A camera sees lines within a few metres of the vehicle; a line further out is not a
    # measurement (issue 20: one rows line at 1e308 m poisoned the filter for the rest of the run).
    vision_max_offset_m: float = param(10.0, gt=0)  # a line further to the side is refused (counted <source>_implausible), ours
    # A line is fused only while the vehicle heads within this of the followed line as driven: a
    # line's angle is known modulo pi, and one seen across or against the line (a headland turn,
    # back in the rows before the turn is counted) turned a_rows by 2.85 rad. pi: every line (before).
    vision_max_angle_rad: float = param(0.6, gt=0)  # vehicle heading vs the followed line above which vision is not fused (about 34 deg), ours
    # The vision gate: 0.99 before the noise was adapted; with R matched to the noise 0.999 is 3.7
    # sigma, and the eval's outliers (20-45 cm) lie 4-9 sigma out.
    vision_gate_prob: float = param(0.999, gt=0, lt=1)  # chi-square (2 dof) Mahalanobis gate, ours
    # How the vision noise is known (adaptive.py). "fixed": sigma_vision_* (over confidence) and the
    # hard gate, as in the first sessions; "adaptive": those sigmas are the floor, scaled up online by
    # robust covariance matching on the last noise_window innovations of the source (refused ones
    # included), and a run of vision_reacquire_after refused lines that agree with each other
    # inflates the filter's covariance (the filter is off, not vision). README "Adaptive noise".
    vision_noise: Literal["adaptive", "fixed"] = "adaptive"  # vision R: adapted online, or fixed (the first sessions')
    vision_noise_max_scale: float = param(5.0, ge=1)  # the adapted vision sigma is at most this x the nominal, ours
    vision_reacquire_after: int = param(10, ge=0)  # consecutive refused, mutually consistent lines before the filter is re-opened; 0 = never, ours
    # The receiver's heading, course and speed: NMEA gives no sigma for them (the data sheet's are
    # the floor); "adaptive" matches them like vision, restarting when the fix quality changes.
    gnss_aid_noise: Literal["adaptive", "fixed"] = "adaptive"  # HDT / COG / SOG sigma: adapted online, or fixed (the first sessions')
    gnss_aid_max_scale: float = param(10.0, ge=1)  # ... at most this x the nominal, ours
    noise_window: int = param(40, ge=1)  # innovations per measurement kind the noise is matched on (4 s at 10 Hz), ours
    noise_min_samples: int = param(10, ge=0)  # ... the nominal sigma until this many, ours
    use_rows: bool = True  # fuse the rows node's centre line
    # --- what xte_m / heading_error_rad are measured from. "line": the guidance line (rows planted
    # along it; the rows' offset is learned as a near-constant bias, as in the first session).
    # "rows": the crop row centre as vision sees it (rows hand-planted, drilled without RTK, or a
    # curved field given as a straight AB line): the row's wander and angle are filter states (model.py)
    # and the followed line blends back into the guidance line, with the constant offset carried,
    # when vision is absent. Default "line" by measurement (nodes/pilot/README.md, "Rows off the AB line"):
    # with a guidance line on the rows, "rows" follows the vision noise too (eval guidance RTK 1.81 vs
    # 0.70 cm); with rows 15 cm off a straight AB line "rows" wins (2.14 vs 6.61 cm), given a good detector.
    # "edge" (the harvest graph): the line edge_offset_m beside the crop edge the edge node sees, with
    # the same wander and angle states as "rows" (the edge curves off a straight AB line)
    follow: Literal["line", "rows", "edge"] = "line"  # what xte_m is measured from: the guidance line, the rows, or the line edge_offset_m beside the crop edge (see above)
    rows_angle_sigma_rad: float = param(0.02, gt=0)  # rows' angle to the guidance line, 1-sigma; ours (sim cotton 15 cm / 60 m: 0.011 RMS; eval --rows-off-line 2.14 / 2.47 cm at 0.02 / 0.01)
    rows_angle_length_m: float = param(10.0, gt=0)  # its correlation length along the row; a 60 m sine's slope: ~lambda / 2 pi, ours
    rows_wander_length_m: float = param(10.0, gt=0)  # the wander fades into the constant offset over this distance without vision, ours
    follow_max_slope: float = param(0.1, gt=0)  # the followed line moves sideways at most this many m per m driven (no jumps), ours
    follow_lock_s: float = param(1.0, ge=0)  # ... except for this long after the followed source's first line: it goes straight to the rows (0: rate-limited from the start, as before), ours
    # follow_carry "common": the shift an update gives vehicle and rows alike is published at once
    # (no xte step when RTK returns; the offset limit widened by the position's sigma); "none":
    # every change of the row offset rate-limited (the second session's).
    follow_carry: Literal["common", "none"] = "common"  # what of a row offset change is published at once (see above)
    follow_max_offset_m: float = param(0.25, ge=0)  # ... and stays within this of the guidance line (a wrong detector cannot take the rover out of the row), ours
    use_edge: bool = True  # fuse the edge node's crop edge

    # --- process model: constant speed and yaw rate, pulled towards the commanded ones when known
    tau_speed_s: float = param(0.5, gt=0)  # first-order lag from commanded to actual speed, ours
    tau_yaw_rate_s: float = param(0.3, gt=0)  # first-order lag from commanded curvature x speed to yaw rate, ours
    # Without a fresh command (a fuser on GNSS alone, a rover driven by hand) the yaw rate relaxes to 0
    # over this: the rows are straight. inf: constant yaw rate (the first sessions'), which extrapolated
    # the yaw-rate noise on the UGA rover's straight passes into 1.9 m after a 10 s fix gap (eval track,
    # seed 0; 0.27 m at 0.5 s, constant velocity 0.16 m; shorter is better in gaps, refuses more fixes in turns).
    tau_yaw_rate_free_s: float = param(0.5, gt=0)  # relaxation time of the yaw rate without a command, s; ours (rowpilot eval track, dev seeds 0-2)
    command_timeout_s: float = param(0.5, gt=0)  # older commands are ignored (constant-velocity model), ours
    q_position_m2ps: float = param(1e-5, ge=0)  # position random walk (wheel slip), m^2/s, ours
    q_yaw_rad2ps: float = param(1e-5, ge=0)  # heading random walk, rad^2/s, ours
    q_accel_m2ps3: float = param(0.05, ge=0)  # speed random walk, (m/s)^2/s, ours
    # Yaw rate: 0.01 before; the sim rover's yaw rate against this model over the 0.1 s between
    # measurements (RTK runs) is 0.022 (default) / 0.049 (hard) (rad/s)^2/s.
    q_yaw_accel_rad2ps3: float = param(0.03, ge=0)  # yaw-rate random walk, (rad/s)^2/s, ours
    q_vision_offset_m2ps: float = param(1e-6, ge=0)  # random walk of the rows/edge line offsets, m^2/s, ours
    sigma_vision_offset_m: float = param(0.10, gt=0)  # prior 1-sigma of those offsets, ours
    max_step_s: float = param(0.05, gt=0)  # prediction sub-step, s

    # --- output (a state is published after every fix and every vision update)
    sources_window_s: float = param(1.0, gt=0)  # a source is "in use" if it updated the filter this recently
    max_position_sigma_m: float = param(5.0, gt=0)  # above this the state is published with valid = False
