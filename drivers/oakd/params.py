"""Parameters of the oakd driver."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class OakdParams:
    width: int = 1280  # colour (and aligned depth) image size, px
    height: int = 720
    fps: float = 30.0
    depth: bool = True  # stereo depth aligned to the colour camera, on the device
    depth_preset: Literal["DEFAULT", "FAST_ACCURACY", "FAST_DENSITY", "HIGH_DETAIL", "ROBOTICS", "FACE"] = "ROBOTICS"
    mono_width: int = 640  # stereo pair resolution fed to StereoDepth
    mono_height: int = 400
    device: str = ""  # device id (mxid) or IP to open; empty: the first one found
    # the camera's pose on the vehicle (vehicle frame: x forward, y left, z up, from the rear axle)
    mount_x_m: float = 0.5
    mount_y_m: float = 0.0
    mount_z_m: float = 2.0  # seed 002 §2.2: OAK-D-S2 mounted 2 m high
    mount_pitch_down_deg: float = 60.0  # seed 002 §2.2: 60° below the horizontal
    mount_yaw_deg: float = 0.0
    mount_roll_deg: float = 0.0
    info_period_s: float = 1.0  # republish camera/info this often (late joiners, recorders)
