"""Renderer prefetch: patches are built ahead of the view, also when it turns on the spot."""
import math

import pytest

from rowpilot.sim import Renderer, make_field, rig_preset


@pytest.mark.parametrize("step_deg", [3.0, -4.0])
def test_a_turn_on_the_spot_is_prefetched(step_deg):
    """Only the first patch (before the first frame) is built inside a frame; the rest are ready or
    being built when the turning view needs them."""
    field = make_field("cotton", seed=1, row_length_m=20.0)
    r = Renderer(field, rig_preset("seed000", 320, 180), prefetch=True)
    x, y, yaw = field.start_pose()
    x += 5.0
    for k in range(int(360 / abs(step_deg))):
        pose = (x, y, yaw + math.radians(step_deg) * k)
        for band in r.bands:
            r.ensure_patch(pose, band)
    assert r.sync_builds == len(r.bands), (r.sync_builds, r.prefetch_hits)
    assert r.prefetch_hits >= 4


def test_steering_corrections_do_not_replan_the_next_patch():
    """Driving along the row with the pilot's small corrections (yaw +-0.003 rad a frame): one
    background build per patch the view drives into, not one per change of the yaw's sign (in the
    default graph the camera waited on rebuilds and the simulated world ran at 0.2x real time)."""
    field = make_field("cotton", seed=1, row_length_m=20.0)
    r = Renderer(field, rig_preset("seed000", 320, 180), prefetch=True)
    x, y, yaw = field.start_pose()
    for k in range(200):  # 4 m at 2 cm a frame
        pose = (x + 0.02 * k, y, yaw + 0.003 * (-1) ** k)
        for band in r.bands:
            r.ensure_patch(pose, band)
    built = r.sync_builds + r.prefetch_hits
    assert r.prefetch_starts <= built + len(r.bands), (r.prefetch_starts, built)


def test_a_standing_view_builds_nothing_ahead_until_it_moves():
    """A vehicle standing at its start (the default graph's first frames) starts no background build:
    it would share the CPU with every node's start. The build planned for it starts with the first
    move and is ready when the view drives into it."""
    field = make_field("cotton", seed=1, row_length_m=20.0)
    r = Renderer(field, rig_preset("seed000", 320, 180), prefetch=True)
    x, y, yaw = field.start_pose()
    for _ in range(3):
        for band in r.bands:
            r.ensure_patch((x, y, yaw), band)
    assert all(b.job is not None and not b.job.started for b in r.bands)
    for k in range(1, 200):  # 4 m at 2 cm a frame
        for band in r.bands:
            r.ensure_patch((x + 0.02 * k, y, yaw), band)
        if k == 1:
            assert all(b.job.started for b in r.bands)
    assert r.sync_builds == len(r.bands) and r.prefetch_hits >= len(r.bands), (r.sync_builds, r.prefetch_hits)
