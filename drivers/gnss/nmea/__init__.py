"""NMEA 0183 decoding: bytes in, one fix per epoch out. No bus, no clock, no serial port.

References: NMEA 0183 v4.11 (sentence layouts of GGA, GNS, RMC, GLL, VTG, GST, HDT, THS, ZDA; the
checksum is the XOR of the bytes between `$` and `*`, two hex digits); the u-blox and Trimble
receiver manuals for the high-precision (longer than 82 bytes) variants; gpsd's
`driver_nmea0183.c` for what receivers do in practice. gpsd's regression logs and its decoded
`.chk` output are the oracle the tests check against (tests/drivers/gnss/test_gnss_gpsd.py).

Three stages, each a pure function over a state value that is handed back, each in its module
(framing.py, sentences.py, epochs.py; params.py holds NmeaParams and the counters):

    framer, raws, counts = split(framer, data, params)        # bytes -> candidate sentences
    sentence = parse_sentence(raw)                            # checksum, talker, fields
    epocher, fixes = add(epocher, sentence, params)           # sentences -> one Fix per epoch

`decode_bytes(data, params)` runs all three over a whole log.

Readings and departures, each a place where the standard leaves room:
- Epochs. A receiver sends one burst of sentences per measurement epoch. We group the sentences
  that carry a time of day (GGA, GNS, RMC, GLL, GST, ZDA) by that time; VTG, HDT and THS carry no
  time and join the epoch open when they arrive. An epoch ends when a timed sentence with another
  time arrives, at the end of the input, or when the caller says the line went idle (`flush`).
  `epoch="time"` (the default) makes the fix from every sentence of the epoch. `epoch="gpsd"`
  makes it from the sentences up to gpsd's last report in the epoch, by gpsd's cycle-ender rule
  (`GpsdCycle`), for comparing with gpsd. The two differ where a receiver sends some sentences
  stamped T before others: B&G's Zeus chartplotter (gpsd's bundg_zeus_9.log) for a minute sends
  GLL and RMC stamped T in the burst before the GGA stamped T, with the position of GGA T-1;
  gpsd, having learned GLL as its cycle ender, reports T at that GLL. A rover wants the position
  the receiver stamped T, one second further on, so "time" is the default.
- Position. Within an epoch several sentences carry a position, sometimes with different numbers
  of decimals (an RMC with 4 decimals of minutes after a GGA with 5). `position="precise"` (the
  default) keeps the one with the most decimals, the latest on a tie; `position="last"` keeps the
  latest, which is what gpsd reports.
- Quality comes from GGA (NMEA 0183 §GGA quality indicator), else from GNS's mode characters, else
  from RMC/GLL's status and mode (the issue: RMC's mode field is not reliable, so it is the last
  resort). 3 (PPS) counts as single; 7 (manual) and 8 (simulator) as none.
- Time. GGA, GNS, GLL and GST carry only the time of day; the date comes from RMC or ZDA and is
  carried forward, stepping a day when the time of day wraps past midnight. Until a date is seen
  an epoch has no `time` (gpsd does the same). A leap second (second = 60) is kept in the ISO
  string; `time_ns` folds it onto the next second, as POSIX time does. GPS week rollover: a date
  before `rollover_pivot` is taken as 1024 weeks too early (the 10-bit week counter wrapped) and
  moved forward until it is not.
- Bytes. Anything that is not a sentence (binary UBX and RTCM3 frames, noise, comment lines) is
  skipped and counted; UBX and RTCM3 frames whose checksum verifies are skipped whole, so that a
  `$` inside their payload does not start a false sentence. A sentence ends at CR/LF, at its
  `*hh` checksum (sentences glued without CR/LF), or at the first byte that cannot be in one.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from rowpilot.drivers.gnss.nmea.epochs import EpochState, Fix, GpsdCycle, add, flush
from rowpilot.drivers.gnss.nmea.framing import FramerState, split
from rowpilot.drivers.gnss.nmea.params import COUNTERS, NmeaParams, new_counts
from rowpilot.drivers.gnss.nmea.sentences import Report, Sentence, decode, parse_sentence

__all__ = ["NmeaParams", "COUNTERS", "new_counts", "FramerState", "split", "Sentence", "Report", "parse_sentence",
           "decode", "Fix", "GpsdCycle", "EpochState", "add", "flush", "Decoder", "feed", "decode_bytes"]


@dataclass(frozen=True)
class Decoder:
    """Framer and epoch state together, for a stream: `decoder, fixes = feed(decoder, data, params)`."""

    framer: FramerState = FramerState()
    epochs: EpochState = EpochState()
    counts: dict = field(default_factory=new_counts)  # copied on each feed; never shared


def feed(decoder: Decoder, data: bytes, params: NmeaParams, final: bool = False,
         idle: bool = False) -> tuple[Decoder, list[Fix]]:
    """Next bytes of the stream -> fixes of the epochs they close.

    final: end of the stream (flushes the tail and the open epoch). idle: the line has been quiet
    for longer than the gap inside an epoch, so the open epoch is complete (flushes it).
    """
    counts = dict(decoder.counts)
    framer, raws = split(decoder.framer, data, params, counts, final=final)
    epochs = decoder.epochs
    fixes: list[Fix] = []
    for raw in raws:
        s = parse_sentence(raw, params, counts)
        if s is None:
            continue
        try:
            report = decode(s)
        except (ValueError, IndexError) as e:  # a field that does not decode, e.g. minutes 60
            counts["bad_field"] += 1
            del e
            continue
        if report is None:
            counts["ignored"] += 1
            continue
        counts["accepted"] += 1
        epochs, out = add(epochs, report, params, counts)
        fixes += out
    if final or idle:
        epochs, out = flush(epochs, params, counts)
        fixes += out
    return Decoder(framer, epochs, counts), fixes


def decode_bytes(data: bytes, params: NmeaParams = NmeaParams()) -> tuple[list[Fix], dict[str, int]]:
    """A whole log -> (one Fix per epoch, counters)."""
    decoder, fixes = feed(Decoder(), data, params, final=True)
    return fixes, decoder.counts
