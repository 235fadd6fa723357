"""Where NMEA bytes come from (a serial port or a log file) and the Fix message they become.

No bus here: the node shell (node.py) publishes what these generators yield, and the tests drive
them over real pty pairs.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable, Iterator

from rowpilot.drivers.gnss import nmea
from rowpilot.drivers.gnss.port import ReconnectingPort
from rowpilot.messages.gnss import Fix as FixMsg


def _rad(deg: float | None) -> float | None:
    return None if deg is None else math.radians(deg % 360.0)


def to_message(fix: nmea.Fix, stamp_ns: int) -> FixMsg:
    """nmea.Fix (degrees, as NMEA) -> the `gnss/fix` message (course and heading in radians)."""
    return FixMsg(
        stamp_ns=int(stamp_ns), quality=fix.quality, lat_deg=fix.lat_deg, lon_deg=fix.lon_deg,
        alt_m=fix.alt_m, geoid_sep_m=fix.geoid_sep_m, time=fix.time, time_ns=fix.time_ns,
        satellites=fix.satellites, hdop=fix.hdop, lat_sigma_m=fix.lat_sigma_m,
        lon_sigma_m=fix.lon_sigma_m, alt_sigma_m=fix.alt_sigma_m, speed_mps=fix.speed_mps,
        course_rad=_rad(fix.course_deg), heading_rad=_rad(fix.heading_deg), dgps_age_s=fix.dgps_age_s,
        sentences=list(fix.sentences),
    )


class CounterDeltas:
    """Turns cumulative decoder counts into increments for `node.count(name, n)`."""

    def __init__(self):
        self._last: dict[str, int] = {}

    def __call__(self, counts: dict[str, int]) -> dict[str, int]:
        out = {}
        for k, v in counts.items():
            d = v - self._last.get(k, 0)
            if d:
                out[k] = d
        self._last = dict(counts)
        return out


def serial_epochs(port: ReconnectingPort, params: nmea.NmeaParams, ticks: Iterable[int],
                  idle_flush_s: float = 0.03) -> Iterator[tuple[list[nmea.Fix], dict[str, int]]]:
    """Poll the port once per tick (now_ns from the runtime clock); yield (fixes, cumulative counts).

    When the line has been quiet for idle_flush_s the receiver has finished its burst, so the open
    epoch is complete and is flushed: that keeps a fix's latency to the idle time plus a tick,
    instead of one epoch period. While the port is gone it is reopened with backoff; the epoch
    open at the loss is flushed, and a sentence cut by it is counted as truncated.
    """
    decoder = nmea.Decoder()
    idle_ns = round(idle_flush_s * 1e9)
    last_byte_ns = None
    for now_ns in ticks:
        data = port.read_nowait() if port.open_now() else None
        if data is None:  # gone (or just lost): close what we were decoding, once
            if decoder.framer.pending or decoder.epochs.tod_us is not None:
                decoder, fixes = nmea.feed(decoder, b"", params, final=True)
                yield fixes, decoder.counts
            else:
                yield [], decoder.counts
            continue
        if data:
            last_byte_ns = now_ns
            decoder, fixes = nmea.feed(decoder, data, params)
        elif (decoder.epochs.tod_us is not None and last_byte_ns is not None
              and now_ns - last_byte_ns >= idle_ns):
            decoder, fixes = nmea.feed(decoder, b"", params, idle=True)
        else:
            fixes = []
        yield fixes, decoder.counts
    decoder, fixes = nmea.feed(decoder, b"", params, final=True)
    yield fixes, decoder.counts


def file_epochs(path: str | Path, params: nmea.NmeaParams, chunk_bytes: int = 4096
                ) -> Iterator[tuple[list[nmea.Fix], dict[str, int]]]:
    """Decode a log file in chunks, as it would arrive from a port; same yields as serial_epochs.

    An RTKLIB / Emlid `.pos` solution log (pos.looks_like_pos) is read by pos.py instead."""
    from rowpilot.drivers.gnss import pos

    if str(path) != "/dev/stdin" and pos.looks_like_pos(path):
        yield from pos.file_epochs(path)
        return
    decoder = nmea.Decoder()
    with open(path, "rb") as fh:
        while True:
            data = fh.read(chunk_bytes)
            if not data:
                break
            decoder, fixes = nmea.feed(decoder, data, params)
            yield fixes, decoder.counts
    decoder, fixes = nmea.feed(decoder, b"", params, final=True)
    yield fixes, decoder.counts


class StreamWatch:
    """Says when a port carries no NMEA: silent for `silence_s`, or bytes that are not NMEA for
    `garbage_s` (a stale link to another device's pty, a wrong baud rate, a binary-only receiver).

    `__call__(now_ns, counts)` takes the decoder's cumulative counts at each poll and returns the
    problem once when it starts (None otherwise); `bad` is True while it lasts. Time is the runtime
    clock's, in ns. The node reopens the port on a stream that is not NMEA, and on silence when its
    link now points elsewhere, so a replaced link is followed.
    """

    NOT_NMEA = ("skipped_bytes", "binary_frames", "bad_checksum", "no_checksum", "truncated", "oversize")

    def __init__(self, source: str, silence_s: float = 3.0, garbage_s: float = 2.0):
        self.source, self.silence_ns, self.garbage_ns = source, int(silence_s * 1e9), int(garbage_s * 1e9)
        self.last_good_ns: int | None = None  # the last poll that saw an NMEA sentence (or the start)
        self.good = self.junk = 0
        self.bad = False
        self.episodes = 0

    def __call__(self, now_ns: int, counts: dict[str, int]) -> str | None:
        good = counts.get("accepted", 0) + counts.get("ignored", 0)
        junk = sum(counts.get(k, 0) for k in self.NOT_NMEA)
        if self.last_good_ns is None or good > self.good:
            self.last_good_ns, self.bad = now_ns, False
        junk_came, self.good, self.junk = junk - self.junk, good, junk
        quiet_ns = now_ns - self.last_good_ns
        if self.bad:
            return None
        if junk_came and quiet_ns >= self.garbage_ns:
            self.bad = True
            self.episodes += 1
            return (f"{self.source}: the stream is not NMEA ({junk} bytes/sentences of something else, no "
                    f"NMEA sentence for {quiet_ns / 1e9:.0f} s): wrong port or baud rate; reopening")
        if quiet_ns >= self.silence_ns:
            self.bad = True
            self.episodes += 1
            return f"{self.source}: no NMEA for {quiet_ns / 1e9:.0f} s"
        return None
