"""Ground truth of a field at a vehicle pose, in the vehicle frame, as the `Truth` message.

Rows: each row centre line is intersected with the vehicle's lateral (y) axis by Newton's method;
offset = y there, heading = row direction minus the vehicle's yaw. The crop edge likewise. The
headland line x = field.headland_x_m is met along the vehicle's +x. Bolls: those whose centre
projects inside the image and whose camera-facing surface point is not hidden by the height field
(the same one the renderer draws), with their ids and 3-D positions.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from rowpilot.messages.sim import Truth, TruthBoll, TruthRow
from rowpilot.sim.camera import CameraRig
from rowpilot.sim.field import Field
from rowpilot.geodesy import enu_to_geodetic, yaw_to_heading_deg
from rowpilot.sim.pose import as_pose
from rowpilot.sim.render import renderer_for


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _cross_lateral_axis(X, Y, psi, y_of_x, slope_of_x, offsets):
    """Where the curves y = offsets + y_of_x(x) cross the vehicle's lateral axis.

    Returns (lateral offset (R,), heading rel. vehicle (R,), field x of the crossing (R,))."""
    c, s = math.cos(psi), math.sin(psi)
    x = np.full(len(offsets), X, np.float64)
    for _ in range(6):   # Newton on g(x) = (x - X) c + (y(x) - Y) s
        y = offsets + y_of_x(x)
        g = (x - X) * c + (y - Y) * s
        dg = c + slope_of_x(x) * s
        x = x - g / np.where(np.abs(dg) < 1e-6, 1e-6, dg)
    y = offsets + y_of_x(x)
    lat = -(x - X) * s + (y - Y) * c
    head = _wrap(np.arctan(slope_of_x(x)) - psi)
    return lat, head, x


def _to_vehicle(X, Y, psi, px, py):
    c, s = math.cos(psi), math.sin(psi)
    dx, dy = px - X, py - Y
    return dx * c + dy * s, -dx * s + dy * c


def visible_bolls(field: Field, pose, rig: CameraRig) -> list[TruthBoll]:
    """Bolls in the image and not hidden by leaves, nearest first."""
    b = field.bolls
    if b is None or b.ids.size == 0:
        return []
    pose = as_pose(pose)
    X, Y, psi = pose.x_m, pose.y_m, pose.yaw_rad
    bx, by = _to_vehicle(X, Y, psi, b.xyz_m[:, 0], b.xyz_m[:, 1])
    Tvc = rig.T()
    near = (np.hypot(bx - Tvc[0, 3], by - Tvc[1, 3]) < rig.max_range_m)
    if not near.any():
        return []
    idx = np.nonzero(near)[0]
    pv = np.stack([bx[idx], by[idx], b.xyz_m[idx, 2]], 1)
    uv, z = rig.project(pv)
    inimg = (z > 0.05) & (uv[:, 0] >= 0) & (uv[:, 0] <= rig.width - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= rig.height - 1)
    idx, pv, uv, z = idx[inimg], pv[inimg], uv[inimg], z[inimg]
    if idx.size == 0:
        return []
    # occlusion: march from the boll's camera-facing surface point to the camera through the height field
    r = renderer_for(field, rig)
    P = r.ensure_patch(pose)
    cam_v = Tvc[:3, 3]
    v = cam_v[None, :] - pv
    dist = np.linalg.norm(v, axis=1)
    u = v / dist[:, None]
    rad = b.diameter_m[idx] / 2
    start = pv + u * (rad[:, None] + 0.004)
    n = 64
    s = np.linspace(0.0, 1.0, n)[None, :, None]
    seg = start[:, None, :] + (cam_v[None, None, :] - start[:, None, :]) * s      # (B, n, 3) vehicle
    c, sn = math.cos(psi), math.sin(psi)
    fx = X + seg[..., 0] * c - seg[..., 1] * sn
    fy = Y + seg[..., 0] * sn + seg[..., 1] * c
    mx = ((fx - P.x0_m) / P.texel_m - 0.5).astype(np.float32)
    my = ((fy - P.y0_m) / P.texel_m - 0.5).astype(np.float32)
    # against the height field grown by one texel: a boll whose centre ray only grazes a leaf edge
    # is not counted as seen (its pixel would mix leaf and lint)
    band = min(r.bands, key=lambda b: b.texel_m)
    hs = cv2.remap(band.top3, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=-1e3)
    visible = ~(hs > seg[..., 2]).any(axis=1)
    out = []
    gz = field.ground_height_m(b.xyz_m[idx, 0], b.xyz_m[idx, 1])
    for j in np.nonzero(visible)[0][np.argsort(z[visible])]:
        i = idx[j]
        out.append(TruthBoll(id=int(b.ids[i]), x_m=float(pv[j, 0]), y_m=float(pv[j, 1]), z_m=float(pv[j, 2]),
                             diameter_m=float(b.diameter_m[i]), height_above_ground_m=float(pv[j, 2] - gz[j]),
                             u_px=float(uv[j, 0]), v_px=float(uv[j, 1]), depth_m=float(z[j])))
    return out


def truth(field: Field, pose, rig: CameraRig | None = None, stamp_ns: int = 0, speed_mps: float = 0.0,
          steer_rad: float = 0.0, ahead_m: tuple[float, float] = (-1.0, 8.0), max_rows: int = 12) -> Truth:
    """The `Truth` message for `pose` (Pose, VehicleState or (x, y, yaw)); bolls need a rig."""
    pose = as_pose(pose)
    p = field.params
    X, Y, psi = pose.x_m, pose.y_m, pose.yaw_rad
    lat, lon, _ = enu_to_geodetic(X, Y, 0.0, p.lat0_deg, p.lon0_deg, p.alt0_m)
    kw: dict = {}
    if field.row_y0_m.size:
        off, head, xc = _cross_lateral_axis(X, Y, psi, field.row_shift_m, field.row_slope, field.row_y0_m)
        inside = (xc >= 0) & (xc <= p.row_length_m)
        order = np.argsort(np.abs(off))
        rows = []
        xs = np.arange(ahead_m[0], ahead_m[1] + 1e-9, 0.5)
        c, s = math.cos(psi), math.sin(psi)
        for i in order[:max_rows]:
            if not inside[i]:
                continue
            # sample the row ahead: field x along the vehicle heading, then to the vehicle frame
            fxs = xc[i] + xs * c
            fys = field.row_y0_m[i] + field.row_shift_m(fxs)
            vx, vy = _to_vehicle(X, Y, psi, fxs, fys)
            keep = (fxs >= 0) & (fxs <= p.row_length_m)
            pts = [[round(float(a), 4), round(float(b), 4)] for a, b in zip(vx[keep], vy[keep])]
            gz = float(field.ground_height_m(xc[i], field.row_y0_m[i] + field.row_shift_m(xc[i])))
            rows.append(TruthRow(index=int(i), offset_m=float(off[i]), heading_rad=float(head[i]), points_m=pts,
                                 ground_z_m=gz))
        kw["rows"] = sorted(rows, key=lambda r: r.offset_m)
        if inside.any():
            k = int(order[np.nonzero(inside[order])[0][0]])
            kw["nearest_row_offset_m"] = float(off[k])
            kw["nearest_row_heading_rad"] = float(head[k])
            kw["row_spacing_m"] = float(p.row_spacing_m)
            left = inside & (off >= 0)
            right = inside & (off < 0)
            if left.any() and right.any():
                il = np.nonzero(left)[0][np.argmin(off[left])]
                ir = np.nonzero(right)[0][np.argmax(off[right])]
                kw["centre_offset_m"] = float((off[il] + off[ir]) / 2)
                kw["centre_heading_rad"] = float(_wrap((head[il] + head[ir]) / 2))
    if p.kind == "harvest":
        eoff, ehead, ex = _cross_lateral_axis(X, Y, psi, field.edge_y_m, field.edge_slope, np.zeros(1))
        kw["edge_offset_m"] = float(eoff[0])
        kw["edge_heading_rad"] = float(ehead[0])
        # the crop as seen by a forward-looking sensor: before it starts, in it, past its end
        kw["crop_state"] = ("before_crop" if X < p.crop_start_x_m else "after_crop" if X > p.crop_end_x_m
                            else "in_crop")
    cpsi = math.cos(psi)
    if cpsi > 0.05:
        d = (field.headland_x_m - X) / cpsi
        kw["headland_distance_m"] = float(d)
        kw["headland_heading_rad"] = float(_wrap(math.pi / 2 - psi))
    if rig is not None:
        kw["bolls"] = visible_bolls(field, pose, rig)
        kw["camera"] = rig.name
    return Truth(stamp_ns=int(stamp_ns), field_kind=p.kind, seed=field.seed, difficulty=p.difficulty,
                 x_m=float(X), y_m=float(Y), yaw_rad=float(psi), lat_deg=float(lat), lon_deg=float(lon),
                 heading_deg=yaw_to_heading_deg(psi), speed_mps=float(speed_mps), steer_rad=float(steer_rad),
                 **kw)
