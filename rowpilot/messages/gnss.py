"""Messages of the gnss part (see docs/ARCHITECTURE.md). Owned by that part."""
from __future__ import annotations

import msgspec  # noqa: F401

from rowpilot.messages import Count, Latitude, Longitude, Message, NonNegative, register

QUALITIES = ("none", "single", "dgps", "rtk-float", "rtk-fixed", "dead-reckoning")


@register(keys=("gnss/fix",))
class Fix(Message, frozen=True):
    """One receiver epoch, on `gnss/fix` (drivers gnss and sim_gnss).

    stamp_ns: runtime clock when the epoch's last sentence arrived. `time` / `time_ns`: the
    receiver's own UTC time of the epoch (ISO 8601 with a leap second kept as :60; ns since the
    Unix epoch with the leap second folded), None until the receiver has told a date.
    Geographic angles: lat_deg/lon_deg WGS 84 degrees (north, east positive); course_rad and
    heading_rad are clockwise from true north, in [0, 2π) (the compass convention, not the
    vehicle frame). lat/lon/alt are None when quality is "none". Sigmas come from GST (1σ, m).
    """

    quality: str  # none | single | dgps | rtk-float | rtk-fixed | dead-reckoning (from GGA)
    lat_deg: Latitude | None = None
    lon_deg: Longitude | None = None
    alt_m: float | None = None  # above mean sea level (GGA/GNS)
    geoid_sep_m: float | None = None  # ellipsoid height = alt_m + geoid_sep_m
    time: str | None = None
    time_ns: int | None = None
    satellites: Count | None = None
    hdop: NonNegative | None = None
    lat_sigma_m: NonNegative | None = None
    lon_sigma_m: NonNegative | None = None
    alt_sigma_m: NonNegative | None = None
    speed_mps: NonNegative | None = None
    course_rad: float | None = None  # course over ground (RMC/VTG), clockwise from true north
    heading_rad: float | None = None  # true heading (HDT/THS), clockwise from true north
    dgps_age_s: NonNegative | None = None
    sentences: list[str] = msgspec.field(default_factory=list)  # sentence types of the epoch
