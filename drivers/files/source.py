"""Frames from a folder of images (with optional depth PNGs beside them) or from a video file.

Pure I/O, no bus: `frames(params)` yields (index, bgr8 image, depth mm or None, name); unreadable
images are reported through `on_bad(name, why)` and skipped, never fatal.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np

from rowpilot.drivers.files.params import FilesParams
from rowpilot.errors import ConfigError
from rowpilot.messages.camera import CameraInfo

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}


def image_files(folder: Path) -> list[Path]:
    """The images of a folder, sorted by name (suffixes in any case: CRBD mixes .JPG and .jpg)."""
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())


def depth_folder(p: FilesParams, images: Path) -> Path | None:
    if p.depth_path:
        d = Path(p.depth_path)
        if not d.is_dir():
            raise ConfigError("params", None, "depth_path", f"not a folder: {d}")
        return d
    sibling = images.parent / "depth"
    return sibling if images.name != "depth" and sibling.is_dir() else None


def frames(p: FilesParams, on_bad: Callable[[str, str], None]) -> Iterator[tuple[int, np.ndarray, np.ndarray | None, str]]:
    path = Path(p.path)
    if not p.path or not path.exists():
        raise ConfigError("params", None, "path", f"no such folder or video file: {p.path!r}")
    if path.is_dir():
        yield from _folder(p, path, on_bad)
    else:
        yield from _video(path, on_bad)


def _folder(p: FilesParams, folder: Path, on_bad) -> Iterator:
    images = image_files(folder)
    if not images:
        raise ConfigError("params", None, "path", f"{folder} holds no images ({', '.join(sorted(IMAGE_SUFFIXES))})")
    depth_dir = depth_folder(p, folder)
    for i, img_path in enumerate(images):
        bgr = cv2.imread(str(img_path), cv2.IMREAD_COLOR)
        if bgr is None:
            on_bad(img_path.name, "not a readable image")
            continue
        depth = None
        if depth_dir is not None:
            d_path = next((c for c in _depth_candidates(img_path, depth_dir) if c.exists()), None)
            if d_path is None:
                on_bad(img_path.name, f"no depth image beside it in {depth_dir}")
            else:
                raw = cv2.imread(str(d_path), cv2.IMREAD_UNCHANGED)
                if raw is None or raw.ndim != 2 or raw.shape != bgr.shape[:2]:
                    on_bad(d_path.name, f"depth must be a single-channel image of {bgr.shape[1]}x{bgr.shape[0]}")
                else:
                    depth = raw.astype(np.float64) * p.depth_scale_mm if p.depth_scale_mm != 1.0 else raw
                    depth = np.clip(depth, 0, 65535).astype(np.uint16)
        yield i, bgr, depth, img_path.name


def _depth_candidates(img: Path, depth_dir: Path) -> list[Path]:
    """Depth files that may belong to an image: the same name, or the name with the colour folder's
    word swapped for the depth folder's (BoniRob: color/color_00003.png -> depth/depth_00003.png)."""
    stems = [img.stem, img.stem.replace(img.parent.name, depth_dir.name)]
    for word in ("color", "colour", "rgb"):
        stems.append(img.stem.replace(word, "depth"))
    return [depth_dir / (s + ".png") for s in dict.fromkeys(stems)]


def _video(path: Path, on_bad) -> Iterator:
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise ConfigError("params", None, "path", f"OpenCV cannot open {path} as a video")
    i = 0
    try:
        while True:
            ok, bgr = cap.read()
            if not ok:
                return
            yield i, bgr, None, f"{path.name}#{i}"
            i += 1
    finally:
        cap.release()


def camera_info(p: FilesParams, width: int, height: int, T_vehicle_camera: np.ndarray) -> CameraInfo:
    fx = p.fx or (width / 2) / math.tan(math.radians(p.hfov_deg) / 2)
    return CameraInfo(stamp_ns=0, width=width, height=height, fx=fx, fy=p.fy or fx,
                      cx=p.cx or (width - 1) / 2, cy=p.cy or (height - 1) / 2,
                      T_vehicle_camera=[float(x) for x in T_vehicle_camera.ravel()], frame_id="files")
