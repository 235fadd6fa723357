"""Shared helpers for the recorder tests: a real Zenoh hub in the test process, real subprocesses."""
from __future__ import annotations

import hashlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from rowpilot.bus import BusConfig, open_session
from rowpilot.messages import encode, encoding_for
from rowpilot.messages.camera import CameraInfo, Frame, pack_frame
from rowpilot.recorder.schemas import FRAME_ENCODING

REPO = Path(__file__).resolve().parents[2]
DATA = REPO.parent / "shared" / "data"
JS_DIR = Path(__file__).resolve().parent / "js"
EYE = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def hub():
    """(endpoint, session): the test process is the graph's hub."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = open_session(BusConfig(hub=endpoint), hub=True)
    yield endpoint, session
    session.close()


def rowpilot(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "rowpilot.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=REPO, **kw)


def run_rowpilot(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rowpilot.cli", *args], capture_output=True, text=True,
                          cwd=REPO, timeout=timeout)


class Collector:
    """Subscribe to a key expression and keep (key, encoding, payload) of every sample."""

    def __init__(self, session, key: str):
        self.samples: list[tuple[str, str, bytes]] = []
        self._cv = threading.Condition()
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, s) -> None:
        with self._cv:
            self.samples.append((str(s.key_expr), str(s.encoding), s.payload.to_bytes()))
            self._cv.notify_all()

    def wait(self, n: int = 1, timeout_s: float = 20.0) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while len(self.samples) < n and time.monotonic() < deadline:
                self._cv.wait(0.05)
            return len(self.samples) >= n

    def close(self) -> None:
        self._sub.undeclare()


def wait_recorder_ready(session, name: str = "record", timeout_s: float = 20.0) -> None:
    """A recorder subprocess is ready once its heartbeat reaches us (then its subscriber is routed too)."""
    c = Collector(session, f"**/node/{name}/health")
    try:
        if not c.wait(1, timeout_s):
            raise TimeoutError(f"no heartbeat from the recorder within {timeout_s} s")
    finally:
        c.close()


class Sources:
    """Camera-like publishers on the test's session: small RGB + depth frames, CameraInfo."""

    def __init__(self, session, ns: str = "rover/1", width: int = 160, height: int = 120):
        self.ns, self.w, self.h = ns, width, height
        block = zenoh.CongestionControl.BLOCK
        self.rgb = session.declare_publisher(f"{ns}/camera/rgb", encoding=zenoh.Encoding(FRAME_ENCODING),
                                             congestion_control=block)
        self.depth = session.declare_publisher(f"{ns}/camera/depth", encoding=zenoh.Encoding(FRAME_ENCODING),
                                               congestion_control=block)
        self.info = session.declare_publisher(f"{ns}/camera/info", encoding=zenoh.Encoding(encoding_for(CameraInfo)),
                                              congestion_control=block)
        self.sent: dict[str, list[str]] = {"camera/rgb": [], "camera/depth": [], "camera/info": []}
        self.seq = 0
        self.sent_at: list[tuple[int, float]] = []  # (seq, wall time.time() when sent)

    def publish(self, i: int) -> None:
        rng = np.random.default_rng(i)
        self.seq += 1
        stamp = time.time_ns()
        rgb = rng.integers(0, 256, (self.h, self.w, 3), dtype=np.uint8)
        depth = rng.integers(300, 5000, (self.h, self.w), dtype=np.uint16)
        payloads = {
            "camera/rgb": pack_frame(Frame(stamp, self.seq, "bgr8", rgb)),
            "camera/depth": pack_frame(Frame(stamp, self.seq, "16UC1", depth)),
            "camera/info": encode(CameraInfo(stamp_ns=stamp, seq=self.seq, width=self.w, height=self.h, fx=120.0,
                                             fy=120.0, cx=80.0, cy=60.0, T_vehicle_camera=EYE)),
        }
        for k, pub in (("camera/rgb", self.rgb), ("camera/depth", self.depth), ("camera/info", self.info)):
            pub.put(payloads[k])
            self.sent[k].append(hashlib.sha256(payloads[k]).hexdigest())
        self.sent_at.append((self.seq, time.time()))

    def run(self, n: int, rate_hz: float = 30.0) -> None:
        t0 = time.monotonic()
        for i in range(n):
            self.publish(i)
            delay = t0 + (i + 1) / rate_hz - time.monotonic()
            if delay > 0:
                time.sleep(delay)


def stop(proc: subprocess.Popen, timeout: float = 30) -> tuple[int, str, str]:
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def node_available() -> str | None:
    """Why the JS reader check cannot run here, or None when it can (installs the npm packages)."""
    from shutil import which

    if which("node") is None or which("npm") is None:
        return "node/npm not installed"
    if not (JS_DIR / "node_modules" / "@mcap" / "core").exists():
        cmd = ["npm", "ci"] if (JS_DIR / "package-lock.json").exists() else ["npm", "install"]
        r = subprocess.run(cmd + ["--no-audit", "--no-fund"], cwd=JS_DIR, capture_output=True, text=True,
                           timeout=300, env={**os.environ, "npm_config_update_notifier": "false"})
        if r.returncode != 0:
            return f"`{' '.join(cmd)}` in {JS_DIR} failed: {r.stderr[-500:]}"
    return None
