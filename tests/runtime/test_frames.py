"""rowpilot.frames between real processes: iceoryx2 on this host, Zenoh as the fallback.

Each test starts publisher / subscriber processes (this file run as a script, see `_child`), over
a Zenoh hub session held by the test, in a namespace of its own. Children print one JSON line per
event; the test waits for lines with deadlines, never fixed sleeps.
"""
from __future__ import annotations

import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import zenoh

from rowpilot import bus
from rowpilot.errors import DecodeError
from rowpilot.frames import FRAME_ENCODING, FramePublisher, FrameSubscriber, service_name
from rowpilot.messages.camera import pack_frame_header

W, H = 1280, 720
KEYS = ("camera/rgb", "camera/depth")


# ---------------------------------------------------------------------------------------------
# sessions
# ---------------------------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def open_session(hub: str, *, is_hub: bool) -> zenoh.Session:
    """Peer session, multicast scouting off, loopback only: the runtime's own configuration."""
    return bus.open_session(bus.BusConfig(hub=hub), hub=is_hub)


# ---------------------------------------------------------------------------------------------
# what the children do
# ---------------------------------------------------------------------------------------------


def _fill(data: np.ndarray, seq: int, gen: int) -> None:
    """A frame content that differs per seq and per publisher generation."""
    flat = data.reshape(-1)
    flat[:] = (np.arange(flat.size, dtype=np.uint32) * (seq + 7) + gen).astype(flat.dtype, copy=False)
    flat[0] = gen


def _crc(data: np.ndarray) -> int:
    return zlib.crc32(np.ascontiguousarray(data).data)


def _emit(**kw) -> None:
    sys.stdout.write(json.dumps(kw) + "\n")
    sys.stdout.flush()


def _child_pub(hub: str, ns: str, gen: int, count: int) -> None:
    session = open_session(hub, is_hub=False)
    pubs = {k: FramePublisher(session, f"{ns}/{k}") for k in KEYS}
    _emit(event="ready", shm=all(p.shared_memory for p in pubs.values()))
    stop = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
    period = 1 / 30
    t_next = time.monotonic()
    for i in range(count):
        if stop.is_set():
            break
        worst = 0.0
        for k, enc in zip(KEYS, ("bgr8", "16UC1")):
            loan = pubs[k].loan(enc, W, H)
            _fill(loan.data, i, gen)
            crc = _crc(loan.data)
            t0 = time.monotonic()
            seq = pubs[k].send(loan, time.time_ns())
            worst = max(worst, time.monotonic() - t0)
            _emit(event="sent", key=k, seq=seq, crc=crc, gen=gen, send_s=worst,
                  remote=pubs[k].remote_subscribers, zenoh=pubs[k].counters["sent_zenoh"])
        t_next += period
        time.sleep(max(0.0, t_next - time.monotonic()))
    for p in pubs.values():
        p.close()
    session.close()
    _emit(event="closed")


def _child_sub(hub: str, ns: str, mode: str) -> None:
    session = open_session(hub, is_hub=False)
    held: list = []
    first_shm: dict = {}
    lock = threading.Lock()

    def deliver(key: str, frame) -> None:
        if mode == "hog":  # holds every frame and is slow: it must hurt nobody but itself
            held.append(frame)
            time.sleep(0.2)
        elif key not in first_shm and frame._keepalive.__class__.__name__ == "_Lease":
            first_shm[key] = (frame, _crc(frame.data))  # kept: must stay valid whatever happens
        with lock:
            kept = first_shm.get(key)
            _emit(event="frame", key=key, seq=frame.seq, crc=_crc(frame.data), gen=int(frame.data.reshape(-1)[0]),
                  encoding=frame.encoding, shape=list(frame.data.shape), dtype=str(frame.data.dtype),
                  shm=subs[key].shared_memory and frame._keepalive.__class__.__name__ == "_Lease",
                  copied=subs[key].counters["copied_over_borrow_limit"],
                  kept_intact=None if kept is None else _crc(kept[0].data) == kept[1])

    subs: dict[str, FrameSubscriber] = {}
    for k in KEYS:
        subs[k] = FrameSubscriber(session, f"{ns}/{k}", lambda f, k=k: deliver(k, f),
                                  on_error=lambda e: _emit(event="error", error=str(e)),
                                  shared_memory=(mode != "zenoh"))
    if mode == "hog":  # plus a raw iceoryx2 subscriber port that never receives
        _raw_never_reading_port(f"{ns}/{KEYS[0]}")
    _emit(event="ready")
    sys.stdin.read()  # until the test closes our stdin
    for s in subs.values():
        s.close()
    session.close()


def _raw_never_reading_port(key: str) -> None:
    import ctypes

    import iceoryx2 as iox

    node = iox.NodeBuilder.new().signal_handling_mode(iox.SignalHandlingMode.Disabled).create(iox.ServiceType.Ipc)
    deadline = time.monotonic() + 20
    while True:
        try:
            ps = (node.service_builder(iox.ServiceName.new(service_name(key)))
                  .publish_subscribe(iox.Slice[ctypes.c_uint8]).max_publishers(1).max_subscribers(1)
                  .max_nodes(1).subscriber_max_buffer_size(1).subscriber_max_borrowed_samples(1)
                  .history_size(0).enable_safe_overflow(True).open())
            break
        except Exception:  # noqa: BLE001 -- the publisher is not up yet
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)
    _raw_never_reading_port.keep = (node, ps, ps.subscriber_builder().create())


def _child(argv: list[str]) -> None:
    role, hub, ns = argv[:3]
    if role == "pub":
        _child_pub(hub, ns, int(argv[3]), int(argv[4]))
    else:
        _child_sub(hub, ns, argv[3])


# ---------------------------------------------------------------------------------------------
# test-side helpers
# ---------------------------------------------------------------------------------------------


class Child:
    """A child process whose JSON stdout lines arrive on a queue."""

    def __init__(self, *args: str):
        self.proc = subprocess.Popen([sys.executable, __file__, *args], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, bufsize=1)
        self.lines: queue.Queue = queue.Queue()
        self.seen: list[dict] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            try:
                self.lines.put(json.loads(line))
            except ValueError:
                self.lines.put({"event": "garbage", "line": line})

    def wait(self, pred, timeout_s: float, what: str) -> dict:
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                tail = self.seen[-3:]
                raise AssertionError(f"timed out after {timeout_s} s waiting for {what}; last lines {tail}")
            try:
                msg = self.lines.get(timeout=min(left, 0.5))
            except queue.Empty:
                if self.proc.poll() is not None and self.lines.empty():
                    raise AssertionError(f"child exited ({self.proc.returncode}) while waiting for {what}")
                continue
            self.seen.append(msg)
            if msg.get("event") == "error" and "expect_errors" not in what:
                raise AssertionError(f"child reported an error: {msg['error']}")
            if pred(msg):
                return msg

    def stop(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()
            except OSError:
                pass
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait()


@pytest.fixture
def hub():
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    session = open_session(endpoint, is_hub=True)
    children: list[Child] = []

    def spawn(*args: str) -> Child:
        c = Child(*args)
        children.append(c)
        return c

    ns = f"test/{uuid.uuid4().hex[:8]}"
    yield endpoint, ns, spawn, session
    for c in children:
        c.stop()
    session.close()


def _sent_crcs(pub: Child) -> dict[tuple[str, int, int], int]:
    return {(m["key"], m["gen"], m["seq"]): m["crc"] for m in pub.seen if m.get("event") == "sent"}


def _drain(child: Child) -> None:
    while True:
        try:
            child.seen.append(child.lines.get_nowait())
        except queue.Empty:
            return


def _check_frames_intact(sub: Child, pub: Child) -> int:
    """Every frame the subscriber got has the checksum the publisher computed; returns the count."""
    _drain(sub)
    _drain(pub)
    got = [m for m in sub.seen if m.get("event") == "frame"]
    gen = max((m["gen"] for m in got), default=0)
    for key in KEYS:
        last = max((m["seq"] for m in got if m["gen"] == gen and m["key"] == key), default=-1)

        def pred(m, key=key, last=last):
            return m.get("event") == "sent" and m["gen"] == gen and m["key"] == key and m["seq"] >= last

        if not any(pred(m) for m in pub.seen):
            pub.wait(pred, 10, f"the publisher's line for {key} seq {last}")
    sent = _sent_crcs(pub)
    n = 0
    for m in sub.seen:
        if m.get("event") != "frame":
            continue
        want = sent.get((m["key"], m["gen"], m["seq"]))
        if want is None:
            continue  # sent after we last read the publisher's lines
        assert m["crc"] == want, f"{m['key']} seq {m['seq']}: crc {m['crc']:#x}, publisher wrote {want:#x}"
        expected = ([H, W, 3], "uint8", "bgr8") if m["key"] == "camera/rgb" else ([H, W], "uint16", "16UC1")
        assert (m["shape"], m["dtype"], m["encoding"]) == expected
        n += 1
    return n


def _frames_via_shm(child: Child, n: int, timeout_s: float, gen: int = 1) -> None:
    """Wait until `n` frames of each key of publisher generation `gen` came through shared memory."""
    got = {k: 0 for k in KEYS}

    def pred(m):
        if m.get("event") == "frame" and m["shm"] and m["gen"] == gen:
            got[m["key"]] += 1
        return all(v >= n for v in got.values())

    child.wait(pred, timeout_s, f"{n} shared-memory frames per key from generation {gen}")


# ---------------------------------------------------------------------------------------------
# tests
# ---------------------------------------------------------------------------------------------


def test_720p_bgr_and_depth_reach_two_subscriber_processes_intact_over_shared_memory(hub):
    endpoint, ns, spawn, _ = hub
    pub = spawn("pub", endpoint, ns, "1", "100000")
    assert pub.wait(lambda m: m["event"] == "ready", 30, "publisher ready")["shm"] is True
    subs = [spawn("sub", endpoint, ns, "shm") for _ in range(2)]
    for s in subs:
        s.wait(lambda m: m["event"] == "ready", 30, "subscriber ready")
    for s in subs:
        _frames_via_shm(s, 5, 30)
    for s in subs:
        assert _check_frames_intact(s, pub) >= 10
    # Every subscriber is local: they dropped Zenoh, the matching status went false, no more copies.
    pub.wait(lambda m: m["event"] == "sent" and m["remote"] is False, 10, "matching status false")
    zenoh_before = max(m["zenoh"] for m in pub.seen if m.get("event") == "sent" and m["key"] == KEYS[0])
    target = max(m["seq"] for m in pub.seen if m.get("event") == "sent") + 15
    pub.wait(lambda m: m["event"] == "sent" and m["key"] == KEYS[0] and m["seq"] >= target, 10, "15 more frames")
    assert max(m["zenoh"] for m in pub.seen if m.get("event") == "sent" and m["key"] == KEYS[0]) == zenoh_before


def test_subscriber_started_before_publisher_gets_shared_memory_frames(hub):
    endpoint, ns, spawn, _ = hub
    sub = spawn("sub", endpoint, ns, "shm")
    sub.wait(lambda m: m["event"] == "ready", 30, "subscriber ready")
    pub = spawn("pub", endpoint, ns, "1", "100000")
    _frames_via_shm(sub, 5, 30)
    assert _check_frames_intact(sub, pub) >= 10


def test_publisher_killed_with_sigkill_and_restarted_reaches_the_same_subscriber(hub):
    endpoint, ns, spawn, _ = hub
    sub = spawn("sub", endpoint, ns, "shm")
    sub.wait(lambda m: m["event"] == "ready", 30, "subscriber ready")
    first = spawn("pub", endpoint, ns, "1", "100000")
    _frames_via_shm(sub, 3, 30, gen=1)
    first.kill()
    t_killed = time.monotonic()
    second = spawn("pub", endpoint, ns, "2", "100000")
    _frames_via_shm(sub, 3, 30, gen=2)
    recovery_s = time.monotonic() - t_killed
    assert recovery_s < 20
    # The first shared-memory frame of the dead publisher, still held, still reads back intact.
    after = [m for m in sub.seen if m.get("event") == "frame" and m["gen"] == 2]
    assert after and all(m["kept_intact"] is True for m in after)
    assert _check_frames_intact(sub, second) >= 6


def test_a_subscriber_that_holds_frames_and_never_keeps_up_blocks_nobody(hub):
    endpoint, ns, spawn, _ = hub
    pub = spawn("pub", endpoint, ns, "1", "100000")
    pub.wait(lambda m: m["event"] == "ready", 30, "publisher ready")
    hog = spawn("sub", endpoint, ns, "hog")
    good = spawn("sub", endpoint, ns, "shm")
    for s in (hog, good):
        s.wait(lambda m: m["event"] == "ready", 30, "subscriber ready")
    _frames_via_shm(good, 5, 30)
    # The hog holds every frame it gets: past its borrow limit its frames are heap copies.
    hog.wait(lambda m: m["event"] == "frame" and m["copied"] > 0, 30, "hog over its borrow limit")
    # Meanwhile the good subscriber sees every frame of a 60-frame window, and sends stay short.
    _drain(good)
    start = max(m["seq"] for m in good.seen if m.get("event") == "frame" and m["key"] == KEYS[0])
    want = set(range(start + 1, start + 61))
    seen: set[int] = set()

    def pred(m):
        if m.get("event") == "frame" and m["key"] == KEYS[0] and m["seq"] in want:
            seen.add(m["seq"])
        return m.get("event") == "frame" and m["key"] == KEYS[0] and m["seq"] >= start + 60

    good.wait(pred, 30, "60 more frames")
    assert len(seen) >= 57, f"good subscriber missed {sorted(want - seen)[:10]}... while the hog held frames"
    _drain(pub)
    window = [m for m in pub.seen if m.get("event") == "sent" and m["seq"] in want]
    sends = [m["send_s"] for m in window]
    copies = window[-1]["zenoh"] - window[0]["zenoh"]
    # A publisher waiting on the hog would take its 0.2 s per frame; CPU contention on a shared
    # 2-core machine alone has been seen to push the median to ~10 ms.
    assert np.median(sends) < 0.05 and max(sends) < 0.25, \
        f"send took {np.median(sends):.4f} s (median), up to {max(sends):.3f} s; {copies} Zenoh copies in the window"
    assert _check_frames_intact(hog, pub) >= 3


def test_subscriber_without_shared_memory_gets_intact_frames_over_zenoh(hub):
    endpoint, ns, spawn, _ = hub
    pub = spawn("pub", endpoint, ns, "1", "100000")
    sub = spawn("sub", endpoint, ns, "zenoh")
    got = {k: 0 for k in KEYS}

    def pred(m):
        if m.get("event") == "frame":
            assert m["shm"] is False
            got[m["key"]] += 1
        return all(v >= 5 for v in got.values())

    sub.wait(pred, 40, "5 Zenoh frames per key")
    assert _check_frames_intact(sub, pub) >= 10
    pub.wait(lambda m: m["event"] == "sent" and m["remote"] is True and m["zenoh"] > 0, 10, "Zenoh copies")


def test_garbage_on_the_key_is_reported_through_on_error_and_frames_still_flow(hub):
    endpoint, ns, spawn, session = hub
    key = f"{ns}/camera/rgb"
    frames, errors = queue.Queue(), queue.Queue()
    sub = FrameSubscriber(session, key, frames.put, on_error=errors.put)
    other = open_session(endpoint, is_hub=False)
    try:
        zpub = other.declare_publisher(key, encoding=zenoh.Encoding(FRAME_ENCODING),
                                       congestion_control=zenoh.CongestionControl.BLOCK)
        deadline = time.monotonic() + 20
        while not zpub.matching_status.matching:  # our subscriber is known to the other session
            assert time.monotonic() < deadline, "subscriber never matched"
            time.sleep(0.01)
        header = pack_frame_header(123, 9, "bgr8", 640, 480, 640 * 3)
        good = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
        expected = [
            (b"short", "frame of 5 bytes is shorter than its 50-byte header"),
            (b"not a frame at all, just some bytes, long enough to hold a header" * 2, "not a rowpilot frame"),
            (header + b"\0" * 1000, "needs 921650 bytes, found 1050"),  # truncated 640x480 bgr8
            (pack_frame_header(5, 1, "yuv9", 4, 4, 4) + b"\0" * 16, "unknown frame encoding 'yuv9'"),
        ]
        # One at a time: the Zenoh path keeps only the newest few samples of a burst (latest-only).
        for payload, message in expected:
            zpub.put(payload)
            err = errors.get(timeout=10)
            assert isinstance(err, DecodeError) and message in str(err) and key in str(err), str(err)
        zpub.put(pack_frame_header(77, 3, "bgr8", 6, 4, 18) + good.tobytes())
        frame = frames.get(timeout=10)
        assert (frame.stamp_ns, frame.seq, frame.encoding) == (77, 3, "bgr8")
        np.testing.assert_array_equal(frame.data, good)
        assert sub.counters["decode_errors"] == 4
    finally:
        sub.close()
        other.close()


def test_close_removes_the_services_files_from_dev_shm(hub):
    _, ns, _, session = hub
    key = f"{ns}/camera/rgb"
    shm = Path("/dev/shm")
    if not shm.is_dir():
        pytest.skip("no /dev/shm on this host")
    before = set(os.listdir(shm))
    got = queue.Queue()
    pub = FramePublisher(session, key, max_bytes=64 * 64)
    sub = FrameSubscriber(session, key, got.put)
    deadline = time.monotonic() + 20
    while not sub.shared_memory:
        assert time.monotonic() < deadline, "subscriber never connected to the service"
        time.sleep(0.01)
    pub.publish(np.full((64, 64), 7, np.uint8), "mono8", 1)
    assert got.get(timeout=10).data[0, 0] == 7
    assert set(os.listdir(shm)) - before, "expected the service's files in /dev/shm"
    del got
    sub.close()
    pub.close()
    left = set(os.listdir(shm)) - before
    assert not left, f"left behind in /dev/shm: {sorted(left)}"


# ---------------------------------------------------------------------------------------------
# end to end: the node runtime's frame output and input, in a launched graph
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Params:
    """This file is also the node module of the graph below (`run: test_frames`)."""

    role: str = "source"  # "source": renders frames into loans; "sink": reports what it received


def main(node) -> None:
    p = node.params(Params)
    if p.role == "source":
        out = node.frame_output("rgb")
        for i, now_ns in enumerate(node.every(1 / 30)):
            loan = out.loan("bgr8", W, H)
            _fill(loan.data, i, 1)  # written straight into shared memory
            out.send(loan, now_ns)
    else:
        from rowpilot.messages.common import Log

        for frame in node.inputs("rgb"):
            report = {"seq": frame.seq, "crc": _crc(frame.data), "shape": list(frame.data.shape),
                      "shm": frame._keepalive.__class__.__name__ == "_Lease"}
            node.publish("report", Log(stamp_ns=frame.stamp_ns, node=node.name, level="info",
                                       text=json.dumps(report)))


GRAPH = """
namespace: {ns}
nodes:
  - name: cam
    run: test_frames
    params: {{role: source}}
    outputs: {{rgb: camera/rgb}}
  - name: check
    run: test_frames
    params: {{role: sink}}
    inputs: {{rgb: camera/rgb}}
    outputs: [report]
"""


def test_a_launched_graph_moves_frames_from_frame_output_to_inputs_through_shared_memory(tmp_path):
    from rowpilot import testing

    ns = f"test/{uuid.uuid4().hex[:8]}"
    with testing.launch_graph(GRAPH.format(ns=ns), tmp_path, pythonpath=[Path(__file__).parent]) as g:
        with testing.BusProbe(g.hub, g.namespace, ["report"]) as probe:
            msg = probe.wait("report", timeout_s=60, where=lambda m: json.loads(m.text)["shm"])
            got = json.loads(msg.text)
            assert got["shape"] == [H, W, 3]
            expected = np.empty((H, W, 3), np.uint8)
            _fill(expected, got["seq"], 1)
            assert got["crc"] == _crc(expected), "the frame the sink read is not the frame the source wrote"


if __name__ == "__main__":
    _child(sys.argv[1:])


def test_rowpilot_echo_on_a_camera_key_reads_shared_memory_and_stops_the_zenoh_copies(hub):
    """Watching a camera key by hand must not make the camera put a Zenoh copy of every frame."""
    hub_ep, ns, _, session = hub
    pub = FramePublisher(session, f"{ns}/camera/rgb", max_bytes=64 * 48 * 3,
                         domain=bus.BusConfig(hub=hub_ep).frames_domain)
    echo = subprocess.Popen([sys.executable, "-m", "rowpilot", "echo", "camera/rgb", "-n", "200", "--timeout", "30",
                             "--hub", hub_ep, "--namespace", ns], stdout=subprocess.PIPE, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(echo.stdout.readline, "")), daemon=True)
    reader.start()
    try:
        seq = 0
        while len(lines) < 20 and echo.poll() is None and seq < 1500:
            seq += 1
            pub.publish(np.full((48, 64, 3), seq % 255, np.uint8), "bgr8", seq)
            time.sleep(0.02)
        assert len(lines) >= 20 and all("Frame" in ln and "bgr8 64x48" in ln for ln in lines), lines[:3]
        copies = pub.counters["sent_zenoh"]
        for _ in range(50):  # echo is still listening: these go by shared memory only
            seq += 1
            pub.publish(np.full((48, 64, 3), seq % 255, np.uint8), "bgr8", seq)
            time.sleep(0.02)
        assert echo.poll() is None and len(lines) >= 60
        assert pub.counters["sent_zenoh"] == copies, "watching the key made the publisher copy frames to Zenoh"
    finally:
        echo.kill()
        echo.wait(10)
        pub.close()


def test_two_graphs_with_the_same_namespace_on_one_host_do_not_see_each_others_frames(hub):
    """iceoryx2 services are host-wide and named by key: the frames domain (the hub's port) keeps a
    second graph's camera/rgb out of the first graph's nodes."""
    _, ns, _, session = hub
    key = f"{ns}/camera/rgb"
    mine, other = (bus.BusConfig(hub=f"tcp/127.0.0.1:{p}").frames_domain for p in (7447, 7448))
    assert mine != other
    got = queue.Queue()
    pub_mine = FramePublisher(session, key, max_bytes=64 * 64, domain=mine, zenoh_copy="never")
    pub_other = FramePublisher(session, key, max_bytes=64 * 64, domain=other, zenoh_copy="never")
    sub = FrameSubscriber(session, key, got.put, domain=mine)
    try:
        deadline = time.monotonic() + 20
        while not sub.shared_memory:
            assert time.monotonic() < deadline, "subscriber never connected to its domain's service"
            time.sleep(0.01)
        for i in range(20):
            pub_other.publish(np.full((64, 64), 200, np.uint8), "mono8", i)
            pub_mine.publish(np.full((64, 64), 7, np.uint8), "mono8", i)
            time.sleep(0.01)
        values = []
        while len(values) < 20:
            values.append(int(got.get(timeout=10).data[0, 0]))
        time.sleep(0.2)
        while not got.empty():
            values.append(int(got.get().data[0, 0]))
        assert set(values) == {7}
    finally:
        sub.close()
        pub_mine.close()
        pub_other.close()
