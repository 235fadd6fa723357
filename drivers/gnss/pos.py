"""RTKLIB / Emlid `.pos` solution logs (LLH), read as the same fixes the NMEA decoder gives.

One line per epoch, `%` lines are the header (RTKLIB's `outsol` format):

    %  GPST                  latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)  sdne(m)  sdeu(m)  sdun(m) age(s)  ratio
    2018/07/02 17:26:39.000   31.519286679  -83.548881144    85.4140   1  20   0.0059   0.0058   0.0139  -0.0030   0.0055  -0.0040   1.80  999.9

- Time: `YYYY/MM/DD hh:mm:ss.sss` or `WEEK TOW` (GPS week, seconds of week). The time system is the
  header's (`GPST`, `UTC`, `JST`); without a header, GPST, RTKLIB's default. GPST is turned into UTC
  with the leap seconds of that date (the table below), so `time` / `time_ns` are UTC as from NMEA.
- Q: 1 fix -> rtk-fixed, 2 float -> rtk-float, 3 SBAS and 4 DGPS -> dgps, 5 single -> single,
  6 PPP -> dgps (a corrected solution; Fix has no PPP quality), 0 -> none.
- sdn, sde, sdu -> lat_sigma_m, lon_sigma_m, alt_sigma_m (1σ, m); ns -> satellites; age -> dgps_age_s.
  The height is RTKLIB's (ellipsoidal unless the log was made with a geoid model): it goes to alt_m
  and geoid_sep_m stays None. sdne/sdeu/sdun and ratio are read and not carried (Fix has no field).
- Only LLH in degrees: an ECEF (`x-ecef(m)`), ENU or degree-minute-second log is refused with a clear
  error. A line that does not parse is counted (`bad_field`) and skipped.
"""
from __future__ import annotations

import datetime as _dt
import re
from pathlib import Path
from typing import Iterator

from rowpilot.drivers.gnss import nmea

QUALITY = {0: "none", 1: "rtk-fixed", 2: "rtk-float", 3: "dgps", 4: "dgps", 5: "single", 6: "dgps"}
GPS_EPOCH = _dt.datetime(1980, 1, 6, tzinfo=_dt.timezone.utc)
# GPS - UTC in seconds from these UTC dates on (IERS bulletin C; the last one, 2017-01-01, still holds)
LEAP_SECONDS = ((_dt.date(2006, 1, 1), 14), (_dt.date(2009, 1, 1), 15), (_dt.date(2012, 7, 1), 16),
                (_dt.date(2015, 7, 1), 17), (_dt.date(2017, 1, 1), 18))
_DATE = re.compile(r"^\d{4}/\d{1,2}/\d{1,2}$")


class PosError(ValueError):
    """A .pos log this reader cannot take (not LLH), with the file and line."""


def looks_like_pos(path: str | Path) -> bool:
    """A `.pos` file, or a file whose first line is a `%` header or a `YYYY/MM/DD hh:mm:ss` epoch."""
    p = Path(path)
    if p.suffix.lower() == ".pos":
        return True
    try:
        with open(p, "rb") as fh:
            head = fh.read(256).decode("ascii", errors="replace").lstrip()
    except OSError:
        return False
    return head.startswith("%") or bool(re.match(r"\d{4}/\d\d/\d\d \d\d:\d\d:\d\d", head))


def gps_minus_utc(day: _dt.date) -> int:
    n = 13  # before 2006
    for since, s in LEAP_SECONDS:
        if day >= since:
            n = s
    return n


def _utc(dt: _dt.datetime, system: str) -> _dt.datetime:
    if system == "GPST":
        return dt - _dt.timedelta(seconds=gps_minus_utc(dt.date()))
    if system == "JST":
        return dt - _dt.timedelta(hours=9)
    return dt


def parse_line(line: str, system: str = "GPST") -> nmea.Fix:
    """One solution line -> nmea.Fix; raises ValueError when it does not parse."""
    f = line.split()
    if len(f) < 6:
        raise ValueError(f"{len(f)} fields, expected at least time, lat, lon, height, Q, ns")
    if _DATE.match(f[0]):
        day = _dt.datetime.strptime(f[0], "%Y/%m/%d").replace(tzinfo=_dt.timezone.utc)
        h, m, s = f[1].split(":")
        dt = day + _dt.timedelta(hours=int(h), minutes=int(m), seconds=float(s))
    else:  # GPS week and time of week (always GPST)
        dt = GPS_EPOCH + _dt.timedelta(weeks=int(f[0]), seconds=float(f[1]))
        system = "GPST"
    rest = f[2:]
    if len(rest) < 4:
        raise ValueError("no lat lon height Q after the time")
    lat, lon, hgt = float(rest[0]), float(rest[1]), float(rest[2])
    q, ns = int(rest[3]), int(rest[4]) if len(rest) > 4 else None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise ValueError(f"latitude {lat} / longitude {lon} out of range")
    sd = [float(x) for x in rest[5:8]] + [None] * (3 - len(rest[5:8]))
    age = float(rest[11]) if len(rest) > 11 else None
    utc = _utc(dt, system)
    time_ns = round(utc.timestamp() * 1e6) * 1000
    quality = QUALITY.get(q, "none")
    has = quality != "none"
    tod_us = (utc.hour * 3600 + utc.minute * 60 + utc.second) * 1_000_000 + utc.microsecond
    iso = utc.strftime("%Y-%m-%dT%H:%M:%S.") + f"{utc.microsecond // 1000:03d}Z"
    return nmea.Fix(tod_us=tod_us, time=iso, time_ns=time_ns, quality=quality,
                    lat_deg=lat if has else None, lon_deg=lon if has else None, alt_m=hgt if has else None,
                    geoid_sep_m=None, satellites=ns, hdop=None, lat_sigma_m=sd[0], lon_sigma_m=sd[1],
                    alt_sigma_m=sd[2], speed_mps=None, course_deg=None, heading_deg=None, dgps_age_s=age,
                    sentences=("POS",))


def header_system(line: str, where: str) -> str | None:
    """The time system a `%` header's column line names (None for other header lines)."""
    low = line.lower()
    if "x-ecef" in low or "e-baseline" in low:
        raise PosError(f"{where}: an ECEF/ENU solution log; only LLH (latitude/longitude/height) is read")
    if "latitude" not in low:
        return None
    if "latitude(d'\")" in low or "latitude(dms)" in low:
        raise PosError(f"{where}: latitude in degrees-minutes-seconds; write the log with degrees (RTKLIB "
                       "option 'Latitude/Longitude Format: ddd.ddddddd')")
    for s in ("GPST", "UTC", "JST"):
        if s.lower() in low:
            return s
    return "GPST"


def file_epochs(path: str | Path, lines_per_yield: int = 64) -> Iterator[tuple[list[nmea.Fix], dict[str, int]]]:
    """Read a .pos log: yields (fixes, cumulative counts) like source.file_epochs does for NMEA."""
    counts = {"epochs": 0, "bad_field": 0, "header_lines": 0}
    system = "GPST"
    batch: list[nmea.Fix] = []
    with open(path, "r", encoding="ascii", errors="replace") as fh:
        for n, line in enumerate(fh, 1):
            s = line.strip()
            if not s:
                continue
            if s.startswith("%"):
                counts["header_lines"] += 1
                system = header_system(s, f"{path}:{n}") or system
                continue
            try:
                batch.append(parse_line(s, system))
            except (ValueError, IndexError, OverflowError):
                counts["bad_field"] += 1
                continue
            counts["epochs"] += 1
            if len(batch) >= lines_per_yield:
                yield batch, dict(counts)
                batch = []
    yield batch, dict(counts)
