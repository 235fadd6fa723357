"""Edge cases of the NMEA decoder, each with hand-made sentences (checksums computed, not typed)."""
from __future__ import annotations

import math
import struct
from pathlib import Path

import pytest

from rowpilot.drivers.gnss import nmea
from rowpilot.drivers.gnss.nmea import framing, sentences
from rowpilot.drivers.gnss.nmea import NmeaParams, decode_bytes

DATA = Path(__file__).resolve().parents[3] / ".." / "shared" / "data"
F9P = DATA / "nmea" / "nmea_navsat_driver" / "f9p-rtk-fixed.log"


def s(body: str) -> bytes:
    """'GPGGA,...' -> b'$GPGGA,...*hh\\r\\n' with its checksum."""
    return f"${body}*{sentences.checksum(body.encode()):02X}\r\n".encode()


GGA = "GPGGA,123519.00,4807.038123,N,01131.000456,E,{q},08,0.9,545.4,M,46.9,M,,"
RMC = "GPRMC,123519.00,A,4807.038123,N,01131.000456,E,022.4,084.4,230394,003.1,W,A"


def test_gga_quality_sets_the_rtk_state():
    got = {}
    for q, name in [(0, "none"), (1, "single"), (2, "dgps"), (4, "rtk-fixed"), (5, "rtk-float"),
                    (6, "dead-reckoning")]:
        (fix,), _ = decode_bytes(s(GGA.format(q=q)))
        got[q] = fix.quality
        assert fix.quality == name
        assert (fix.lat_deg is None) == (name == "none")
    (fix,), _ = decode_bytes(s(GGA.format(q=4)))
    assert fix.lat_deg == pytest.approx(48 + 7.038123 / 60, abs=1e-12)
    assert fix.lon_deg == pytest.approx(11 + 31.000456 / 60, abs=1e-12)
    assert fix.alt_m == 545.4 and fix.geoid_sep_m == 46.9 and fix.satellites == 8 and fix.hdop == 0.9
    assert fix.time is None  # GGA alone: no date known


def test_rmc_mode_does_not_override_gga_quality():
    # RMC says "A" (autonomous) but GGA says RTK fixed: the issue says trust GGA
    fixes, _ = decode_bytes(s(GGA.format(q=4)) + s(RMC))
    (fix,) = fixes
    assert fix.quality == "rtk-fixed"
    assert fix.time == "1994-03-23T12:35:19.000Z"
    assert fix.speed_mps == pytest.approx(22.4 * 1852 / 3600)
    assert fix.course_deg == pytest.approx(84.4)


def test_talker_is_ignored():
    for talker in ("GP", "GN", "GL", "GA", "GB", "BD", "GQ", "IN"):
        body = GGA.format(q=1).replace("GPGGA", talker + "GGA")
        (fix,), counts = decode_bytes(s(body))
        assert fix.quality == "single" and counts["accepted"] == 1


def test_bad_and_missing_checksums_are_counted_and_dropped():
    good = s(GGA.format(q=1))
    bad = good.replace(b"*", b"*0").replace(good[-4:-2], b"")  # wrong digits
    bad = b"$" + GGA.format(q=1).encode() + b"*00\r\n"
    none = b"$" + GGA.format(q=1).replace("123519", "123520").encode() + b"\r\n"
    fixes, counts = decode_bytes(bad + none + good)
    assert counts["bad_checksum"] == 1 and counts["no_checksum"] == 1
    assert len(fixes) == 1 and fixes[0].tod_us == (12 * 3600 + 35 * 60 + 19) * 1_000_000
    fixes, counts = decode_bytes(none, NmeaParams(require_checksum=False))
    assert len(fixes) == 1 and counts["no_checksum"] == 0


def test_sentences_glued_without_crlf():
    a = s(GGA.format(q=4)).rstrip(b"\r\n")
    b = s(RMC).rstrip(b"\r\n")
    fixes, counts = decode_bytes(a + b)
    assert len(fixes) == 1 and fixes[0].sentences == ("GGA", "RMC") and counts["accepted"] == 2


def test_truncated_line_is_dropped_and_the_next_sentence_survives():
    cut = s(GGA.format(q=4))[:40]  # no checksum, then the next sentence glued on
    fixes, counts = decode_bytes(cut + s(RMC))
    assert counts["truncated"] == 1
    assert len(fixes) == 1 and fixes[0].sentences == ("RMC",) and fixes[0].quality == "single"
    # cut by the end of the input
    fixes, counts = decode_bytes(s(RMC) + cut)
    assert counts["truncated"] == 1 and len(fixes) == 1


def test_binary_frames_interleaved_are_skipped_even_with_a_dollar_inside():
    payload = b"$GPGGA,junk*00" + bytes(range(0, 40))  # a '$' inside the binary payload
    ubx = b"\xb5\x62\x01\x07" + struct.pack("<H", len(payload)) + payload
    ck_a = ck_b = 0
    for x in ubx[2:]:
        ck_a = (ck_a + x) & 0xFF
        ck_b = (ck_b + ck_a) & 0xFF
    ubx += bytes((ck_a, ck_b))
    rtcm_payload = b"\x3e\xd0$GPRMC,x*11" + bytes(10)
    rtcm = b"\xd3" + struct.pack(">H", len(rtcm_payload)) + rtcm_payload
    rtcm += framing._crc24q(rtcm).to_bytes(3, "big")
    fixes, counts = decode_bytes(s(GGA.format(q=4)) + ubx + rtcm + s(RMC))
    assert counts["binary_frames"] == 2
    assert counts["bad_checksum"] == 0 and counts["truncated"] == 0
    assert len(fixes) == 1 and fixes[0].sentences == ("GGA", "RMC")


def test_crc24q_known_vector():
    # RTCM 3 message 1005 from the RTCM 10403 example: D3 00 13 3E D7 D3 02 02 98 0E DE EF 34 B4 BD
    # 62 AC 09 41 98 6F 33 36 0B 98 (CRC 36 0B 98)
    frame = bytes.fromhex("D300133ED7D30202980EDEEF34B4BD62AC0941986F33360B98")
    assert framing._crc24q(frame[:-3]) == int.from_bytes(frame[-3:], "big")


def test_long_high_precision_sentence_is_accepted_and_oversize_is_counted():
    body = "GNGGA,092542.00,4846.40086661234,N,00854.72490961234,E,4,12,0.47,419.166,M,47.535,M,0.0,0000"
    raw = s(body)
    assert len(raw) > 82
    (fix,), _ = decode_bytes(raw)
    assert fix.lat_deg == pytest.approx(48 + 46.40086661234 / 60, abs=1e-13)
    huge = s("GPTXT," + "A" * 400)
    fixes, counts = decode_bytes(huge + raw)
    assert counts["oversize"] == 1 and len(fixes) == 1


def test_empty_fields_give_none_not_zero():
    (fix,), _ = decode_bytes(s("GPGGA,123519.00,4807.038,N,01131.000,E,1,,,,,,,,"))
    assert fix.satellites is None and fix.hdop is None and fix.alt_m is None and fix.quality == "single"
    fixes, counts = decode_bytes(s("GPGGA,123520.00,,,,,0,00,99.99,,,,,,"))
    assert fixes[0].quality == "none" and fixes[0].lat_deg is None


def test_bad_field_is_counted_and_does_not_stop_the_stream():
    fixes, counts = decode_bytes(s("GPGGA,123519.00,4860.000,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")
                                 + s("GPGGA,123520.00,48x7.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")
                                 + s(GGA.format(q=1).replace("123519", "123521")))
    assert counts["bad_field"] == 2 and len(fixes) == 1


def test_leap_second_60_is_kept_in_the_iso_time():
    zda = s("GPZDA,235960.00,31,12,2016,00,00")
    gga = s("GPGGA,235960.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")
    gga2 = s("GPGGA,000000.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")
    fixes, _ = decode_bytes(zda + gga + gga2)
    assert [f.time for f in fixes] == ["2016-12-31T23:59:60.000Z", "2017-01-01T00:00:00.000Z"]
    # POSIX time folds the leap second onto the next second
    assert fixes[0].time_ns == fixes[1].time_ns == 1483228800 * 10**9


def test_midnight_rollover_steps_the_date_for_gga_only_epochs():
    rmc = s("GPRMC,235959.50,A,4807.038,N,01131.000,E,0.0,0.0,311299,,,A")
    gga = s("GPGGA,235959.50,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")
    after = s("GPGGA,000000.50,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")
    fixes, _ = decode_bytes(rmc + gga + after)
    assert [f.time for f in fixes] == ["1999-12-31T23:59:59.500Z", "2000-01-01T00:00:00.500Z"]
    assert fixes[1].time_ns - fixes[0].time_ns == 1_000_000_000


def test_week_rollover_moves_a_wrapped_date_on_by_1024_weeks():
    # a receiver with the 10-bit week bug in April 2019 reports August 1999
    rmc = s("GPRMC,120000.00,A,4807.038,N,01131.000,E,0.0,0.0,220899,,,A")
    (fix,), _ = decode_bytes(rmc, NmeaParams(rollover_pivot="2010-01-01"))
    assert fix.time == "2019-04-07T12:00:00.000Z"
    (fix,), _ = decode_bytes(rmc)
    assert fix.time == "1999-08-22T12:00:00.000Z"


def test_receiver_sending_only_gns_gll_zda():
    gns = s("GNGNS,101010.00,4807.0381,N,01131.0004,E,RRN,20,0.6,540.1,46.9,1.0,0000,V")
    gll = s("GNGLL,4807.0381,N,01131.0004,E,101010.00,A,R")
    zda = s("GNZDA,101010.00,05,06,2024,00,00")
    (fix,), _ = decode_bytes(gns + gll + zda)
    assert fix.quality == "rtk-fixed"  # best of GNS's per-constellation modes
    assert fix.time == "2024-06-05T10:10:10.000Z"
    assert fix.alt_m == 540.1 and fix.satellites == 20 and fix.hdop == 0.6
    (fix,), _ = decode_bytes(gll + zda)
    assert fix.quality == "rtk-fixed" and fix.lat_deg == pytest.approx(48 + 7.0381 / 60)


def test_gst_sigmas_vtg_speed_and_true_heading_join_their_epoch():
    data = (s(GGA.format(q=4)) + s("GPVTG,054.7,T,034.4,M,005.5,N,010.2,K,D")
            + s("GPGST,123519.00,0.006,0.023,0.020,273.6,0.021,0.018,0.035") + s("GPHDT,274.07,T"))
    (fix,), _ = decode_bytes(data)
    assert (fix.lat_sigma_m, fix.lon_sigma_m, fix.alt_sigma_m) == (0.021, 0.018, 0.035)
    assert fix.speed_mps == pytest.approx(10.2 / 3.6) and fix.course_deg == 54.7
    assert fix.heading_deg == 274.07
    (fix,), _ = decode_bytes(s(GGA.format(q=4)) + s("GNTHS,123.4,A"))
    assert fix.heading_deg == 123.4
    (fix,), _ = decode_bytes(s(GGA.format(q=4)) + s("GNTHS,123.4,V"))
    assert fix.heading_deg is None  # V: not valid


def test_nmea15_vtg_without_unit_letters():
    (fix,), _ = decode_bytes(s(GGA.format(q=1)) + s("GPVTG,054.7,034.4,005.5,010.2"))
    assert fix.course_deg == 54.7 and fix.speed_mps == pytest.approx(10.2 / 3.6)


def test_a_fix_quality_without_coordinates_is_no_position():
    # a GGA claiming a fix with empty coordinates: quality "none", never "single" without a position
    (fix,), _ = decode_bytes(s("GPGGA,123519.00,,,,,1,08,0.9,545.4,M,46.9,M,,"))
    assert fix.quality == "none" and fix.lat_deg is None and fix.alt_m is None and fix.satellites == 8


def test_gga_without_time_after_fix_loss_does_not_spoil_the_epoch_before():
    fixes, counts = decode_bytes(s(GGA.format(q=1)) + s("GPGGA,,,,,,0,,,,,,,,"))
    assert fixes[0].quality == "single" and counts["orphan"] == 1


def test_precise_position_prefers_more_decimals_last_prefers_later():
    gga = s("GPGGA,123519.00,4807.03812,N,01131.00046,E,1,08,0.9,545.4,M,46.9,M,,")
    rmc = s("GPRMC,123519.00,A,4807.0381,N,01131.0005,E,0.0,0.0,230394,,,A")
    (p,), _ = decode_bytes(gga + rmc)
    (last,), _ = decode_bytes(gga + rmc, NmeaParams(position="last"))
    assert p.lat_deg == pytest.approx(48 + 7.03812 / 60, abs=1e-12)
    assert last.lat_deg == pytest.approx(48 + 7.0381 / 60, abs=1e-12)


def _deg(minutes: str) -> float:
    return 52 + float(minutes) / 60


def _zeus_like() -> bytes:
    """Like gpsd's bundg_zeus_9.log: GGA/GLL of T, RMC/ZDA of T+1 first; then GLL T sent before GGA T."""
    def gga(t, m):
        return s(f"GPGGA,{t},52{m},N,00518.8172,E,1,12,0.60,-4,M,46.8,M,,")

    def gll(t, m):
        return s(f"GPGLL,52{m},N,00518.8172,E,{t},A,A")

    def rmc(t, m):
        return s(f"GPRMC,{t},A,52{m},N,00518.8172,E,5.6,230.5,200818,1.4,E,A")

    def zda(t):
        return s(f"GPZDA,{t},20,08,2018,-01,00")

    return b"".join([
        gga("100001", "01.0001"), gll("100001", "01.0001"),
        rmc("100002", "01.0001"), zda("100002"), gga("100002", "01.0002"), gll("100002", "01.0002"),
        # from here the GLL stamped T comes right after GGA T-1, with its position
        gll("100003", "01.0002"), rmc("100003", "01.0002"), zda("100003"), gga("100003", "01.0003"),
        gll("100004", "01.0003"), rmc("100004", "01.0003"), zda("100004"), gga("100004", "01.0004"),
        # a ZDA (no cycle continuer) starts 100005: GGA, the sentence before it, becomes an ender too
        zda("100005"), gga("100005", "01.0005"), rmc("100005", "01.0006"),
    ])


def test_gpsd_epochs_end_at_gpsds_last_report_time_epochs_take_every_sentence():
    time_mode, _ = decode_bytes(_zeus_like(), NmeaParams(position="last"))
    gpsd_mode, _ = decode_bytes(_zeus_like(), NmeaParams(position="last", epoch="gpsd"))
    seconds = [36001, 36002, 36003, 36004, 36005]
    assert [f.tod_us // 10**6 for f in time_mode] == [f.tod_us // 10**6 for f in gpsd_mode] == seconds
    # ours: the last position stamped T (GGA T; RMC after it at 10:00:05)
    assert [f.lat_deg for f in time_mode] == pytest.approx(
        [_deg("01.0001"), _deg("01.0002"), _deg("01.0003"), _deg("01.0004"), _deg("01.0006")], abs=1e-12)
    # gpsd: tagged GLL as cycle ender at RMC 10:00:02, reports at each GLL; GLL is a cycle
    # continuer, so starting 10:00:04 it does not make GGA an ender; the ZDA at 10:00:05 does
    assert [f.lat_deg for f in gpsd_mode] == pytest.approx(
        [_deg("01.0001"), _deg("01.0002"), _deg("01.0002"), _deg("01.0003"), _deg("01.0005")], abs=1e-12)
    assert [f.sentences for f in gpsd_mode][2:] == [("GLL",), ("GLL",), ("ZDA", "GGA")]


def test_gpsd_epoch_reported_before_its_position_is_an_epoch_without_position():
    rmc = "GPRMC,{},A,5201.0001,N,00518.8172,E,5.6,230.5,200818,1.4,E,A"
    data = b"".join([s("GPZDA,100001,20,08,2018,-01,00"), s(rmc.format("100002")),  # ZDA: ender
                     s("GPZDA,100003,20,08,2018,-01,00"),  # reported at once, ...
                     s("GPGLL,5201.0003,N,00518.8172,E,100003,A,A")])  # ... before its position
    time_mode, _ = decode_bytes(data, NmeaParams(position="last"))
    gpsd_mode, _ = decode_bytes(data, NmeaParams(position="last", epoch="gpsd"))
    assert [f.time for f in gpsd_mode] == [f.time for f in time_mode]  # the same epochs
    assert time_mode[-1].lat_deg == pytest.approx(_deg("01.0003"), abs=1e-12)
    assert gpsd_mode[-1].quality == "none" and gpsd_mode[-1].lat_deg is None
    assert gpsd_mode[-1].sentences == ("ZDA",)


def test_gpsd_epochs_after_a_void_rmc_report_every_position_like_time_epochs():
    tail = s("GPGLL,5201.0007,N,00518.8172,E,100006,A,A") + s(
        "GPRMC,100006,A,5201.0008,N,00518.8172,E,5.6,230.5,200818,1.4,E,A")
    reliable, _ = decode_bytes(_zeus_like() + tail, NmeaParams(position="last", epoch="gpsd"))
    assert reliable[-1].lat_deg == pytest.approx(_deg("01.0007"), abs=1e-12)  # reported at GLL only
    # "No time available. That breaks cycle end detector": gpsd then reports at every position
    void, _ = decode_bytes(_zeus_like() + s("GPRMC,,V,,,,,,,,,,N") + tail,
                           NmeaParams(position="last", epoch="gpsd"))
    assert void[-1].lat_deg == pytest.approx(_deg("01.0008"), abs=1e-12)


@pytest.mark.skipif(not F9P.is_file(), reason=f"no {F9P} (../shared/data/nmea/nmea_navsat_driver)")
@pytest.mark.parametrize("chunk", [1, 7, 82, 4096])
def test_streaming_in_chunks_equals_decoding_at_once(chunk):
    data = F9P.read_bytes()
    whole, whole_counts = decode_bytes(data)
    dec, fixes = nmea.Decoder(), []
    for i in range(0, len(data), chunk):
        dec, out = nmea.feed(dec, data[i:i + chunk], NmeaParams())
        fixes += out
    dec, out = nmea.feed(dec, b"", NmeaParams(), final=True)
    assert fixes + out == whole and dec.counts == whole_counts


def test_idle_flush_hands_out_the_epoch_at_once_and_counts_late_sentences():
    dec = nmea.Decoder()
    dec, out = nmea.feed(dec, s(GGA.format(q=4)), NmeaParams())
    assert out == []  # the epoch might go on
    dec, out = nmea.feed(dec, b"", NmeaParams(), idle=True)
    assert len(out) == 1 and out[0].quality == "rtk-fixed"
    dec, out = nmea.feed(dec, s(RMC), NmeaParams(), final=True)  # same time, after the flush
    assert out == [] and dec.counts["late"] == 1


def test_params_reject_bad_values_with_the_field_name():
    with pytest.raises(ValueError, match="position"):
        NmeaParams(position="best")
    with pytest.raises(ValueError, match="epoch: expected 'time' or 'gpsd', found 'cycle'"):
        NmeaParams(epoch="cycle")
    with pytest.raises(ValueError, match="max_sentence_bytes"):
        NmeaParams(max_sentence_bytes=40)
    with pytest.raises(ValueError, match=r"rollover_pivot: expected an ISO date \(YYYY-MM-DD\), found '2019-13-01'"):
        NmeaParams(rollover_pivot="2019-13-01")


def test_course_and_heading_convert_to_radians_in_the_message():
    from rowpilot.drivers.gnss.source import to_message
    (fix,), _ = decode_bytes(s(GGA.format(q=4)) + s("GPHDT,270.0,T") + s(RMC))
    msg = to_message(fix, 5)
    assert msg.heading_rad == pytest.approx(math.radians(270.0))
    assert msg.course_rad == pytest.approx(math.radians(84.4))
    assert msg.stamp_ns == 5 and msg.quality == "rtk-fixed" and msg.sentences == ["GGA", "HDT", "RMC"]


def test_dates_at_the_ends_of_the_calendar_do_not_crash():
    zda = s("GPZDA,235959.00,31,12,9999,00,00")
    gga = s("GPGGA,000001.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")
    fixes, _ = decode_bytes(s("GPGGA,235959.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,") + zda + gga)
    assert [f.time for f in fixes] == ["9999-12-31T23:59:59.000Z", None]
    (fix,), _ = decode_bytes(s("GPRMC,120000.00,A,4807.038,N,01131.000,E,0.0,0.0,010190,,,A"),
                             NmeaParams(rollover_pivot="9999-01-01"))
    assert fix.time.startswith("9997-")  # 1990 moved on 1024 weeks at a time, as far as the calendar goes
