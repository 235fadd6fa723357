"""The AgOpenGPS steering-module serial protocol: PGN 254 "Steer Data" out, PGN 253 "From AutoSteer" in.

Built from the published message table (AgOpenGPS Boards, PGN.md, "Steer Module") and the
AgOpenGPS autosteer firmware that implements it. Every frame is

    0x80 0x81 | source | PGN | length | payload (length bytes) | checksum

with the checksum the sum of the bytes from `source` to the last payload byte, mod 256.

PGN 254 Steer Data (source 0x7F, AgOpenGPS), length 8:
    speed        u16 LE   km/h × 10
    status       u8       bit 0 = steer on (guidance status)
    steer angle  i16 LE   degrees × 100, positive = right
    xte          u8       cross-track error in 2 cm counts, offset 127 (255 = no line); positive = right
    sc1to8, sc9to16       section bytes (we send 0)
PGN 253 From AutoSteer (the module; the firmware sends source 0x7F, the table lists 0x7E), length 8:
    actual angle i16 LE   degrees × 100, positive = right
    heading      i16 LE   degrees × 10 (IMU), 9999 = none
    roll         i16 LE   degrees × 10 (IMU), 8888 = none
    switch       u8       bit 0 work switch, bit 1 steer switch, bit 2 remote
    pwm          u8       motor PWM being applied

Worked example (issue 8): 5 km/h, steer on, −3.25°, xte −10 cm →
`80 81 7F FE 08 32 00 01 BB FE 7A 00 00 EB`.

AgOpenGPS counts angles and cross-track error positive to the right; rowpilot's vehicle frame counts
them positive to the left. `encode_cmd` and the `*_rad` / `*_m` properties convert between the two; `encode_steer_data`
and `SteerData` speak the wire's own units. Pure functions: no serial port, no clock.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass

HEADER = b"\x80\x81"
SRC_AOG = 0x7F
PGN_STEER_DATA = 0xFE  # 254
PGN_FROM_AUTOSTEER = 0xFD  # 253
XTE_NO_LINE = 255
XTE_OFFSET = 127
HEADING_NONE = 9999
ROLL_NONE = 8888
MAX_PAYLOAD = 64  # longest PGN we will wait for when resynchronising (AgOpenGPS PGNs are <= 16)

_STEER = struct.Struct("<HBhBBB")  # speed, status, angle, xte, sc1to8, sc9to16
_FROM = struct.Struct("<hhhBB")  # actual angle, heading, roll, switch, pwm


def checksum(frame_wo_crc: bytes) -> int:
    """Sum of the bytes from the source byte (index 2) to the end, mod 256."""
    return sum(frame_wo_crc[2:]) & 0xFF


def frame(pgn: int, payload: bytes, source: int = SRC_AOG) -> bytes:
    """One AgOpenGPS frame around a payload."""
    if len(payload) > 255:
        raise ValueError(f"AgOpenGPS payload of {len(payload)} bytes; at most 255 fit the length byte")
    body = HEADER + bytes((source, pgn, len(payload))) + payload
    return body + bytes((checksum(body),))


def _clamp(v: int, lo: int, hi: int) -> int:
    return lo if v < lo else hi if v > hi else v


def encode_steer_data(speed_kmh: float, steer_on: bool, steer_angle_deg: float,
                      xte_cm: float | None, sections: int = 0) -> bytes:
    """PGN 254 in wire units: km/h, degrees (+ right), cross-track cm (+ right) or None for no line.

    Out-of-range values saturate (speed to 0..6553.5 km/h, angle to ±327.67°, xte to ±254 cm)
    rather than wrap: a wrapped angle would steer the wrong way.
    """
    if not (math.isfinite(speed_kmh) and math.isfinite(steer_angle_deg)):
        raise ValueError(f"steer data must be finite, found speed {speed_kmh} km/h, angle {steer_angle_deg}°")
    speed = _clamp(round(speed_kmh * 10.0), 0, 0xFFFF)
    angle = _clamp(round(steer_angle_deg * 100.0), -0x8000, 0x7FFF)
    if xte_cm is None or not math.isfinite(xte_cm):
        xte = XTE_NO_LINE
    else:
        xte = _clamp(round(xte_cm / 2.0) + XTE_OFFSET, 0, 254)
    payload = _STEER.pack(speed, 1 if steer_on else 0, angle, xte, sections & 0xFF, (sections >> 8) & 0xFF)
    return frame(PGN_STEER_DATA, payload)


def encode_cmd(steer_angle_rad: float, speed_mps: float, steer_on: bool, xte_m: float | None) -> bytes:
    """PGN 254 from vehicle-frame values (angle and xte + = left, as `SteerCmd`)."""
    return encode_steer_data(speed_mps * 3.6, steer_on, -math.degrees(steer_angle_rad),
                             None if xte_m is None else -xte_m * 100.0)


def encode_from_autosteer(actual_steer_angle_deg: float, heading_deg: float | None = None,
                          roll_deg: float | None = None, switch_byte: int = 0, pwm: int = 0) -> bytes:
    """PGN 253 as a steering module sends it, in wire units (angle + = right; None = no IMU)."""
    angle = _clamp(round(actual_steer_angle_deg * 100.0), -0x8000, 0x7FFF)
    heading = HEADING_NONE if heading_deg is None else _clamp(round(heading_deg * 10.0), -0x8000, 0x7FFF)
    roll = ROLL_NONE if roll_deg is None else _clamp(round(roll_deg * 10.0), -0x8000, 0x7FFF)
    return frame(PGN_FROM_AUTOSTEER, _FROM.pack(angle, heading, roll, switch_byte & 0xFF, _clamp(int(pwm), 0, 255)))


def encode_status(actual_steer_angle_rad: float, switch_byte: int = 0b010, pwm: int = 0) -> bytes:
    """PGN 253 from a vehicle-frame actual angle (+ = left), no IMU: what a simulated module sends."""
    return encode_from_autosteer(-math.degrees(actual_steer_angle_rad), None, None, switch_byte, pwm)


def stop_frame() -> bytes:
    """Steer off, speed 0, no line: what the watchdog and the shutdown send."""
    return encode_steer_data(0.0, False, 0.0, None)


@dataclass(frozen=True)
class SteerData:
    """A decoded PGN 254, in wire units (+ right)."""

    speed_kmh: float
    steer_on: bool
    status: int
    steer_angle_deg: float
    xte_cm: float | None
    sections: int

    @property
    def steer_angle_rad(self) -> float:
        """Vehicle frame, + = left."""
        return -math.radians(self.steer_angle_deg)

    @property
    def speed_mps(self) -> float:
        return self.speed_kmh / 3.6

    @property
    def xte_m(self) -> float | None:
        """Vehicle frame, + = left of the line."""
        return None if self.xte_cm is None else -self.xte_cm / 100.0


@dataclass(frozen=True)
class FromAutoSteer:
    """A decoded PGN 253, in wire units (+ right); None where the module sends its no-value code."""

    actual_steer_angle_deg: float
    heading_deg: float | None
    roll_deg: float | None
    switch_byte: int
    pwm: int

    @property
    def actual_steer_angle_rad(self) -> float:
        return -math.radians(self.actual_steer_angle_deg)


@dataclass(frozen=True)
class Unknown:
    """A frame with a good checksum but a PGN (or length) we do not decode."""

    source: int
    pgn: int
    payload: bytes


def decode_payload(source: int, pgn: int, payload: bytes) -> SteerData | FromAutoSteer | Unknown:
    if pgn == PGN_STEER_DATA and len(payload) == 8:
        speed, status, angle, xte, sc1, sc2 = _STEER.unpack(payload)
        return SteerData(speed / 10.0, bool(status & 1), status, angle / 100.0,
                         None if xte == XTE_NO_LINE else (xte - XTE_OFFSET) * 2.0, sc1 | (sc2 << 8))
    if pgn == PGN_FROM_AUTOSTEER and len(payload) == 8:
        angle, heading, roll, switch, pwm = _FROM.unpack(payload)
        return FromAutoSteer(angle / 100.0, None if heading == HEADING_NONE else heading / 10.0,
                             None if roll == ROLL_NONE else roll / 10.0, switch, pwm)
    return Unknown(source, pgn, bytes(payload))


@dataclass(frozen=True)
class ParserState:
    pending: bytes = b""


@dataclass(frozen=True)
class ParseCounts:
    frames: int = 0
    bad_checksum: int = 0
    skipped_bytes: int = 0

    def __add__(self, other: "ParseCounts") -> "ParseCounts":
        return ParseCounts(self.frames + other.frames, self.bad_checksum + other.bad_checksum,
                           self.skipped_bytes + other.skipped_bytes)


def parse(state: ParserState, data: bytes) -> tuple[ParserState, list, ParseCounts]:
    """Bytes from the line -> decoded frames, resynchronising on 0x80 0x81 after garbage.

    A frame whose checksum fails is dropped and the search resumes one byte after its header, so a
    0x80 0x81 inside garbage cannot hide the real frame that follows.
    Returns (state, [SteerData | FromAutoSteer | Unknown], counts of this call).
    """
    buf = state.pending + bytes(data)
    out: list = []
    frames = bad = skipped = 0
    i, n = 0, len(buf)
    while True:
        j = buf.find(HEADER, i)
        if j < 0:
            # keep a trailing 0x80: it may be the first half of the next header
            keep = n - 1 if n > i and buf[-1] == 0x80 else n
            skipped += keep - i
            i = keep
            break
        skipped += j - i
        i = j
        if n - i < 5:
            break
        length = buf[i + 4]
        if length > MAX_PAYLOAD:
            bad += 1
            i += 1
            continue
        total = 5 + length + 1
        if n - i < total:
            break
        body = buf[i:i + total - 1]
        if checksum(body) != buf[i + total - 1]:
            bad += 1
            i += 1
            continue
        out.append(decode_payload(buf[i + 2], buf[i + 3], buf[i + 5:i + total - 1]))
        frames += 1
        i += total
    return ParserState(buf[i:]), out, ParseCounts(frames, bad, skipped)
