"""A serial port (pyserial) that reopens itself with backoff when the device disappears and returns.

USB receivers and steering controllers vanish when a cable is bumped and come back, often under
the same /dev/serial/by-id/... link. Reads and writes here never raise for that: while the port is
gone `read` returns None and `write` returns False, and the port is reopened after 0.1, 0.2, 0.4,
... up to `backoff_max_s` seconds. Used by the gnss and the steer drivers.
"""
from __future__ import annotations

import logging
import os
import time
from typing import Callable

import serial

from rowpilot.errors import DeviceError


class ReconnectingPort:
    """pyserial port `url` (a device path or any pyserial URL) at `baud` 8N1, reopened on loss.

    read_timeout_s: how long `read` blocks for the first byte. monotonic/sleep: injected so a test
    can check the backoff; they time I/O retries only, never message stamps.
    """

    def __init__(self, url: str, baud: int, *, read_timeout_s: float = 0.05, write_timeout_s: float = 0.5,
                 backoff_min_s: float = 0.1, backoff_max_s: float = 5.0, log: logging.Logger | None = None,
                 monotonic: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep):
        if backoff_min_s <= 0 or backoff_max_s < backoff_min_s:
            raise ValueError(f"backoff must satisfy 0 < min <= max, found min {backoff_min_s} s, max {backoff_max_s} s")
        self.url, self.baud = url, int(baud)
        self.read_timeout_s, self.write_timeout_s = read_timeout_s, write_timeout_s
        self.backoff_min_s, self.backoff_max_s = backoff_min_s, backoff_max_s
        self.log = log or logging.getLogger("rowpilot.serial")
        self._monotonic, self._sleep = monotonic, sleep
        self._ser: serial.SerialBase | None = None
        self._backoff = backoff_min_s
        self._next_try = 0.0
        self.opens = 0  # successful opens (the first one included)
        self.losses = 0  # times an open port failed and was closed
        self.open_failures = 0  # attempts to open that failed
        self.last_error: str | None = None
        self.opened_target: str | None = None

    def moved(self) -> bool:
        """True when the path now resolves elsewhere than the device opened (a link replaced: a
        simulator restarted, a USB device back under another number)."""
        return self.opened_target is not None and os.path.realpath(self.url) != self.opened_target

    @property
    def connected(self) -> bool:
        return self._ser is not None

    def _open(self) -> bool:
        now = self._monotonic()
        if now < self._next_try:
            return False
        try:
            self._ser = serial.serial_for_url(self.url, baudrate=self.baud, bytesize=serial.EIGHTBITS,
                                              parity=serial.PARITY_NONE, stopbits=serial.STOPBITS_ONE,
                                              timeout=self.read_timeout_s, write_timeout=self.write_timeout_s)
        except (serial.SerialException, OSError, ValueError) as e:
            self.open_failures += 1
            self.last_error = f"{self.url}: cannot open: {e}"
            self._next_try = now + self._backoff
            self._backoff = min(self._backoff * 2.0, self.backoff_max_s)
            if self.open_failures == 1 or self.open_failures % 10 == 0:
                self.log.warning("%s (attempt %d, retrying in %.1f s)", self.last_error,
                                 self.open_failures, self._next_try - now)
            return False
        self.opens += 1
        self.opened_target = os.path.realpath(self.url)  # where a link pointed when we opened it
        self.log.info("%s open at %d 8N1%s", self.url, self.baud, " (reconnected)" if self.opens > 1 else "")
        return True

    def _lost(self, e: Exception) -> None:
        self.losses += 1
        self.last_error = f"{self.url}: lost: {e}"
        self.log.warning("%s; reopening", self.last_error)
        self.close()
        self._next_try = self._monotonic() + self._backoff
        self._backoff = min(self._backoff * 2.0, self.backoff_max_s)

    def open_now(self) -> bool:
        """Open if closed and the backoff allows; True if the port is open afterwards."""
        return self._ser is not None or self._open()

    def require(self) -> None:
        """Open now or raise DeviceError naming the port (for a command line that must not wait)."""
        if not self.open_now():
            raise DeviceError(f"{self.last_error}; check the cable and the `port` parameter")

    def read(self, max_bytes: int = 4096) -> bytes | None:
        """Bytes available within read_timeout_s (b"" if none came), None while the port is gone."""
        if self._ser is None and not self._open():
            self._sleep(min(self.read_timeout_s, max(0.0, self._next_try - self._monotonic())))
            return None
        try:
            data = self._ser.read(1)
            if data:
                waiting = self._ser.in_waiting
                if waiting:
                    data += self._ser.read(min(waiting, max_bytes - 1))
                self._backoff = self.backoff_min_s
            return data
        except (serial.SerialException, OSError) as e:
            self._lost(e)
            return None

    def write(self, data: bytes) -> bool:
        """Write all of data; False (and the port scheduled for reopening) if it could not."""
        if self._ser is None and not self._open():
            return False
        try:
            self._ser.write(data)
            self._ser.flush()
            self._backoff = self.backoff_min_s
            return True
        except (serial.SerialException, OSError) as e:
            self._lost(e)
            return False

    def read_nowait(self, max_bytes: int = 4096) -> bytes | None:
        """What has arrived already, without blocking; None while the port is gone."""
        if self._ser is None:
            return None
        try:
            waiting = self._ser.in_waiting
            return self._ser.read(min(waiting, max_bytes)) if waiting else b""
        except (serial.SerialException, OSError) as e:
            self._lost(e)
            return None

    def close(self) -> None:
        if self._ser is not None:
            try:
                self._ser.close()
            except (serial.SerialException, OSError):
                pass
            self._ser = None
