"""Fuzzing the NMEA decoder with hypothesis: random bytes and mutated real logs.

Properties, all of which a bug can break:
- nothing raises, whatever the bytes;
- every fix is sane: a known quality, lat in [-90, 90], lon in [-180, 180], a position exactly when
  the quality is not "none", an ISO time that parses (or None);
- the counters account for every framed sentence;
- cutting the stream into arbitrary chunks gives the same fixes as decoding it at once;
- edits to a real log never invent a position: every fix's position is one that a checksum-valid
  sentence carries;
- both epoch modes (ours, "time", and gpsd's cycle-ender rule, "gpsd") hold all of these, and
  hand out the same epochs.
Example counts are bounded so the file runs in a few seconds.
"""
from __future__ import annotations

import datetime as dt
import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rowpilot.drivers.gnss import nmea
from rowpilot.drivers.gnss.nmea import sentences
from rowpilot.drivers.gnss.nmea import NmeaParams, decode_bytes
from rowpilot.messages.gnss import QUALITIES

DATA = Path(__file__).resolve().parents[3] / ".." / "shared" / "data"
LOGS = [DATA / "nmea" / "nmea_navsat_driver" / "f9p-rtk-fixed.log",
        DATA / "nmea" / "gpsd" / "ublox-zed-f9t-ubx_nmea_l5.log",  # UBX interleaved
        DATA / "nmea" / "gpsd" / "st-teseo-liv4f.log",  # "$$" doubled starts
        DATA / "nmea" / "gpsd" / "nmea-fuzzy-cases.log"]
have_logs = all(p.is_file() for p in LOGS)
needs_logs = pytest.mark.skipif(not have_logs, reason=f"no NMEA logs in {DATA / 'nmea'} (../shared/data/nmea)")
SETTINGS = dict(max_examples=60, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

MODES = (NmeaParams(), NmeaParams(epoch="gpsd"))  # our epochs, and gpsd's cycle-ender rule

# bytes that matter to the framer, so random data hits its branches often
ALPHABET = list(b"$!*,.\r\n0123456789ABCDEFNSEWGPRMCGAV\xb5\x62\xd3\x00\xff")
special_bytes = st.lists(st.sampled_from(ALPHABET), max_size=600).map(bytes)


def sane(fixes, counts):
    for f in fixes:
        assert f.quality in QUALITIES
        assert (f.lat_deg is None) == (f.quality == "none") == (f.lon_deg is None)
        if f.lat_deg is not None:
            assert -90.0 <= f.lat_deg <= 90.0 and -180.0 <= f.lon_deg <= 180.0
        if f.time is not None:
            stamp = f.time.replace(":60.", ":59.")  # a leap second is legal in our string
            dt.datetime.strptime(stamp, "%Y-%m-%dT%H:%M:%S.%f%z")
    framed = counts["sentences"]
    outcome = (counts["accepted"] + counts["bad_checksum"] + counts["no_checksum"] + counts["truncated"]
               + counts["oversize"] + counts["bad_field"] + counts["ignored"])
    assert framed == outcome, counts
    assert counts["epochs"] == len(fixes)


@settings(**SETTINGS)
@given(st.one_of(st.binary(max_size=600), special_bytes))
def test_random_bytes_never_raise_and_give_sane_fixes(data):
    for params in MODES:
        fixes, counts = decode_bytes(data, params)
        sane(fixes, counts)


@settings(**SETTINGS)
@given(data=special_bytes, cuts=st.lists(st.integers(0, 600), max_size=8), mode=st.sampled_from(MODES))
def test_chunking_does_not_change_the_result(data, cuts, mode):
    whole, counts = decode_bytes(data, mode)
    dec, fixes = nmea.Decoder(), []
    bounds = sorted({0, len(data), *[c for c in cuts if c < len(data)]})
    for a, b in zip(bounds, bounds[1:]):
        dec, out = nmea.feed(dec, data[a:b], mode)
        fixes += out
    dec, out = nmea.feed(dec, b"", mode, final=True)
    assert fixes + out == whole and dec.counts == counts


def _positions(data: bytes) -> set[tuple[float, float]]:
    """Every (lat, lon) a well-formed sentence of the original log carries."""
    out = set()
    for raw in re.findall(rb"\$[A-Z]{5},[\x20-\x23\x25-\x29\x2b-\x7e]*\*[0-9A-Fa-f]{2}", data):
        sen = sentences.parse_sentence(raw, NmeaParams(), nmea.new_counts())
        if sen is None:
            continue
        try:
            rep = sentences.decode(sen)
        except (ValueError, IndexError):
            continue
        if rep is not None and rep.lat is not None:
            out.add((rep.lat, rep.lon))
    return out


field_text = st.text(alphabet="0123456789.-+NSEWAVTMKDRFP", max_size=12)
valid_sentence = st.builds(
    lambda talker, kind, fields: (lambda body: b"$" + body + b"*%02X\r\n" % sentences.checksum(body))(
        (talker + kind + "," + ",".join(fields)).encode()),
    st.sampled_from(["GP", "GN", "BD", "GA"]), st.sampled_from(sorted(sentences.KNOWN)),
    st.lists(field_text, max_size=16))


@settings(**{**SETTINGS, "max_examples": 150})
@given(st.lists(valid_sentence, min_size=1, max_size=12))
def test_checksum_valid_sentences_with_random_fields_never_raise(sentences):
    # past the checksum, every field decoder meets garbage: numbers out of range, dates that do
    # not exist, years 0 and 9999, seconds 60, half coordinates
    for params in MODES:
        fixes, counts = decode_bytes(b"".join(sentences), params)
        sane(fixes, counts)
        assert counts["bad_checksum"] == 0 and counts["accepted"] + counts["bad_field"] == len(sentences)


mutation = st.tuples(st.integers(0, 10**9), st.sampled_from(["insert", "delete", "flip", "dup"]),
                     st.binary(min_size=1, max_size=12))


@needs_logs
@settings(**SETTINGS)
@given(which=st.integers(0, len(LOGS) - 1), edits=st.lists(mutation, min_size=1, max_size=12))
def test_mutated_real_logs_never_raise_and_never_invent_a_position(which, edits):
    original = LOGS[which].read_bytes()[:20000]
    data = bytearray(original)
    for pos, kind, blob in edits:
        i = pos % max(1, len(data))
        if kind == "insert":
            data[i:i] = blob
        elif kind == "delete":
            del data[i:i + len(blob)]
        elif kind == "flip":
            data[i] ^= blob[0] or 1
        else:
            data[i:i] = data[i:i + 80]
    fixes, counts = decode_bytes(bytes(data))
    sane(fixes, counts)
    gpsd_fixes, gpsd_counts = decode_bytes(bytes(data), MODES[1])
    sane(gpsd_fixes, gpsd_counts)
    # the same epochs either way, only their contents can differ
    assert [f.tod_us for f in gpsd_fixes] == [f.tod_us for f in fixes]
    # An edit can make a new valid sentence (inserting "11" leaves the XOR checksum unchanged:
    # NMEA's own blind spot), so the positions allowed are those of every checksum-valid sentence
    # an independent regex finds in the mutated bytes, plus the original log's.
    known = _positions(original) | _positions(bytes(data))
    for f in fixes + gpsd_fixes:
        if f.lat_deg is not None:
            assert (f.lat_deg, f.lon_deg) in known


@needs_logs
def test_dropping_one_byte_in_400_loses_exactly_the_sentences_it_hits():
    data = LOGS[0].read_bytes()  # F9P: 240 sentences, RMC + GGA per epoch
    fixes, counts = decode_bytes(bytes(b for i, b in enumerate(data) if i % 400 != 7))
    sane(fixes, counts)
    broken = counts["bad_checksum"] + counts["truncated"] + counts["no_checksum"]
    hits = sum(1 for i in range(7, len(data), 400) if data[i] not in b"\r\n")
    assert broken == hits == 49  # each lost byte but a CR/LF breaks its sentence
    assert counts["accepted"] == 240 - broken
    assert len(fixes) == 120  # no epoch lost both its sentences
