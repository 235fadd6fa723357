"""The decoder's tunables (NmeaParams) and its counters (COUNTERS), shared by the three stages."""
from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass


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

