"""Parameters of the files driver."""
from __future__ import annotations

from dataclasses import dataclass

from rowpilot.params import param


@dataclass(frozen=True)
class FilesParams:
    path: str = ""  # a folder of images, or a video file (anything OpenCV's VideoCapture reads)
    depth_path: str = ""  # folder of 16-bit depth PNGs named like the images; "" = a sibling depth/ folder if any
    depth_scale_mm: float = param(1.0, gt=0)  # depth PNG units -> mm (BoniRob's Kinect PNGs are mm: 1)
    rate_hz: float = param(10.0, gt=0)  # frames per second played
    loop: bool = False  # start again at the end; otherwise the node ends when the files do
    # intrinsics; fx = 0 derives fx = fy from hfov_deg and a centred principal point
    fx: float = param(0.0, ge=0)
    fy: float = param(0.0, ge=0)
    cx: float = 0.0
    cy: float = 0.0
    hfov_deg: float = param(70.6, gt=0, lt=180)  # Kinect v2 depth camera: 70.6° (BoniRob, fx ≈ 365 px at 512 px)
    # the camera's pose on the vehicle (x forward, y left, z up, from the rear axle)
    mount_x_m: float = 0.0
    mount_y_m: float = 0.0
    mount_z_m: float = 0.85  # BoniRob's Kinect, about 85 cm above the soil looking straight down
    mount_pitch_down_deg: float = 90.0
    mount_yaw_deg: float = 0.0
