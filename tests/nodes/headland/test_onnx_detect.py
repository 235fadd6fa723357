"""The ONNX path with a tiny YOLO-style model the test builds itself (onnx.helper), on cv2.dnn."""
from __future__ import annotations

import numpy as np
import pytest

onnx = pytest.importorskip("onnx", reason="the onnx package builds the test model (pip install onnx)")
from onnx import TensorProto, helper  # noqa: E402

from rowpilot.errors import ConfigError  # noqa: E402
from rowpilot.evals.common import headland_rig  # noqa: E402
from rowpilot.nodes.headland.detect import Calib, geometry  # noqa: E402
from rowpilot.nodes.headland.onnx_detect import OnnxDetector, letterbox  # noqa: E402
from rowpilot.nodes.headland.params import HeadlandParams  # noqa: E402

S = 64  # model input, px
# two candidates in input pixels (cx, cy, w, h): the first scores sigmoid(k (mean - 0.3)), the
# second half that and overlapping it, so NMS must keep only the first
BOXES = np.array([[32.0, 33.0], [30.0, 31.0], [20.0, 18.0], [16.0, 14.0]], np.float32)  # (4, N=2)


def yolo_model(path):
    """(1, 3, S, S) -> (1, 5, 2): YOLOv8's (1, 4 + classes, N) layout, one class."""
    const = lambda name, arr: helper.make_tensor(name, TensorProto.FLOAT, arr.shape, arr.ravel())  # noqa: E731
    nodes = [
        helper.make_node("ReduceMean", ["images"], ["m"], axes=[1, 2, 3], keepdims=1),     # (1,1,1,1)
        helper.make_node("Sub", ["m", "c"], ["d"]),
        helper.make_node("Mul", ["d", "k"], ["z"]),
        helper.make_node("Sigmoid", ["z"], ["s"]),
        helper.make_node("Reshape", ["s", "shape"], ["s3"]),                                # (1,1,1)
        helper.make_node("Mul", ["s3", "w2"], ["scores"]),                                  # (1,1,2)
        helper.make_node("Concat", ["boxes", "scores"], ["output0"], axis=1),               # (1,5,2)
    ]
    inits = [const("c", np.array([0.3], np.float32)), const("k", np.array([40.0], np.float32)),
             helper.make_tensor("shape", TensorProto.INT64, [3], [1, 1, 1]),
             const("w2", np.array([[[1.0, 0.5]]], np.float32)), const("boxes", BOXES[None])]
    graph = helper.make_graph(nodes, "tiny_yolo",
                              [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, S, S])],
                              [helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, 5, 2])], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def flat_ground_depth(calib: Calib) -> np.ndarray:
    """Depth (mm) of a flat ground z = 0 seen by the calibrated camera: the closed form."""
    g = geometry(calib)
    s = -g.t[2] / g.rays_v[..., 2].astype(np.float64)        # optical z = 1 rays: depth = s
    return np.where(np.isfinite(s) & (s > 0) & (s < 60), np.round(s * 1000), 0).astype(np.uint16)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    path = yolo_model(tmp_path_factory.mktemp("onnx") / "tiny_yolo.onnx")
    rig = headland_rig()
    calib = Calib.from_info(rig.info(0))
    return path, calib, flat_ground_depth(calib)


def test_onnx_box_maps_back_through_the_letterbox_and_lands_on_the_ground(setup):
    path, calib, depth = setup
    p = HeadlandParams(detector="onnx", model_path=str(path), input_size_px=S)
    bright = np.full((calib.height, calib.width, 3), 200, np.uint8)
    det = OnnxDetector(p).detect(bright, depth, calib)
    assert det.detected and det.method == "onnx"
    # letterbox: 640x480 -> 64x48 at scale 0.1, 8 px of padding above and below
    _, lb = letterbox(bright, S)
    assert (lb.scale, lb.pad_x, lb.pad_y) == (0.1, 0.0, 8.0)
    x0, y0, x1, y1 = det.bbox_px
    # candidate 0: cx 32, cy 30, w 20, h 16 input px -> centre (320, (30 - 8) / 0.1 = 220), 200 x 160
    assert (x0, y0, x1, y1) == pytest.approx((320 - 100, 220 - 80, 320 + 100, 220 + 80), abs=1e-3)
    # sigmoid(40 (200/255 - 0.3)) and NMS dropped the half-score twin
    assert det.confidence == pytest.approx(1 / (1 + np.exp(-40 * (200 / 255 - 0.3))), abs=1e-4)
    # eqs. (1)-(3) at the bottom edge: the point is on the ground where that pixel's ray meets z = 0
    g = geometry(calib)
    # (the median depth comes from a 6-px band above the edge, depths in whole mm)
    assert det.p_vehicle[2] == pytest.approx(0.0, abs=0.03)
    assert det.distance_m == pytest.approx(g.gx[int(y1), 320], rel=0.01)


def test_onnx_dark_image_scores_below_the_threshold(setup):
    path, calib, depth = setup
    p = HeadlandParams(detector="onnx", model_path=str(path), input_size_px=S)
    det = OnnxDetector(p).detect(np.full((calib.height, calib.width, 3), 20, np.uint8), depth, calib)
    assert not det.detected and "no box scores" in det.reason


def test_onnx_missing_or_broken_model_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="model_path"):
        HeadlandParams(detector="onnx")
    with pytest.raises(ConfigError, match="expected an existing .onnx file"):
        OnnxDetector(HeadlandParams(detector="onnx", model_path=str(tmp_path / "nope.onnx")))
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(ConfigError, match="cannot load"):
        OnnxDetector(HeadlandParams(detector="onnx", model_path=str(bad)))
