"""RTKLIB / Emlid .pos logs (drivers/gnss/pos.py): parsed as fixes, by `rowpilot gnss parse` and by
the gnss node, which plays them at the receiver's pace."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from rowpilot.drivers.gnss import pos
from rowpilot.drivers.gnss.source import file_epochs
from rowpilot.drivers.gnss.nmea import NmeaParams
from rowpilot.messages.gnss import Fix
from rowpilot.testing import BusProbe, launch_graph

HEADER = ("% program   : RTKPOST ver.2.4.3\n"
          "%  UTC                   latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)  "
          "sdne(m)  sdeu(m)  sdun(m) age(s)  ratio\n")
LINES = ("2018/07/02 17:26:39.000   31.519286679  -83.548881144    85.4140   1  20   0.0059   0.0058   0.0139  "
         "-0.0030   0.0055  -0.0040   1.80  999.9\n"
         "2018/07/02 17:26:39.200   31.519287510  -83.548883218    85.4294   2  19   0.0600   0.0580   0.1450  "
         "-0.0031   0.0056  -0.0045   2.01    1.2\n"
         "this line is broken\n"
         "2018/07/02 17:26:39.400   31.519288227  -83.548885210    85.4319   5  18   1.0068   1.0058   2.0146  "
         "-0.0032   0.0056  -0.0051   0.20    0.0\n")


def read(path):
    fixes, counts = [], {}
    for batch, counts in file_epochs(path, NmeaParams()):
        fixes += batch
    return fixes, counts


def test_llh_lines_with_q_and_sigmas_become_fixes(tmp_path):
    f = tmp_path / "a.pos"
    f.write_text(HEADER + LINES)
    fixes, counts = read(f)
    assert counts["epochs"] == 3 and counts["bad_field"] == 1  # the broken line is counted, skipped
    assert [x.quality for x in fixes] == ["rtk-fixed", "rtk-float", "single"]
    a = fixes[0]
    assert (a.lat_deg, a.lon_deg, a.alt_m, a.satellites) == (31.519286679, -83.548881144, 85.414, 20)
    assert (a.lat_sigma_m, a.lon_sigma_m, a.alt_sigma_m, a.dgps_age_s) == (0.0059, 0.0058, 0.0139, 1.8)
    assert a.time == "2018-07-02T17:26:39.000Z"  # the header says UTC
    assert [x.time_ns - a.time_ns for x in fixes] == [0, 200_000_000, 400_000_000]


def test_gpst_without_a_header_and_week_tow_are_utc_after_the_leap_seconds(tmp_path):
    f = tmp_path / "b.log"  # no .pos name: known by its first line
    f.write_text(LINES.splitlines()[0] + "\n")
    (fix,), _ = read(f)
    assert fix.time == "2018-07-02T17:26:21.000Z"  # GPST - 18 s
    # the same instant as GPS week 2008, second of week 149199 (Monday 17:26:39 GPST)
    week = pos.parse_line("2008 149199.000 31.5 -83.5 85.0 1 20 0.01 0.01 0.02 0 0 0 1.0 9.9")
    assert week.time_ns == fix.time_ns


def test_an_ecef_log_is_refused_by_name(tmp_path):
    f = tmp_path / "c.pos"
    f.write_text("%  GPST                      x-ecef(m)      y-ecef(m)      z-ecef(m)   Q  ns\n")
    p = subprocess.run([sys.executable, "-m", "rowpilot.cli", "gnss", "parse", str(f)], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 1 and "c.pos:1" in p.stderr and "LLH" in p.stderr and "Traceback" not in p.stderr


def test_the_real_dev_track_parses_whole(shared_data):
    track = shared_data / "uga" / "track-dev.pos"
    p = subprocess.run([sys.executable, "-m", "rowpilot.cli", "gnss", "parse", str(track)], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    fixes = [json.loads(line) for line in p.stdout.splitlines()]
    assert len(fixes) == 3605 and "epochs=3605" in p.stderr  # 12 minutes at 5 Hz
    quality = {q: sum(f["quality"] == q for f in fixes) for q in ("rtk-fixed", "rtk-float")}
    assert quality["rtk-fixed"] > 0 and quality["rtk-float"] > 0 and sum(quality.values()) == 3605
    assert {b["time_ns"] - a["time_ns"] for a, b in zip(fixes, fixes[1:])} == {200_000_000}
    assert all(f["lat_sigma_m"] > 0 and f["lon_sigma_m"] > 0 for f in fixes)


def test_the_gnss_node_plays_a_pos_log_at_the_receivers_pace(tmp_path, shared_data, graphs):
    track = tmp_path / "t.pos"
    track.write_text("".join((shared_data / "uga" / "track-dev.pos").read_text().splitlines(True)[:200]))
    with launch_graph(graphs.yaml("test/gnsspos", graphs.gnss(file=track)), tmp_path) as g, BusProbe(g.hub, g.namespace, ["gnss/fix"]) as probe:
        probe.wait("gnss/fix", timeout_s=30, count=8)
        got = list(probe.received["gnss/fix"])
    assert all(isinstance(f, Fix) and f.quality in ("rtk-fixed", "rtk-float") for f in got)
    assert {b.time_ns - a.time_ns for a, b in zip(got, got[1:])} == {200_000_000}
    sent = sorted((b.stamp_ns - a.stamp_ns) / 1e9 for a, b in zip(got, got[1:]))
    assert 0.12 < sent[len(sent) // 2] < 0.35, sent  # 5 Hz as the receiver logged it (median: a loaded machine)
