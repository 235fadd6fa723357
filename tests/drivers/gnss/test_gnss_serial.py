"""The gnss serial path over a real pty pair: fixes flow, the port disappears and comes back."""
from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from rowpilot.drivers.gnss.nmea import NmeaParams
from rowpilot.drivers.gnss.port import ReconnectingPort
from rowpilot.drivers.gnss.source import serial_epochs

DATA = Path(__file__).resolve().parents[3] / ".." / "shared" / "data"
F9P = DATA / "nmea" / "nmea_navsat_driver" / "f9p-rtk-fixed.log"
pytestmark = pytest.mark.skipif(not F9P.is_file(), reason=f"no {F9P} (../shared/data/nmea/nmea_navsat_driver)")


def epochs_of(path: Path) -> list[bytes]:
    lines = path.read_bytes().splitlines(keepends=True)
    return [lines[i] + lines[i + 1] for i in range(0, len(lines), 2)]  # RMC + GGA


class Reader:
    """serial_epochs in a thread, recording each fix with its arrival time."""

    def __init__(self, port):
        self.port, self.fixes, self.stop, self.counts = port, [], False, {}
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def ticks(self):
        """What node.every(0.005) yields: now_ns at 200 Hz until stopped."""
        while not self.stop:
            yield time.monotonic_ns()
            time.sleep(0.005)

    def _run(self):
        for fixes, counts in serial_epochs(self.port, NmeaParams(), self.ticks(), idle_flush_s=0.03):
            self.fixes += [(time.monotonic(), f) for f in fixes]
            self.counts = counts

    def close(self):
        self.stop = True
        self.thread.join(5)
        self.port.close()


def test_fixes_arrive_within_the_idle_timeout_and_survive_unplugging(linked_pty, wait):
    epochs = epochs_of(F9P)
    port = ReconnectingPort(linked_pty.path, 115200, read_timeout_s=0.0, backoff_min_s=0.05, backoff_max_s=0.4)
    reader = Reader(port)
    try:
        wait(lambda: port.connected, 2.0, "the port to open")
        latencies = []
        for k in range(3):
            sent = time.monotonic()
            linked_pty.write(epochs[k])
            wait(lambda: len(reader.fixes) == k + 1, 2.0, f"fix {k}")
            latencies.append(reader.fixes[k][0] - sent)
        # a fix is out one idle timeout (30 ms) after its burst, not one epoch (500 ms) later
        assert max(latencies) < 0.25, latencies

        # unplug mid-sentence: the cut sentence is counted, the driver keeps retrying
        linked_pty.write(epochs[3][:40])
        time.sleep(0.05)
        linked_pty.unplug()
        wait(lambda: port.losses == 1, 2.0, "the loss to be noticed")
        time.sleep(0.5)  # long enough for a few reopen attempts on the missing link
        assert port.open_failures >= 2 and not port.connected

        linked_pty.plug()
        wait(lambda: port.opens == 2, 3.0, "the reconnect")
        for k in range(4, 7):
            linked_pty.write(epochs[k])
            wait(lambda: len(reader.fixes) == k, 2.0, f"fix {k} after the reconnect")
    finally:
        reader.close()
    times = [f.time for _, f in reader.fixes]
    assert times == ["2020-04-20T09:25:42.000Z", "2020-04-20T09:25:42.500Z", "2020-04-20T09:25:43.000Z",
                     "2020-04-20T09:25:44.000Z", "2020-04-20T09:25:44.500Z", "2020-04-20T09:25:45.000Z"]
    assert all(f.quality == "rtk-fixed" for _, f in reader.fixes)
    assert reader.counts["truncated"] == 1  # the half RMC cut by the unplug


def test_backoff_doubles_up_to_its_maximum_while_the_port_is_missing(tmp_path):
    clock = [0.0]
    tries = []

    def sleep(s):
        clock[0] += s

    port = ReconnectingPort(str(tmp_path / "absent"), 38400, read_timeout_s=0.05, backoff_min_s=0.1,
                            backoff_max_s=0.8, monotonic=lambda: clock[0], sleep=sleep)
    last = port.open_failures
    while clock[0] < 5.0:
        assert port.read() is None
        if port.open_failures != last:
            tries.append(round(clock[0], 3))
            last = port.open_failures
    gaps = [round(b - a, 3) for a, b in zip(tries, tries[1:])]
    assert gaps[:4] == [0.1, 0.2, 0.4, 0.8] and set(gaps[4:]) == {0.8}
    assert "absent: cannot open" in port.last_error
