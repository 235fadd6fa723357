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

    def steer_frames(self, seconds: float) -> list:
        """(arrival time, frame) of each AgOpenGPS frame the steer driver wrote in `seconds`."""
        from rowpilot.drivers.steer import protocol

        state, out = protocol.ParserState(), []
        for t, data in self.read_for(seconds):
            state, frames, _ = protocol.parse(state, data)
            out += [(t, f) for f in frames]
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


def poll_until(cond, timeout_s: float, every_s: float = 0.02) -> bool:
    """Whether cond() came true within timeout_s (asked every every_s)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(every_s)
    return False


@pytest.fixture
def poll():
    return poll_until


class Graphs:
    """graph.yaml texts for the drivers' launched tests, from one stanza per driver they launch:
    `graphs.yaml("test/steer", graphs.steer(port), clock="driven")`."""

    @staticmethod
    def yaml(namespace: str, *nodes: dict, **top) -> str:
        import yaml

        return yaml.safe_dump({"namespace": namespace, **top, "nodes": list(nodes)}, sort_keys=False)

    @staticmethod
    def steer(port, **params) -> dict:
        """The steer driver on the serial port (a pty's link) `port`: steer/cmd in, steer/status out."""
        return {"name": "steer", "run": "rowpilot.drivers.steer", "params": {"port": str(port), **params},
                "inputs": {"cmd": "steer/cmd"}, "outputs": {"status": "steer/status"}}

    @staticmethod
    def sim_steer(link, kind: str = "beet", seed: int = 2, lockstep: bool = False, **params) -> dict:
        """The simulated vehicle behind the steer link `link`, driving the graph's clock; with
        `lockstep` it holds its clock for the camera's truth (sim/truth)."""
        return {"name": "sim_steer", "run": "rowpilot.drivers.sim_steer",
                "params": {"kind": kind, "seed": seed, "link": str(link), **params},
                **({"inputs": {"camera_truth": "sim/truth"}} if lockstep else {}),
                "outputs": {"clock": "clock", "pose": "sim/pose"}}

    @staticmethod
    def sim_camera(width: int, height: int, rate_hz: float, kind: str = "beet", seed: int = 2,
                   name: str = "sim_camera") -> dict:
        """The simulated camera at the vehicle's pose: RGB-D, its CameraInfo and the truth."""
        return {"name": name, "run": "rowpilot.drivers.sim_camera",
                "params": {"kind": kind, "seed": seed, "width": width, "height": height, "rate_hz": rate_hz},
                "inputs": {"pose": "sim/pose"},
                "outputs": {"rgb": "camera/rgb", "depth": "camera/depth", "info": "camera/info", "truth": "sim/truth"}}

    @staticmethod
    def sim_gnss(link, rate_hz: float, kind: str = "beet", seed: int = 2) -> dict:
        """The simulated receiver at the vehicle's pose, NMEA into the pty `link`."""
        return {"name": "sim_gnss", "run": "rowpilot.drivers.sim_gnss",
                "params": {"kind": kind, "seed": seed, "link": str(link), "rate_hz": rate_hz},
                "inputs": {"pose": "sim/pose"}}

    @staticmethod
    def gnss(**params) -> dict:
        """The gnss driver (`port=` a serial port, or `file=` a log): gnss/fix out."""
        return {"name": "gnss", "run": "rowpilot.drivers.gnss", "params": {k: str(v) if k in ("port", "file") else v
                                                                          for k, v in params.items()},
                "outputs": {"fix": "gnss/fix"}}


@pytest.fixture
def graphs():
    return Graphs
