"""rowpilot eval track (evals/track.py): passes, turns and spacing of a made track whose answers are
known; the real fuser through a slice of the UGA rover's RTK track, gaps scored against the baseline."""
from __future__ import annotations

import io
import math
import re
from contextlib import redirect_stdout

import numpy as np
import pytest

from rowpilot.evals import track
from rowpilot.geodesy import Datum

SPACING_M = 1.9
SPEED = 1.8


def boustrophedon(n_passes=4, length_m=60.0, rate_hz=5.0, noise_m=0.003, seed=1):
    """(t_s, east, north): passes along 70 deg from east, SPACING_M apart, semicircle turns between."""
    rng = np.random.default_rng(seed)
    u = np.array([math.cos(math.radians(70)), math.sin(math.radians(70))])
    nrm = np.array([-u[1], u[0]])
    pts = []
    for k in range(n_passes):
        d = 1 if k % 2 == 0 else -1
        start = (0.0 if d > 0 else length_m)
        s = np.arange(0.0, length_m, SPEED / rate_hz)
        pts += [u * (start + d * x) + nrm * (k * SPACING_M) for x in s]
        if k < n_passes - 1:  # a half circle to the next pass, on the far end
            c = u * (length_m if d > 0 else 0.0) + nrm * ((k + 0.5) * SPACING_M)
            r = SPACING_M / 2
            for a in np.arange(0.0, math.pi, SPEED / rate_hz / r):
                v = -nrm * math.cos(a) * r + u * d * math.sin(a) * r
                pts.append(c + v)
    xy = np.array(pts) + rng.normal(0, noise_m, (len(pts), 2))
    return np.arange(len(xy)) / rate_hz, xy


def write_pos(path, t, xy):
    datum = Datum(31.5, -83.5, 85.0)
    lat, lon, _ = datum.to_geodetic(xy[:, 0], xy[:, 1])
    with open(path, "w") as fh:
        fh.write("%  GPST                  latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)\n")
        for ti, la, lo in zip(t, lat, lon):
            s = 30.0 + ti
            fh.write(f"2018/07/02 17:{int(s // 60):02d}:{s % 60:06.3f}   {la:.9f}  {lo:.9f}    85.0000   1  20"
                     f"   0.0060   0.0060   0.0140  0.0  0.0  0.0  1.0  999.9\n")


def run(argv):
    out = io.StringIO()
    with redirect_stdout(out):
        assert track.main(argv) == 0
    return out.getvalue()


def summary(text):
    line = text.strip().splitlines()[-1]
    assert re.fullmatch(r"summary: gaps=\d+ err_m_5s=[\d.]+ err_m_10s=[\d.]+ err_m_20s=[\d.]+ baseline_m_10s=[\d.]+ "
                        r"heading_noise_deg=[\d.]+ passes=\d+ turns=\d+", line), line
    return {k: float(v) for k, v in re.findall(r"(\w+)=([\d.]+)", line)}


def test_a_made_track_gives_its_passes_turns_and_spacing(tmp_path):
    t, xy = boustrophedon()
    f = tmp_path / "made.pos"
    write_pos(f, t, xy)
    tr = track.load(str(f))
    row = track.row_direction(tr)
    assert abs(math.degrees(row) - 70.0) < 0.5
    passes = track.find_passes(tr, row)
    assert [p.direction for p in passes] == [1, -1, 1, -1] and track.turns_between(passes) == 3
    assert np.allclose(np.diff(track.pass_lines(passes)), SPACING_M, atol=0.02)
    text = run([str(f), "--seed", "3", "--gaps", "6"])
    s = summary(text)
    assert s["passes"] == 4 and s["turns"] == 3 and s["gaps"] == 6 and "never diverges: yes" in text
    assert s["baseline_m_10s"] < 0.1  # straight passes at constant speed: constant velocity is the truth


@pytest.mark.xfail(strict=True, reason="open (issue 17): without commands the fuser's yaw rate is as noisy "
                   "as its commanded-mode process noise allows (0.02 rad/s on a straight made track): 10 s gaps "
                   "end 0.32 m off against 0.06 m for constant velocity")
def test_on_a_straight_track_the_fuser_predicts_a_gap_as_well_as_constant_velocity(tmp_path):
    t, xy = boustrophedon()
    f = tmp_path / "made.pos"
    write_pos(f, t, xy)
    s = summary(run([str(f), "--seed", "3", "--gaps", "6"]))
    assert s["err_m_10s"] <= 1.5 * s["baseline_m_10s"]


def test_the_fuser_on_the_real_track_never_diverges(tmp_path, shared_data):
    lines = (shared_data / "uga" / "track-dev.pos").read_text().splitlines(True)
    f = tmp_path / "slice.pos"
    f.write_text("".join(lines[1600:2800]))  # 4 minutes from the rover setting off: 3 passes, 2 turns
    text = run([str(f), "--seed", "5", "--gaps", "6"])
    s = summary(text)
    assert s["passes"] >= 3 and s["turns"] >= 2 and s["gaps"] == 6
    assert "never diverges: yes" in text, text
    assert 0 < s["err_m_5s"] < s["err_m_10s"] < s["err_m_20s"] < 3.0
    spacing = re.search(r"median ([\d.]+)", text)
    assert spacing and 1.7 < float(spacing.group(1)) < 2.0  # the rover's passes lie ~1.87 m apart
