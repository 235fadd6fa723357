"""`rowpilot gnss parse FILE`: decode an NMEA log (or an RTKLIB / Emlid .pos log), print one JSON
object per fix epoch."""
from __future__ import annotations

import argparse
import sys

import msgspec

from rowpilot.drivers.gnss import nmea
from rowpilot.drivers.gnss.source import file_epochs, to_message


def parse_main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(
        prog="rowpilot gnss parse",
        description="Decode an NMEA 0183 log (any talker; GGA GNS RMC GLL VTG GST HDT THS ZDA) and print "
                    "one JSON object per fix epoch on stdout, with `time` in ISO 8601 UTC. Counts of "
                    "dropped and bad input go to stderr. An RTKLIB / Emlid .pos solution log (LLH, "
                    "with Q and the per-axis sigmas) is read too (by its .pos name or its %% header).")
    ap.add_argument("file", help="the log ('-' for stdin); binary and comment lines in it are skipped")
    ap.add_argument("--position", choices=("precise", "last"), default=nmea.NmeaParams.position,
                    help="which position of an epoch to keep when its sentences disagree: the one "
                         "with most decimals (default) or the last one (as gpsd)")
    ap.add_argument("--epoch", choices=("time", "gpsd"), default=nmea.NmeaParams.epoch,
                    help="an epoch's fix from every sentence stating its time (default) or as of "
                         "gpsd's last report in it (gpsd's cycle-ender rule, to compare with gpsd)")
    ap.add_argument("--rollover-pivot", metavar="DATE", default=None,
                    help="ISO date: receiver dates before it are moved on by 1024 GPS weeks")
    ap.add_argument("--allow-no-checksum", action="store_true",
                    help="accept sentences without a '*hh' checksum (dropped by default)")
    ap.add_argument("--quiet", action="store_true", help="no counts on stderr")
    a = ap.parse_args(argv)
    try:
        params = nmea.NmeaParams(position=a.position, epoch=a.epoch, rollover_pivot=a.rollover_pivot,
                                 require_checksum=not a.allow_no_checksum)
    except ValueError as e:
        print(f"rowpilot gnss parse: {e}", file=sys.stderr)
        return 2
    path = "/dev/stdin" if a.file == "-" else a.file
    enc = msgspec.json.Encoder()
    out = sys.stdout.buffer
    counts: dict[str, int] = {}
    try:
        for fixes, counts in file_epochs(path, params):
            for fix in fixes:
                d = msgspec.structs.asdict(to_message(fix, fix.time_ns or 0))
                del d["stamp_ns"], d["seq"]
                out.write(enc.encode({"time": d.pop("time"), **d}) + b"\n")
    except BrokenPipeError:  # `| head`
        sys.stdout = None  # no second error while the interpreter flushes at exit
        return 0
    except OSError as e:
        print(f"rowpilot gnss parse: {a.file}: {e.strerror or e}", file=sys.stderr)
        return 1
    except ValueError as e:  # pos.PosError: a .pos log that is not LLH
        print(f"rowpilot gnss parse: {e}", file=sys.stderr)
        return 1
    out.flush()
    if not a.quiet:
        shown = " ".join(f"{k}={v}" for k, v in counts.items() if v or k in ("epochs", "bad_checksum"))
        print(f"{a.file}: {shown}", file=sys.stderr)
    return 0
