"""`rowpilot gnss parse FILE`: one JSON object per fix epoch, `time` in ISO 8601 UTC."""
from __future__ import annotations

import datetime as dt
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from rowpilot.drivers.gnss.cli import parse_main

DATA = Path(__file__).resolve().parents[3] / ".." / "shared" / "data"
F9P = DATA / "nmea" / "nmea_navsat_driver" / "f9p-rtk-fixed.log"
UBX = DATA / "nmea" / "gpsd" / "ublox-zed-f9t-ubx_nmea_l5.log"
needs_data = pytest.mark.skipif(not (F9P.is_file() and UBX.is_file()),
                                reason=f"no NMEA logs in {DATA / 'nmea'} (../shared/data/nmea)")
FIELDS = ["time", "quality", "lat_deg", "lon_deg", "alt_m", "geoid_sep_m", "time_ns", "satellites", "hdop",
          "lat_sigma_m", "lon_sigma_m", "alt_sigma_m", "speed_mps", "course_rad", "heading_rad", "dgps_age_s",
          "sentences"]


@needs_data
def test_parse_prints_one_json_object_per_epoch_with_iso_time(capsys):
    assert parse_main([str(F9P)]) == 0
    out, err = capsys.readouterr()
    rows = [json.loads(line) for line in out.splitlines()]
    assert len(rows) == 120 and list(rows[0]) == FIELDS
    for r in rows:
        t = dt.datetime.strptime(r["time"], "%Y-%m-%dT%H:%M:%S.%f%z")
        assert t.tzinfo == dt.timezone.utc and r["time"].endswith("Z")
        assert r["time_ns"] == int(t.timestamp()) * 10**9 + t.microsecond * 1000
        assert r["quality"] == "rtk-fixed"
    assert rows[0]["time"] == "2020-04-20T09:25:42.000Z"
    assert rows[0]["lat_deg"] == pytest.approx(48 + 46.4008666 / 60, abs=1e-12)
    assert "epochs=120" in err and "bad_checksum=0" in err


@needs_data
def test_the_installed_command_skips_binary_and_reports_counts():
    exe = shutil.which("rowpilot")
    cmd = [exe] if exe else [sys.executable, "-m", "rowpilot.cli"]
    p = subprocess.run(cmd + ["gnss", "parse", str(UBX)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    rows = [json.loads(line) for line in p.stdout.splitlines()]
    assert len(rows) == 9 and all(r["time"].startswith("2025-07-31T19:33:") for r in rows)
    assert "binary_frames=83" in p.stderr


def test_errors_name_the_file_or_the_option(tmp_path, capsys):
    missing = tmp_path / "nope.log"
    assert parse_main([str(missing)]) == 1
    assert f"{missing}: No such file or directory" in capsys.readouterr().err
    assert parse_main([str(missing), "--rollover-pivot", "2019-13-40"]) == 2
    assert "rollover_pivot: expected an ISO date (YYYY-MM-DD), found '2019-13-40'" in capsys.readouterr().err


ZEUS = DATA / "nmea" / "gpsd" / "bundg_zeus_9.log"


@pytest.mark.skipif(not ZEUS.is_file(), reason=f"no {ZEUS} (../shared/data/nmea/gpsd)")
def test_epoch_gpsd_prints_gpsds_fix_where_the_default_keeps_the_gga_stamped_t(capsys):
    rows = {}
    for mode in ("time", "gpsd"):
        assert parse_main([str(ZEUS), "--position", "last", "--epoch", mode, "--quiet"]) == 0
        rows[mode] = {r["time"]: r for r in map(json.loads, capsys.readouterr().out.splitlines())}
    assert rows["time"].keys() == rows["gpsd"].keys()
    t = "2018-08-20T09:48:30.000Z"
    # gpsd's last TPV for 09:48:30 (the .chk): 52.849303333, 5.311750000, from the GLL stamped
    # 09:48:30 ($GPGLL,5250.9582,N,00518.7050,E,094830,A,A), sent before GGA 09:48:30
    assert rows["gpsd"][t]["lat_deg"] == pytest.approx(52.849303333, abs=1e-9)
    assert rows["gpsd"][t]["lon_deg"] == pytest.approx(5.311750000, abs=1e-9)
    assert rows["gpsd"][t]["sentences"] == ["GLL"]
    assert rows["time"][t]["sentences"][-1] == "GGA"  # $GPGGA,094830,5250.9573,N,00518.7030,E,...
    assert rows["time"][t]["lat_deg"] == pytest.approx(52 + 50.9573 / 60, abs=1e-12)
    assert rows["time"][t]["lon_deg"] == pytest.approx(5 + 18.7030 / 60, abs=1e-12)
