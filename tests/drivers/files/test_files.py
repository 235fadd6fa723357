"""The files driver plays real BoniRob Kinect frames (colour + depth PNGs in mm) as a camera."""
import shutil

import numpy as np
import pytest
import cv2

from rowpilot.drivers.files.params import FilesParams
from rowpilot.drivers.files.source import frames
from rowpilot.messages.camera import CameraInfo, Frame
from rowpilot.messages.common import Health
from rowpilot.testing import BusProbe, launch_graph


def test_bonirob_folder_yields_colour_with_its_depth_in_mm(shared_data):
    color = shared_data / "bonirob" / "kinect" / "color"
    bad = []
    got = list(frames(FilesParams(path=str(color)), lambda n, w: bad.append((n, w))))
    assert len(got) == 4 and bad == []
    for _, bgr, depth, name in got:
        assert bgr.shape == (424, 512, 3) and depth.shape == (424, 512) and depth.dtype == np.uint16
        ground = np.median(depth[depth > 0])
        assert 500 < ground < 1500, f"{name}: Kinect looking down at soil from under a metre, found {ground} mm"


def test_unreadable_images_are_counted_and_skipped(tmp_path):
    ok = np.full((20, 30, 3), 90, np.uint8)
    cv2.imwrite(str(tmp_path / "a.png"), ok)
    (tmp_path / "b.png").write_bytes(b"not a png at all")
    cv2.imwrite(str(tmp_path / "c.JPG"), ok)
    bad = []
    got = list(frames(FilesParams(path=str(tmp_path)), lambda n, w: bad.append(n)))
    assert [g[3] for g in got] == ["a.png", "c.JPG"] and bad == ["b.png"]


def test_files_node_publishes_rgb_depth_and_info_on_the_bus(shared_data, tmp_path):
    color = tmp_path / "color"
    shutil.copytree(shared_data / "bonirob" / "kinect" / "color", color)
    shutil.copytree(shared_data / "bonirob" / "kinect" / "depth", tmp_path / "depth")
    (color / "zz-garbage.png").write_bytes(b"\x89PNG broken")
    graph = f"""\
nodes:
  - name: camera
    run: rowpilot.drivers.files
    params: {{path: {color}, rate_hz: 10, loop: true}}
    outputs: {{rgb: camera/rgb, depth: camera/depth, info: camera/info}}
"""
    with launch_graph(graph, tmp_path) as g, \
            BusProbe(g.hub, g.namespace, ["camera/rgb", "camera/depth", "camera/info", "node/camera/health"]) as probe:
        rgb = probe.wait("camera/rgb", timeout_s=20, where=lambda f: isinstance(f, Frame))
        depth = probe.wait("camera/depth", timeout_s=10, where=lambda f: isinstance(f, Frame) and f.stamp_ns == rgb.stamp_ns)
        assert rgb.encoding == "bgr8" and rgb.data.shape == (424, 512, 3)
        assert depth.encoding == "16UC1" and depth.data.shape == (424, 512)
        info = probe.wait("camera/info", where=lambda m: isinstance(m, CameraInfo))
        assert info.fx == pytest.approx(365, abs=5) and (info.width, info.height) == (512, 424)
        h = probe.wait("node/camera/health", timeout_s=15,
                       where=lambda h: isinstance(h, Health) and h.counters.get("bad_files", 0) >= 1)
        assert "zz-garbage.png" in h.last_error
