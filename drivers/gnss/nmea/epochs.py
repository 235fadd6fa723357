"""Stage 3, epochs: decoded sentences -> one Fix per receiver epoch (`add`, `flush`), with gpsd's
cycle-ender rule for epoch="gpsd". See the package's docstring for the readings and departures."""
from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, replace

from rowpilot.drivers.gnss.nmea.params import NmeaParams
from rowpilot.drivers.gnss.nmea.sentences import POSITION, TIMED, Report

ROLLOVER_S = 1024 * 7 * 86400  # 10-bit GPS week counter period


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

