"""Stage 2, one sentence: checksum, talker and fields (`parse_sentence`), then what it says
(`decode` -> Report). See the package's docstring for the readings and departures."""
from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass

from rowpilot.drivers.gnss.nmea.params import NmeaParams

KNOT_MPS = 1852.0 / 3600.0

# GGA quality indicator, NMEA 0183 v4.11 GGA field 6.
GGA_QUALITY = {0: "none", 1: "single", 2: "dgps", 3: "single", 4: "rtk-fixed", 5: "rtk-float",
               6: "dead-reckoning", 7: "none", 8: "none"}
# Mode indicator of GNS (one character per constellation), RMC, GLL, VTG (NMEA 0183 v2.3+).
MODE_QUALITY = {"N": "none", "A": "single", "D": "dgps", "P": "dgps", "F": "rtk-float",
                "R": "rtk-fixed", "E": "dead-reckoning", "M": "none", "S": "none"}
# Which one wins when GNS gives several constellations different modes.
_RANK = {"none": 0, "dead-reckoning": 1, "single": 2, "dgps": 3, "rtk-float": 4, "rtk-fixed": 5}

TIMED = frozenset({"GGA", "GNS", "RMC", "GLL", "GST", "ZDA"})
UNTIMED = frozenset({"VTG", "HDT", "THS"})
POSITION = frozenset({"GGA", "GNS", "RMC", "GLL"})
KNOWN = TIMED | UNTIMED



@dataclass(frozen=True)
class Sentence:
    """A sentence whose checksum verified: talker ("GP", "GN", ... or "P" for proprietary),
    type ("GGA", ...; the whole address for proprietary ones) and its fields as text."""

    talker: str
    type: str
    fields: tuple[str, ...]


def checksum(body: bytes) -> int:
    """XOR of the bytes between the start character and '*' (NMEA 0183 §5.2.1.3)."""
    x = 0
    for b in body:
        x ^= b
    return x


def parse_sentence(raw: bytes, params: NmeaParams, counts: dict[str, int]) -> Sentence | None:
    """One framed sentence -> Sentence, or None (counted) when its checksum is missing or wrong."""
    star = raw.rfind(b"*")
    if star >= 0 and star == len(raw) - 3:
        body = raw[1:star]
        if checksum(body) != int(raw[star + 1:], 16):
            counts["bad_checksum"] += 1
            return None
    else:
        if params.require_checksum:
            counts["no_checksum"] += 1
            return None
        body = raw[1:]
    text = body.decode("ascii")  # the framer let only printable ASCII through
    parts = text.split(",")
    address = parts[0]
    if address.startswith("P") or len(address) < 5:
        return Sentence("P" if address.startswith("P") else "", address, tuple(parts[1:]))
    return Sentence(address[:-3], address[-3:], tuple(parts[1:]))


# ---------------------------------------------------------------------------------------------
# field decoders: None for an empty field, ValueError for a malformed one


def _f(s: str) -> float | None:
    if s == "":
        return None
    v = float(s)
    if not math.isfinite(v):
        raise ValueError(f"not a finite number: {s!r}")
    return v


def _i(s: str) -> int | None:
    return None if s == "" else int(s)


def _tod_us(s: str) -> int | None:
    """hhmmss[.sss] -> microseconds since midnight (second 60 allowed: a leap second)."""
    if s == "":
        return None
    head, _, frac = s.partition(".")
    if len(head) != 6 or not head.isdigit() or (frac and not frac.isdigit()):
        raise ValueError(f"time of day {s!r} is not hhmmss.ss")
    hh, mm, ss = int(head[:2]), int(head[2:4]), int(head[4:6])
    if hh > 23 or mm > 59 or ss > 60:
        raise ValueError(f"time of day {s!r} out of range")
    us = int((frac + "000000")[:6]) if frac else 0
    return ((hh * 60 + mm) * 60 + ss) * 1_000_000 + us


def _angle(value: str, hemi: str, deg_digits: int) -> tuple[float, int] | None:
    """(d)ddmm.mmmm + hemisphere -> (signed degrees, decimals of the minutes)."""
    if value == "" and hemi == "":
        return None
    if value == "" or hemi == "":
        raise ValueError(f"half a coordinate: {value!r} {hemi!r}")
    dot = value.find(".")
    whole = value if dot < 0 else value[:dot]
    if len(whole) < 3 or not whole.lstrip("-").isdigit():
        raise ValueError(f"coordinate {value!r} is not (d)ddmm.mmmm")
    deg = int(whole[:-2])
    minutes = float(value[len(whole) - 2:])
    if not 0.0 <= minutes < 60.0 or deg < 0:
        raise ValueError(f"coordinate {value!r}: minutes must be in [0, 60)")
    v = deg + minutes / 60.0
    limit = 90.0 if deg_digits == 2 else 180.0
    if v > limit:
        raise ValueError(f"coordinate {value!r} beyond {limit:g} degrees")
    if hemi in ("S", "W"):
        v = -v
    elif hemi not in ("N", "E"):
        raise ValueError(f"hemisphere {hemi!r} is not N, S, E or W")
    return v, (0 if dot < 0 else len(value) - dot - 1)


def _field(fields: tuple[str, ...], k: int) -> str:
    return fields[k] if k < len(fields) else ""


@dataclass(frozen=True)
class Report:
    """What one sentence says; None where it says nothing."""

    type: str
    tod_us: int | None = None
    date: _dt.date | None = None
    lat: float | None = None
    lon: float | None = None
    decimals: int = -1  # decimals of the latitude minutes, for position="precise"
    valid: bool = True  # status A / quality > 0: its position may be used
    quality: str | None = None
    alt_m: float | None = None
    geoid_sep_m: float | None = None
    satellites: int | None = None
    hdop: float | None = None
    dgps_age_s: float | None = None
    speed_mps: float | None = None
    course_deg: float | None = None
    heading_deg: float | None = None
    sigma: tuple[float | None, float | None, float | None] | None = None
    gpsd_clock: bool = False  # gpsd's cycle detector takes this sentence's time (see GpsdCycle)
    gpsd_void: bool = False  # a void GGA/RMC without time: gpsd reports at once and stops trusting its enders


def _position(f, k) -> tuple[float | None, float | None, int]:
    lat = _angle(_field(f, k), _field(f, k + 1), 2)
    lon = _angle(_field(f, k + 2), _field(f, k + 3), 3)
    if (lat is None) != (lon is None):
        raise ValueError("latitude without longitude")
    if lat is None:
        return None, None, -1
    return lat[0], lon[0], lat[1]


def _yy(yy: int) -> int:
    return 2000 + yy if yy < 80 else 1900 + yy  # two-digit RMC year; ZDA gives four


def decode(s: Sentence) -> Report | None:
    """Sentence -> Report for the types we use, None for the others; ValueError on a bad field."""
    f, t = s.fields, s.type
    if t == "GGA":
        lat, lon, dec = _position(f, 1)
        q = _i(_field(f, 5))
        quality = GGA_QUALITY.get(q, "none") if q is not None else None
        tod = _tod_us(_field(f, 0))
        return Report("GGA", tod, None, lat, lon, dec,
                      valid=quality not in (None, "none") and lat is not None, quality=quality,
                      satellites=_i(_field(f, 6)), hdop=_f(_field(f, 7)), alt_m=_f(_field(f, 8)),
                      geoid_sep_m=_f(_field(f, 10)), dgps_age_s=_f(_field(f, 12)),
                      gpsd_clock=tod is not None, gpsd_void=tod is None and q == 0)
    if t == "GNS":
        lat, lon, dec = _position(f, 1)
        modes = _field(f, 5)
        quality = None
        if modes:
            quality = max((MODE_QUALITY.get(c, "none") for c in modes), key=_RANK.__getitem__)
        tod = _tod_us(_field(f, 0))
        return Report("GNS", tod, None, lat, lon, dec,
                      valid=quality not in (None, "none") and lat is not None, quality=quality,
                      satellites=_i(_field(f, 6)), hdop=_f(_field(f, 7)), alt_m=_f(_field(f, 8)),
                      geoid_sep_m=_f(_field(f, 9)), dgps_age_s=_f(_field(f, 10)), gpsd_clock=tod is not None)
    if t == "RMC":
        lat, lon, dec = _position(f, 2)
        status = _field(f, 1)
        mode = _field(f, 11)
        quality = "none" if status != "A" else MODE_QUALITY.get(mode[:1], "single") if mode else "single"
        d = _field(f, 8)
        date = None
        if d:
            if len(d) != 6 or not d.isdigit():
                raise ValueError(f"date {d!r} is not ddmmyy")
            date = _dt.date(_yy(int(d[4:6])), int(d[2:4]), int(d[0:2]))
        speed = _f(_field(f, 6))
        tod = _tod_us(_field(f, 0))
        return Report("RMC", tod, date, lat, lon, dec,
                      valid=status == "A" and lat is not None and quality != "none", quality=quality,
                      speed_mps=None if speed is None else speed * KNOT_MPS, course_deg=_f(_field(f, 7)),
                      gpsd_clock=status in ("A", "D") and tod is not None and date is not None,
                      gpsd_void=status not in ("A", "D") and (tod is None or date is None))
    if t == "GLL":
        lat, lon, dec = _position(f, 0)
        status = _field(f, 5)
        mode = _field(f, 6)
        quality = "none" if status != "A" else MODE_QUALITY.get(mode[:1], "single") if mode else "single"
        tod = _tod_us(_field(f, 4))
        return Report("GLL", tod, None, lat, lon, dec,
                      valid=status == "A" and lat is not None and quality != "none", quality=quality,
                      gpsd_clock=tod is not None)
    if t == "VTG":
        if _field(f, 1) in ("T", "M", "N", "K"):  # NMEA 2.x+: value, unit pairs
            course, kn, kmh = _f(_field(f, 0)), _f(_field(f, 4)), _f(_field(f, 6))
        else:  # NMEA 1.5: course true, course magnetic, knots, km/h
            course, kn, kmh = _f(_field(f, 0)), _f(_field(f, 2)), _f(_field(f, 3))
        speed = kmh / 3.6 if kmh is not None else (kn * KNOT_MPS if kn is not None else None)
        mode = _field(f, 8)
        if mode == "N":
            return Report("VTG", valid=False)
        return Report("VTG", speed_mps=speed, course_deg=course)
    if t == "GST":
        sig = (_f(_field(f, 5)), _f(_field(f, 6)), _f(_field(f, 7)))
        return Report("GST", _tod_us(_field(f, 0)), sigma=sig if any(v is not None for v in sig) else None)
    if t == "HDT":
        return Report("HDT", heading_deg=_f(_field(f, 0)))
    if t == "THS":
        mode = _field(f, 1)
        ok = mode in ("A", "E", "M", "S")  # V = not valid
        return Report("THS", heading_deg=_f(_field(f, 0)) if ok else None, valid=ok)
    if t == "ZDA":
        day, month, year = _i(_field(f, 1)), _i(_field(f, 2)), _i(_field(f, 3))
        date = None
        if day is not None and month is not None and year is not None:
            date = _dt.date(year, month, day)
        tod = _tod_us(_field(f, 0))
        return Report("ZDA", tod, date, gpsd_clock=tod is not None and date is not None)
    return None

