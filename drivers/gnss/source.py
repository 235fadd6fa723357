"""Where NMEA bytes come from (a serial port or a log file) and the Fix message they become.

No bus here: the node shell (node.py) publishes what these generators yield, and the tests drive
them over real pty pairs.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Iterator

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


def serial_epochs(port: ReconnectingPort, params: nmea.NmeaParams,
                  stopping: Callable[[], bool]) -> Iterator[tuple[list[nmea.Fix], dict[str, int]]]:
    """Read the port until `stopping()`; yield (fixes closed by this read, cumulative counts).

    A read that times out (port.read_timeout_s without a byte) means the receiver finished its
    burst, so the open epoch is complete and is flushed: that keeps the latency of a fix to the
    idle timeout instead of one epoch period. A lost port flushes too, and decoding resumes on the
    next bytes after it comes back (a sentence cut by the loss is counted as truncated).
    """
    decoder = nmea.Decoder()
    while not stopping():
        data = port.read()
        if data is None:  # the port is gone; ReconnectingPort waits and retries
            if decoder.framer.pending or decoder.epochs.tod_us is not None:
                decoder, fixes = nmea.feed(decoder, b"", params, final=True)
                yield fixes, decoder.counts
            else:
                yield [], decoder.counts
            continue
        decoder, fixes = nmea.feed(decoder, data, params, idle=not data)
        yield fixes, decoder.counts
    decoder, fixes = nmea.feed(decoder, b"", params, final=True)
    yield fixes, decoder.counts


def file_epochs(path: str | Path, params: nmea.NmeaParams, chunk_bytes: int = 4096
                ) -> Iterator[tuple[list[nmea.Fix], dict[str, int]]]:
    """Decode a log file in chunks, as it would arrive from a port; same yields as serial_epochs."""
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
