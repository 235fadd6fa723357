"""GNSS receiver model: NMEA 0183 bytes as a real RTK receiver sends them.

Per epoch (rate_hz, 1-10 Hz) it emits, with the GN talker, valid checksums and CRLF:
RMC, VTG, GGA, GST and HDT, in the formats of a u-blox ZED-F9P with high-precision NMEA (7 decimals
of arc-minutes, NMEA 4.11 RMC with mode and navigational status; compare
../shared/data/nmea/nmea_navsat_driver/f9p-rtk-fixed.log) plus a dual-antenna HDT.

Error model: the reported antenna position = truth + a first-order Gauss-Markov error per axis whose
σ and time constant depend on the fix quality (RTK fixed 1-2 cm, float 10-30 cm, DGPS ~0.5 m,
single 1-3 m). Scripted degradations (e.g. RTK lost for 30 s under trees) switch the quality; after
one ends the receiver re-converges through float for `reconverge_s` before it is fixed again.
Receiver faults (garbled characters, truncated lines without CR/LF, dropped sentences) are injected
at given probabilities, each counted.

Velocity (RMC/VTG speed and course over ground) is Doppler-derived, with its own Gauss-Markov error
per axis: σ by fix quality from real receivers at standstill (../shared/data/nmea:
f9p-rtk-fixed.log, an F9P in RTK fixed, speed median 0.0072 m/s -> σ 0.006 m/s per axis; gpsd's
ublox-zed-f9p-nmea.log, an F9P without corrections, median 0.021 m/s -> 0.018 m/s), plus a little
in proportion to speed. Speed over ground is the norm of the measured velocity (biased up at
standstill, as real receivers' is) and the course its direction, so the course's error is about
σ_v / speed: a fraction of a degree at working speed, garbage at standstill. Like a u-blox, the
receiver leaves the course empty below `cog_min_speed_mps` (neither the F9P logs nor gpsd's
u-blox 8 log print a course at standstill, up to 0.13 m/s); 0 prints it always, as SiRF, MTK and
Quectel receivers do (gpsd's logs: courses at 0.000 kn). HDT (dual antenna) is independent of
speed; its σ grows in float and it is empty without a carrier solution.
"""
from __future__ import annotations

import math
import os
import tty
from dataclasses import dataclass, field as dc_field, replace
from datetime import datetime, timezone

import numpy as np

from rowpilot.errors import ConfigError

QUALITIES = ("none", "single", "dgps", "float", "fixed")
GGA_QUALITY = {"none": 0, "single": 1, "dgps": 2, "fixed": 4, "float": 5}
RMC_MODE = {"none": "N", "single": "A", "dgps": "D", "fixed": "R", "float": "F"}


@dataclass(frozen=True)
class Degradation:
    """From start_s to end_s (sim time since the receiver's start) the fix quality is `quality`."""

    start_s: float
    end_s: float
    quality: str = "float"

    def __post_init__(self):
        if self.quality not in QUALITIES:
            raise ConfigError("Degradation", None, "quality", f"expected one of {QUALITIES}, found {self.quality!r}")


@dataclass(frozen=True)
class GnssParams:
    rate_hz: float = 10.0
    quality: str = "fixed"                         # nominal quality when nothing is scripted
    sentences: tuple[str, ...] = ("RMC", "VTG", "GGA", "GST", "HDT")
    talker: str = "GN"
    sigma_m: dict = dc_field(default_factory=lambda: {   # horizontal 1σ per axis (issue 3)
        "fixed": 0.012, "float": 0.18, "dgps": 0.5, "single": 1.6, "none": 0.0})
    tau_s: dict = dc_field(default_factory=lambda: {     # error correlation time (ours)
        "fixed": 5.0, "float": 20.0, "dgps": 40.0, "single": 60.0, "none": 1.0})
    vertical_factor: float = 1.8                   # vertical σ / horizontal σ
    reconverge_s: float = 15.0                     # float after an outage before RTK fixes again
    script: tuple[Degradation, ...] = ()
    velocity_sigma_mps: dict = dc_field(default_factory=lambda: {   # Doppler velocity 1σ per axis
        "fixed": 0.006, "float": 0.007, "dgps": 0.008, "single": 0.018, "none": 0.0})  # (module doc)
    velocity_sigma_per_mps: float = 0.001          # + this × speed (ours: the F9P data sheet's
    #                                                0.05 m/s is quoted at 30 m/s)
    velocity_tau_s: float = 1.0                    # velocity error correlation time (ours; the F9P
    #                                                log's static speeds wander over ~1 s)
    cog_min_speed_mps: float = 0.15                # course empty below this measured speed (u-blox)
    heading_sigma_deg: float = 0.15                # dual-antenna heading (HDT) with RTK fixed
    heading_float_factor: float = 8.0              # HDT σ × this in float (ours); none without RTK
    garble_probability: float = 0.0                # per sentence: one character replaced
    truncate_probability: float = 0.0              # per sentence: cut short, no CR/LF
    drop_probability: float = 0.0                  # per sentence: not sent
    geoid_separation_m: float = 47.5
    diff_station_id: str = "0000"
    noise_scale: float = 1.0                       # multiplies the σ (difficulty "hard": 2)

    def __post_init__(self):
        if not (1.0 <= self.rate_hz <= 10.0):
            raise ConfigError("GnssParams", None, "rate_hz", f"expected 1-10 Hz, found {self.rate_hz}")
        if self.quality not in QUALITIES:
            raise ConfigError("GnssParams", None, "quality", f"expected one of {QUALITIES}, found {self.quality!r}")
        bad = [s for s in self.sentences if s not in ("RMC", "VTG", "GGA", "GST", "HDT")]
        if bad:
            raise ConfigError("GnssParams", None, "sentences", f"unknown sentence types {bad}")


@dataclass(frozen=True)
class GnssState:
    """Receiver state handed from epoch to epoch."""

    seed: int
    start_ns: int | None = None
    last_ns: int | None = None
    err_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    verr_mps: tuple[float, float] = (0.0, 0.0)   # velocity error (e, n)
    quality: str = "fixed"
    bad_until_s: float = -1e9        # end of the last degraded period (for re-convergence)
    epochs: int = 0
    garbled: int = 0
    truncated: int = 0
    dropped: int = 0
    faulty: int = 0                  # sentences sent garbled and/or truncated


@dataclass(frozen=True)
class GnssEpoch:
    """What one epoch reported (for tests and truth): geodetic position, quality, its σ."""

    t_ns: int
    quality: str
    lat_deg: float | None
    lon_deg: float | None
    alt_m: float | None
    err_enu_m: tuple[float, float, float]
    sigma_m: float
    sentences: tuple[bytes, ...]
    speed_mps: float | None = None       # speed over ground as sent (None without a fix)
    course_deg: float | None = None      # course over ground as sent (None: the field was empty)


def checksum(body: str) -> str:
    """NMEA checksum (XOR of the characters between '$' and '*') as two upper-case hex digits."""
    c = 0
    for ch in body.encode("ascii"):
        c ^= ch
    return f"{c:02X}"


def sentence(body: str) -> bytes:
    """'$' + body + '*' + checksum + CRLF."""
    return f"${body}*{checksum(body)}\r\n".encode("ascii")


def _latlon_fields(lat: float, lon: float, decimals: int = 7) -> tuple[str, str, str, str]:
    la, lo = abs(lat), abs(lon)
    dla, dlo = int(la), int(lo)
    mla, mlo = (la - dla) * 60.0, (lo - dlo) * 60.0
    # carry when rounding reaches 60'
    if round(mla, decimals) >= 60.0:
        dla, mla = dla + 1, 0.0
    if round(mlo, decimals) >= 60.0:
        dlo, mlo = dlo + 1, 0.0
    return (f"{dla:02d}{mla:0{3 + decimals}.{decimals}f}", "N" if lat >= 0 else "S",
            f"{dlo:03d}{mlo:0{3 + decimals}.{decimals}f}", "E" if lon >= 0 else "W")


def quality_at(t_s: float, state: GnssState, params: GnssParams) -> tuple[str, float]:
    """Fix quality at t_s (since start) from the script and re-convergence; and the new bad_until."""
    bad_until = state.bad_until_s
    for d in params.script:
        if d.start_s <= t_s < d.end_s:
            if QUALITIES.index(d.quality) < QUALITIES.index("fixed"):
                bad_until = max(bad_until, d.end_s)
            return d.quality, bad_until
    q = params.quality
    if q == "fixed" and t_s < bad_until + params.reconverge_s and bad_until > -1e8:
        q = "float"
    return q, bad_until


def epoch(state: GnssState, t_ns: int, antenna_enu_m, velocity_enu_mps, yaw_rad: float,
          datum: tuple[float, float, float], params: GnssParams = GnssParams()) -> tuple[GnssState, bytes, GnssEpoch]:
    """One receiver epoch at time t_ns (ns since the Unix epoch, UTC) -> (state, NMEA bytes, report).

    antenna_enu_m: true (e, n, u) of the antenna in the field frame; velocity_enu_mps: (ve, vn);
    yaw_rad: vehicle yaw (ENU, from east, CCW) for HDT; datum: (lat0_deg, lon0_deg, alt0_m).
    """
    from rowpilot.geodesy import enu_to_geodetic, yaw_to_heading_deg

    start = state.start_ns if state.start_ns is not None else int(t_ns)
    t_s = (int(t_ns) - start) * 1e-9
    dt = 1.0 / params.rate_hz if state.last_ns is None else max(1e-3, (int(t_ns) - state.last_ns) * 1e-9)
    rng = np.random.default_rng([state.seed, state.epochs, 77])
    q, bad_until = quality_at(t_s, state, params)
    sig = params.sigma_m[q] * params.noise_scale
    tau = params.tau_s[q]
    a = math.exp(-dt / tau)
    e = np.asarray(state.err_m, np.float64)
    if q != state.quality:
        # a change of solution moves the error to the new solution's statistics
        prev_sig = params.sigma_m[state.quality] * params.noise_scale
        e = e * (sig / prev_sig) if prev_sig > 0 else rng.normal(0, 1, 3) * np.array([sig, sig, sig * params.vertical_factor])
    sv = np.array([sig, sig, sig * params.vertical_factor])
    e = a * e + math.sqrt(max(0.0, 1 - a * a)) * sv * rng.normal(0, 1, 3)
    ant = np.asarray(antenna_enu_m, np.float64)
    lat0, lon0, alt0 = datum
    lat, lon, alt = enu_to_geodetic(ant[0] + e[0], ant[1] + e[1], ant[2] + e[2], lat0, lon0, alt0)
    lat, lon, alt = float(lat), float(lon), float(alt)
    utc = datetime.fromtimestamp(int(t_ns) // 1_000_000_000, tz=timezone.utc)
    cs = (int(t_ns) // 10_000_000) % 100
    hms = f"{utc:%H%M%S}.{cs:02d}"
    date = f"{utc:%d%m%y}"
    ve, vn = float(velocity_enu_mps[0]), float(velocity_enu_mps[1])
    # Doppler velocity: its own Gauss-Markov error per axis (e, n); speed and course from it
    true_speed = math.hypot(ve, vn)
    sv_q = (params.velocity_sigma_mps[q] + params.velocity_sigma_per_mps * true_speed) * params.noise_scale
    av = math.exp(-dt / params.velocity_tau_s)
    ev = np.asarray(state.verr_mps, np.float64)
    if state.epochs == 0 or q != state.quality:
        ev = rng.normal(0, 1, 2) * sv_q          # a new solution: its own statistics at once
    else:
        ev = av * ev + math.sqrt(max(0.0, 1 - av * av)) * sv_q * rng.normal(0, 1, 2)
    fix = q != "none"
    vme, vmn = ve + ev[0], vn + ev[1]
    speed = math.hypot(vme, vmn)
    cog = (math.degrees(math.atan2(vme, vmn)) % 360.0) if fix and speed >= params.cog_min_speed_mps else None
    knots, kmh = speed / 0.514444, speed * 3.6
    T = params.talker
    sats = {"none": 0, "single": 9, "dgps": 11, "float": 14, "fixed": 18}[q] + int(rng.integers(0, 4)) if fix else 0
    hdop = {"none": 99.99, "single": 0.95, "dgps": 0.8, "float": 0.62, "fixed": 0.52}[q] + float(rng.uniform(0, 0.1))
    out: list[bytes] = []
    la, ns_, lo, ew = _latlon_fields(lat, lon) if fix else ("", "", "", "")
    for s in params.sentences:
        if s == "RMC":
            kn_f = f"{knots:.3f}" if fix else ""
            body = (f"{T}RMC,{hms},{'A' if fix else 'V'},{la},{ns_},{lo},{ew},{kn_f},"
                    f"{'' if cog is None else f'{cog:.2f}'},{date},,,{RMC_MODE[q]},V")
        elif s == "VTG":
            kn_f, km_f = (f"{knots:.3f}", f"{kmh:.3f}") if fix else ("", "")
            body = (f"{T}VTG,{'' if cog is None else f'{cog:.2f}'},T,,M,{kn_f},N,{km_f},K,"
                    f"{'A' if q == 'single' else 'D' if fix else 'N'}")
        elif s == "GGA":
            age = "" if q in ("single", "none") else f"{float(rng.uniform(0.2, 1.5)):.1f}"
            sid = "" if q in ("single", "none") else params.diff_station_id
            alt_f = f"{alt - params.geoid_separation_m:.3f}" if fix else ""
            body = (f"{T}GGA,{hms},{la},{ns_},{lo},{ew},{GGA_QUALITY[q]},{sats:02d},{hdop:.2f},{alt_f},M,"
                    f"{params.geoid_separation_m:.3f},M,{age},{sid}")
        elif s == "GST":
            if fix:
                sh = max(sig, 0.005)
                body = (f"{T}GST,{hms},{sh * 1.2:.3f},{sh * 1.1:.3f},{sh * 0.9:.3f},{float(rng.uniform(0, 180)):.1f},"
                        f"{sh:.3f},{sh:.3f},{sh * params.vertical_factor:.3f}")
            else:
                body = f"{T}GST,{hms},,,,,,,"
        else:  # HDT: dual-antenna true heading, valid with any carrier solution
            if q in ("fixed", "float"):
                hs = params.heading_sigma_deg * params.noise_scale * (params.heading_float_factor if q == "float" else 1.0)
                hd = (yaw_to_heading_deg(yaw_rad) + rng.normal(0, hs)) % 360.0
                body = f"{T}HDT,{hd:.2f},T"
            else:
                body = f"{T}HDT,,T"
        out.append(sentence(body))
    # receiver faults
    garbled = truncated = dropped = faulty = 0
    wire: list[bytes] = []
    for b in out:
        r = rng.random(3)
        if r[0] < params.drop_probability:
            dropped += 1
            continue
        bad = False
        if r[2] < params.truncate_probability:
            b = b[: int(rng.integers(6, len(b) - 3))]
            truncated += 1
            bad = True
        if r[1] < params.garble_probability:
            i = int(rng.integers(1, len(b) - (2 if bad else 5)))
            ch = b[i]
            new = ch
            while new == ch or new in b"$*\r\n":
                new = int(rng.integers(0x20, 0x7F))
            b = b[:i] + bytes([new]) + b[i + 1:]
            garbled += 1
            bad = True
        faulty += bad
        wire.append(b)
    new_state = replace(state, start_ns=start, last_ns=int(t_ns), err_m=tuple(float(v) for v in e),
                        verr_mps=(float(ev[0]), float(ev[1])), quality=q,
                        bad_until_s=bad_until, epochs=state.epochs + 1, garbled=state.garbled + garbled,
                        truncated=state.truncated + truncated, dropped=state.dropped + dropped,
                        faulty=state.faulty + faulty)
    rep = GnssEpoch(int(t_ns), q, lat if fix else None, lon if fix else None, alt if fix else None,
                    tuple(float(v) for v in e), sig, tuple(out), speed if fix else None, cog)
    return new_state, b"".join(wire), rep


class PtyPort:
    """A pseudo-terminal pair: the simulator holds the master, a serial driver opens `path`.

    The slave side is put in raw mode (no CR/LF translation, no echo) and kept open by us, so the
    driver may open and close it without the master seeing EIO.
    """

    def __init__(self):
        self.master_fd, self.slave_fd = os.openpty()
        tty.setraw(self.slave_fd)
        self.path = os.ttyname(self.slave_fd)
        self.link: str | None = None  # a symlink to `path` (sim.world.open_linked_pty), removed on close
        os.set_blocking(self.master_fd, False)

    def write(self, data: bytes) -> int:
        """Write to the master (what the driver reads); returns bytes written (drops when full)."""
        try:
            return os.write(self.master_fd, data)
        except BlockingIOError:
            return 0

    def read(self, n: int = 4096) -> bytes:
        """Bytes the driver wrote to its side (b"" when none)."""
        try:
            return os.read(self.master_fd, n)
        except (BlockingIOError, OSError):
            return b""

    def close(self) -> None:
        if self.link is not None:
            try:
                if os.readlink(self.link) == self.path:  # still ours (not replaced by a newer run)
                    os.unlink(self.link)
            except OSError:
                pass
            self.link = None
        for fd in (self.master_fd, self.slave_fd):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
