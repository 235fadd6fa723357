"""Compare our decoder with gpsd on gpsd's regression logs (`<log>` + `<log>.chk`).

    python -m rowpilot.drivers.gnss.gpsd ../shared/data/nmea/gpsd [--position last|precise]
                                                                 [--epoch gpsd|time]

prints one line per log and, last, `summary: logs=<n> gpsd_fixes=<n> matched=<n> differ=<n>`.
tests/drivers/gnss/test_gnss_gpsd.py asserts the same comparison and explains every difference.

The defaults are gpsd's choices, so that the comparison checks the decoding and not two policies:
`--position last` (gpsd keeps the latest position of a cycle) and `--epoch gpsd` (an epoch's fix is
what it held at gpsd's last report of that epoch, by gpsd's cycle-ender rule: nmea.GpsdCycle).
Our rover default (`--epoch time`: every sentence that states the epoch's time counts) differs
from gpsd in 38 epochs, all in bundg_zeus_9.log, 09:48:17-09:48:54: there the chartplotter sends
its GLL and RMC stamped T in the burst before the GGA stamped T, with the position of GGA T-1
(within 0.4 m), and gpsd, having learned GLL as its cycle ender, reports T at that GLL and never
sees GGA T. We keep GGA T, the position the receiver stamped T, 2.8 m (one second at 5.7 kn) on.

The oracle: gpsd prints a TPV report after some sentences, several per epoch as the epoch's
sentences merge in; the last TPV carrying a given `time` is gpsd's final word for that epoch.
Where that TPV is a fix (mode >= 2, with lat and lon), we must report an epoch with the same time,
a position within 1e-7° and the same quality (gpsd's status 1 single, 2 DGPS, 3 RTK fixed,
4 RTK float, 5 dead reckoning).

Why the last TPV that is a fix, not the last TPV: when the next epoch's sentence is void (RMC
status V, a GGA with no time), gpsd prints a mode-1 TPV that still carries the previous epoch's
time, because it does not take the time from a void sentence. In 5 epochs of these logs
(eXplorist210 2, meinberg-gps164, quectel, tomtom-mkII) that report follows a fix of that time;
it belongs to the void epoch after it, and we report the fix.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from rowpilot.drivers.gnss.nmea import Fix, NmeaParams, decode_bytes

TOL_DEG = 1e-7
GPSD_STATUS = {1: "single", 2: "dgps", 3: "rtk-fixed", 4: "rtk-float", 5: "dead-reckoning"}
# gpsd moves dates before 2017-01-01 on by 1024 weeks when it believes it knows the leap-second
# count; the gpsd that wrote these two .chk files did, the others' did not (see the test module).
ROLLED_BY_GPSD = {"rst39.log": "2017-01-01", "tcp-torture.log": "2017-01-01"}


def gpsfake_bytes(path: Path) -> bytes:
    """The bytes gpsfake writes to gpsd for a log: `#` header lines dropped, delay cookies removed."""
    lines = Path(path).read_bytes().split(b"\n")
    cookie = None
    for line in lines:
        m = re.match(rb"# Delay-Cookie: (\S)", line)
        if m:
            cookie = m.group(1)
    body = b"\n".join(line for line in lines if not line.startswith(b"#"))
    return body.replace(cookie, b"") if cookie else body


def gpsd_epochs(chk: Path) -> dict[str, dict]:
    """time -> gpsd's last TPV with that time, where it is a fix (mode >= 2, lat and lon)."""
    out: dict[str, dict] = {}
    for line in Path(chk).read_text(errors="replace").splitlines():
        if not line.startswith('{"class":"TPV"'):
            continue
        tpv = json.loads(line)
        if tpv.get("mode", 0) >= 2 and "time" in tpv and "lat" in tpv and "lon" in tpv:
            out[tpv["time"]] = tpv
    return out


def our_epochs(log: Path, position: str, epoch: str = "gpsd") -> dict[str, Fix]:
    params = NmeaParams(position=position, epoch=epoch, rollover_pivot=ROLLED_BY_GPSD.get(Path(log).name))
    fixes, _ = decode_bytes(gpsfake_bytes(log), params)
    return {f.time: f for f in fixes if f.time is not None}


def compare(log: Path, position: str = "last", epoch: str = "gpsd") -> tuple[int, list[tuple]]:
    """(number of gpsd fixes, [(time, what, gpsd's value, our Fix or None)] where they differ)."""
    mine = our_epochs(log, position, epoch)
    theirs = gpsd_epochs(Path(str(log) + ".chk"))
    problems = []
    for t, tpv in theirs.items():
        f = mine.get(t)
        if f is None or f.lat_deg is None:
            problems.append((t, "no fix from us", (tpv["lat"], tpv["lon"]), f))
        elif abs(f.lat_deg - tpv["lat"]) > TOL_DEG or abs(f.lon_deg - tpv["lon"]) > TOL_DEG:
            problems.append((t, "position", (tpv["lat"], tpv["lon"]), f))
        elif f.quality != GPSD_STATUS.get(tpv.get("status", 1)):
            problems.append((t, "quality", tpv.get("status", 1), f))
    return len(theirs), problems


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rowpilot.drivers.gnss.gpsd", description=__doc__.split("\n\n")[0])
    ap.add_argument("folder", help="gpsd's test/daemon folder (*.log with *.log.chk)")
    ap.add_argument("--position", choices=("last", "precise"), default="last",
                    help="which position of an epoch we keep: the latest (gpsd's, default) or the "
                         "one with most decimals (our rover default)")
    ap.add_argument("--epoch", choices=("gpsd", "time"), default="gpsd",
                    help="an epoch's fix as of gpsd's last report in it (gpsd's cycle-ender rule, "
                         "default) or from every sentence stating its time (our rover default)")
    a = ap.parse_args(argv)
    logs = sorted(Path(a.folder).glob("*.log"))
    if not logs:
        print(f"no *.log in {a.folder}", file=sys.stderr)
        return 1
    total = differ = 0
    for log in logs:
        n, problems = compare(log, a.position, a.epoch)
        total += n
        differ += len(problems)
        first = f"  first: {problems[0][0]} {problems[0][1]}" if problems else ""
        print(f"{log.name:40s} gpsd_fixes={n:4d} differ={len(problems):3d}{first}")
    print(f"summary: logs={len(logs)} gpsd_fixes={total} matched={total - differ} differ={differ}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
