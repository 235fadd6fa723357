"""The simulator's pictures in docs/: each field kind (colour, depth, truth overlay) and side by side
with the real frames in ../shared/data (CRBD photos, BoniRob Kinect colour and depth).

    python -m rowpilot.sim.pictures [--out docs] [--data ../shared/data]
"""
from __future__ import annotations

import argparse
import glob
import math
from pathlib import Path

import cv2
import numpy as np

from rowpilot.sim.camera import rig_preset
from rowpilot.sim.field import make_field
from rowpilot.sim.render import render
from rowpilot.sim.truth import truth


def depth_colour(depth_mm: np.ndarray, lo_mm: float | None = None, hi_mm: float | None = None) -> np.ndarray:
    """16UC1 depth -> a BGR picture (turbo, near = red), holes black."""
    valid = depth_mm > 0
    if not valid.any():
        return np.zeros(depth_mm.shape + (3,), np.uint8)
    lo = np.percentile(depth_mm[valid], 1) if lo_mm is None else lo_mm
    hi = np.percentile(depth_mm[valid], 99) if hi_mm is None else hi_mm
    v = np.clip((depth_mm.astype(np.float32) - lo) / max(hi - lo, 1.0), 0, 1)
    out = cv2.applyColorMap(((1 - v) * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    out[~valid] = 0
    return out


def overlay(rgb: np.ndarray, t, rig) -> np.ndarray:
    """The truth drawn on a frame: rows (green, centre line yellow), crop edge (magenta), headland
    (red), visible bolls (cyan circles with ids)."""
    im = rgb.copy()

    def poly(pts_v, colour, width=2):
        if len(pts_v) < 2:
            return
        pv = np.asarray(pts_v, np.float64)
        T = rig.T()
        pc = (pv - T[:3, 3]) @ T[:3, :3]
        # only points inside the field of view (distortion folds far-off points back in)
        ok = (pc[:, 2] > 0.1) & (np.abs(pc[:, 0] / np.maximum(pc[:, 2], 1e-6)) < 1.2 * rig.cx / rig.fx) \
            & (np.abs(pc[:, 1] / np.maximum(pc[:, 2], 1e-6)) < 1.2 * rig.cy / rig.fy)
        uv, _ = rig.project(pv[ok])
        if len(uv) >= 2:
            cv2.polylines(im, [np.round(uv * 4).astype(np.int32)], False, colour, width, cv2.LINE_AA, 2)

    zc = 0.0
    for r in t.rows:
        pts = [[x, y, r.ground_z_m] for x, y in r.points_m]
        poly(pts, (60, 255, 60))
    if t.centre_offset_m is not None:
        xs = np.linspace(0.0, 8.0, 40)
        ys = t.centre_offset_m + xs * math.tan(t.centre_heading_rad)
        poly(np.stack([xs, ys, np.zeros_like(xs)], 1), (0, 230, 255), 2)
    if t.edge_offset_m is not None:
        xs = np.linspace(0.0, 30.0, 60)
        ys = t.edge_offset_m + xs * math.tan(t.edge_heading_rad)
        poly(np.stack([xs, ys, np.zeros_like(xs)], 1), (255, 0, 255), 2)
    if t.headland_distance_m is not None and t.headland_distance_m < 40:
        d, h = t.headland_distance_m, t.headland_heading_rad
        s = np.linspace(-6, 6, 40)
        poly(np.stack([d + s * math.cos(h), s * math.sin(h), np.zeros_like(s)], 1), (40, 40, 255), 3)
    for b in t.bolls:
        r = max(3, int(rig.fx * b.diameter_m / max(b.depth_m, 0.1) / 2) + 2)
        cv2.circle(im, (int(round(b.u_px)), int(round(b.v_px))), r, (255, 255, 0), 1, cv2.LINE_AA)
    return im


def _label(im, text):
    # a black outline: the text itself shifted around (a thicker stroke would also space the glyphs
    # wider, and the white text would not sit on it)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            if dx or dy:
                cv2.putText(im, text, (8 + dx, 22 + dy), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(im, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
    return im


def kind_picture(kind: str, difficulty: str = "default", seed: int = 0, width: int = 480, height: int = 270,
                 crop: str | None = None):
    rig = rig_preset(kind, width, height if kind != "harvest" else 384)
    f = make_field(kind, seed=seed, difficulty=difficulty, crop=crop)
    pose = f.start_pose()
    if kind == "harvest":
        pose = (pose[0] + 14.0, pose[1], pose[2])
    if kind == "soybean":
        # near the end of the field: the headland is in view
        x = f.params.row_length_m - 2.0
        pose = (x, float(f.row_shift_m(x)), float(np.arctan(f.row_slope(x))))
    rgb, depth = render(f, pose, rig, seed=1)
    t = truth(f, pose, rig)
    tiles = [_label(rgb.copy(), f"{kind} {crop or ''} {difficulty} seed {seed}"),
             _label(depth_colour(depth), "depth (16UC1), holes black"),
             _label(overlay(rgb, t, rig), "truth: rows, centre, edge, headland, bolls")]
    return np.hstack(tiles)


def crbd_side_by_side(data: Path, width=320, height=240) -> np.ndarray:
    """Four CRBD photos (top) and four sim frames from a CRBD-like camera (bottom)."""
    imgs = sorted(glob.glob(str(data / "crbd" / "Images" / "*")))
    pick = [imgs[i] for i in (0, 40, 80, 120) if i < len(imgs)]
    top = [cv2.resize(cv2.imread(p), (width, height)) for p in pick]
    bottom = []
    for kind, seed in (("beet", 1), ("soybean", 2), ("beet", 3), ("soybean", 4)):
        f = make_field(kind, seed=seed, curve_amplitude_m=0.3)
        # CRBD: hand-held, about 1.2 m high looking ~35° down ahead along the rows
        from rowpilot.sim.camera import CameraRig, mount_transform
        fx = (width / 2) / math.tan(math.radians(30))
        rig = CameraRig("crbd-like", width, height, fx, fx, width / 2 - 0.5, height / 2 - 0.5, (0, 0, 0, 0, 0),
                        tuple(mount_transform(0.0, 0.0, 1.3, 35.0).ravel()), baseline_m=0.075, max_range_m=20)
        x, y, yaw = f.start_pose()
        rgb, _ = render(f, (x + 5, y + 0.1, yaw), rig, seed=seed)
        bottom.append(rgb)
    return np.vstack([_label(np.hstack(top), "CRBD (real)"), _label(np.hstack(bottom), "rowpilot.sim (beet, soybean)")])


def bonirob_side_by_side(data: Path) -> np.ndarray:
    """BoniRob Kinect colour and depth (top) vs the sim's bonirob rig over a beet field (bottom)."""
    c = cv2.imread(str(data / "bonirob" / "kinect" / "color" / "color_00000.png"))
    d = cv2.imread(str(data / "bonirob" / "kinect" / "depth" / "depth_00000.png"), cv2.IMREAD_UNCHANGED)
    rig = rig_preset("bonirob")
    f = make_field("beet", seed=0)
    x, y, yaw = f.start_pose()
    rgb, depth = render(f, (x + 2.0, y + 0.2, yaw), rig, seed=4)
    lo, hi = 700, 1300
    top = np.hstack([_label(c, "BoniRob Kinect colour (real)"), _label(depth_colour(d, lo, hi), "real depth 0.7-1.3 m")])
    bot = np.hstack([_label(rgb, "rowpilot.sim beet, bonirob rig"), _label(depth_colour(depth, lo, hi), "sim depth 0.7-1.3 m")])
    return np.vstack([top, bot])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs")
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[1].parent / "shared" / "data"))
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    for kind, crop in (("cotton", None), ("soybean", None), ("beet", None), ("harvest", "wheat"), ("harvest", "rapeseed")):
        for diff in ("default", "hard"):
            name = f"sim-{kind}{'-' + crop if crop and crop != 'wheat' else ''}{'-hard' if diff == 'hard' else ''}.png"
            if diff == "hard" and kind != "cotton":
                continue   # one "hard" picture is enough to show what the difficulty does
            cv2.imwrite(str(out / name), kind_picture(kind, diff, crop=crop), [cv2.IMWRITE_PNG_COMPRESSION, 9])
            print("wrote", out / name)
    data = Path(a.data)
    if (data / "crbd" / "Images").is_dir():
        cv2.imwrite(str(out / "sim-vs-crbd.png"), crbd_side_by_side(data))
        print("wrote", out / "sim-vs-crbd.png")
    if (data / "bonirob" / "kinect").is_dir():
        cv2.imwrite(str(out / "sim-vs-bonirob.png"), bonirob_side_by_side(data))
        print("wrote", out / "sim-vs-bonirob.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
