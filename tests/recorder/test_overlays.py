"""Edge and headland overlays, and the transforms that line the 3-D scene up, decoded from the file.

Decoded with google.protobuf from the schemas stored in the MCAP file and read with the `mcap`
package's reader (neither is our code); the geometry is checked against closed forms: a camera
1.5 m up, pitched 30° down, sees the ground point 1.5/tan 30° ahead of it at the principal point,
and every pixel of a ground line back-projects (ray/ground-plane intersection) onto that line.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from mcap.reader import make_reader

from rowpilot.geometry import mount_transform
from rowpilot.recorder.testkit import OVERLAY_CAMERA, OVERLAY_MOUNT, write_overlays_recording

pb = pytest.importorskip("google.protobuf", reason="protobuf (installed with onnx, a test dependency) decodes the schemas")
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory  # noqa: E402


def _decoders(schemas):
    out = {}
    for s in schemas.values():
        if s.encoding != "protobuf":
            continue
        fds = descriptor_pb2.FileDescriptorSet.FromString(s.data)
        pool = descriptor_pool.DescriptorPool()
        pending = list(fds.file)
        while pending:  # dependencies first, whatever order the set lists them in
            left = []
            for f in pending:
                try:
                    pool.Add(f)
                except (TypeError, KeyError):
                    left.append(f)
            if len(left) == len(pending):
                raise AssertionError(f"{s.name}: descriptor set does not resolve")
            pending = left
        out[s.id] = message_factory.GetMessageClass(pool.FindMessageTypeByName(s.name))
    return out


def read(path) -> dict[str, list]:
    """topic -> decoded protobuf messages, in log-time order."""
    with open(path, "rb") as f:
        rd = make_reader(f)
        summary = rd.get_summary()
        dec = _decoders(summary.schemas)
        out: dict[str, list] = {}
        for schema, channel, msg in rd.iter_messages(log_time_order=True):
            if schema is not None and schema.id in dec:
                out.setdefault(channel.topic, []).append(dec[schema.id].FromString(msg.data))
    return out


def kind(msg) -> str:
    """The name of a PointsAnnotation's type (LINE_STRIP, POINTS, LINE_LOOP, ...)."""
    return msg.DESCRIPTOR.fields_by_name["type"].enum_type.values_by_number[msg.type].name


def back_project(u, v, T):
    """The ground point (z = 0, vehicle frame) a pixel sees through the undistorted pinhole camera."""
    c = OVERLAY_CAMERA
    d_cam = np.array([(u - c["cx"]) / c["fx"], (v - c["cy"]) / c["fy"], 1.0])
    d = T[:3, :3] @ d_cam
    s = -T[2, 3] / d[2]
    return T[:3, 3] + s * d


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    path, last = write_overlays_recording(tmp_path_factory.mktemp("ov") / "ov.mcap")
    return read(path), last


T = mount_transform(**OVERLAY_MOUNT)
AHEAD = OVERLAY_MOUNT["x_m"] + OVERLAY_MOUNT["z_m"] / math.tan(math.radians(OVERLAY_MOUNT["pitch_down_deg"]))


def test_schemas_of_the_derived_channels(tmp_path):
    path, _ = write_overlays_recording(tmp_path / "s.mcap", n=1)
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    names = {c.topic: s.schemas[c.schema_id].name for c in s.channels.values()}
    assert names["rover/1/edge/annotations"] == names["rover/1/headland/annotations"] == "foxglove.ImageAnnotations"
    assert names["rover/1/edge/scene"] == names["rover/1/headland/scene"] == "foxglove.SceneUpdate"
    assert names["rover/1/camera/info/transform"] == names["rover/1/state/transform"] == "foxglove.FrameTransform"
    assert all(c.metadata.get("rowpilot.derived_from") for c in s.channels.values()
               if c.topic.endswith(("/annotations", "/scene", "/transform")))


def test_edge_line_on_the_image_back_projects_onto_the_edge(rec):
    topics, last = rec
    edge = last["edge"]
    # the EdgeMsg before the first CameraInfo has a scene (vehicle frame) but nothing to project
    assert len(topics["rover/1/edge/scene"]) == len(topics["rover/1/edge/annotations"]) + 1
    ann = topics["rover/1/edge/annotations"][-1]
    line, inl, outl = ann.points  # LineStrip of the edge, Points of the inliers, Points of the outliers
    assert kind(line) == "LINE_STRIP" and len(line.points) >= 10
    for p in line.points:
        assert 0 <= p.x < OVERLAY_CAMERA["width"] and 0 <= p.y < OVERLAY_CAMERA["height"]
        x, y, _ = back_project(p.x, p.y, T)
        assert abs(y - (edge.lateral_offset_m + math.tan(edge.heading_rad) * x)) < 1e-6
    # candidates: 3 inliers, 1 outlier, each back-projecting onto its own (x, y)
    assert [len(inl.points), len(outl.points)] == [3, 1] and kind(inl) == kind(outl) == "POINTS"
    for p, x, y in zip(list(inl.points) + list(outl.points), edge.candidates_x_m, edge.candidates_y_m):
        assert np.allclose(back_project(p.x, p.y, T)[:2], (x, y), atol=1e-6)
    assert ann.texts[0].text.startswith("edge guidance ok 0.90")


def test_edge_scene_is_the_ground_line_in_the_vehicle_frame(rec):
    topics, last = rec
    edge = last["edge"]
    (entity,) = topics["rover/1/edge/scene"][-1].entities
    assert entity.frame_id == "vehicle" and entity.id == "edge"
    (line,) = entity.lines
    (a, b) = line.points
    assert (a.x, a.y, a.z) == (0.0, edge.lateral_offset_m, 0.0)
    assert b.x == 10.0 and abs(b.y - (0.6 + math.tan(0.08) * 10.0)) < 1e-12
    assert [(s.pose.position.x, s.pose.position.y) for s in entity.spheres] == list(zip(edge.candidates_x_m,
                                                                                      edge.candidates_y_m))


def test_headland_point_on_the_optical_axis_lands_on_the_principal_point(rec):
    topics, last = rec
    head = last["headland"]
    assert abs(head.x_m - AHEAD) < 1e-12
    ann = topics["rover/1/headland/annotations"][-1]
    (circle,) = ann.circles
    assert abs(circle.position.x - OVERLAY_CAMERA["cx"]) < 1e-6 and abs(circle.position.y - OVERLAY_CAMERA["cy"]) < 1e-6
    path, box, line = ann.points
    assert [(p.x, p.y) for p in path.points] == list(zip(head.path_u_px, head.path_v_px))
    assert kind(box) == "LINE_LOOP" and [(p.x, p.y) for p in box.points] == [(100, 200), (540, 200), (540, 300), (100, 300)]
    # the headland line across the rows (heading 0.1 rad): every pixel back-projects onto it
    for p in line.points:
        g = back_project(p.x, p.y, T)
        across = (g[0] - head.x_m) * math.cos(0.1) + (g[1] - head.y_m) * math.sin(0.1)
        assert abs(across) < 1e-6
    assert ann.texts[0].text.startswith(f"headland {AHEAD:.1f} m")


def test_headland_scene_has_the_line_the_point_and_the_turn_path(rec):
    topics, last = rec
    head = last["headland"]
    (entity,) = topics["rover/1/headland/scene"][-1].entities
    line, path = entity.lines
    a, b = (np.array([p.x, p.y, p.z]) for p in line.points)
    assert np.allclose((a + b) / 2, (head.x_m, head.y_m, 0.0), atol=1e-12)
    assert abs(np.dot(b - a, (math.cos(0.1), math.sin(0.1), 0.0))) < 1e-12  # perpendicular to the rows
    assert abs(np.linalg.norm(b - a) - 6.0) < 1e-12
    assert [(p.x, p.y, p.z) for p in path.points] == [(x, y, 0.0) for x, y in zip(head.path_x_m, head.path_y_m)]
    (sphere,) = entity.spheres
    assert (sphere.pose.position.x, sphere.pose.position.y) == (head.x_m, head.y_m)


def _rotate(q, v):
    x, y, z, w = q.x, q.y, q.z, q.w
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    return R @ np.asarray(v, dtype=float)


def test_vehicle_to_camera_transform_is_the_calibration_extrinsics(rec):
    topics, _ = rec
    tf = topics["rover/1/camera/info/transform"][-1]
    assert (tf.parent_frame_id, tf.child_frame_id) == ("vehicle", "camera")
    assert np.allclose([tf.translation.x, tf.translation.y, tf.translation.z], (0.5, 0.0, 1.5), atol=1e-12)
    # the optical axis (camera +z) points forward and 30° down; camera +x (right) is the vehicle's -y
    fwd = _rotate(tf.rotation, (0, 0, 1))
    assert np.allclose(fwd, (math.cos(math.radians(30)), 0.0, -math.sin(math.radians(30))), atol=1e-9)
    assert np.allclose(_rotate(tf.rotation, (1, 0, 0)), (0.0, -1.0, 0.0), atol=1e-9)
    # and the principal ray from the camera's origin meets the ground AHEAD m in front of the axle
    o = np.array([tf.translation.x, tf.translation.y, tf.translation.z])
    g = o + fwd * (-o[2] / fwd[2])
    assert abs(g[0] - AHEAD) < 1e-9 and abs(g[1]) < 1e-9
    calib = topics["rover/1/camera/info/foxglove"][-1]
    assert calib.frame_id == tf.child_frame_id  # the image in 3-D hangs on this transform


def test_field_to_vehicle_transform_is_the_fused_pose(rec):
    topics, last = rec
    tfs = topics["rover/1/state/transform"]
    assert [t.translation.x for t in tfs] == [10.0, 11.0, 12.0]
    tf = tfs[-1]
    assert (tf.parent_frame_id, tf.child_frame_id) == ("field", "vehicle")
    assert (tf.translation.y, tf.translation.z) == (5.0, 0.0)
    # yaw pi/2 from east: the vehicle's +x points north
    assert np.allclose(_rotate(tf.rotation, (1, 0, 0)), (0.0, 1.0, 0.0), atol=1e-12)


def test_overlays_follow_distortion(tmp_path):
    # with barrel distortion the projected edge is bent: its pixels no longer back-project through
    # the pinhole onto the line, but undistorted (cv2.undistortPoints) they do
    import cv2

    D = (-0.2, 0.05, 0.0, 0.0, 0.0)
    path, last = write_overlays_recording(tmp_path / "d.mcap", n=1, D=D)
    ann = read(path)["rover/1/edge/annotations"][-1]
    uv = np.array([[p.x, p.y] for p in ann.points[0].points])
    c = OVERLAY_CAMERA
    K = np.array([[c["fx"], 0, c["cx"]], [0, c["fy"], c["cy"]], [0, 0, 1]])
    und = cv2.undistortPoints(uv.reshape(-1, 1, 2), K, np.array(D), P=K).reshape(-1, 2)
    edge = last["edge"]
    err_raw = max(abs(back_project(u, v, T)[1] - (0.6 + math.tan(0.08) * back_project(u, v, T)[0])) for u, v in uv)
    err_und = max(abs(back_project(u, v, T)[1] - (0.6 + math.tan(0.08) * back_project(u, v, T)[0])) for u, v in und)
    assert err_raw > 0.01 and err_und < 1e-3, (err_raw, err_und)
    assert edge.lateral_offset_m == 0.6
