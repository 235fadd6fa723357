"""The Foxglove view of each message type: one conversion per type, used by the recorder (derived
channels beside each recorded key, recorder/schemas.py) and the live view (drivers/live), so a
recording and the live rover show the same thing.

`VIEWS` (at the bottom) is the one table: type name -> [(topic suffix, schema, converter)]. A new
message type with a Foxglove picture adds its converter here and one line to VIEWS; a type
without one needs nothing here (it is recorded and shown as JSON with its JSON Schema).

- CameraInfo: `/foxglove` foxglove.CameraCalibration, `/transform` foxglove.FrameTransform
  vehicle -> camera (so the 3-D panel places the camera and its image).
- Fix: `/foxglove` foxglove.LocationFix, altitude above the WGS 84 ellipsoid.
- RowsMsg, BollsMsg, EdgeMsg, HeadlandMsg: `/annotations` foxglove.ImageAnnotations on the camera
  image (edge and headland projected through the latest CameraInfo) and `/scene`
  foxglove.SceneUpdate (3-D, frame `vehicle`); HeadlandMsg also `/path` foxglove.GeoJSON, the
  planned turn on the map (its path_lat_deg / path_lon_deg).
- State: `/transform` foxglove.FrameTransform field -> vehicle.
"""
from __future__ import annotations

import json
from typing import Callable

import foxglove.messages as fg
import numpy as np

DERIVED_SUFFIX = "/foxglove"


def schema_of(cls) -> tuple[str, str, bytes]:
    """(name, encoding, data) of a foxglove.messages class's schema."""
    s = cls.get_schema()
    return s.name, s.encoding, bytes(s.data)


CAMERA_CALIBRATION_SCHEMA = schema_of(fg.CameraCalibration)
LOCATION_FIX_SCHEMA = schema_of(fg.LocationFix)
GEOJSON_SCHEMA = schema_of(fg.GeoJson)


def fg_time(stamp_ns: int):
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return fg.Timestamp(sec=sec, nsec=nsec)


def camera_calibration(msg, camera=None) -> bytes:
    K = [msg.fx, 0.0, msg.cx, 0.0, msg.fy, msg.cy, 0.0, 0.0, 1.0]
    P = [msg.fx, 0.0, msg.cx, 0.0, 0.0, msg.fy, msg.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    R = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    return fg.CameraCalibration(timestamp=fg_time(msg.stamp_ns), frame_id=msg.frame_id, width=msg.width,
                                height=msg.height, distortion_model=msg.distortion_model, D=list(msg.D),
                                K=K, R=R, P=P).encode()


def ellipsoidal_height_m(fix) -> float | None:
    """Height above the WGS 84 ellipsoid of a Fix: alt_m (above mean sea level, GGA/GNS) plus the
    geoid separation where the receiver gave one, else alt_m as it is; None without a height."""
    if fix.alt_m is None:
        return None
    return fix.alt_m + (fix.geoid_sep_m or 0.0)


def location_fix(msg, camera=None) -> bytes | None:
    """Fix -> foxglove.LocationFix; None when it has no position.

    altitude: above the WGS 84 ellipsoid, which is what LocationFix (after ROS NavSatFix) means:
    ellipsoidal_height_m, 0 without a height. Covariance is diagonal in East-North-Up from the GST
    sigmas (lon_sigma_m east, lat_sigma_m north, alt_sigma_m up, 0 where that one is missing) where
    the receiver gave them, else "unknown".
    """
    if msg.lat_deg is None or msg.lon_deg is None:
        return None
    alt = ellipsoidal_height_m(msg)
    cov = [0.0] * 9
    ctype = fg.LocationFixPositionCovarianceType.Unknown
    se, sn, su = msg.lon_sigma_m, msg.lat_sigma_m, msg.alt_sigma_m
    if se is not None and sn is not None:
        cov[0], cov[4] = float(se) ** 2, float(sn) ** 2
        cov[8] = float(su) ** 2 if su is not None else 0.0
        ctype = fg.LocationFixPositionCovarianceType.DiagonalKnown
    return fg.LocationFix(timestamp=fg_time(msg.stamp_ns), frame_id="gnss", latitude=float(msg.lat_deg),
                          longitude=float(msg.lon_deg), altitude=float(alt or 0.0), position_covariance=cov,
                          position_covariance_type=ctype).encode()


IMAGE_ANNOTATIONS_SCHEMA = schema_of(fg.ImageAnnotations)
SCENE_UPDATE_SCHEMA = schema_of(fg.SceneUpdate)
_ROW_COLOUR = fg.Color(r=0.1, g=0.9, b=0.2, a=1.0)
_BOLL_COLOUR = fg.Color(r=1.0, g=0.95, b=0.3, a=1.0)
_IDENTITY = fg.Pose(position=fg.Vector3(x=0.0, y=0.0, z=0.0), orientation=fg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
ROW_DRAW_LENGTH_M = 10.0  # how far ahead a row line is drawn in 3-D


def rows_image_annotations(msg, camera=None) -> bytes | None:
    """RowsMsg -> foxglove.ImageAnnotations: each row's polyline_px on the camera image."""
    t = fg_time(msg.stamp_ns)
    points = [fg.PointsAnnotation(timestamp=t, type=fg.PointsAnnotationType.LineStrip, thickness=3.0,
                                  outline_color=_ROW_COLOUR,
                                  points=[fg.Point2(x=float(u), y=float(v)) for u, v in r.polyline_px])
              for r in msg.rows if len(r.polyline_px) >= 2]
    return fg.ImageAnnotations(points=points).encode() if points else None


def rows_scene(msg, camera=None) -> bytes | None:
    """RowsMsg -> foxglove.SceneUpdate: each row as a ground line y = offset + tan(heading)·x in the
    vehicle frame, from x = 0 to ROW_DRAW_LENGTH_M."""
    import math

    lines = []
    for r in msg.rows:
        k = math.tan(r.heading_rad)
        pts = [fg.Point3(x=x, y=r.offset_m + k * x, z=0.0) for x in (0.0, ROW_DRAW_LENGTH_M)]
        lines.append(fg.LinePrimitive(type=fg.LinePrimitiveLineType.LineStrip, pose=_IDENTITY, thickness=0.05,
                                      scale_invariant=False, points=pts, color=_ROW_COLOUR))
    entity = fg.SceneEntity(timestamp=fg_time(msg.stamp_ns), frame_id="vehicle", id="rows", lines=lines,
                            frame_locked=True)
    return fg.SceneUpdate(entities=[entity]).encode()


def bolls_image_annotations(msg, camera=None) -> bytes | None:
    """BollsMsg -> foxglove.ImageAnnotations: a circle on each boll seen in this frame."""
    t = fg_time(msg.stamp_ns)
    circles = [fg.CircleAnnotation(timestamp=t, position=fg.Point2(x=float(b.u_px), y=float(b.v_px)), diameter=16.0,
                                   thickness=2.0, outline_color=_BOLL_COLOUR, fill_color=fg.Color(r=0, g=0, b=0, a=0))
               for b in msg.bolls if b.observed]
    return fg.ImageAnnotations(circles=circles).encode() if circles else None


def bolls_scene(msg, camera=None) -> bytes | None:
    """BollsMsg -> foxglove.SceneUpdate: a 4 cm sphere at each boll with a 3-D position (vehicle frame)."""
    spheres = [fg.SpherePrimitive(pose=fg.Pose(position=fg.Vector3(x=b.x_m, y=b.y_m, z=b.z_m),
                                               orientation=fg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                                  size=fg.Vector3(x=0.04, y=0.04, z=0.04), color=_BOLL_COLOUR)
               for b in msg.bolls if b.x_m is not None and b.y_m is not None and b.z_m is not None]
    entity = fg.SceneEntity(timestamp=fg_time(msg.stamp_ns), frame_id="vehicle", id="bolls", spheres=spheres,
                            frame_locked=True)
    return fg.SceneUpdate(entities=[entity]).encode()


# -- edge, headland --------------------------------------------------------------------------------
FRAME_TRANSFORM_SCHEMA = schema_of(fg.FrameTransform)
_EDGE_COLOUR = fg.Color(r=0.0, g=0.8, b=1.0, a=1.0)
_INLIER_COLOUR = fg.Color(r=0.2, g=1.0, b=0.2, a=1.0)
_OUTLIER_COLOUR = fg.Color(r=1.0, g=0.2, b=0.2, a=1.0)
_HEADLAND_COLOUR = fg.Color(r=1.0, g=0.5, b=0.0, a=1.0)
_PATH_COLOUR = fg.Color(r=1.0, g=0.25, b=0.25, a=1.0)
_TEXT_BG = fg.Color(r=0.0, g=0.0, b=0.0, a=0.6)
_WHITE = fg.Color(r=1.0, g=1.0, b=1.0, a=1.0)
_CLEAR = fg.Color(r=0.0, g=0.0, b=0.0, a=0.0)
HEADLAND_DRAW_HALF_M = 3.0  # the headland line is drawn this far either side of its measured point
LINE_SAMPLES = 61  # a ground line is projected into the image as this many points (curves under distortion)


def _pts2(uv) -> list:
    return [fg.Point2(x=float(u), y=float(v)) for u, v in uv]


def _image_runs(camera, p_vehicle):
    """Runs of consecutive in-view pixels of vehicle-frame points (a line leaving the image and
    coming back is two runs, never a segment across the outside, where distortion folds)."""
    from rowpilot.geometry import project_vehicle_points  # cv2: only where there is something to draw

    uv, ok = project_vehicle_points(camera, np.asarray(p_vehicle, dtype=np.float64))
    runs, run = [], []
    for p, good in zip(uv, ok):
        if good:
            run.append(p)
        elif run:
            runs.append(run)
            run = []
    if run:
        runs.append(run)
    return [r for r in runs if len(r) >= 2]


def _ground_line(offset_m: float, heading_rad: float, x0: float, x1: float, n: int = LINE_SAMPLES) -> np.ndarray:
    """(n, 3) points of y = offset + tan(heading)·x, z = 0, for x from x0 to x1 (vehicle frame)."""
    x = np.linspace(x0, x1, n)
    return np.column_stack([x, offset_m + np.tan(heading_rad) * x, np.zeros(n)])


def _label(stamp, text: str):
    return fg.TextAnnotation(timestamp=stamp, position=fg.Point2(x=8.0, y=20.0), text=text, font_size=16.0,
                             text_color=_WHITE, background_color=_TEXT_BG)


def _line_strip(stamp, uv, colour, thickness=3.0, kind=None):
    return fg.PointsAnnotation(timestamp=stamp, type=kind or fg.PointsAnnotationType.LineStrip, thickness=thickness,
                               outline_color=colour, points=_pts2(uv))


def edge_image_annotations(msg, camera=None) -> bytes | None:
    """EdgeMsg -> foxglove.ImageAnnotations, projected through the latest CameraInfo (with its
    distortion): the edge line on the ground from 0 to ROW_DRAW_LENGTH_M ahead (cyan), the scan-line
    candidates (points: green inliers, red outliers) and a label. None without a CameraInfo."""
    if camera is None:
        return None
    t = fg_time(msg.stamp_ns)
    points = []
    if msg.lateral_offset_m is not None and msg.heading_rad is not None:
        for run in _image_runs(camera, _ground_line(msg.lateral_offset_m, msg.heading_rad, 0.0, ROW_DRAW_LENGTH_M)):
            points.append(_line_strip(t, run, _EDGE_COLOUR))
    n = min(len(msg.candidates_x_m), len(msg.candidates_y_m))
    if n:
        from rowpilot.geometry import project_vehicle_points

        inlier = list(msg.candidates_inlier[:n]) + [False] * (n - len(msg.candidates_inlier[:n]))
        uv, ok = project_vehicle_points(camera, np.column_stack([msg.candidates_x_m[:n], msg.candidates_y_m[:n]]))
        for want, colour in ((True, _INLIER_COLOUR), (False, _OUTLIER_COLOUR)):
            sel = [p for p, good, inl in zip(uv, ok, inlier) if good and inl == want]
            if sel:
                points.append(_line_strip(t, sel, colour, 4.0, fg.PointsAnnotationType.Points))
    text = f"edge {msg.state} {msg.quality} {msg.confidence:.2f}" + (f" ({msg.reason})" if msg.reason else "")
    return fg.ImageAnnotations(points=points, texts=[_label(t, text)]).encode()


def _ground_primitive(pts: np.ndarray, colour, thickness=0.05):
    return fg.LinePrimitive(type=fg.LinePrimitiveLineType.LineStrip, pose=_IDENTITY, thickness=thickness,
                            scale_invariant=False, points=[fg.Point3(x=float(x), y=float(y), z=float(z)) for x, y, z in pts],
                            color=colour)


def _sphere(x, y, z, size, colour):
    return fg.SpherePrimitive(pose=fg.Pose(position=fg.Vector3(x=float(x), y=float(y), z=float(z)),
                                           orientation=fg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                              size=fg.Vector3(x=size, y=size, z=size), color=colour)


def edge_scene(msg, camera=None) -> bytes | None:
    """EdgeMsg -> foxglove.SceneUpdate (frame `vehicle`): the edge line on the ground from x = 0 to
    ROW_DRAW_LENGTH_M, and a 3 cm sphere on the ground at each candidate (green inlier, red outlier)."""
    lines = []
    if msg.lateral_offset_m is not None and msg.heading_rad is not None:
        lines.append(_ground_primitive(_ground_line(msg.lateral_offset_m, msg.heading_rad, 0.0, ROW_DRAW_LENGTH_M, 2),
                                       _EDGE_COLOUR))
    n = min(len(msg.candidates_x_m), len(msg.candidates_y_m))
    inlier = list(msg.candidates_inlier[:n]) + [False] * (n - len(msg.candidates_inlier[:n]))
    spheres = [_sphere(x, y, 0.0, 0.03, _INLIER_COLOUR if inl else _OUTLIER_COLOUR)
               for x, y, inl in zip(msg.candidates_x_m[:n], msg.candidates_y_m[:n], inlier)]
    entity = fg.SceneEntity(timestamp=fg_time(msg.stamp_ns), frame_id="vehicle", id="edge", lines=lines,
                            spheres=spheres, frame_locked=True)
    return fg.SceneUpdate(entities=[entity]).encode()


def headland_line(msg) -> np.ndarray | None:
    """(2, 3): the headland line on the ground, through the measured headland point, across the rows
    (perpendicular to row_heading_rad, 0 when unknown), HEADLAND_DRAW_HALF_M either side."""
    if msg.x_m is None or msg.y_m is None:
        return None
    h = msg.row_heading_rad or 0.0
    d = np.array([-np.sin(h), np.cos(h), 0.0]) * HEADLAND_DRAW_HALF_M
    c = np.array([msg.x_m, msg.y_m, 0.0])
    return np.stack([c - d, c + d])


def headland_image_annotations(msg, camera=None) -> bytes | None:
    """HeadlandMsg -> foxglove.ImageAnnotations: the turn path as the node projected it (path_u_px,
    path_v_px, red), the headland region (bbox_px, orange box), and with a CameraInfo the headland
    line on the ground and a circle on the measured point; a label with the distance."""
    t = fg_time(msg.stamp_ns)
    points, circles = [], []
    n = min(len(msg.path_u_px), len(msg.path_v_px))
    if n >= 2:
        points.append(_line_strip(t, zip(msg.path_u_px[:n], msg.path_v_px[:n]), _PATH_COLOUR))
    if len(msg.bbox_px) == 4:
        u0, v0, u1, v1 = msg.bbox_px
        points.append(_line_strip(t, [(u0, v0), (u1, v0), (u1, v1), (u0, v1)], _HEADLAND_COLOUR, 2.0,
                                  fg.PointsAnnotationType.LineLoop))
    line = headland_line(msg)
    if camera is not None and line is not None:
        from rowpilot.geometry import project_vehicle_points

        a, b = line
        for run in _image_runs(camera, a + (b - a) * np.linspace(0.0, 1.0, LINE_SAMPLES)[:, None]):
            points.append(_line_strip(t, run, _HEADLAND_COLOUR))
        uv, ok = project_vehicle_points(camera, np.array([[msg.x_m, msg.y_m, msg.z_m or 0.0]]))
        if ok[0]:
            circles.append(fg.CircleAnnotation(timestamp=t, position=fg.Point2(x=float(uv[0, 0]), y=float(uv[0, 1])),
                                               diameter=14.0, thickness=2.0, outline_color=_HEADLAND_COLOUR,
                                               fill_color=_CLEAR))
    if msg.detected and msg.distance_m is not None:
        text = f"headland {msg.distance_m:.1f} m {msg.state}" + (f", turn {msg.turn} ({msg.pattern})" if msg.turn else "")
    else:
        text = f"headland: none {msg.state}" + (f" ({msg.reason})" if msg.reason else "")
    return fg.ImageAnnotations(points=points, circles=circles, texts=[_label(t, text)]).encode()


def headland_scene(msg, camera=None) -> bytes | None:
    """HeadlandMsg -> foxglove.SceneUpdate (frame `vehicle`): the headland line on the ground, a
    6 cm sphere on the measured point, and the turn path (path_x_m, path_y_m) on the ground."""
    lines, spheres = [], []
    line = headland_line(msg)
    if line is not None:
        lines.append(_ground_primitive(line, _HEADLAND_COLOUR))
        spheres.append(_sphere(msg.x_m, msg.y_m, msg.z_m or 0.0, 0.06, _HEADLAND_COLOUR))
    n = min(len(msg.path_x_m), len(msg.path_y_m))
    if n >= 2:
        lines.append(_ground_primitive(np.column_stack([msg.path_x_m[:n], msg.path_y_m[:n], np.zeros(n)]),
                                       _PATH_COLOUR))
    entity = fg.SceneEntity(timestamp=fg_time(msg.stamp_ns), frame_id="vehicle", id="headland", lines=lines,
                            spheres=spheres, frame_locked=True)
    return fg.SceneUpdate(entities=[entity]).encode()


def headland_path_geojson(msg, camera=None) -> bytes | None:
    """HeadlandMsg -> foxglove.GeoJSON: the turn path (path_lat_deg, path_lon_deg) as a LineString
    for the map; None without a path in WGS84."""
    n = min(len(msg.path_lat_deg), len(msg.path_lon_deg))
    if n < 2:
        return None
    line = {"type": "Feature", "properties": {"name": "planned turn", "held": msg.held},
            "geometry": {"type": "LineString",
                         "coordinates": [[round(lon, 9), round(lat, 9)] for lat, lon in
                                         zip(msg.path_lat_deg[:n], msg.path_lon_deg[:n])]}}
    return fg.GeoJson(geojson=json.dumps(line)).encode()


# -- transforms ------------------------------------------------------------------------------------
def quaternion_xyzw(R: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a 3x3 rotation matrix (Shepperd's method; w >= 0)."""
    R = np.asarray(R, dtype=np.float64)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = ((R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s)
    elif R[0, 0] >= R[1, 1] and R[0, 0] >= R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = (0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s)
    elif R[1, 1] >= R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = ((R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s)
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = ((R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s)
    q = np.asarray(q) / np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    return tuple(float(v) for v in q)


def _frame_transform(stamp_ns: int, parent: str, child: str, R: np.ndarray, t) -> bytes:
    x, y, z, w = quaternion_xyzw(R)
    return fg.FrameTransform(timestamp=fg_time(stamp_ns), parent_frame_id=parent, child_frame_id=child,
                             translation=fg.Vector3(x=float(t[0]), y=float(t[1]), z=float(t[2])),
                             rotation=fg.Quaternion(x=x, y=y, z=z, w=w)).encode()


def camera_transform(msg, camera=None) -> bytes | None:
    """CameraInfo -> foxglove.FrameTransform `vehicle` -> the camera's frame_id (its optical frame,
    x right, y down, z forward, as Foxglove's CameraCalibration expects), from T_vehicle_camera."""
    T = np.asarray(msg.T_vehicle_camera, dtype=np.float64)
    if T.size != 16:
        raise ValueError(f"T_vehicle_camera has {T.size} values, not 16")
    T = T.reshape(4, 4)
    return _frame_transform(msg.stamp_ns, "vehicle", msg.frame_id or "camera", T[:3, :3], T[:3, 3])


FIELD_FRAME = "field"  # the fuser's local tangent plane (ENU at the datum)


def state_transform(msg, camera=None) -> bytes | None:
    """State -> foxglove.FrameTransform `field` (ENU at the datum, metres) -> `vehicle`: the fused
    position on the ground (z = 0) and yaw about z."""
    c, s = np.cos(msg.yaw_rad), np.sin(msg.yaw_rad)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return _frame_transform(msg.stamp_ns, FIELD_FRAME, "vehicle", R, (msg.x_east_m, msg.y_north_m, 0.0))


# THE TABLE: type name -> its Foxglove channels: (topic suffix, schema, converter(message, camera)
# -> Foxglove bytes, or None when a message has nothing to draw). `camera` is the latest CameraInfo
# in the message's namespace (any namespace's when there is none there), or None before the first.
# The recorder writes them as derived channels `<key><suffix>`; the live view sends them too.
VIEWS: dict[str, list[tuple[str, tuple[str, str, bytes], Callable]]] = {
    "CameraInfo": [(DERIVED_SUFFIX, CAMERA_CALIBRATION_SCHEMA, camera_calibration),
                   ("/transform", FRAME_TRANSFORM_SCHEMA, camera_transform)],
    "Fix": [(DERIVED_SUFFIX, LOCATION_FIX_SCHEMA, location_fix)],
    "RowsMsg": [("/annotations", IMAGE_ANNOTATIONS_SCHEMA, rows_image_annotations),
                ("/scene", SCENE_UPDATE_SCHEMA, rows_scene)],
    "BollsMsg": [("/annotations", IMAGE_ANNOTATIONS_SCHEMA, bolls_image_annotations),
                 ("/scene", SCENE_UPDATE_SCHEMA, bolls_scene)],
    "EdgeMsg": [("/annotations", IMAGE_ANNOTATIONS_SCHEMA, edge_image_annotations),
                ("/scene", SCENE_UPDATE_SCHEMA, edge_scene)],
    "HeadlandMsg": [("/annotations", IMAGE_ANNOTATIONS_SCHEMA, headland_image_annotations),
                    ("/scene", SCENE_UPDATE_SCHEMA, headland_scene),
                    ("/path", GEOJSON_SCHEMA, headland_path_geojson)],
    "State": [("/transform", FRAME_TRANSFORM_SCHEMA, state_transform)],
}
