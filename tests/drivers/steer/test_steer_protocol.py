"""The AgOpenGPS steer protocol codec: the issue's worked example, roundtrips, resync after garbage."""
from __future__ import annotations

import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rowpilot.drivers.steer import protocol
from rowpilot.drivers.steer.protocol import (FromAutoSteer, ParserState, SteerData, Unknown, encode_cmd,
                                             encode_steer_data, parse, stop_frame)

WORKED = bytes.fromhex("80 81 7F FE 08 32 00 01 BB FE 7A 00 00 EB")


def test_worked_example_from_the_issue_encodes_exactly():
    # 5 km/h, steer on, -3.25 deg, cross-track -10 cm (wire convention: + = right)
    assert encode_steer_data(5.0, True, -3.25, -10.0) == WORKED


def test_worked_example_from_a_vehicle_frame_command():
    # the same frame from rowpilot's convention (+ = left): 3.25 deg left, 10 cm left of the line
    assert encode_cmd(math.radians(3.25), 5.0 / 3.6, True, 0.10) == WORKED


def test_worked_example_decodes_back():
    _, (msg,), counts = parse(ParserState(), WORKED)
    assert msg == SteerData(speed_kmh=5.0, steer_on=True, status=1, steer_angle_deg=-3.25, xte_cm=-10.0, sections=0)
    assert msg.steer_angle_rad == pytest.approx(math.radians(3.25))
    assert msg.xte_m == pytest.approx(0.10) and msg.speed_mps == pytest.approx(5.0 / 3.6)
    assert counts.frames == 1 and counts.bad_checksum == 0 and counts.skipped_bytes == 0


def test_checksum_is_the_sum_from_the_source_byte():
    assert sum(WORKED[2:-1]) % 256 == WORKED[-1] == 0xEB
    assert protocol.checksum(WORKED[:-1]) == 0xEB


def test_stop_frame_is_steer_off_speed_zero_no_line():
    _, (msg,), _ = parse(ParserState(), stop_frame())
    assert (msg.speed_kmh, msg.steer_on, msg.steer_angle_deg, msg.xte_cm) == (0.0, False, 0.0, None)
    assert stop_frame()[10] == 255  # xte byte: no line


def test_values_saturate_instead_of_wrapping():
    _, (msg,), _ = parse(ParserState(), encode_steer_data(1e6, True, 400.0, 900.0))
    assert msg.speed_kmh == 6553.5 and msg.steer_angle_deg == 327.67 and msg.xte_cm == 254.0
    _, (msg,), _ = parse(ParserState(), encode_steer_data(-3.0, True, -400.0, -900.0))
    assert msg.speed_kmh == 0.0 and msg.steer_angle_deg == -327.68 and msg.xte_cm == -254.0
    with pytest.raises(ValueError, match="finite"):
        encode_steer_data(float("nan"), True, 0.0, None)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(speed=st.floats(0, 6553.5), on=st.booleans(), angle=st.floats(-327.68, 327.67),
       xte=st.one_of(st.none(), st.floats(-254, 254)))
def test_encode_decode_roundtrip_to_the_wire_resolution(speed, on, angle, xte):
    _, (msg,), _ = parse(ParserState(), encode_steer_data(speed, on, angle, xte))
    assert abs(msg.speed_kmh - speed) <= 0.05 + 1e-9
    assert abs(msg.steer_angle_deg - angle) <= 0.005 + 1e-9
    assert msg.steer_on == on
    if xte is None:
        assert msg.xte_cm is None
    else:
        assert abs(msg.xte_cm - xte) <= 1.0 + 1e-9  # 2 cm counts


def _from_autosteer(angle_x100: int, heading_x10: int, roll_x10: int, switch: int, pwm: int) -> bytes:
    payload = (angle_x100.to_bytes(2, "little", signed=True) + heading_x10.to_bytes(2, "little", signed=True)
               + roll_x10.to_bytes(2, "little", signed=True) + bytes((switch, pwm)))
    return protocol.frame(protocol.PGN_FROM_AUTOSTEER, payload, source=0x7F)


def test_pgn253_from_autosteer_decodes_per_the_table():
    raw = _from_autosteer(-1234, 2705, -35, 0b010, 87)
    assert raw[:5] == bytes.fromhex("80 81 7F FD 08") and raw[-1] == sum(raw[2:-1]) % 256
    _, (msg,), _ = parse(ParserState(), raw)
    assert msg == FromAutoSteer(actual_steer_angle_deg=-12.34, heading_deg=270.5, roll_deg=-3.5,
                                switch_byte=2, pwm=87)
    assert msg.actual_steer_angle_rad == pytest.approx(math.radians(12.34))  # 12.34 deg left
    _, (msg,), _ = parse(ParserState(), _from_autosteer(0, 9999, 8888, 0, 0))
    assert msg.heading_deg is None and msg.roll_deg is None


def test_garbage_between_frames_is_skipped_and_every_frame_recovered():
    rng = random.Random(8)
    frames = [encode_steer_data(rng.uniform(0, 20), rng.random() < 0.5, rng.uniform(-30, 30), rng.uniform(-200, 200))
              for _ in range(50)] + [_from_autosteer(100, 9999, 8888, 1, 10)]
    stream = bytearray()
    for f in frames:
        junk = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 20)))
        # headers inside the junk, some with plausible lengths, to tempt a false frame
        if rng.random() < 0.5:
            junk += b"\x80\x81\x7f\xfe\x08" + bytes(rng.randrange(256) for _ in range(3))
        stream += junk + f
    # feed in random chunks, as a serial port delivers
    state, out, total = ParserState(), [], protocol.ParseCounts()
    i = 0
    while i < len(stream):
        n = rng.randrange(1, 30)
        state, got, counts = parse(state, bytes(stream[i:i + n]))
        out += got
        total = total + counts
        i += n
    decoded = [o for o in out if not isinstance(o, Unknown)]
    expect = [parse(ParserState(), f)[1][0] for f in frames]
    assert decoded == expect
    assert total.bad_checksum > 0 and total.skipped_bytes > 0


def test_a_frame_split_across_reads_is_held_until_complete():
    state, out, _ = parse(ParserState(), WORKED[:7])
    assert out == [] and state.pending == WORKED[:7]
    state, out, _ = parse(state, WORKED[7:])
    assert len(out) == 1 and state.pending == b""


def test_pgn253_encoders_match_the_table_layout():
    assert protocol.encode_from_autosteer(-12.34, 270.5, -3.5, 0b010, 87) == _from_autosteer(-1234, 2705, -35, 2, 87)
    raw = protocol.encode_status(math.radians(4.5), pwm=30)  # 4.5 deg left, as a simulated module
    _, (msg,), _ = parse(ParserState(), raw)
    assert msg.actual_steer_angle_deg == -4.5 and msg.heading_deg is None and msg.roll_deg is None
    assert msg.actual_steer_angle_rad == pytest.approx(math.radians(4.5), abs=1e-4) and msg.pwm == 30
