"""gnss node: NMEA from a serial port (or a log file) to `gnss/fix`, one message per receiver epoch."""
from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass

from rowpilot.drivers.gnss import nmea
from rowpilot.drivers.gnss.port import ReconnectingPort
from rowpilot.drivers.gnss.source import CounterDeltas, StreamWatch, file_epochs, serial_epochs, to_message

from rowpilot.params import param


DROPPED = ("bad_checksum", "no_checksum", "truncated", "oversize", "bad_field")
REPORT_PERIOD_NS = 10 * 10**9


@dataclass(frozen=True)
class Params:
    """None of these comes from a paper; each comment says where its value is from."""

    port: str = "/dev/ttyACM0"  # device or pyserial URL; a u-blox F9P on USB appears as ttyACM0
    baud: int = param(115200, gt=0)  # F9P UART1 default is 38400; over USB the rate is ignored
    file: str = ""  # read this NMEA (or RTKLIB/Emlid .pos) log instead of the port, paced by its receiver times
    idle_flush_s: float = param(0.03, gt=0)  # line quiet this long = the epoch's burst is over (ours: USB gaps are ms)
    poll_s: float = param(0.005, gt=0)  # how often the port is read
    backoff_min_s: float = param(0.1, gt=0)  # first reopen delay after the port disappears, doubling each try
    backoff_max_s: float = param(5.0, gt=0)  # longest reopen delay
    position: str = nmea.NmeaParams.position  # "precise" or "last" (gpsd's); see nmea/__init__.py
    require_checksum: bool = nmea.NmeaParams.require_checksum  # drop sentences without *hh (the issue)
    max_sentence_bytes: int = param(nmea.NmeaParams.max_sentence_bytes, ge=82)  # longer ones are counted and dropped
    rollover_weeks_back: int = param(512, ge=0)  # dates this many weeks before the clock's are 1024-week rollovers
    silence_s: float = param(3.0, gt=0)  # no NMEA sentence this long: an error in health, the port reopened (ours: 10 Hz x 30)
    garbage_s: float = param(2.0, gt=0)  # bytes that are not NMEA this long: an error, the port reopened (ours)

    def nmea_params(self, now_ns: int) -> nmea.NmeaParams:
        pivot = None
        if self.rollover_weeks_back > 0:
            today = _dt.datetime.fromtimestamp(now_ns / 1e9, _dt.timezone.utc).date()
            pivot = (today - _dt.timedelta(weeks=self.rollover_weeks_back)).isoformat()
        return nmea.NmeaParams(max_sentence_bytes=self.max_sentence_bytes,
                               require_checksum=self.require_checksum, position=self.position,
                               rollover_pivot=pivot)


def main(node) -> None:
    params = node.params(Params)
    nmea_params = params.nmea_params(node.clock.now_ns())
    deltas = CounterDeltas()
    port = None
    if params.file:
        epochs = _paced(file_epochs(params.file, nmea_params), node)
    else:
        port = ReconnectingPort(params.port, params.baud, read_timeout_s=0.0,
                                backoff_min_s=params.backoff_min_s, backoff_max_s=params.backoff_max_s,
                                log=node.log)
        epochs = serial_epochs(port, nmea_params, node.every(params.poll_s), params.idle_flush_s)
    opens = losses = 0
    source = params.file or params.port
    dropped: dict[str, int] = {}
    next_report_ns = node.clock.now_ns() + REPORT_PERIOD_NS
    watch = StreamWatch(source, params.silence_s, params.garbage_s) if port is not None else None
    try:
        for fixes, counts in epochs:
            if watch is not None:
                was_bad = watch.bad
                problem = watch(node.clock.now_ns(), counts)
                if problem is not None:
                    node.error(problem)
                    node.report_state("no-nmea")
                    node.count("no_nmea")
                if watch.bad and (problem is not None and "not NMEA" in problem or port.moved()):
                    port.close()  # reopened at the next poll: a link replaced meanwhile is followed
                elif was_bad and not watch.bad:
                    node.report_state(None)
                    node.log.info("%s: NMEA again", source)
            for fix in fixes:
                node.publish("fix", to_message(fix, node.clock.now_ns()))
            for name, n in deltas(counts).items():
                node.count(name, n)
                if name in DROPPED:
                    dropped[name] = dropped.get(name, 0) + n
            if dropped and node.clock.now_ns() >= next_report_ns:  # one line per period, not per line
                node.log.warning("%s: dropped in the last %.0f s: %s", source, REPORT_PERIOD_NS / 1e9,
                                 " ".join(f"{k}={v}" for k, v in sorted(dropped.items())))
                dropped = {}
                next_report_ns = node.clock.now_ns() + REPORT_PERIOD_NS
            if port is not None and (port.opens, port.losses) != (opens, losses):
                node.count("port_opens", port.opens - opens)
                node.count("port_losses", port.losses - losses)
                opens, losses = port.opens, port.losses
            if node.stopping:
                break
    finally:
        if port is not None:
            port.close()


def _paced(epochs, node):
    """A log's fixes at the pace the receiver sent them (gaps capped at 1 s), then the node idles."""
    last = None
    for fixes, counts in epochs:
        for fix in fixes:
            if fix.time_ns is not None:
                if last is not None and fix.time_ns > last:
                    node.clock.sleep(min(1.0, (fix.time_ns - last) / 1e9))
                last = fix.time_ns
            yield [fix], counts
            if node.stopping:
                return
        if not fixes:
            yield [], counts
    for _ in node.every(0.5):  # stay up (and healthy) after the log ends, like a quiet receiver
        yield [], counts
