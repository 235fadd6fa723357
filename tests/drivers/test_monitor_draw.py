"""The monitor's picture draws what the nodes publish (a field name read wrong draws nothing, silently)."""
import numpy as np

from rowpilot.drivers.monitor.draw import PATH, overlay
from rowpilot.messages.headland import HeadlandMsg


def test_the_headland_turn_path_is_drawn_through_its_pixels():
    msg = HeadlandMsg(stamp_ns=0, seq=1, detected=True, distance_m=4.0,
                      path_u_px=[100.0, 320.0, 540.0], path_v_px=[400.0, 300.0, 400.0])
    img = overlay(np.zeros((480, 640, 3), np.uint8), headland=msg)
    assert (img[300, 320] == PATH).all()  # on the path's middle vertex
    assert not img[100, 320].any()  # far from it nothing is drawn
