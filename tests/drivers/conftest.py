"""A pty pair behind a stable link (as /dev/serial/by-id/... is): unplug and plug it again."""
from __future__ import annotations

import os
import select
import time
import tty

import pytest


class LinkedPty:
    """The test holds the master end; the driver opens `path`, a symlink to the current slave.

    unplug() closes both ends and removes the link (a USB device going away); plug() makes a new
    pair behind the same link (it coming back, usually under another /dev/pts number).
    """

    def __init__(self, path):
        self.path = str(path)
        self.master = self.slave = None
        self.plug()

    def plug(self):
        m, s = os.openpty()
        tty.setraw(s)  # no echo, no line editing, before the driver opens it
        self.master, self.slave = m, s
        os.symlink(os.ttyname(s), self.path)

    def unplug(self):
        os.unlink(self.path)
        os.close(self.master)
        os.close(self.slave)
        self.master = self.slave = None

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self.master, view)
            view = view[n:]

    def read_for(self, seconds: float) -> list[tuple[float, bytes]]:
        """(monotonic arrival time, bytes) chunks read from the master for `seconds`."""
        out, end = [], time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            r, _, _ = select.select([self.master], [], [], left)
            if r:
                out.append((time.monotonic(), os.read(self.master, 4096)))
        return out

    def close(self):
        if self.master is not None:
            self.unplug()


@pytest.fixture
def linked_pty(tmp_path):
    p = LinkedPty(tmp_path / "ttyTEST")
    yield p
    p.close()


def wait_until(cond, timeout_s: float, what: str):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.005)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


@pytest.fixture
def wait():
    return wait_until
