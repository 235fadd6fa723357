"""The stereo node in a real graph: the simulator's pair mode in, depth out, against the true depth."""
import numpy as np

from rowpilot.messages.camera import CameraInfo, Frame
from rowpilot.testing import BusProbe, launch_graph


def test_stereo_node_turns_the_simulators_pair_into_depth_close_to_the_truth(tmp_path):
    graph = f"""\
clock: driven
nodes:
  - name: sim_steer
    run: rowpilot.drivers.sim_steer
    params: {{kind: soybean, seed: 1, link: {tmp_path}/steer}}
    outputs: {{clock: clock, pose: sim/pose}}
  - name: camera
    run: rowpilot.drivers.sim_camera
    params: {{kind: soybean, seed: 1, width: 320, height: 240, rate_hz: 2}}
    inputs: {{pose: sim/pose}}
    outputs: {{left: camera/left, right: camera/right, left_info: camera/left_info,
              right_info: camera/right_info, depth: camera/true_depth}}
    hang_timeout_s: 15
  - name: stereo
    run: rowpilot.nodes.stereo
    params: {{num_disparities: 64}}
    inputs: {{left: camera/left, right: camera/right, left_info: camera/left_info, right_info: camera/right_info}}
    outputs: {{depth: camera/depth, rgb: camera/rgb, info: camera/info}}
"""
    with launch_graph(graph, tmp_path) as g, \
            BusProbe(g.hub, g.namespace, ["camera/depth", "camera/true_depth", "camera/info"]) as probe:
        depth = probe.wait("camera/depth", timeout_s=90, where=lambda f: isinstance(f, Frame))
        truth = probe.wait("camera/true_depth", timeout_s=10,
                           where=lambda f: isinstance(f, Frame) and f.stamp_ns == depth.stamp_ns)
        info = probe.wait("camera/info", timeout_s=10, where=lambda m: isinstance(m, CameraInfo))
        assert depth.encoding == "16UC1" and depth.data.shape == (240, 320)
        assert info.baseline_m and info.baseline_m > 0
        centre = (slice(60, 180), slice(80, 240))
        d, t = depth.data[centre].astype(float), truth.data[centre].astype(float)
        both = (d > 0) & (t > 0)
        assert both.mean() > 0.5, g.output()[-2000:]
        assert abs(np.median(d[both]) / np.median(t[both]) - 1) < 0.05
