import numpy as np
import pytest

from rowpilot.geometry import project_vehicle_points
from rowpilot.messages.camera import CameraInfo


def forward_camera(height_m=1.0):
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # optical z forward, x right, y down
    T[2, 3] = height_m
    return CameraInfo(stamp_ns=0, width=640, height=480, fx=500, fy=500, cx=320, cy=240, T_vehicle_camera=list(T.ravel()))


def test_a_point_ahead_on_the_ground_projects_below_the_centre_by_f_h_over_x():
    uv, ok = project_vehicle_points(forward_camera(1.0), np.array([[5.0, 0.0], [5.0, 1.0], [-2.0, 0.0]]))
    assert ok.tolist() == [True, True, False]
    assert uv[0] == pytest.approx([320, 240 + 500 * 1.0 / 5.0])
    assert uv[1][0] == pytest.approx(320 - 500 * 1.0 / 5.0)  # y left is image left


def test_wrong_shape_is_refused_with_both_shapes():
    with pytest.raises(ValueError, match=r"must be \(N, 2\) or \(N, 3\), found \(4,\)"):
        project_vehicle_points(forward_camera(), np.zeros(4))
