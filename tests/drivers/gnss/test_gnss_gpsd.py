"""Our NMEA decoder against gpsd's: every log of gpsd's regression suite, and the F9P RTK log.

The oracle is gpsd's decoded output (`<log>.chk`, JSON TPV reports, see ../shared/data/README.md).
gpsd prints a TPV after some sentences, several per epoch as the epoch's sentences merge in; the
last TPV carrying a given `time` is gpsd's final word for that epoch. Wherever that TPV is a fix
(mode >= 2, with lat/lon), we must report an epoch with the same time and a position within 1e-7°
(1 cm), and the same quality (gpsd's status 1 single, 2 DGPS, 3 RTK fixed, 4 RTK float).

How the bytes reach gpsd: gpsfake drops the `#` header lines and, where the header names a
Delay-Cookie character (tcp-torture.log: `|`), strips it to cut the writes; we feed the same bytes.

Known, explained differences (asserted below, not skipped):
- Week rollover. gpsd moves a date before 2017-01-01 on by 1024 weeks when it believes it knows
  the leap-second count (gpsd_utc_resolve). Which logs it did that for depends on the gpsd version
  that wrote the .chk: rst39.log (2014 → 2033) and tcp-torture.log (2007 → 2027), but not
  udp-test.log, which holds the same sentences as tcp-torture.log. We run those two with
  rollover_pivot=2017-01-01, the rest without.
- bundg_zeus_9.log (a B&G chartplotter relaying a GPS): its sentences disagree about when a
  position was taken: the GLL stamped T+1 mostly repeats the position of the GGA stamped T, the
  RMC of T+1 is a step further, and now and then a GGA is missing. Each epoch runs GLL, GSA, RMC,
  ..., GGA; gpsd reports its TPV for T right after the GLL and GSA, before the RMC and GGA of T
  arrive, so its position for T is the GLL's. We group by the time each sentence states and keep
  the last position of the epoch (GGA's, or RMC's where the GGA is missing), at equal precision.
  Where we differ, gpsd's is exactly the GLL position stamped T, which the test checks with pynmea2.
- position="precise" (our default) keeps GGA's 5 decimals of minutes where RMC sends 4 after it
  (ac12.log, udp-test.log, tcp-torture.log); gpsd keeps the later RMC. The difference is then within RMC's rounding.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from rowpilot.drivers.gnss.gpsd import TOL_DEG, compare, gpsfake_bytes
from rowpilot.drivers.gnss.nmea import NmeaParams, decode_bytes

DATA = Path(__file__).resolve().parents[3] / ".." / "shared" / "data"
GPSD = DATA / "nmea" / "gpsd"
F9P = DATA / "nmea" / "nmea_navsat_driver" / "f9p-rtk-fixed.log"
LOGS = sorted(p.name for p in GPSD.glob("*.log")) if GPSD.is_dir() else []
needs_gpsd = pytest.mark.skipif(not LOGS, reason=f"no gpsd logs in {GPSD} (../shared/data/nmea/gpsd)")


@needs_gpsd
def test_every_gpsd_log_is_present():
    # 53 logs per the data README; a smaller folder would silently shrink the oracle
    assert len(LOGS) == 53


@needs_gpsd
@pytest.mark.parametrize("name", [n for n in LOGS if n != "bundg_zeus_9.log"])
def test_gpsd_fixes_match_in_time_position_and_quality(name):
    n, problems = compare(GPSD / name, position="last")
    assert n > 0, f"{name}: gpsd reports no fix at all; the oracle is empty"
    assert problems == [], f"{name}: {len(problems)} of {n} gpsd fixes differ, first: {problems[:3]}"


@needs_gpsd
def test_chartplotter_log_differs_only_where_gpsd_reported_before_the_epochs_gga():
    pynmea2 = pytest.importorskip("pynmea2")
    name = "bundg_zeus_9.log"
    n, problems = compare(GPSD / name, position="last")
    gll = {}
    for line in gpsfake_bytes(GPSD / name).decode("ascii", "replace").splitlines():
        if line.startswith("$GPGLL"):
            try:
                m = pynmea2.parse(line, check=True)
            except pynmea2.ParseError:
                continue
            gll[f"2018-08-20T{m.timestamp.strftime('%H:%M:%S')}.000Z"] = (m.latitude, m.longitude)
    assert n == 147
    assert 30 <= len(problems) <= 40  # 38 today: the epochs where the boat moved a 1e-4' step
    for t, kind, (lat, lon), f in problems:
        assert kind == "position", (t, kind)
        assert "GLL" in f.sentences and ("GGA" in f.sentences or "RMC" in f.sentences)
        g_lat, g_lon = gll[t]
        assert abs(g_lat - lat) < TOL_DEG and abs(g_lon - lon) < TOL_DEG, (t, gll[t], lat, lon)


@needs_gpsd
@pytest.mark.parametrize("name", ["ac12.log", "udp-test.log", "tcp-torture.log"])
def test_precise_position_keeps_gga_decimals_where_gpsd_takes_coarser_rmc(name):
    n, problems = compare(GPSD / name, position="precise")
    assert n > 0 and len(problems) == n  # every epoch: RMC (4 decimals) follows GGA (5)
    half_step = 0.5e-4 / 60.0  # half of RMC's last digit, in degrees
    for t, kind, (lat, lon), f in problems:
        assert kind == "position"
        assert abs(f.lat_deg - lat) <= half_step + 1e-9 and abs(f.lon_deg - lon) <= half_step + 1e-9


@needs_gpsd
@pytest.mark.parametrize("name", ["rst39.log", "tcp-torture.log"])
def test_without_rollover_pivot_these_logs_keep_the_receivers_date(name):
    fixes, _ = decode_bytes(gpsfake_bytes(GPSD / name), NmeaParams(position="last"))
    years = {f.time[:4] for f in fixes if f.time}
    assert years == ({"2014"} if name == "rst39.log" else {"2007"})


@pytest.mark.skipif(not F9P.is_file(), reason=f"no {F9P} (../shared/data/nmea/nmea_navsat_driver)")
def test_f9p_log_gives_120_rtk_fixed_epochs_matching_pynmea2():
    pynmea2 = pytest.importorskip("pynmea2")
    fixes, counts = decode_bytes(F9P.read_bytes())
    gga = [pynmea2.parse(line) for line in F9P.read_text().splitlines() if line.startswith("$GNGGA")]
    assert len(fixes) == len(gga) == 120
    assert counts["bad_checksum"] == counts["no_checksum"] == counts["truncated"] == 0
    for f, g in zip(fixes, gga):
        assert f.quality == "rtk-fixed"
        assert f.time == f"2020-04-20T{g.timestamp.strftime('%H:%M:%S.%f')[:12]}Z"
        assert abs(f.lat_deg - g.latitude) < 1e-9 and abs(f.lon_deg - g.longitude) < 1e-9
        assert f.alt_m == pytest.approx(float(g.altitude)) and f.satellites == int(g.num_sats)
    # 2 Hz: consecutive epochs 0.5 s apart
    steps = {b.time_ns - a.time_ns for a, b in zip(fixes, fixes[1:])}
    assert steps == {500_000_000}
