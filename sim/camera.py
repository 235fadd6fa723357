"""Camera rigs: pinhole + distortion at a pose on the vehicle, with presets from the seeds.

Frames: vehicle x forward, y left, z up, origin on the ground under the rear axle centre; camera
optical frame x right, y down, z forward. `T_vehicle_camera` maps optical-frame points into the
vehicle frame (the same matrix CameraInfo carries).

Presets (issue 3):
- "seed000" (cotton, Fue et al. 2020 §2.1): ZED looking down 81.9° below the horizontal, 96° x 54°
  field of view at 1280x720 (§2.4 Fig. 9); mounted above the canopy (1.9 m, ours: the paper gives
  the rover's 122 cm maximum height and a canopy up to 1.2 m, not the mast height);
- "seed002" (soybean, Ren et al. 2025 §2.1, as issue 3 words it): OAK-D-S2 2 m above the ground,
  "60°" read as the optical axis 60° below the horizontal, baseline 7.5 cm, 69° horizontal field of
  view (the OAK-D-S2 colour camera), 1280x720: it sees the ground only 0.3-2.5 m ahead of the lens;
- "seed002-headland" (the paper's own geometry, seed 002 §2.5 eqs. (16)-(18)): the same camera
  rotated 30° about the horizontal axis (R_X(30°), origin 2 m up), i.e. the optical axis 30° below
  the horizontal ("60° to the ground" is the camera face's angle, Fig. 3), at the colour sensor's
  full 4:3 (1280x960, 69° x 54.5°): the ground from 1.3 m to about 45 m ahead of the lens, so the
  headlands the paper located at 1-10 m (Table 4) are in view;
- "seed004" (sugar beet, Winterhalter et al.): about 1 m high, 25° down;
- "seed003" (harvest, Kneip et al. 2020 §8): stereo on the cab roof beside the cabin, looking
  ahead and towards the header side, 640x512;
- "bonirob": the BoniRob Kinect v2, straight down from 1.13 m, fx = fy = 365 px at 512x424 (the
  ../shared/data/bonirob frames), for side-by-side comparisons.
Values not printed in a paper are marked "ours".
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from rowpilot.errors import ConfigError, ShapeError
from rowpilot.geometry import EXACT, grid_rays, mount_transform, project, vehicle_to_camera
from rowpilot.messages.camera import CameraInfo


@dataclass(frozen=True)
class CameraRig:
    """One camera (or the left camera of a stereo pair) on the vehicle.

    fx, fy, cx, cy in pixels for width x height; D = OpenCV (k1, k2, p1, p2, k3);
    T_vehicle_camera: (4, 4); baseline_m: stereo baseline (the right camera sits baseline_m along the
    left camera's +x); min/max_range_m: the depth the stereo camera reports (outside: 0 = hole).
    """

    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    D: tuple[float, ...]
    T_vehicle_camera: tuple[float, ...]      # 16 numbers, row-major
    baseline_m: float = 0.12
    min_range_m: float = 0.3
    max_range_m: float = 20.0
    disparity_sigma_px: float = 0.25         # stereo matching error, 1σ (drives depth noise ∝ Z²)

    def T(self) -> np.ndarray:
        return np.asarray(self.T_vehicle_camera, np.float64).reshape(4, 4)

    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def dist(self) -> np.ndarray:
        return np.asarray(self.D, np.float64)

    def info(self, stamp_ns: int = 0, frame_id: str = "camera") -> CameraInfo:
        """The calibration as the camera driver publishes it on camera/info."""
        return CameraInfo(stamp_ns=int(stamp_ns), width=self.width, height=self.height, fx=self.fx,
                          fy=self.fy, cx=self.cx, cy=self.cy, distortion_model="plumb_bob",
                          D=[float(v) for v in self.D], T_vehicle_camera=[float(v) for v in self.T_vehicle_camera],
                          baseline_m=self.baseline_m, frame_id=frame_id)

    def resized(self, width: int, height: int) -> "CameraRig":
        """The same lens and mount at another resolution (intrinsics scaled, same field of view)."""
        # square pixels and the horizontal field of view are kept; another aspect ratio crops or
        # extends the sensor vertically around the principal point
        s = width / self.width
        return dataclasses.replace(self, width=int(width), height=int(height), fx=self.fx * s,
                                   fy=self.fy * s, cx=(self.cx + 0.5) * s - 0.5,
                                   cy=(self.cy + 0.5 - self.height / 2) * s + height / 2 - 0.5)

    def right(self) -> "CameraRig":
        """The right camera of the stereo pair (same intrinsics, shifted baseline_m along +x)."""
        T = self.T().copy()
        T[:3, 3] = T[:3, 3] + T[:3, 0] * self.baseline_m
        return dataclasses.replace(self, name=self.name + "-right", T_vehicle_camera=tuple(T.ravel()))

    def project(self, p_vehicle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vehicle-frame points (N, 3) -> pixels (N, 2) float64 (with distortion) and depth z (N,) m.

        Points behind the camera get z <= 0 (their pixels are meaningless)."""
        p = np.asarray(p_vehicle, np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ShapeError(f"project: p_vehicle must be (N, 3), found {p.shape}")
        pc = vehicle_to_camera(p, self.T())          # R^T (p - t)
        z = pc[:, 2]
        if p.shape[0] == 0:
            return np.zeros((0, 2)), z
        zs = np.where(np.abs(z) < 1e-9, 1e-9, z)
        return project(pc / np.abs(zs)[:, None] * np.sign(zs)[:, None], self.K(), self.dist()), z

    def rays(self) -> np.ndarray:
        """Per-pixel ray directions in the optical frame, (H, W, 3) float32, with z = 1.

        A point at depth Z (the depth image's value) on pixel (u, v) is Z * rays[v, u]. Distortion is
        inverted exactly (cv2.undistortPoints, iterated)."""
        return grid_rays(self.K(), self.dist(), self.width, self.height, criteria=EXACT).astype(np.float32)


def _fx_for_hfov(width: int, hfov_deg: float) -> float:
    return (width / 2) / math.tan(math.radians(hfov_deg) / 2)


PRESETS = ("seed000", "seed002", "seed002-headland", "seed003", "seed004", "bonirob")
_ALIASES = {"cotton": "seed000", "soybean": "seed002", "harvest": "seed003", "beet": "seed004"}


# name: width, height (the paper's camera), fx = fy (square pixels), D, mount (x, y, z, pitch down,
# yaw left; rowpilot.geometry.mount_transform), baseline, min and max range (m), disparity σ (px)
_PRESET_TABLE = {
    # 96° horizontal FOV at 1280x720 (seed 000 §2.4). ZED: baseline 0.12 m.
    "seed000": (1280, 720, _fx_for_hfov(1280, 96.0), (-0.04, 0.012, 0.0, 0.0, 0.0), (0.9, 0.0, 1.9, 81.9),
                0.12, 0.3, 20.0, 0.2),
    "seed002": (1280, 720, _fx_for_hfov(1280, 69.0), (-0.06, 0.03, 0.0, 0.0, 0.0), (0.5, 0.0, 2.0, 60.0),
                0.075, 0.35, 15.0, 0.2),
    # seed 002 §2.5 eqs. (16)-(18): the camera frame is the world frame rotated 30° about X_W,
    # 2 m above the ground; the OAK-D-S2 colour sensor (IMX378) is 4:3, 69° x 54.5°
    "seed002-headland": (1280, 960, _fx_for_hfov(1280, 69.0), (-0.06, 0.03, 0.0, 0.0, 0.0), (0.5, 0.0, 2.0, 30.0),
                         0.075, 0.35, 15.0, 0.2),
    "seed004": (1280, 720, _fx_for_hfov(1280, 75.0), (-0.03, 0.01, 0.0, 0.0, 0.0), (0.8, 0.0, 1.0, 25.0),
                0.075, 0.3, 12.0, 0.2),
    # seed 003 §8: two stereo cameras on the sides of the cabin, angled towards the header, 640x512
    "seed003": (640, 512, _fx_for_hfov(640, 62.0), (-0.02, 0.0, 0.0, 0.0, 0.0), (3.2, 1.2, 3.8, 22.0, 10.0),
                0.25, 1.0, 30.0, 0.3),
    "bonirob": (512, 424, 365.0, (0.0, 0.0, 0.0, 0.0, 0.0), (0.6, 0.0, 1.13, 90.0), 0.0, 0.5, 4.5, 0.0),
}


def rig_preset(name: str, width: int | None = None, height: int | None = None) -> CameraRig:
    """A camera rig preset by seed name ("seed000" ...) or field kind ("cotton" ...), any resolution.

    width/height default to the preset's own: 1280x720 for seed000/002/004, 1280x960 for
    seed002-headland, 640x512 for seed003 (the paper's cameras), 512x424 for bonirob."""
    key = _ALIASES.get(name, name)
    if key not in _PRESET_TABLE:
        raise ConfigError("rig_preset", None, "name", f"expected one of {PRESETS + tuple(_ALIASES)}, found {name!r}")
    w0, h0, fx, D, mount, baseline_m, min_range_m, max_range_m, sigma_px = _PRESET_TABLE[key]
    rig = CameraRig(key, w0, h0, fx, fx, w0 / 2 - 0.5, h0 / 2 - 0.5, D, tuple(mount_transform(*mount).ravel()),
                    baseline_m=baseline_m, min_range_m=min_range_m, max_range_m=max_range_m,
                    disparity_sigma_px=sigma_px)
    width, height = int(width or rig.width), int(height or rig.height)
    if (width, height) != (rig.width, rig.height):
        rig = rig.resized(width, height)
    return rig
