"""Bus benchmark: frames (rowpilot.frames) against a plain Zenoh put of bytes and an OS pipe.

    python bench/bus.py [--seconds 10] [--rate 30] [--subs 1,3] [--payloads 8,4096,921600,4608000]

One publisher process and 1, then 3, subscriber processes; for each payload and transport, `rate`
Hz for `seconds`, after a warm-up that is not counted. Latency is from just before the publish
call (for frames: after the producer wrote the pixels into the loaned sample, just before `send`)
to the subscriber holding a numpy array of the payload, both read from CLOCK_MONOTONIC (shared by
all processes of the host). Loss is frames sent in the window and not received, summed over the
subscribers. CPU is each subscriber process's user+system time over the window, in % of one core.

Payloads as frames: 8 B = mono8 8x1, 4 KB = mono8 64x64, 921 KB = bgr8 640x480, 4.6 MB = the bytes
of a 720p bgr8 image plus its 720p 16UC1 depth, carried as one mono8 1280x3600 frame (one sample,
like the baselines' one message). The `pair` row sends the real thing: a bgr8 frame on camera/rgb
and a 16UC1 frame on camera/depth, latency until the subscriber holds both.

The last line is `summary: ...` (3 subscribers; baseline = zenoh put).
"""
from __future__ import annotations

import argparse
import json
import os
import select
import socket
import struct
import subprocess
import sys
import threading
import time

import numpy as np

PREFIX = struct.Struct("<QQQ")  # seq, t0_ns, payload length (bytes transports)
PAYLOADS = (8, 4096, 921_600, 4_608_000)
TRANSPORTS = ("frames", "zenoh", "pipe")


def frame_layout(nbytes: int) -> tuple[str, int, int]:
    """(encoding, width, height) of the frame that carries a payload of `nbytes`."""
    return {8: ("mono8", 8, 1), 4096: ("mono8", 64, 64), 921_600: ("bgr8", 640, 480),
            4_608_000: ("mono8", 1280, 3600)}.get(nbytes, ("mono8", nbytes, 1))


def label(nbytes: int) -> str:
    return {8: "8B", 4096: "4KB", 921_600: "921KB", 4_608_000: "4.6MB"}.get(nbytes, f"{nbytes}B")


def _session(hub: str, is_hub: bool):
    from rowpilot.bus import BusConfig, open_session

    return open_session(BusConfig(hub=hub), hub=is_hub)


def _say(**kw) -> None:
    sys.stdout.write(json.dumps(kw) + "\n")
    sys.stdout.flush()


# ---------------------------------------------------------------------------------------------
# publisher process
# ---------------------------------------------------------------------------------------------


def run_pub(a) -> None:
    go = threading.Event()
    stop = threading.Event()
    plan: dict = {}

    def control():
        for line in sys.stdin:
            word, *rest = line.split()
            if word == "go":
                plan["n"] = int(rest[0])
                go.set()
        stop.set()
        go.set()

    threading.Thread(target=control, daemon=True).start()
    period = 1.0 / a.rate
    seq = 0
    send = None
    session = None
    if a.transport == "pipe":
        fds = [int(f) for f in a.fds.split(",")]
        buf = bytearray(PREFIX.size + a.payload)
        view = memoryview(buf)

        def send(seq):
            t0 = time.monotonic_ns()
            PREFIX.pack_into(buf, 0, seq, t0, a.payload)
            for fd in fds:
                off = 0
                while off < len(buf):
                    off += os.write(fd, view[off:])
    elif a.transport == "zenoh":
        session = _session(a.hub, True)
        zpub = session.declare_publisher(a.key)
        buf = bytearray(PREFIX.size + a.payload)

        def send(seq):
            t0 = time.monotonic_ns()
            PREFIX.pack_into(buf, 0, seq, t0, a.payload)
            zpub.put(buf)
    else:
        from rowpilot.frames import FramePublisher

        session = _session(a.hub, True)
        if a.transport == "frames":
            enc, w, h = frame_layout(a.payload)
            pub = FramePublisher(session, a.key, max_bytes=max(a.payload, 64))

            def send(seq):
                loan = pub.loan(enc, w, h)
                loan.data.reshape(-1)[:64] = seq % 251  # the producer writes into the loan
                return pub.send(loan, time.monotonic_ns())
        else:  # pair: 720p bgr8 + 720p 16UC1 on two keys
            rgb = FramePublisher(session, a.key + "/rgb")
            depth = FramePublisher(session, a.key + "/depth")
            pub = rgb

            def send(seq):
                lr = rgb.loan("bgr8", 1280, 720)
                ld = depth.loan("16UC1", 1280, 720)
                lr.data[0, :8] = seq % 251
                ld.data[0, :8] = seq
                t0 = time.monotonic_ns()
                rgb.send(lr, t0)
                depth.send(ld, t0)

    _say(event="ready")
    t_next = time.monotonic()
    n_measured = None
    first = None
    while not stop.is_set():
        if go.is_set() and first is None:
            if a.transport in ("frames", "pair"):  # start once no Zenoh copy is being made
                deadline = time.monotonic() + 5
                while pub.remote_subscribers and time.monotonic() < deadline:
                    send(seq)
                    seq += 1
                    time.sleep(period)
                _say(event="zenoh_copies", remote=pub.remote_subscribers,
                     sent_zenoh=pub.counters["sent_zenoh"])
            first, n_measured = seq, plan["n"]
            t_next = time.monotonic()
        send(seq)
        seq += 1
        if first is not None and seq >= first + n_measured:
            extra = pub.counters["sent_zenoh"] if a.transport in ("frames", "pair") else 0
            _say(event="done", first=first, last=seq - 1, sent_zenoh=extra)
            first = None
            go.clear()
            n_measured = None
        t_next += period
        time.sleep(max(0.0, t_next - time.monotonic()))
    if session is not None:
        session.close()


# ---------------------------------------------------------------------------------------------
# subscriber process
# ---------------------------------------------------------------------------------------------


def run_sub(a) -> None:
    record: list[tuple[int, float]] = []  # (seq, latency ms)
    warm = threading.Event()
    lock = threading.Lock()

    def got(seq: int, t0: int, arr: np.ndarray) -> None:
        t1 = time.monotonic_ns()
        if arr.size == 0:
            return
        with lock:
            record.append((seq, (t1 - t0) / 1e6))
        if not warm.is_set():
            warm.set()
            _say(event="warm")

    session = None
    keep = []
    if a.transport == "pipe":
        fd = int(a.fds)

        def reader():
            hdr = bytearray(PREFIX.size)
            while True:
                if not _read_exact(fd, hdr):
                    return
                seq, t0, n = PREFIX.unpack(hdr)
                body = bytearray(n)
                if not _read_exact(fd, body):
                    return
                got(seq, t0, np.frombuffer(body, np.uint8))

        threading.Thread(target=reader, daemon=True).start()
    elif a.transport == "zenoh":
        session = _session(a.hub, False)

        def on_sample(sample):
            b = sample.payload.to_bytes()
            seq, t0, n = PREFIX.unpack_from(b)
            got(seq, t0, np.frombuffer(b, np.uint8, count=n, offset=PREFIX.size))

        keep.append(session.declare_subscriber(a.key, on_sample))
    elif a.transport == "frames":
        from rowpilot.frames import FrameSubscriber

        session = _session(a.hub, False)

        def deliver(frame):
            if frame._keepalive.__class__.__name__ != "_Lease":  # count only shared-memory frames when warm
                if not warm.is_set():
                    return
            got(frame.seq, frame.stamp_ns, frame.data)

        keep.append(FrameSubscriber(session, a.key, deliver))
    else:  # pair
        from rowpilot.frames import FrameSubscriber

        session = _session(a.hub, False)
        halves: dict[int, dict] = {}

        def deliver(name, frame):
            if frame._keepalive.__class__.__name__ != "_Lease" and not warm.is_set():
                return
            with lock:
                h = halves.setdefault(frame.stamp_ns, {})
                h[name] = frame
                both = len(h) == 2
                if both:
                    del halves[frame.stamp_ns]
                    for k in [k for k in halves if k < frame.stamp_ns]:
                        del halves[k]
            if both:
                got(h["rgb"].seq, frame.stamp_ns, h["depth"].data)

        keep.append(FrameSubscriber(session, a.key + "/rgb", lambda f: deliver("rgb", f)))
        keep.append(FrameSubscriber(session, a.key + "/depth", lambda f: deliver("depth", f)))
    _say(event="ready")
    sys.stdin.readline()  # "stop"
    with lock:
        out = list(record)
    _say(event="result", record=out)
    for k in keep:
        (k.close if hasattr(k, "close") else k.undeclare)()
    if session is not None:
        session.close()


def _read_exact(fd: int, buf: bytearray) -> bool:
    view = memoryview(buf)
    off = 0
    while off < len(buf):
        n = os.readv(fd, [view[off:]])
        if n == 0:
            return False
        off += n
    return True


# ---------------------------------------------------------------------------------------------
# the orchestrator
# ---------------------------------------------------------------------------------------------


class Proc:
    def __init__(self, args: list[str], pass_fds=()):
        self.p = subprocess.Popen([sys.executable, __file__, *args], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, text=True, bufsize=1, pass_fds=pass_fds)
        self.buf = ""
        self.pending: list[dict] = []

    def expect(self, event: str, timeout_s: float) -> dict:
        """The next message of this `event` (messages of other events are kept for later)."""
        for i, msg in enumerate(self.pending):
            if msg.get("event") == event:
                return self.pending.pop(i)
        deadline = time.monotonic() + timeout_s
        while True:
            line = self._readline(deadline)
            if line is None:
                raise TimeoutError(f"no {event!r} from {self.p.args[2:6]} within {timeout_s} s")
            msg = json.loads(line)
            if msg.get("event") == event:
                return msg
            self.pending.append(msg)

    def _readline(self, deadline: float) -> str | None:
        while "\n" not in self.buf:
            left = deadline - time.monotonic()
            if left <= 0 or self.p.poll() is not None and not select.select([self.p.stdout], [], [], 0)[0]:
                return None
            r, _, _ = select.select([self.p.stdout], [], [], min(left, 0.5))
            if r:
                chunk = os.read(self.p.stdout.fileno(), 1 << 20).decode()
                if not chunk:
                    return None
                self.buf += chunk
        line, self.buf = self.buf.split("\n", 1)
        return line

    def tell(self, text: str) -> None:
        self.p.stdin.write(text + "\n")
        self.p.stdin.flush()

    def end(self) -> None:
        try:
            self.p.stdin.close()
        except OSError:
            pass
        try:
            self.p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def measure(transport: str, payload: int, nsubs: int, seconds: float, rate: float, run_id: str) -> dict:
    import psutil

    hub = f"tcp/127.0.0.1:{_free_port()}"
    key = f"bench/{run_id}/{transport}/{label(payload)}/{nsubs}"
    common = ["--transport", transport, "--payload", str(payload), "--hub", hub, "--key", key,
              "--rate", str(rate)]
    pipes = [os.pipe() for _ in range(nsubs)] if transport == "pipe" else []
    pub = Proc(["--role", "pub", *common, *(["--fds", ",".join(str(w) for _, w in pipes)] if pipes else [])],
               pass_fds=[w for _, w in pipes])
    subs = []
    try:
        pub.expect("ready", 30)
        for i in range(nsubs):
            extra = ["--fds", str(pipes[i][0])] if pipes else []
            subs.append(Proc(["--role", "sub", *common, *extra], pass_fds=[pipes[i][0]] if pipes else []))
        for r, w in pipes:
            os.close(r)
            os.close(w)
        for s in subs:
            s.expect("ready", 30)
        for s in subs:
            s.expect("warm", 30)
        time.sleep(0.5)  # let the switch-over settle (frames: Zenoh undeclared, matching false)
        n = int(round(seconds * rate))
        cpu0 = [psutil.Process(s.p.pid).cpu_times() for s in subs]
        t0 = time.monotonic()
        pub.tell(f"go {n}")
        copies = pub.expect("zenoh_copies", 15) if transport in ("frames", "pair") else {}
        if copies:
            t0 = time.monotonic()
            cpu0 = [psutil.Process(s.p.pid).cpu_times() for s in subs]
        done = pub.expect("done", seconds + 30)
        time.sleep(0.3)
        t1 = time.monotonic()
        cpu1 = [psutil.Process(s.p.pid).cpu_times() for s in subs]
        lat, lost, cpu = [], 0, []
        for s, c0, c1 in zip(subs, cpu0, cpu1):
            s.tell("stop")
            rec = s.expect("result", 30)["record"]
            inwin = {seq: ms for seq, ms in rec if done["first"] <= seq <= done["last"]}
            lat.extend(inwin.values())
            lost += n - len(inwin)
            cpu.append(100.0 * ((c1.user + c1.system) - (c0.user + c0.system)) / (t1 - t0))
        lat_a = np.asarray(lat) if lat else np.asarray([np.nan])
        return {"transport": transport, "payload": payload, "subs": nsubs, "sent": n * nsubs,
                "p50_ms": float(np.percentile(lat_a, 50)), "p99_ms": float(np.percentile(lat_a, 99)),
                "lost": lost, "cpu_pct": float(np.mean(cpu)),
                "zenoh_copies_in_window": done.get("sent_zenoh", 0) - copies.get("sent_zenoh", 0)}
    finally:
        for s in subs:
            s.end()
        pub.end()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="measured seconds per configuration")
    ap.add_argument("--rate", type=float, default=30.0, help="publish rate, Hz")
    ap.add_argument("--subs", default="1,3", help="subscriber counts, comma separated")
    ap.add_argument("--payloads", default=",".join(str(p) for p in PAYLOADS), help="payload bytes")
    ap.add_argument("--transports", default="frames,zenoh,pipe,pair",
                    help="frames, zenoh (plain put of bytes), pipe (OS pipe), pair (720p bgr8+16UC1, two keys)")
    ap.add_argument("--json", help="also write the rows to this file")
    ap.add_argument("--role", help=argparse.SUPPRESS)
    ap.add_argument("--transport", help=argparse.SUPPRESS)
    ap.add_argument("--payload", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--hub", help=argparse.SUPPRESS)
    ap.add_argument("--key", help=argparse.SUPPRESS)
    ap.add_argument("--fds", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.role == "pub":
        try:
            run_pub(a)
        except BrokenPipeError:  # the subscribers of a pipe row went away: the row is over
            pass
        return 0
    if a.role == "sub":
        run_sub(a)
        return 0

    run_id = f"{os.getpid()}"
    subs = [int(s) for s in a.subs.split(",")]
    payloads = [int(p) for p in a.payloads.split(",")]
    transports = a.transports.split(",")
    rows = []
    for nsubs in subs:
        for payload in payloads:
            for transport in transports:
                if transport == "pair" and payload != 4_608_000:
                    continue
                row = measure(transport, payload, nsubs, a.seconds, a.rate, run_id)
                rows.append(row)
                print(f"# {transport:6s} {label(payload):6s} subs={nsubs} p50={row['p50_ms']:.3f} ms "
                      f"p99={row['p99_ms']:.3f} ms lost={row['lost']}/{row['sent']} "
                      f"cpu={row['cpu_pct']:.1f}%", file=sys.stderr, flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    print(f"{a.rate:g} Hz for {a.seconds:g} s per row; latency publish -> subscriber holding a numpy array; "
          f"CPU per subscriber in % of one core\n")
    print("| transport | payload | subs | p50 ms | p99 ms | lost | CPU/sub % |")
    print("|---|---|---|---|---|---|---|")
    names = {"frames": "frames (iceoryx2, written into the loan)", "zenoh": "zenoh put of bytes",
             "pipe": "OS pipe", "pair": "frames, 720p bgr8 + 16UC1 on 2 keys"}
    for r in rows:
        print(f"| {names[r['transport']]} | {label(r['payload'])} | {r['subs']} | {r['p50_ms']:.2f} | "
              f"{r['p99_ms']:.2f} | {r['lost']} of {r['sent']} | {r['cpu_pct']:.1f} |")

    def pick(transport, payload, nsubs=3):
        for r in rows:
            if (r["transport"], r["payload"], r["subs"]) == (transport, payload, nsubs):
                return r
        return {"p50_ms": float("nan"), "p99_ms": float("nan"), "lost": -1}

    big, small = 4_608_000, 8
    print()
    print(f"summary: p50_ms_4.6MB={pick('frames', big)['p50_ms']:.3f} p50_ms_8B={pick('frames', small)['p50_ms']:.3f} "
          f"p99_ms_4.6MB={pick('frames', big)['p99_ms']:.3f} pipe_p99_ms_4.6MB={pick('pipe', big)['p99_ms']:.3f} "
          f"loss_4.6MB={pick('frames', big)['lost']} baseline_p50_ms_4.6MB={pick('zenoh', big)['p50_ms']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
