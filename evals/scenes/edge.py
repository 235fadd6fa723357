"""Closed-form scenes for tests and the benchmark (no simulator needed).

A flat stubble field (z = ground_m) with standing crop of height crop_m on one side of a straight
edge y = b + m·x (vehicle frame), seen by a pinhole depth camera: every pixel's depth is the first
hit of its ray with the crop's top, the crop's wall along the edge, or the ground, in closed form.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rowpilot.messages.camera import CameraInfo


@dataclass(frozen=True)
class StepScene:
    """Crop stands where y > b + m·x (crop_side "left") or y < b + m·x ("right"), and for x < x_end."""

    b: float  # edge offset at x = 0, m
    m: float  # edge slope dy/dx
    crop_m: float = 0.6
    ground_m: float = 0.03
    crop_side: str = "left"
    x_end: float = np.inf  # the crop ends at this x (the end of the field), m
    x_start: float = -np.inf  # and starts at this x, m

    def is_crop(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        side = (y > self.b + self.m * x) if self.crop_side == "left" else (y < self.b + self.m * x)
        return side & (x < self.x_end) & (x >= self.x_start)


def step_cloud(scene: StepScene, n: int, rng: np.random.Generator, x_range=(6.0, 18.5),
               y_range=(0.25, 7.75), noise_m: float = 0.0) -> np.ndarray:
    """n points spread uniformly over the ground plan (default: EdgeParams' grid), at the scene's
    height plus Gaussian noise of noise_m: (n, 3) float32."""
    x = rng.uniform(*x_range, n)
    y = rng.uniform(*y_range, n)
    z = np.where(scene.is_crop(x, y), scene.crop_m, scene.ground_m) + rng.normal(0.0, noise_m, n) \
        if noise_m > 0 else np.where(scene.is_crop(x, y), scene.crop_m, scene.ground_m)
    return np.stack([x, y, z], axis=1).astype(np.float32)


def camera_info(width: int = 640, height: int = 512, hfov_deg: float = 62.0,
                position=(3.2, 1.2, 3.8), pitch_deg: float = 22.0, yaw_deg: float = 10.0) -> CameraInfo:
    """A pinhole camera at `position` (vehicle frame, m), pitched down by pitch_deg and turned
    yaw_deg to the left. The defaults are the simulator's seed-003 rig (a 640x512 stereo camera on
    the cab roof, looking ahead and towards the header's left divider), without its distortion."""
    a, g = np.radians(pitch_deg), np.radians(yaw_deg)
    z_c = np.array([np.cos(a) * np.cos(g), np.cos(a) * np.sin(g), -np.sin(a)])  # optical axis
    x_c = np.array([np.sin(g), -np.cos(g), 0.0])  # image right
    y_c = np.cross(z_c, x_c)  # image down
    T = np.eye(4)
    T[:3, :3] = np.stack([x_c, y_c, z_c], axis=1)
    T[:3, 3] = position
    f_px = float((width / 2) / np.tan(np.radians(hfov_deg) / 2))
    return CameraInfo(stamp_ns=0, width=width, height=height, fx=f_px, fy=f_px, cx=(width - 1) / 2,
                      cy=(height - 1) / 2, T_vehicle_camera=[float(v) for v in T.ravel()])


def render_depth(scene: StepScene, info: CameraInfo, max_range_m: float = 20.0,
                 noise_m: float = 0.0, rng: np.random.Generator | None = None) -> np.ndarray:
    """Depth image of the scene: (H, W) uint16 millimetres along the optical axis, 0 = no return.

    noise_m: standard deviation of Gaussian noise on depth (m), scaled with depth² as a stereo
    camera's is (noise_m at 5 m).
    """
    T = info.T()
    R, c = T[:3, :3], T[:3, 3]
    u, v = np.meshgrid(np.arange(info.width, dtype=np.float64), np.arange(info.height, dtype=np.float64))
    ray_cam = np.stack([(u - info.cx) / info.fx, (v - info.cy) / info.fy, np.ones_like(u)])
    d = np.einsum("ab,bhw->ahw", R, ray_cam)  # per unit optical depth
    inf = np.full(u.shape, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        # crop top z = crop_m
        t_top = (scene.crop_m - c[2]) / d[2]
        xt, yt = c[0] + t_top * d[0], c[1] + t_top * d[1]
        top = np.where((t_top > 0) & scene.is_crop(xt, yt), t_top, inf)
        # ground z = ground_m
        t_gr = (scene.ground_m - c[2]) / d[2]
        xg, yg = c[0] + t_gr * d[0], c[1] + t_gr * d[1]
        ground = np.where((t_gr > 0) & ~scene.is_crop(xg, yg), t_gr, inf)
        # the crop's wall along the edge: y − m·x = b
        t_w = (scene.b + scene.m * c[0] - c[1]) / (d[1] - scene.m * d[0])
        xw, zw = c[0] + t_w * d[0], c[2] + t_w * d[2]
        wall = np.where((t_w > 0) & (zw >= scene.ground_m) & (zw <= scene.crop_m) &
                        (xw < scene.x_end) & (xw >= scene.x_start), t_w, inf)
        # the crop's wall at its end: x = x_end (and at its start)
        walls = [wall]
        for xe in (scene.x_end, scene.x_start):
            if np.isfinite(xe):
                t_e = (xe - c[0]) / d[0]
                ye, ze = c[1] + t_e * d[1], c[2] + t_e * d[2]
                side = (ye > scene.b + scene.m * xe) if scene.crop_side == "left" else \
                    (ye < scene.b + scene.m * xe)
                walls.append(np.where((t_e > 0) & side & (ze >= scene.ground_m) & (ze <= scene.crop_m),
                                      t_e, inf))
    t = np.minimum.reduce([top, ground, *walls])
    if noise_m > 0:
        rng = rng if rng is not None else np.random.default_rng(0)
        finite = np.isfinite(t)
        t[finite] += rng.normal(0.0, 1.0, int(finite.sum())) * noise_m * (t[finite] / 5.0) ** 2
    t[~np.isfinite(t) | (t > max_range_m) | (t <= 0)] = 0.0
    return np.rint(t * 1000.0).astype(np.uint16)
