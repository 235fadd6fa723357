"""Helpers for tests and benchmarks of recording and replay (as rowpilot.testing is for graphs).

Real parts only: Zenoh sessions, `rowpilot` subprocesses, MCAP files written by the real recorder.
"""
from __future__ import annotations

import hashlib
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import zenoh

from rowpilot.bus import free_port
from rowpilot.frames import FRAME_ENCODING
from rowpilot.messages import encode, encoding_for
from rowpilot.messages.camera import CameraInfo, Frame, pack_frame
from rowpilot.messages.common import Health
from rowpilot.recorder.writer import Recorder, RecorderParams
from rowpilot.testing import Inbox

EYE = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]


def rowpilot(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "rowpilot.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def run_rowpilot(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rowpilot.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


class Collector(Inbox):
    """Subscribe to a key expression and keep (key, encoding, payload) of every sample."""

    def __init__(self, session, key: str):
        super().__init__(lambda s: (str(s.key_expr), str(s.encoding), s.payload.to_bytes()))
        self.samples: list[tuple[str, str, bytes]] = self.got
        self._sub = session.declare_subscriber(key, self)

    def wait(self, n: int = 1, timeout_s: float = 20.0) -> bool:
        return super().wait(n, timeout_s)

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


T0 = 1_700_000_000_123_456_789

# What a record_fixes recording replays through: the real Kalman fuser, in lockstep through
# rowpilot.node, on the fixes the recording holds in place of the gnss driver
FUSER_GRAPH = textwrap.dedent("""
    namespace: rover/1
    nodes:
      - name: gnss                        # a source: the recording stands in for it
        run: rowpilot.drivers.gnss
        outputs: {fix: gnss/fix}
      - name: fuser
        run: rowpilot.nodes.fuser
        params: {guidance: first-pass}
        inputs: {fix: gnss/fix}
        outputs: [state]
""")


def write_sample_recording(path, n=30, **params):
    """A small recording made by the real Recorder (no bus): rgb + depth frames, CameraInfo, Health.

    Returns (files, [(key, payload), ...] in put order). Frame i is stamped T0 + i * 33.3 ms and
    received 1 ms later.
    """
    rec = Recorder(RecorderParams(output=str(path), **params)).start()
    rng = np.random.default_rng(7)
    payloads = []
    for i in range(n):
        stamp = T0 + i * 33_333_333
        rgb = rng.integers(0, 256, (24, 32, 3), dtype=np.uint8)
        depth = (np.arange(24 * 32, dtype=np.uint16).reshape(24, 32) + i)
        for key, enc, payload in (
            ("rover/1/camera/rgb", FRAME_ENCODING, pack_frame(Frame(stamp, i + 1, "bgr8", rgb))),
            ("rover/1/camera/depth", FRAME_ENCODING, pack_frame(Frame(stamp, i + 1, "16UC1", depth))),
            ("rover/1/camera/info", encoding_for(CameraInfo),
             encode(CameraInfo(stamp_ns=stamp, seq=i + 1, width=32, height=24, fx=30.0, fy=30.0, cx=16.0, cy=12.0,
                               T_vehicle_camera=EYE))),
            ("rover/1/node/rows/health", encoding_for(Health),
             encode(Health(stamp_ns=stamp, seq=i + 1, node="rows", state="running", pid=1, rate_hz=30.0,
                           received=i, processed=i, dropped=0, errors=0))),
        ):
            rec.put(key, enc, payload, stamp + 1_000_000, block=True)
            payloads.append((key, payload))
    files = rec.stop()
    return files, payloads


def real_fixes(log) -> list:
    """Fix messages from a real NMEA log, decoded by the gnss part's own CLI (`rowpilot gnss parse`)."""
    import json
    import subprocess
    import sys

    from rowpilot.messages.gnss import Fix

    r = subprocess.run([sys.executable, "-m", "rowpilot.cli", "gnss", "parse", str(log)], capture_output=True,
                       text=True, timeout=60)
    if r.returncode != 0:
        raise RuntimeError(f"rowpilot gnss parse {log}: {r.stderr[-2000:]}")
    rows = [json.loads(line) for line in r.stdout.splitlines() if line.strip()]
    fields = set(Fix.__struct_fields__)
    return [Fix(stamp_ns=d["time_ns"], seq=i + 1, **{k: v for k, v in d.items() if k in fields and k not in
                                                     ("stamp_ns", "seq")}) for i, d in enumerate(rows)]


def replay_through_twice(recording, graph_text: str, tmp_path, timeout: float = 180) -> list:
    """`rowpilot replay RECORDING --through graph -o OUT` twice; the two OUT paths (each run must succeed)."""
    graph = Path(tmp_path) / "graph.yaml"
    graph.write_text(graph_text)
    outs = []
    for k in range(2):
        out = Path(tmp_path) / f"out{k}.mcap"
        r = run_rowpilot("replay", str(recording), "--through", str(graph), "-o", str(out), "--no-progress",
                         timeout=timeout)
        assert r.returncode == 0, r.stderr[-3000:]
        outs.append(out)
    return outs


def record_fixes(path, fixes, *, period_ns: int | None = None, latency_ns: int = 20_000_000) -> str:
    """Record Fix messages on rover/1/gnss/fix, received latency_ns after their stamp; with period_ns
    they are restamped T0, T0 + period_ns, ... (seq 1, 2, ...) first."""
    import msgspec

    from rowpilot.messages.gnss import Fix

    if period_ns is not None:
        fixes = [msgspec.structs.replace(f, stamp_ns=T0 + i * period_ns, seq=i + 1) for i, f in enumerate(fixes)]
    rec = Recorder(RecorderParams(output=str(path))).start()
    for f in fixes:
        rec.put("rover/1/gnss/fix", encoding_for(Fix), encode(f), f.stamp_ns + latency_ns, block=True)
    return rec.stop()[0]


def write_detections_recording(path, n=5) -> str:
    """RowsMsg (two rows, with image polylines) and BollsMsg (one boll with, one without a 3-D
    position) on rover/1/rows and rover/1/bolls, n of each."""
    from rowpilot.messages.bolls import BollsMsg, TrackedBoll
    from rowpilot.messages.rows import RowLine, RowsMsg

    rec = Recorder(RecorderParams(output=str(path))).start()
    for i in range(n):
        stamp = T0 + i * 100_000_000
        rows = RowsMsg(stamp_ns=stamp, seq=i + 1, method="pattern", quality="good", confidence=0.9,
                       rows=[RowLine(offset_m=0.375, heading_rad=0.05, polyline_px=[[100.0, 700.0], [600.0, 100.0]]),
                             RowLine(offset_m=-0.375, heading_rad=0.05, polyline_px=[[900.0, 700.0], [700.0, 100.0]])],
                       image_width_px=1280, image_height_px=720)
        bolls = BollsMsg(stamp_ns=stamp, seq=i + 1, matches=40, detections=2, frame_ok=True, homography=None,
                         bolls=[TrackedBoll(id=1, u_px=640.0, v_px=360.0, x_m=1.2, y_m=0.1, z_m=0.8,
                                            height_above_ground_m=0.8, height_count=3, observations=4, observed=True,
                                            last_seen_ns=stamp),
                                TrackedBoll(id=2, u_px=100.0, v_px=50.0, x_m=None, y_m=None, z_m=None,
                                            height_above_ground_m=None, height_count=0, observations=1,
                                            observed=True, last_seen_ns=stamp)])
        rec.put("rover/1/rows", encoding_for(RowsMsg), encode(rows), stamp + 5_000_000, block=True)
        rec.put("rover/1/bolls", encoding_for(BollsMsg), encode(bolls), stamp + 6_000_000, block=True)
    return rec.stop()[0]


OVERLAY_CAMERA = dict(width=640, height=480, fx=500.0, fy=500.0, cx=320.0, cy=240.0)
OVERLAY_MOUNT = dict(x_m=0.5, y_m=0.0, z_m=1.5, pitch_down_deg=30.0)  # looks at the ground 1.5/tan 30° ahead


def write_overlays_recording(path, n=3, D=(0.0, 0.0, 0.0, 0.0, 0.0)) -> tuple[str, dict]:
    """CameraInfo (640x480, mounted OVERLAY_MOUNT, distortion D), EdgeMsg, HeadlandMsg and State on
    rover/1, n of each, and one EdgeMsg on rover/1/edge before the first CameraInfo.

    Returns (file, {"camera", "edge", "headland", "state": the last message of each}).
    """
    from rowpilot.geometry import mount_transform
    from rowpilot.messages.edge import EdgeMsg
    from rowpilot.messages.headland import HeadlandMsg
    from rowpilot.messages.state import State

    T = mount_transform(**OVERLAY_MOUNT)
    rec = Recorder(RecorderParams(output=str(path))).start()
    early = EdgeMsg(stamp_ns=T0 - 1_000_000, seq=1, state="detect_start", quality="none", reason="no depth yet")
    rec.put("rover/1/edge", encoding_for(EdgeMsg), encode(early), T0 - 500_000, block=True)
    ahead = float(0.5 + 1.5 / np.tan(np.radians(30.0)))  # x of the ground point on the optical axis
    last = {}
    for i in range(n):
        stamp = T0 + i * 200_000_000
        cam = CameraInfo(stamp_ns=stamp, seq=i + 1, **OVERLAY_CAMERA, D=list(D),
                         T_vehicle_camera=[float(v) for v in T.ravel()], frame_id="camera")
        edge = EdgeMsg(stamp_ns=stamp, seq=i + 2, state="guidance", quality="ok", lateral_offset_m=0.6,
                       heading_rad=0.08, confidence=0.9, candidates_x_m=[2.0, 3.0, 4.0, 5.0],
                       candidates_y_m=[0.75, 0.85, 0.9, 1.5], candidates_inlier=[True, True, True, False])
        # rows heading 0.1 rad; the headland point on the vehicle's optical axis line (y = 0)
        head = HeadlandMsg(stamp_ns=stamp, seq=i + 1, detected=True, state="guidance", confidence=0.8,
                           distance_m=ahead, x_m=ahead, y_m=0.0, z_m=0.0, row_heading_rad=0.1,
                           bbox_px=[100.0, 200.0, 540.0, 300.0], turn="left", pattern="u",
                           path_x_m=[0.0, 1.0, 2.0, 2.5], path_y_m=[0.0, 0.0, 0.3, 0.9],
                           path_u_px=[320.0, 330.0, 350.0], path_v_px=[470.0, 400.0, 300.0])
        state = State(stamp_ns=stamp, seq=i + 1, datum_lat_deg=31.4667, datum_lon_deg=-83.5167, datum_alt_m=100.0,
                      x_east_m=10.0 + i, y_north_m=5.0, yaw_rad=float(np.pi / 2), speed_mps=1.0, yaw_rate_radps=0.0,
                      lat_deg=31.4667, lon_deg=-83.5167, covariance=[0.0] * 25)
        for key, m in (("camera/info", cam), ("edge", edge), ("headland", head), ("state", state)):
            rec.put(f"rover/1/{key}", encoding_for(type(m)), encode(m), stamp + 5_000_000, block=True)
        last = {"camera": cam, "edge": edge, "headland": head, "state": state}
    return rec.stop()[0], last


# -- traffic at simulated times (the memory benchmark and test) ---------------------------------------
class Stream:
    """One key's traffic: template payloads cycled at `rate_hz`, each re-stamped (stamp_ns, seq).

    templates: frames as rowpilot Frames, JSON messages as msgspec Structs, anything else as bytes.
    """

    def __init__(self, key: str, encoding: str, rate_hz: float, templates: list):
        if rate_hz <= 0 or not templates:
            raise ValueError(f"{key}: a stream needs a positive rate and at least one template")
        self.key, self.encoding, self.rate_hz, self.templates = key, encoding, float(rate_hz), list(templates)
        self.sent = 0
        self.sent_bytes = 0

    def payload(self, i: int, stamp_ns: int) -> bytes:
        import msgspec

        from rowpilot.messages.camera import pack_frame_header

        t = self.templates[i % len(self.templates)]
        if isinstance(t, Frame):
            head = pack_frame_header(stamp_ns, i + 1, t.encoding, t.data.shape[1], t.data.shape[0], t.data.strides[0])
            return b"".join((head, t.data.data))  # one copy, as the recorder's frame callback makes
        if isinstance(t, msgspec.Struct):
            return encode(msgspec.structs.replace(t, stamp_ns=stamp_ns, seq=i + 1))
        return bytes(t)


def push_traffic(rec: Recorder, streams: list[Stream], t0_ns: int, seconds: int, *, start_s: int = 0,
                 latency_ns: int = 1_000_000, on_second=None) -> int:
    """Put `seconds` simulated seconds of every stream into `rec` (log_time = stamp + latency_ns), in
    time order, as fast as the writer takes them: after each simulated second, wait until the
    writer has written it (so the queue holds about one second, as it does live), then call
    on_second(simulated seconds done). Returns the number of samples put."""
    n = 0
    for s in range(start_s, start_s + seconds):
        events = []
        for j, st in enumerate(streams):
            k0, k1 = int(np.floor(s * st.rate_hz)), int(np.floor((s + 1) * st.rate_hz))
            for k in range(k0, k1):
                events.append((t0_ns + int(round(k * 1e9 / st.rate_hz)), j, k))
        events.sort()
        for stamp, j, k in events:
            st = streams[j]
            payload = st.payload(k, stamp)
            rec.put(st.key, st.encoding, payload, stamp + latency_ns, block=True)
            st.sent += 1
            st.sent_bytes += len(payload)
        n += len(events)
        if not rec.drain(60.0):
            raise TimeoutError(f"the recorder did not write simulated second {s} within 60 s")
        if on_second is not None:
            on_second(s + 1)
    return n


def synthetic_streams(ns: str = "rover/1", width: int = 64, height: int = 48, camera_hz: float = 5.0) -> list[Stream]:
    """A small stand-in for the default graph's traffic (no recording needed): rgb + depth frames,
    CameraInfo, rows, edge and Health at the camera rate, Fix and State at 10 Hz, the clock at 100 Hz."""
    from rowpilot.messages.common import Clock
    from rowpilot.messages.edge import EdgeMsg
    from rowpilot.messages.rows import RowLine, RowsMsg
    from rowpilot.messages.state import State

    rng = np.random.default_rng(3)
    rgb = [Frame(0, 0, "bgr8", rng.integers(0, 256, (height, width, 3), dtype=np.uint8)) for _ in range(4)]
    depth = [Frame(0, 0, "16UC1", rng.integers(300, 5000, (height, width), dtype=np.uint16)) for _ in range(4)]
    info = CameraInfo(stamp_ns=0, seq=0, width=width, height=height, fx=50.0, fy=50.0, cx=width / 2, cy=height / 2,
                      T_vehicle_camera=EYE)
    rows = RowsMsg(stamp_ns=0, seq=0, method="depth-window", quality="good", confidence=0.9,
                   rows=[RowLine(offset_m=o, heading_rad=0.02, polyline_px=[[10.0, 40.0], [30.0, 5.0]]) for o in (-0.45, 0.45)])
    edge = EdgeMsg(stamp_ns=0, seq=0, state="guidance", quality="ok", lateral_offset_m=0.5, heading_rad=0.0,
                   candidates_x_m=[2.0, 3.0], candidates_y_m=[0.5, 0.5], candidates_inlier=[True, True])
    state = State(stamp_ns=0, seq=0, datum_lat_deg=31.4667, datum_lon_deg=-83.5167, datum_alt_m=0.0, x_east_m=1.0,
                  y_north_m=2.0, yaw_rad=0.1, speed_mps=0.8, yaw_rate_radps=0.0, lat_deg=31.4667, lon_deg=-83.5167,
                  covariance=[0.0] * 25)
    health = Health(stamp_ns=0, seq=0, node="rows", state="running", pid=1, rate_hz=5.0, received=1, processed=1,
                    dropped=0, errors=0)
    js = lambda m: encoding_for(type(m))  # noqa: E731
    return [
        Stream(f"{ns}/camera/rgb", FRAME_ENCODING, camera_hz, rgb),
        Stream(f"{ns}/camera/depth", FRAME_ENCODING, camera_hz, depth),
        Stream(f"{ns}/camera/info", js(info), camera_hz, [info]),
        Stream(f"{ns}/rows", js(rows), camera_hz, [rows]),
        Stream(f"{ns}/edge", js(edge), camera_hz, [edge]),
        Stream(f"{ns}/state", js(state), 10.0, [state]),
        Stream(f"{ns}/clock", encoding_for(Clock), 100.0, [Clock(stamp_ns=0, seq=0)]),
        Stream(f"{ns}/node/rows/health", js(health), 2.0, [health]),
    ]
