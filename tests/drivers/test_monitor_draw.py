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


def test_the_status_line_says_no_pilot_when_the_last_command_is_old():
    from rowpilot.drivers.monitor.draw import status_line
    from rowpilot.messages.steer import SteerCmd

    cmd = SteerCmd(stamp_ns=10_000_000_000, steer_angle_rad=0.0192, speed_mps=0.8, steer_on=True, mode="pure-pursuit")
    assert "steer  +1.1° pure-pursuit" in status_line(10_100_000_000, 0, cmd=cmd)
    line = status_line(25_000_000_000, 0, cmd=cmd)  # the pilot was given up 15 s ago
    assert "steer: no pilot (last command 15.0 s ago)" in line and "pure-pursuit" not in line


def test_the_status_line_and_the_picture_say_who_stopped_the_rover_when_and_why():
    from rowpilot import operator as op
    from rowpilot.drivers.monitor.draw import banner, status_line

    stop = op.new_command("stop", "ann@base", "fence down", stamp_ns=1_766_000_000_000_000_000, via="base")
    latch, _ = op.apply(op.Latch(), stop)
    held = op.to_state(latch, "monitor", 0)
    line = status_line(10_000_000_000, 0, operator=held)
    import time
    when = time.strftime("%H:%M:%S", time.localtime(stop.stamp_ns / 1e9))
    assert f"STOPPED: stop by ann@base at {when} (base): fence down" in line
    img = banner(np.zeros((480, 640, 3), np.uint8), held)
    assert (img[5, 600] == (0, 0, 200)).all() and not img[200, 320].any()  # a red band on top, nothing else
    latch, _ = op.apply(latch, op.new_command("resume", "ann@base", clears=[stop.id]))
    free = op.to_state(latch, "monitor", 0)
    assert "STOPPED" not in status_line(10_000_000_000, 0, operator=free)
    assert not banner(np.zeros((480, 640, 3), np.uint8), free).any()
