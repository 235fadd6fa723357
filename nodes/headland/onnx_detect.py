"""Headland detection with a user-supplied ONNX model, a YOLO-style detector such as seed 002's
YOLO-PFL (§2.3.2), run with OpenCV's DNN module; its 3-D position from depth (§2.3.3).

Ren et al., Front. Plant Sci. 16 (2025) 1673567: one class, "headland" (§2.3.1), 640 × 640 input
(§3.1.1). Nothing is downloaded: `model_path` names a file the user exported (e.g. Ultralytics
`model.export(format="onnx")`).

The model's output is read as YOLOv8 exports it, (1, 4 + classes, N): per candidate cx, cy, w, h
(input pixels) and one score per class (already sigmoid); (1, N, 4 + classes) is accepted too.
The image is letterboxed (scaled to fit, padded with grey 114) as Ultralytics trains it.
Position: the box's bottom edge is where the headland starts (the rows end); the median depth of
the pixels just above that edge around the box's centre column gives the 3-D point (eqs. 1-3),
and the vehicle-frame x of that point is the distance. The rows' heading for the turn comes from
the §2.4 centre lines (detect.row_lines).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import cv2
import numpy as np

from rowpilot.errors import ConfigError, ShapeError
from rowpilot.geometry import camera_to_vehicle
from rowpilot.nodes.headland.detect import Calib, Detection, green_mask, row_lines
from rowpilot.nodes.headland.params import HeadlandParams
from rowpilot.nodes.headland.position import median_depth_m, point_camera


@dataclass(frozen=True)
class Letterbox:
    scale: float
    pad_x: float
    pad_y: float


def letterbox(bgr: np.ndarray, size: int) -> tuple[np.ndarray, Letterbox]:
    """Scale (H, W, 3) to fit size × size keeping the aspect, pad with 114; the mapping back."""
    H, W = bgr.shape[:2]
    s = min(size / W, size / H)
    w, h = int(round(W * s)), int(round(H * s))
    out = np.full((size, size, 3), 114, np.uint8)
    px, py = (size - w) // 2, (size - h) // 2
    out[py:py + h, px:px + w] = cv2.resize(bgr, (w, h), interpolation=cv2.INTER_LINEAR)
    return out, Letterbox(s, float(px), float(py))


def decode(out: np.ndarray, lb: Letterbox, class_id: int, score_min: float, nms_iou: float):
    """YOLO output -> boxes (M, 4) x0, y0, x1, y1 in image pixels and scores (M,), best first."""
    a = np.asarray(out, np.float32)
    if a.ndim == 3:
        a = a[0]
    if a.ndim != 2:
        raise ShapeError(f"onnx headland model: expected a (1, 4 + classes, N) output, found {np.shape(out)}")
    if a.shape[0] > a.shape[1] and a.shape[1] >= 5:   # (N, 4 + classes), N candidates the longer axis
        a = a.T
    if a.shape[0] < 5 + class_id:
        raise ShapeError(f"onnx headland model: output has {a.shape[0]} rows, class {class_id} needs {5 + class_id}")
    cx, cy, w, h = a[0], a[1], a[2], a[3]
    score = a[4 + class_id]
    keep = score >= score_min
    if not keep.any():
        return np.zeros((0, 4)), np.zeros(0)
    cx, cy, w, h, score = cx[keep], cy[keep], w[keep], h[keep], score[keep]
    x0 = (cx - w / 2 - lb.pad_x) / lb.scale
    y0 = (cy - h / 2 - lb.pad_y) / lb.scale
    bw, bh = w / lb.scale, h / lb.scale
    idx = cv2.dnn.NMSBoxes([[float(a), float(b), float(c), float(d)] for a, b, c, d in zip(x0, y0, bw, bh)],
                           [float(s) for s in score], score_min, nms_iou)
    idx = np.asarray(idx, int).ravel()
    idx = idx[np.argsort(-score[idx])]
    boxes = np.stack([x0[idx], y0[idx], x0[idx] + bw[idx], y0[idx] + bh[idx]], 1)
    return boxes, score[idx]


class OnnxDetector:
    """A YOLO-style ONNX headland model on cv2.dnn. detect(bgr, depth_mm, calib) -> Detection."""

    def __init__(self, p: HeadlandParams):
        if not p.model_path or not os.path.isfile(p.model_path):
            raise ConfigError("HeadlandParams", None, "model_path",
                              f"expected an existing .onnx file, found {p.model_path!r}")
        try:
            self.net = cv2.dnn.readNetFromONNX(p.model_path)
        except cv2.error as e:
            raise ConfigError("HeadlandParams", None, "model_path",
                              f"OpenCV cannot load {p.model_path!r} as ONNX: {str(e).strip()[-200:]}") from None
        self.p = p

    def detect(self, bgr: np.ndarray, depth_mm: np.ndarray, calib: Calib) -> Detection:
        p = self.p
        if bgr.shape[:2] != depth_mm.shape or depth_mm.dtype != np.uint16:
            raise ShapeError(f"bgr {bgr.shape} and depth {depth_mm.shape} {depth_mm.dtype}: expected the same "
                             "size and uint16 depth")
        img, lb = letterbox(bgr, p.input_size_px)
        blob = cv2.dnn.blobFromImage(img, 1.0 / 255.0, (p.input_size_px, p.input_size_px), swapRB=True)
        self.net.setInput(blob)
        boxes, scores = decode(self.net.forward(), lb, p.class_id, p.score_min, p.nms_iou)
        if len(boxes) == 0:
            return Detection(False, reason=f"no box scores >= {p.score_min}", method="onnx", rows_seen=True)
        x0, y0, x1, y1 = boxes[0]
        H, W = depth_mm.shape
        x0, x1 = np.clip([x0, x1], 0, W - 1)
        y0, y1 = np.clip([y0, y1], 0, H - 1)
        uc, qw = (x0 + x1) / 2, max(2.0, (x1 - x0) / 4)
        # eq. (1)-(3) at the box's bottom edge (the row end), median depth of a band just above it
        Z, n = median_depth_m(depth_mm, int(uc - qw), int(y1) - 6, int(uc + qw) + 1, int(y1) + 1)
        if Z is None:
            return Detection(False, reason="no depth at the box's bottom edge", method="onnx", rows_seen=True,
                             confidence=float(scores[0]))
        pc = point_camera([uc], [float(y1)], [Z], calib.K, calib.D)
        pv = camera_to_vehicle(pc, calib.T)[0]
        rows = row_lines(green_mask(bgr, p), depth_mm, calib, p, x_max_m=float(pv[0]) + 0.5)
        return Detection(True, confidence=float(scores[0]), distance_m=float(pv[0]), p_vehicle=pv,
                         p_camera=pc[0], ends_vehicle=pv[None, :], bbox_px=(float(x0), float(y0), float(x1), float(y1)),
                         rows=rows, rows_seen=True, method="onnx")
