"""Renderer: determinism, and geometry against the ground truth (rows, bolls, depth)."""
import dataclasses
import math

import cv2
import numpy as np
import pytest

from rowpilot.errors import ShapeError
from rowpilot.sim import Renderer, make_field, render, rig_preset, truth


def test_same_seed_gives_same_bytes_and_another_seed_does_not():
    rig = rig_preset("seed000", 320, 180)
    a = make_field("cotton", seed=5, row_length_m=12.0)
    b = make_field("cotton", seed=5, row_length_m=12.0)
    pose = a.start_pose()
    rgb1, d1 = Renderer(a, rig).render(pose, seed=11)
    rgb2, d2 = Renderer(b, rig).render(pose, seed=11)
    assert rgb1.tobytes() == rgb2.tobytes() and d1.tobytes() == d2.tobytes()
    rgb3, d3 = Renderer(a, rig).render(pose, seed=12)
    assert rgb3.tobytes() != rgb1.tobytes() and d3.tobytes() != d1.tobytes()
    c = make_field("cotton", seed=6, row_length_m=12.0)
    rgb4, _ = Renderer(c, rig).render(c.start_pose(), seed=11)
    assert np.abs(rgb4.astype(int) - rgb1.astype(int)).mean() > 10


def test_render_writes_into_the_callers_arrays_and_checks_them(cotton, rig_cotton):
    rgb = np.zeros((rig_cotton.height, rig_cotton.width, 3), np.uint8)
    depth = np.zeros((rig_cotton.height, rig_cotton.width), np.uint16)
    r, d = render(cotton, cotton.start_pose(), rig_cotton, 0, out_rgb=rgb, out_depth=depth)
    assert r is rgb and d is depth and rgb.any() and depth.any()
    with pytest.raises(ShapeError, match=r"out_depth must be \(360, 640\) uint16, found \(360, 640\) float32"):
        render(cotton, cotton.start_pose(), rig_cotton, 0, out_depth=np.zeros((360, 640), np.float32))


def _greenness(rgb):
    b, g, r = (rgb[..., i].astype(np.float32) for i in range(3))
    return (2 * g - r - b)


def test_truth_rows_projected_with_the_calibration_fall_on_the_rendered_plants(beet, rig_beet):
    """Beet seedlings are 1-3 cm tall, so the row centre lines on the ground are where the plants are."""
    pose = (beet.start_pose()[0] + 0.37, beet.start_pose()[1] + 0.06, 0.03)   # off-centre, turned
    rgb, _ = render(beet, pose, rig_beet, 0, ideal=True)
    t = truth(beet, pose)
    green = _greenness(rgb) > 25
    on_row, between = [], []
    for row in t.rows:
        pts = np.array(row.points_m)
        pts = pts[(pts[:, 0] > 1.0) & (pts[:, 0] < 5.0)]
        for dy, bucket in ((0.0, on_row), (t.row_spacing_m / 2, between)):
            xs = np.linspace(pts[0, 0], pts[-1, 0], 400)
            ys = np.interp(xs, pts[:, 0], pts[:, 1]) + dy
            uv, z = rig_beet.project(np.stack([xs, ys, np.zeros_like(xs)], 1))
            ok = (z > 0) & (uv[:, 0] >= 2) & (uv[:, 0] < rig_beet.width - 2) & (uv[:, 1] >= 2) & (uv[:, 1] < rig_beet.height - 2)
            u, v = np.round(uv[ok]).astype(int).T
            # a 3x3 neighbourhood around each projected point
            hit = np.zeros(u.size, bool)
            for du in (-1, 0, 1):
                for dv in (-1, 0, 1):
                    hit |= green[v + dv, u + du]
            bucket.append(hit.mean())
    on, off = np.mean(on_row), np.mean(between)
    assert len(t.rows) >= 4
    assert on > 0.25, f"only {on:.2f} of the projected row line is on green plants"
    assert off < 0.06, f"{off:.2f} of the lines between rows is green"


def test_each_visible_boll_projects_onto_a_white_blob_and_its_depth_matches(cotton, rig_cotton):
    pose = cotton.start_pose()
    rgb, depth = render(cotton, pose, rig_cotton, 0, ideal=True)
    t = truth(cotton, pose, rig_cotton)
    assert len(t.bolls) >= 10
    white = (rgb.min(axis=2) > 150) & (rgb.max(axis=2).astype(int) - rgb.min(axis=2) < 40)
    n_white, errs = 0, []
    for b in t.bolls:
        u, v = int(round(b.u_px)), int(round(b.v_px))
        if 1 <= u < rig_cotton.width - 1 and 1 <= v < rig_cotton.height - 1:
            n_white += white[v - 1:v + 2, u - 1:u + 2].any()
            # the rendered surface is the boll's camera-facing side: centre depth minus up to a radius
            errs.append(depth[v, u] / 1000.0 - (b.depth_m - b.diameter_m / 2))
    assert n_white / len(t.bolls) > 0.9, f"{n_white} of {len(t.bolls)} truth bolls land on a white blob"
    errs = np.abs(np.array(errs))
    assert np.median(errs) < 0.01 and np.mean(errs < 0.03) > 0.85, f"boll depth errors {np.percentile(errs, [50, 90])}"


def test_ground_depth_matches_the_plane_distance_and_noise_grows_with_range_squared(beet, rig_beet):
    pose = beet.start_pose()
    _, ideal = render(beet, pose, rig_beet, 0, ideal=True)
    _, noisy = render(beet, pose, rig_beet, 3)
    rays = rig_beet.rays()
    T = rig_beet.T()
    dz = (rays.reshape(-1, 3) @ T[:3, :3].T)[:, 2].reshape(rays.shape[:2])
    plane = np.where(dz < -1e-6, T[2, 3] / -np.where(dz < -1e-6, dz, -1), 0)    # optical z to z = 0
    m = (ideal > 0) & (plane < 10)
    err = ideal[m] / 1000.0 - plane[m]
    # soil micro-relief is ±1.5 cm, seedlings 1-3 cm: the depth sits on the plane within that
    assert abs(np.median(err)) < 0.01 and np.percentile(np.abs(err), 95) < 0.05
    both = (ideal > 0) & (noisy > 0)
    e = (noisy[both].astype(float) - ideal[both]) / 1000.0
    Z = ideal[both] / 1000.0
    near, far = (Z > 1.5) & (Z < 2.5), (Z > 5) & (Z < 7)
    ratio = e[far].std() / e[near].std()
    expected = (np.mean(Z[far] ** 2) / np.mean(Z[near] ** 2))
    assert 0.6 * expected < ratio < 1.4 * expected, (ratio, expected)
    holes = (noisy == 0) & (ideal > 0)
    assert 0.002 < holes.mean() < 0.2


def test_camera_info_carries_the_seed_000_tilt(rig_cotton):
    info = rig_cotton.info(123)
    T = info.T()
    axis = T[:3, 2]                        # optical z in the vehicle frame
    assert math.degrees(math.asin(-axis[2])) == pytest.approx(81.9, abs=1e-6)
    assert T[2, 3] == pytest.approx(1.9) and info.stamp_ns == 123 and info.width == 640
    # the optical x axis points to the vehicle's right
    assert T[1, 0] == pytest.approx(-1.0, abs=1e-9)


def test_the_stereo_pair_has_the_disparity_of_the_depth(beet):
    """render_pair: a left pixel with depth Z reappears f·b/Z pixels to the left in the right image."""
    from rowpilot.sim import render_pair
    rig = dataclasses.replace(rig_preset("seed004", 320, 180), max_range_m=5.0)
    pose = beet.start_pose()
    left, right, depth = render_pair(beet, pose, rig, seed=2)
    gl = cv2.cvtColor(left, cv2.COLOR_BGR2GRAY).astype(np.float32)
    gr = cv2.cvtColor(right, cv2.COLOR_BGR2GRAY).astype(np.float32)
    rng = np.random.default_rng(0)
    best_shift_err = []
    for _ in range(60):
        v, u = int(rng.integers(100, 170)), int(rng.integers(60, 300))
        if depth[v, u] == 0:
            continue
        d = rig.fx * rig.baseline_m / (depth[v, u] / 1000.0)
        a = gl[v - 4:v + 5, u - 4:u + 5]
        scores = []
        for s in range(0, 40):
            x = u - s
            if x - 4 < 0:
                break
            b = gr[v - 4:v + 5, x - 4:x + 5]
            scores.append(-np.abs(a - b).mean())
        best_shift_err.append(int(np.argmax(scores)) - d)
    e = np.abs(np.array(best_shift_err))
    assert len(e) > 30 and np.median(e) <= 1.0, np.percentile(e, [50, 90])
