"""rowpilot eval session against hand-made recordings (the project's Recorder writes real MCAP files)
whose answers are known: a pass driven 5 cm off its centre, a wheel run over a row once."""
from __future__ import annotations

import io
import math

import numpy as np
import pytest

from rowpilot.messages import encode, encoding_for
from rowpilot.messages.sim import SimPose, Truth
from rowpilot.messages.steer import SteerCmd
from rowpilot.recorder.writer import Recorder, RecorderParams
from rowpilot.evals import session
from rowpilot.sim.world import field_from

FIELD = dict(row_length_m=10.0, n_rows=6)
T0 = 1_700_000_000_000_000_000


def _record(path, poses, cmds=(), rate=1.0, kind="cotton", overrides=FIELD, track_m=None):
    """poses: [(x, y, yaw, speed, steer)] at 50 Hz of sim time; received at sim time / rate."""
    rec = Recorder(RecorderParams(output=str(path))).start()
    truth = Truth(stamp_ns=T0, field_kind=kind, seed=0, difficulty="default", x_m=0.0, y_m=0.0, yaw_rad=0.0,
                  lat_deg=0.0, lon_deg=0.0, heading_deg=90.0, field_overrides=overrides)
    rec.put("rover/1/sim/truth", encoding_for(Truth), encode(truth), T0, block=True)
    for i, (x, y, yaw, v, steer) in enumerate(poses):
        stamp = T0 + i * 20_000_000
        m = SimPose(stamp_ns=stamp, seq=i + 1, x_m=x, y_m=y, yaw_rad=yaw, speed_mps=v, yaw_rate_rad_s=0.0,
                    steer_rad=steer, track_m=track_m)
        rec.put("rover/1/sim/pose", encoding_for(SimPose), encode(m), T0 + int(i * 20_000_000 / rate) + 1, block=True)
    for i, (t_s, mode, reason) in enumerate(cmds):
        c = SteerCmd(stamp_ns=T0 + int(t_s * 1e9), seq=i + 1, steer_angle_rad=0.0, speed_mps=0.0, steer_on=True,
                     xte_m=0.0, curvature_1pm=0.0, mode=mode, reason=reason, turns=0)
        rec.put("rover/1/steer/cmd", encoding_for(SteerCmd), encode(c), T0 + int(t_s * 1e9) + 1, block=True)
    return rec.stop()


def _pass(fld, lane_y, x0, x1, v=0.8, off=0.0):
    xs = np.arange(x0, x1, v * 0.02) if x1 > x0 else np.arange(x0, x1, -v * 0.02)
    yaw0 = 0.0 if x1 > x0 else math.pi
    return [(float(x), float(lane_y + off + fld.row_shift_m(x)), yaw0 + float(math.atan(fld.row_slope(x))), v, 0.0)
            for x in xs]


def _score(files, **kw):
    out = io.StringIO()
    res = session.score(session.load(files), out=out, **kw)
    return res, out.getvalue()


def test_a_pass_driven_5_cm_off_scores_5_cm(tmp_path):
    fld = field_from("cotton", 0, "default", "", FIELD)
    lane = float(session.lanes(fld)[1])
    files = _record(tmp_path / "s.mcap", _pass(fld, lane, 1.0, 10.5, off=0.05), rate=0.5)
    res, text = _score(files)
    assert abs(res["xte_rms_cm"] - 5.0) < 0.05 and abs(res["xte_max_cm"] - 5.0) < 0.05
    assert res["passes_done"] == 1 and res["turns"] == 0 and res["wheels_on_crop"] == 0
    assert abs(res["realtime_factor"] - 0.5) < 0.01
    assert text.splitlines()[-1].startswith("summary: passes_done=1 passes_planned=1 turns=0 ")
    assert [f.split("=")[0] for f in text.splitlines()[-1].split()[1:]] == list(session.SUMMARY_FIELDS)


def test_a_wheel_over_a_row_counts_once_and_a_turn_lands_off_centre(tmp_path):
    fld = field_from("cotton", 0, "default", "", FIELD)
    lanes = session.lanes(fld)
    spacing = float(np.diff(fld.row_y0_m)[0])
    # pass 1 on lane 0 (out to 4.5 m past the row end); 3-5 m in it swerves half a row spacing left
    # (both wheel tracks over a row) and back; a half circle in the headland; pass 2 two rows over, 7 cm off
    p1 = _pass(fld, lanes[0], 1.0, 14.5)
    p1 = [(x, y + (0.5 * spacing if 3.0 <= x <= 5.0 else 0.0), yaw, v, s) for x, y, yaw, v, s in p1]
    y_end = float(lanes[0] + fld.row_shift_m(14.5))
    turn = [(14.5 + 2 * math.sin(a), y_end + spacing - spacing * math.cos(a), a + math.pi / 2, 0.8, 0.0)
            for a in map(float, np.linspace(0, math.pi, 40))]
    p2 = _pass(fld, lanes[2], 14.5, 1.0, off=-0.07)
    cmds = [(1.0, "pure-pursuit", "ok"), (13.0, "headland", "ok"), (16.0, "pure-pursuit", "ok"),
            (34.5, "stop", "done")]
    res, text = _score(_record(tmp_path / "s.mcap", p1 + turn + p2, cmds), passes_planned=2)
    assert res["wheels_on_crop"] == 1, text
    assert res["turns"] == 1 and res["passes_planned"] == 2
    assert abs(res["turn_landing_cm_max"] - 7.0) < 0.1, text
    assert res["passes_done"] == 1, text           # the swerve left pass 1's lane: not done
    assert res["false_row_ends"] == 0              # the turn began in the headland


def test_a_turn_that_leaves_the_line_inside_the_rows_is_a_false_row_end(tmp_path):
    fld = field_from("cotton", 0, "default", "", FIELD)
    lane = float(session.lanes(fld)[2])
    # the pilot takes a turn path at 4 s (x = 4.2 m) and the rover leaves its line 0.5 m later;
    # the same pass driven straight on (the path taken a look-ahead early) is no false end
    swerve = [(x, y + max(0.0, x - 4.7) * 0.3, yaw, v, st) for x, y, yaw, v, st in _pass(fld, lane, 1.0, 10.5)]
    cmds = [(2.0, "pure-pursuit", "ok"), (4.0, "headland", "ok")]
    res, _ = _score(_record(tmp_path / "a.mcap", swerve, cmds))
    assert res["false_row_ends"] == 1
    res, _ = _score(_record(tmp_path / "b.mcap", _pass(fld, lane, 1.0, 10.5), cmds))
    assert res["false_row_ends"] == 0


def test_soybean_passes_run_in_the_furrows_one_ridge_apart():
    """Seed 002's ridges (three rows 0.225 m apart on each, 1.1 m ridge to ridge): the lanes are the
    furrows between ridges and the next pass is one ridge over; cotton's are midway between rows,
    two rows over."""
    soy = field_from("soybean", 2, "default", "", {})
    furrows, spacing, step = session.pass_geometry(soy)
    ridges = np.sort(soy.row_y0_m).reshape(-1, 3)[:, 1]
    np.testing.assert_allclose(furrows, (ridges[1:] + ridges[:-1]) / 2, atol=1e-9)
    assert spacing == step == pytest.approx(1.1)
    d = np.min(np.abs(furrows[:, None] - soy.row_y0_m[None, :]), axis=1)
    np.testing.assert_allclose(d, 0.55 - 0.225, atol=1e-9)   # no furrow on a ridge
    cotton = field_from("cotton", 0, "default", "", FIELD)
    lanes, spacing, step = session.pass_geometry(cotton)
    assert spacing == pytest.approx(0.914) and step == pytest.approx(2 * 0.914)
    np.testing.assert_allclose(np.diff(lanes), 0.914, atol=1e-9)


def test_the_wheels_are_put_by_the_track_the_simulator_drove(tmp_path):
    """A soybean pass on a furrow's centre: seed 000's 1.82 m track puts each wheel 13.5 cm from a
    ridge's outer row (on it, with a 15 cm tyre half width); the soybean profile's 2.2 m track
    puts them in the furrows beside, clear of every row."""
    over = dict(row_length_m=10.0)
    soy = field_from("soybean", 0, "default", "", over)
    furrow = float(session.pass_geometry(soy)[0][1])
    poses = _pass(soy, furrow, 1.0, 9.0)
    narrow, _ = _score(_record(tmp_path / "a.mcap", poses, kind="soybean", overrides=over))
    wide, _ = _score(_record(tmp_path / "b.mcap", poses, kind="soybean", overrides=over, track_m=2.2))
    assert narrow["wheels_on_crop"] == 1 and wide["wheels_on_crop"] == 0
    assert wide["xte_max_cm"] < 0.1
