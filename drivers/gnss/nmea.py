"""NMEA 0183 decoding: bytes in, one fix per epoch out. No bus, no clock, no serial port.

References: NMEA 0183 v4.11 (sentence layouts of GGA, GNS, RMC, GLL, VTG, GST, HDT, THS, ZDA; the
checksum is the XOR of the bytes between `$` and `*`, two hex digits); the u-blox and Trimble
receiver manuals for the high-precision (longer than 82 bytes) variants; gpsd's
`driver_nmea0183.c` for what receivers do in practice. gpsd's regression logs and its decoded
`.chk` output are the oracle the tests check against (tests/drivers/gnss/test_gnss_gpsd.py).

Three stages, each a pure function over a state value that is handed back:

    framer, raws, counts = split(framer, data, params)        # bytes -> candidate sentences
    sentence = parse_sentence(raw)                            # checksum, talker, fields
    epocher, fixes = add(epocher, sentence, params)           # sentences -> one Fix per epoch

`decode_bytes(data, params)` runs all three over a whole log.

Readings and departures, each a place where the standard leaves room:
- Epochs. A receiver sends one burst of sentences per measurement epoch. We group the sentences
  that carry a time of day (GGA, GNS, RMC, GLL, GST, ZDA) by that time; VTG, HDT and THS carry no
  time and join the epoch open when they arrive. An epoch ends when a timed sentence with another
  time arrives, at the end of the input, or when the caller says the line went idle (`flush`).
  `epoch="time"` (the default) makes the fix from every sentence of the epoch. `epoch="gpsd"`
  makes it from the sentences up to gpsd's last report in the epoch, by gpsd's cycle-ender rule
  (`GpsdCycle`), for comparing with gpsd. The two differ where a receiver sends some sentences
  stamped T before others: B&G's Zeus chartplotter (gpsd's bundg_zeus_9.log) for a minute sends
  GLL and RMC stamped T in the burst before the GGA stamped T, with the position of GGA T-1;
  gpsd, having learned GLL as its cycle ender, reports T at that GLL. A rover wants the position
  the receiver stamped T, one second further on, so "time" is the default.
- Position. Within an epoch several sentences carry a position, sometimes with different numbers
  of decimals (an RMC with 4 decimals of minutes after a GGA with 5). `position="precise"` (the
  default) keeps the one with the most decimals, the latest on a tie; `position="last"` keeps the
  latest, which is what gpsd reports.
- Quality comes from GGA (NMEA 0183 §GGA quality indicator), else from GNS's mode characters, else
  from RMC/GLL's status and mode (the issue: RMC's mode field is not reliable, so it is the last
  resort). 3 (PPS) counts as single; 7 (manual) and 8 (simulator) as none.
- Time. GGA, GNS, GLL and GST carry only the time of day; the date comes from RMC or ZDA and is
  carried forward, stepping a day when the time of day wraps past midnight. Until a date is seen
  an epoch has no `time` (gpsd does the same). A leap second (second = 60) is kept in the ISO
  string; `time_ns` folds it onto the next second, as POSIX time does. GPS week rollover: a date
  before `rollover_pivot` is taken as 1024 weeks too early (the 10-bit week counter wrapped) and
  moved forward until it is not.
- Bytes. Anything that is not a sentence (binary UBX and RTCM3 frames, noise, comment lines) is
  skipped and counted; UBX and RTCM3 frames whose checksum verifies are skipped whole, so that a
  `$` inside their payload does not start a false sentence. A sentence ends at CR/LF, at its
  `*hh` checksum (sentences glued without CR/LF), or at the first byte that cannot be in one.
"""
from __future__ import annotations

import datetime as _dt
import math
import re
from dataclasses import dataclass, field, replace

KNOT_MPS = 1852.0 / 3600.0
ROLLOVER_S = 1024 * 7 * 86400  # 10-bit GPS week counter period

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
class NmeaParams:
    """Tunables of the decoder. None of them comes from a paper; each says where its value is from."""

    max_sentence_bytes: int = 256  # NMEA allows 82; u-blox HP and Trimble send 131, proprietary 203
    require_checksum: bool = True  # the issue: sentences without a checksum are counted and dropped
    position: str = "precise"  # "precise" (most decimals) or "last" (gpsd's choice); see above
    epoch: str = "time"  # "time" (every sentence stating it) or "gpsd" (as of gpsd's report); see above
    rollover_pivot: str | None = None  # ISO date; receiver dates before it move on 1024 weeks
    max_binary_frame_bytes: int = 4096  # longest UBX/RTCM3 frame waited for before giving up on it

    def __post_init__(self):
        if self.position not in ("precise", "last"):
            raise ValueError(f"NmeaParams.position: expected 'precise' or 'last', found {self.position!r}")
        if self.epoch not in ("time", "gpsd"):
            raise ValueError(f"NmeaParams.epoch: expected 'time' or 'gpsd', found {self.epoch!r}")
        if self.max_sentence_bytes < 82:
            raise ValueError(f"NmeaParams.max_sentence_bytes: expected >= 82 (NMEA's own limit), "
                             f"found {self.max_sentence_bytes}")
        if self.rollover_pivot is not None:
            try:
                _dt.date.fromisoformat(self.rollover_pivot)
            except (TypeError, ValueError) as e:
                raise ValueError(f"NmeaParams.rollover_pivot: expected an ISO date (YYYY-MM-DD), "
                                 f"found {self.rollover_pivot!r} ({e})") from None


# ---------------------------------------------------------------------------------------------
# counters


COUNTERS = (
    "sentences",  # candidate sentences framed
    "accepted",  # sentences with a good checksum that we decoded
    "bad_checksum",  # checksum present and wrong
    "no_checksum",  # sentence without '*hh' (also truncated lines)
    "truncated",  # sentence cut by a byte that cannot be in one, or by the end of the input
    "oversize",  # longer than max_sentence_bytes
    "bad_field",  # good checksum, but a field does not decode (minutes >= 60, letters in a number)
    "ignored",  # good sentence of a type we do not use (GSV, GSA, proprietary, AIS)
    "binary_frames",  # UBX / RTCM3 frames skipped whole
    "skipped_bytes",  # bytes outside any sentence or frame (not counting CR, LF)
    "late",  # timed sentence for an epoch already handed out
    "orphan",  # untimed sentence (VTG/HDT/THS) with no epoch open
    "epochs",  # fixes handed out
)


def new_counts() -> dict[str, int]:
    return {k: 0 for k in COUNTERS}


# ---------------------------------------------------------------------------------------------
# stage 1: framing


@dataclass(frozen=True)
class FramerState:
    pending: bytes = b""  # bytes of an incomplete sentence or binary frame, kept for the next call


_START = re.compile(rb"[$!\xb5\xd3]")
# body bytes: printable ASCII except the starters and '*'
_SENTENCE = re.compile(rb"[$!][\x20-\x23\x25-\x29\x2b-\x7e]*")
_HEX = b"0123456789ABCDEFabcdef"


def _ubx_ok(frame: bytes) -> bool:
    ck_a = ck_b = 0
    for b in frame[2:-2]:
        ck_a = (ck_a + b) & 0xFF
        ck_b = (ck_b + ck_a) & 0xFF
    return frame[-2] == ck_a and frame[-1] == ck_b


def _crc24q(data: bytes) -> int:
    crc = 0
    for b in data:
        crc ^= b << 16
        for _ in range(8):
            crc <<= 1
            if crc & 0x1000000:
                crc ^= 0x1864CFB
    return crc & 0xFFFFFF


def _binary_frame(buf: bytes, i: int, params: NmeaParams) -> int | None:
    """Length of a valid UBX/RTCM3 frame at buf[i], 0 if none is there, None if more bytes are needed."""
    n = len(buf) - i
    if buf[i] == 0xB5:
        if n < 2:
            return None
        if buf[i + 1] != 0x62:
            return 0
        if n < 6:
            return None
        total = 8 + int.from_bytes(buf[i + 4:i + 6], "little")
    else:  # 0xD3, RTCM 3: 6 reserved bits, 10-bit length, payload, CRC-24Q
        if n < 3:
            return None
        if buf[i + 1] & 0xFC:
            return 0
        total = 6 + (((buf[i + 1] & 0x03) << 8) | buf[i + 2])
    if total > params.max_binary_frame_bytes:
        return 0
    if n < total:
        return None
    frame = buf[i:i + total]
    if buf[i] == 0xB5:
        return total if _ubx_ok(frame) else 0
    return total if _crc24q(frame[:-3]) == int.from_bytes(frame[-3:], "big") else 0


def split(state: FramerState, data: bytes, params: NmeaParams, counts: dict[str, int],
          final: bool = False) -> tuple[FramerState, list[bytes]]:
    """Cut a byte stream into candidate sentences (`$...*hh` or `$...` ended by CR/LF).

    data: the next bytes of the stream, any size; `final=True` at the end of the stream, so that an
    incomplete tail is counted as truncated instead of kept.
    Returns the new state and the sentences found, each without CR/LF; `counts` is updated in place.
    """
    buf = state.pending + bytes(data)
    out: list[bytes] = []
    i, n = 0, len(buf)
    while i < n:
        m = _START.search(buf, i)
        start = m.start() if m else n
        # bytes before the next start are noise (CR/LF do not count)
        gap = buf[i:start]
        if gap:
            counts["skipped_bytes"] += len(gap) - gap.count(b"\r") - gap.count(b"\n")
        if m is None:
            i = n
            break
        i = start
        c = buf[i]
        if c in (0xB5, 0xD3):
            length = _binary_frame(buf, i, params)
            if length is None and not final:
                break  # wait for the rest of the frame
            if length:
                counts["binary_frames"] += 1
                i += length
            else:
                counts["skipped_bytes"] += 1
                i += 1
            continue
        s = _SENTENCE.match(buf, i)
        end = s.end()
        if end - i > params.max_sentence_bytes:
            counts["sentences"] += 1
            counts["oversize"] += 1
            # resume after the run of sentence bytes; its tail cannot start a sentence
            i = end
            continue
        if end == n:
            if final:
                counts["sentences"] += 1
                counts["truncated"] += 1
                i = n
            break  # wait for more
        nxt = buf[end]
        if nxt == 0x2A:  # '*': checksum follows
            if end + 3 > n:
                if final:
                    counts["sentences"] += 1
                    counts["truncated"] += 1
                    i = n
                break
            if buf[end + 1] in _HEX and buf[end + 2] in _HEX:
                if end + 3 - i > params.max_sentence_bytes:
                    counts["sentences"] += 1
                    counts["oversize"] += 1
                else:
                    counts["sentences"] += 1
                    out.append(buf[i:end + 3])
                i = end + 3
                continue
            counts["sentences"] += 1
            counts["truncated"] += 1
            i = end + 1
            continue
        if nxt in (0x0D, 0x0A):
            counts["sentences"] += 1
            out.append(buf[i:end])  # no checksum; parse_sentence decides
        elif end - i < 6:
            counts["skipped_bytes"] += end - i  # a stray '$' (a doubled "$$", a byte of binary)
        else:
            counts["sentences"] += 1
            counts["truncated"] += 1  # cut by a start byte, binary or a control byte
        i = end
    pending = buf[i:]
    if len(pending) > params.max_sentence_bytes + params.max_binary_frame_bytes:
        counts["skipped_bytes"] += len(pending)
        pending = b""
    return FramerState(pending), out


# ---------------------------------------------------------------------------------------------
# stage 2: one sentence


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


# ---------------------------------------------------------------------------------------------
# stage 3: epochs


@dataclass(frozen=True)
class Fix:
    """One epoch of the receiver. Angles in degrees here (NMEA's unit); the message converts.

    time: ISO 8601 UTC ("2020-03-18T13:28:20.600Z"), None until a date was seen. time_ns: the same
    instant in ns since the Unix epoch (a leap second folds onto the next second).
    tod_us: the receiver's time of day, microseconds (86_400_000_000 + x during a leap second).
    lat_deg/lon_deg: None when the epoch has no usable position (quality "none").
    """

    tod_us: int
    time: str | None
    time_ns: int | None
    quality: str
    lat_deg: float | None
    lon_deg: float | None
    alt_m: float | None
    geoid_sep_m: float | None
    satellites: int | None
    hdop: float | None
    lat_sigma_m: float | None
    lon_sigma_m: float | None
    alt_sigma_m: float | None
    speed_mps: float | None
    course_deg: float | None
    heading_deg: float | None
    dgps_age_s: float | None
    sentences: tuple[str, ...]


# driver_nmea0183.c, nmea_phrase[]: the sentence types whose `cycle_continue` is true (of those we
# decode): a cycle that such a sentence starts does not make the sentence before it a cycle ender.
GPSD_CONTINUES = frozenset({"GLL"})


@dataclass(frozen=True)
class GpsdCycle:
    """gpsd's end-of-cycle detector (driver_nmea0183.c, end of nmea_parse(); gpsd.c, all_reports()).

    gpsd does not group sentences by the time they state. It keeps one fix and reports it (a TPV)
    at chosen sentences. A sentence whose time gpsd registers (`register_fractional_time`: GGA, GLL,
    GNS with a time; RMC with status A/D, time and date; ZDA with time and date; not GST) and whose
    time differs from the previous such sentence's starts a cycle: the fix is cleared
    (CLEAR_IS), and the type of the previous timed sentence is tagged a cycle ender, unless the new
    sentence is a cycle continuer (GLL). A timed sentence of an ender type triggers a report
    (REPORT_IS) with the fix as it stands. A GLL without time moves the ender to GLL. Until an ender
    is tagged, and after a void GGA/RMC without time, gpsd has no reliable cycle end and reports at
    every sentence that sets a position or mode. What comes after a cycle's last report and before
    the next cycle starts is never reported: the next cycle clears it.
    """

    enders: frozenset[str] = frozenset()  # types tagged as cycle enders
    last_tag: str | None = None  # type of the last sentence whose time was registered
    last_tod_us: int | None = None  # ... and that time
    reliable: bool = False  # session->cycle_end_reliable
    cut: int = 0  # sentences of the open epoch up to gpsd's last report in it; 0: none yet


def _gpsd_step(g: GpsdCycle, report: Report) -> tuple[GpsdCycle, bool]:
    """One decoded sentence through gpsd's cycle detector: (new state, whether gpsd reports now)."""
    enders, reliable, now = g.enders, g.reliable, False
    last_tag, last_tod = g.last_tag, g.last_tod_us
    if report.gpsd_clock:
        if report.tod_us != last_tod:  # gpsd: |this_frac_time - last_frac_time| > 0.01 s
            if last_tag is not None and last_tag not in enders and report.type not in GPSD_CONTINUES:
                enders, reliable = enders | {last_tag}, True
        now = report.type in enders
        last_tag, last_tod = report.type, report.tod_us
    elif report.type in GPSD_CONTINUES:  # untimed continuer: "extends the reporting cycle"
        enders, reliable, now = (enders - {last_tag}) | {report.type}, True, True
    if report.gpsd_void:  # "No time available. That breaks cycle end detector"
        reliable, now = False, True
    if not reliable and report.type in POSITION:  # LATLON_SET or MODE_SET without a reliable end
        now = True
    return GpsdCycle(enders, last_tag, last_tod, reliable, g.cut), now


@dataclass(frozen=True)
class EpochState:
    """The epoch being gathered and what is carried from one epoch to the next."""

    tod_us: int | None = None  # time of the open epoch, None when none is open
    reports: tuple[Report, ...] = ()
    ref_date: _dt.date | None = None  # last known date ...
    ref_tod_us: int | None = None  # ... and the time of day it belongs to
    last_tod_us: int | None = None  # time of the last epoch handed out
    gpsd: GpsdCycle = GpsdCycle()  # gpsd's cycle detector, followed when params.epoch == "gpsd"


_DAY_US = 86_400_000_000


def _date_for(state: EpochState, tod_us: int, own: _dt.date | None) -> _dt.date | None:
    if own is not None:
        return own
    if state.ref_date is None or state.ref_tod_us is None:
        return None
    d = state.ref_date
    try:
        if tod_us < state.ref_tod_us - _DAY_US // 2:
            d += _dt.timedelta(days=1)  # past midnight
        elif tod_us > state.ref_tod_us + _DAY_US // 2:
            d -= _dt.timedelta(days=1)  # a late sentence from before midnight
    except OverflowError:  # a receiver claiming 9999-12-31 (or 0001-01-01): no date, not a crash
        return None
    return d


def _unroll(date: _dt.date, params: NmeaParams) -> _dt.date:
    if params.rollover_pivot is None:
        return date
    pivot = _dt.date.fromisoformat(params.rollover_pivot)
    try:
        while date < pivot:
            date += _dt.timedelta(weeks=1024)
    except OverflowError:  # a pivot near year 9999
        pass
    return date


def _iso(date: _dt.date, tod_us: int) -> tuple[str, int]:
    s_total, us = divmod(tod_us, 1_000_000)
    hh, rem = divmod(s_total, 3600)
    mm, ss = divmod(rem, 60)
    if hh == 24:  # second 60 of 23:59 arrives as 86400 s
        hh, mm, ss = 23, 59, 60
    text = f"{date.isoformat()}T{hh:02d}:{mm:02d}:{ss:02d}.{us // 1000:03d}Z"
    if us % 1000:
        text = f"{date.isoformat()}T{hh:02d}:{mm:02d}:{ss:02d}.{us:06d}Z"
    midnight = _dt.datetime(date.year, date.month, date.day, tzinfo=_dt.timezone.utc)
    ns = int(midnight.timestamp()) * 1_000_000_000 + tod_us * 1000
    return text, ns


def _merge(state: EpochState, params: NmeaParams) -> tuple[EpochState, Fix | None]:
    reports = state.reports
    tod = state.tod_us
    if tod is None:
        return state, None
    own_date = next((r.date for r in reversed(reports) if r.date is not None), None)
    date = _date_for(state, tod, own_date)
    new_state = EpochState(None, (), state.ref_date, state.ref_tod_us, tod, replace(state.gpsd, cut=0))
    if date is not None:
        new_state = replace(new_state, ref_date=date, ref_tod_us=tod)
    if not any(r.type in POSITION for r in reports):
        return new_state, None  # a ZDA or GST alone is not a fix epoch
    if params.epoch == "gpsd" and state.gpsd.cut:
        # what gpsd's last report of this epoch held (the same epochs, only their contents differ)
        reports = reports[:state.gpsd.cut]
    time_text = time_ns = None
    if date is not None:
        time_text, time_ns = _iso(_unroll(date, params), tod)

    def last(attr, types=None):
        for r in reversed(reports):
            if (types is None or r.type in types) and r.valid and getattr(r, attr) is not None:
                return getattr(r, attr)
        return None

    quality = None
    for kind in ("GGA", "GNS", "RMC", "GLL"):
        q = next((r.quality for r in reversed(reports) if r.type == kind and r.quality is not None), None)
        if q is not None:
            quality = q
            break
    quality = quality or "none"
    candidates = [r for r in reports if r.type in POSITION and r.valid and r.lat is not None]
    pos = None
    if quality != "none" and candidates:
        if params.position == "last":
            pos = candidates[-1]
        else:
            best = max(r.decimals for r in candidates)
            pos = [r for r in candidates if r.decimals == best][-1]
    if pos is None:
        quality = "none"  # e.g. GGA quality 1 with empty coordinates: no usable position
    sigma = last("sigma")
    fix = Fix(
        tod_us=tod, time=time_text, time_ns=time_ns, quality=quality,
        lat_deg=pos.lat if pos else None, lon_deg=pos.lon if pos else None,
        alt_m=last("alt_m", ("GGA", "GNS")) if pos else None,
        geoid_sep_m=last("geoid_sep_m", ("GGA", "GNS")) if pos else None,
        satellites=next((r.satellites for r in reversed(reports) if r.satellites is not None), None),
        hdop=next((r.hdop for r in reversed(reports) if r.hdop is not None), None),
        lat_sigma_m=sigma[0] if sigma else None, lon_sigma_m=sigma[1] if sigma else None,
        alt_sigma_m=sigma[2] if sigma else None,
        speed_mps=last("speed_mps"), course_deg=last("course_deg"), heading_deg=last("heading_deg"),
        dgps_age_s=last("dgps_age_s") if pos else None,
        sentences=tuple(dict.fromkeys(r.type for r in reports)),
    )
    return new_state, fix


def add(state: EpochState, report: Report, params: NmeaParams,
        counts: dict[str, int]) -> tuple[EpochState, list[Fix]]:
    """Add one decoded sentence; hand out the fix of the epoch it closes, if any."""
    out: list[Fix] = []
    gpsd_reports = False
    if params.epoch == "gpsd":
        g, gpsd_reports = _gpsd_step(state.gpsd, report)
        state = replace(state, gpsd=g)
    if report.type in TIMED and report.tod_us is not None:
        if state.tod_us is not None and report.tod_us != state.tod_us:
            state, fix = _merge(state, params)
            if fix is not None:
                counts["epochs"] += 1
                out.append(fix)
        if state.tod_us is None:
            if report.tod_us == state.last_tod_us:
                counts["late"] += 1  # its epoch was flushed already (the line went idle mid-epoch)
                return state, out
            state = replace(state, tod_us=report.tod_us, reports=())
        return _append(state, report, gpsd_reports), out
    if state.tod_us is None or report.type in TIMED:
        # a GGA/RMC/... with an empty time cannot be placed in time: after a fix is lost some
        # receivers send `$GPGGA,,,,,,0,...`; it must not spoil the epoch before it
        counts["orphan"] += 1
        if gpsd_reports and state.tod_us is not None and not report.gpsd_void:
            # a GLL without time: gpsd reports the fix as it stands (a void one has no position)
            state = replace(state, gpsd=replace(state.gpsd, cut=len(state.reports)))
        return state, out
    return _append(state, report, gpsd_reports), out


def _append(state: EpochState, report: Report, gpsd_reports: bool) -> EpochState:
    reports = state.reports + (report,)
    if gpsd_reports:
        return replace(state, reports=reports, gpsd=replace(state.gpsd, cut=len(reports)))
    return replace(state, reports=reports)


def flush(state: EpochState, params: NmeaParams, counts: dict[str, int]) -> tuple[EpochState, list[Fix]]:
    """Close the open epoch now (end of input, or the line went idle): its fix, if it is one."""
    state, fix = _merge(state, params)
    if fix is None:
        return state, []
    counts["epochs"] += 1
    return state, [fix]


# ---------------------------------------------------------------------------------------------
# all three


@dataclass(frozen=True)
class Decoder:
    """Framer and epoch state together, for a stream: `decoder, fixes = feed(decoder, data, params)`."""

    framer: FramerState = FramerState()
    epochs: EpochState = EpochState()
    counts: dict = field(default_factory=new_counts)  # copied on each feed; never shared


def feed(decoder: Decoder, data: bytes, params: NmeaParams, final: bool = False,
         idle: bool = False) -> tuple[Decoder, list[Fix]]:
    """Next bytes of the stream -> fixes of the epochs they close.

    final: end of the stream (flushes the tail and the open epoch). idle: the line has been quiet
    for longer than the gap inside an epoch, so the open epoch is complete (flushes it).
    """
    counts = dict(decoder.counts)
    framer, raws = split(decoder.framer, data, params, counts, final=final)
    epochs = decoder.epochs
    fixes: list[Fix] = []
    for raw in raws:
        s = parse_sentence(raw, params, counts)
        if s is None:
            continue
        try:
            report = decode(s)
        except (ValueError, IndexError) as e:  # a field that does not decode, e.g. minutes 60
            counts["bad_field"] += 1
            del e
            continue
        if report is None:
            counts["ignored"] += 1
            continue
        counts["accepted"] += 1
        epochs, out = add(epochs, report, params, counts)
        fixes += out
    if final or idle:
        epochs, out = flush(epochs, params, counts)
        fixes += out
    return Decoder(framer, epochs, counts), fixes


def decode_bytes(data: bytes, params: NmeaParams = NmeaParams()) -> tuple[list[Fix], dict[str, int]]:
    """A whole log -> (one Fix per epoch, counters)."""
    decoder, fixes = feed(Decoder(), data, params, final=True)
    return fixes, decoder.counts
