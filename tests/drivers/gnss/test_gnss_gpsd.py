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
- Epochs. gpsd does not group sentences by the time they state: it reports its fix at the
  sentences it has learned to end a cycle (driver_nmea0183.c; nmea.GpsdCycle), and what comes
  after a cycle's last report is never shown. The comparison runs our decoder with epoch="gpsd",
  which follows that rule, and matches every log. With our rover default epoch="time" (every
  sentence stating the epoch's time counts) 38 epochs of bundg_zeus_9.log differ, 09:48:17 to
  09:48:54: that B&G chartplotter then sends GLL and RMC stamped T in the burst before the GGA
  stamped T, with GGA T-1's position; gpsd, whose cycle ender is GLL, reports T there. We keep
  GGA T (RMC T where GGA T is missing). The test checks each of the 38 with pynmea2.
- position="precise" (our default) keeps GGA's 5 decimals of minutes where RMC sends 4 after it
  (ac12.log, udp-test.log, tcp-torture.log); gpsd keeps the later RMC. The difference is then within RMC's rounding.
"""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from rowpilot.drivers.gnss.gpsd import TOL_DEG, compare, gpsfake_bytes
from rowpilot.drivers.gnss.nmea import NmeaParams, decode_bytes

DATA = Path(__file__).resolve().parents[3] / ".." / "shared" / "data"
GPSD = DATA / "nmea" / "gpsd"
F9P = DATA / "nmea" / "nmea_navsat_driver" / "f9p-rtk-fixed.log"
LOGS = sorted(p.name for p in GPSD.glob("*.log")) if GPSD.is_dir() else []
ZEUS = "bundg_zeus_9.log"
needs_gpsd = pytest.mark.skipif(not LOGS, reason=f"no gpsd logs in {GPSD} (../shared/data/nmea/gpsd)")


@needs_gpsd
def test_every_gpsd_log_is_present():
    # 53 logs per the data README; a smaller folder would silently shrink the oracle
    assert len(LOGS) == 53


@needs_gpsd
@pytest.mark.parametrize("name", LOGS)
def test_gpsd_fixes_match_in_time_position_and_quality(name):
    # the comparison's defaults are gpsd's choices: position="last", epoch="gpsd"
    n, problems = compare(GPSD / name)
    assert n > 0, f"{name}: gpsd reports no fix at all; the oracle is empty"
    assert problems == [], f"{name}: {len(problems)} of {n} gpsd fixes differ, first: {problems[:3]}"


@needs_gpsd
@pytest.mark.parametrize("name", [n for n in LOGS if n != ZEUS])
def test_rover_epochs_match_gpsd_too_on_every_other_log(name):
    n, problems = compare(GPSD / name, position="last", epoch="time")
    assert problems == [], f"{name}: {len(problems)} of {n} gpsd fixes differ, first: {problems[:3]}"


def _zeus_sentences():
    """(line number, type, 'hhmmss', lat, lon) of the log's checksum-valid GGA, GLL and RMC."""
    pynmea2 = pytest.importorskip("pynmea2")
    out = []
    for i, line in enumerate(gpsfake_bytes(GPSD / ZEUS).decode("ascii", "replace").splitlines()):
        if line[3:6] in ("GGA", "GLL", "RMC"):
            try:
                m = pynmea2.parse(line, check=True)
            except pynmea2.ParseError:
                continue
            out.append((i, line[3:6], m.timestamp.strftime("%H%M%S"), m.latitude, m.longitude))
    return out


def _same(a, b, tol=TOL_DEG):
    return abs(a[0] - b[0]) < tol and abs(a[1] - b[1]) < tol


def _metres(a, b):
    return math.hypot((a[0] - b[0]) * 111_320.0, (a[1] - b[1]) * 111_320.0 * math.cos(math.radians(a[0])))


@needs_gpsd
def test_zeus_rover_epochs_keep_the_gga_stamped_t_where_gpsd_reports_an_earlier_gll():
    # before gpsd's cycle rule was followed (epoch="gpsd"), the comparison failed on these 38
    n, problems = compare(GPSD / ZEUS, position="last", epoch="time")
    assert n == 147
    times = [t for t, *_ in problems]
    assert times == [f"2018-08-20T09:48:{s:02d}.000Z" for s in range(17, 55)]
    first = {}
    for i, kind, hhmmss, lat, lon in _zeus_sentences():
        first.setdefault((kind, hhmmss), (i, (lat, lon)))
    for t, kind, gpsd_pos, f in problems:
        hhmmss = t[11:19].replace(":", "")
        before = f"{hhmmss[:4]}{int(hhmmss[4:]) - 1:02d}"
        assert kind == "position", (t, kind)
        i_gll, gll = first[("GLL", hhmmss)]
        assert _same(gll, gpsd_pos), t  # gpsd's position for T is the GLL stamped T ...
        if ("GGA", before) in first:  # ... sent after GGA T-1, and within 0.4 m of it
            assert first[("GGA", before)][0] < i_gll and _metres(first[("GGA", before)][1], gll) < 0.4
        if ("GGA", hhmmss) in first:  # ours is GGA T, which came later, one second of travel on
            i_gga, gga = first[("GGA", hhmmss)]
            assert i_gll < i_gga and _same(gga, (f.lat_deg, f.lon_deg), 1e-9), t
            assert 2.0 < _metres(gga, gll) < 3.5
        else:  # 09:48:54 has no GGA: ours is RMC T, the last position stamped T
            assert t.endswith("09:48:54.000Z")
            assert _same(first[("RMC", hhmmss)][1], (f.lat_deg, f.lon_deg), 1e-9)


@needs_gpsd
def test_zeus_gpsd_epochs_end_at_the_gll_once_gpsd_learned_it_as_cycle_ender():
    fixes, _ = decode_bytes(gpsfake_bytes(GPSD / ZEUS), NmeaParams(position="last", epoch="gpsd"))
    by_time = {f.time: f for f in fixes}
    run = by_time["2018-08-20T09:48:30.000Z"]
    assert run.sentences == ("GLL",)  # gpsd's TPV for 09:48:30 came at the GLL, first of the epoch
    before = by_time["2018-08-20T09:48:00.000Z"]
    assert before.sentences[-1] == "GLL" and "GGA" in before.sentences


@needs_gpsd
@pytest.mark.parametrize("name", ["ac12.log", "udp-test.log", "tcp-torture.log"])
def test_precise_position_keeps_gga_decimals_where_gpsd_takes_coarser_rmc(name):
    n, problems = compare(GPSD / name, position="precise", epoch="gpsd")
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
